//! Moments of a 3-vector sample up to third order (the per-channel radiance
//! of one path), accumulated in one pass: mean, covariance matrix and the
//! third central moment tensor, from sums of the data shifted by the first
//! sample (the shifted-data algorithm: constant data give exactly zero
//! variance, and cancellation is limited to the spread, not the level).
//!
//! The cross-check needs all three: the covariance because the channels of
//! one path are correlated (often exactly proportional), the third moments
//! for the skewness of a mean in any direction (its normal approximation).

use crate::radiance::Rgb;

/// Index of the unordered pair (c, d), c ≤ d, into a packed symmetric 3×3.
pub const PAIRS: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
/// The unordered triples (c ≤ d ≤ e) of a packed symmetric 3×3×3 tensor.
pub const TRIPLES: [(usize, usize, usize); 10] = [
    (0, 0, 0),
    (0, 0, 1),
    (0, 0, 2),
    (0, 1, 1),
    (0, 1, 2),
    (0, 2, 2),
    (1, 1, 1),
    (1, 1, 2),
    (1, 2, 2),
    (2, 2, 2),
];

/// Packed index of the pair {c, d}.
pub fn pair_index(c: usize, d: usize) -> usize {
    let (a, b) = if c <= d { (c, d) } else { (d, c) };
    PAIRS.iter().position(|&p| p == (a, b)).expect("c, d < 3")
}

/// Packed index of the triple {c, d, e}.
pub fn triple_index(c: usize, d: usize, e: usize) -> usize {
    let mut t = [c, d, e];
    t.sort_unstable();
    TRIPLES
        .iter()
        .position(|&p| p == (t[0], t[1], t[2]))
        .expect("c, d, e < 3")
}

/// One-pass accumulator of a 3-vector sample.
#[derive(Clone, Debug, Default)]
pub struct Moments3 {
    n: u64,
    nonzero: u64,
    shift: Rgb,
    s1: Rgb,
    s2: [f64; 6],
    s3: [f64; 10],
    max: f64,
}

/// What a [`Moments3`] summarises, as plain data.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MomentSummary {
    /// Sample size.
    pub n: u64,
    /// Samples that were not all zero.
    pub nonzero: u64,
    /// Sample mean.
    pub mean: Rgb,
    /// Sample covariance (divisor n − 1), packed as [`PAIRS`].
    pub cov: [f64; 6],
    /// Third central sample moment (divisor n), packed as [`TRIPLES`].
    pub m3: [f64; 10],
    /// Largest single sample component.
    pub max: f64,
}

impl Moments3 {
    /// Adds one sample.
    #[inline]
    pub fn push(&mut self, x: Rgb) {
        if self.n == 0 {
            self.shift = x;
        }
        self.n += 1;
        if !x.is_black() {
            self.nonzero += 1;
        }
        self.max = self.max.max(x[0]).max(x[1]).max(x[2]);
        let y = x - self.shift;
        if y.is_black() {
            return;
        }
        for (s, yc) in self.s1.0.iter_mut().zip(y.0) {
            *s += yc;
        }
        for (s, &(c, d)) in self.s2.iter_mut().zip(PAIRS.iter()) {
            *s += y[c] * y[d];
        }
        for (s, &(c, d, e)) in self.s3.iter_mut().zip(TRIPLES.iter()) {
            *s += y[c] * y[d] * y[e];
        }
    }

    /// Mean, covariance and third central moments.
    pub fn summary(&self) -> MomentSummary {
        let n = self.n as f64;
        if self.n == 0 {
            return MomentSummary::default();
        }
        let ybar = self.s1 / n;
        let mean = self.shift + ybar;
        let mut cov = [0.0; 6];
        if self.n > 1 {
            for (v, (&(c, d), s)) in cov.iter_mut().zip(PAIRS.iter().zip(self.s2)) {
                *v = (s - n * ybar[c] * ybar[d]) / (n - 1.0);
            }
        } else {
            cov = [f64::INFINITY; 6];
        }
        // E[(y−ȳ)_c (y−ȳ)_d (y−ȳ)_e] = S_cde/n − (ȳ_c S_de + ȳ_d S_ce + ȳ_e S_cd)/n + 2 ȳ_c ȳ_d ȳ_e.
        let s2 = |c, d| self.s2[pair_index(c, d)];
        let mut m3 = [0.0; 10];
        for (v, (&(c, d, e), s)) in m3.iter_mut().zip(TRIPLES.iter().zip(self.s3)) {
            *v = s / n - (ybar[c] * s2(d, e) + ybar[d] * s2(c, e) + ybar[e] * s2(c, d)) / n
                + 2.0 * ybar[c] * ybar[d] * ybar[e];
        }
        MomentSummary {
            n: self.n,
            nonzero: self.nonzero,
            mean,
            cov,
            m3,
            max: self.max,
        }
    }
}

impl MomentSummary {
    /// The covariance as a full symmetric matrix.
    pub fn cov_matrix(&self) -> [[f64; 3]; 3] {
        let mut m = [[0.0; 3]; 3];
        for (v, &(c, d)) in self.cov.iter().zip(PAIRS.iter()) {
            m[c][d] = *v;
            m[d][c] = *v;
        }
        m
    }

    /// Third central moment of the projection wᵀx: Σ w_c w_d w_e M_cde.
    pub fn m3_along(&self, w: [f64; 3]) -> f64 {
        let mut s = 0.0;
        for c in 0..3 {
            for d in 0..3 {
                for e in 0..3 {
                    s += w[c] * w[d] * w[e] * self.m3[triple_index(c, d, e)];
                }
            }
        }
        s
    }

    /// Standard error of each channel's mean.
    pub fn stderr(&self) -> Rgb {
        let n = self.n as f64;
        Rgb([0, 3, 5].map(|p| {
            if self.n > 1 {
                (self.cov[p].max(0.0) / n).sqrt()
            } else {
                f64::INFINITY
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_match_two_pass_formulas() {
        let xs: Vec<[f64; 3]> = (0..50)
            .map(|i| {
                let t = i as f64;
                [
                    1e3 + (t * 0.7).sin(),
                    2.0 * (t * 0.7).sin() + t * 0.01,
                    (t * 1.3).cos().powi(3),
                ]
            })
            .collect();
        let mut m = Moments3::default();
        xs.iter().for_each(|&x| m.push(Rgb(x)));
        let s = m.summary();
        let n = xs.len() as f64;
        let mean: [f64; 3] = [0, 1, 2].map(|c| xs.iter().map(|x| x[c]).sum::<f64>() / n);
        for c in 0..3 {
            assert!((s.mean[c] - mean[c]).abs() < 1e-12 * mean[c].abs().max(1.0));
            for d in 0..3 {
                let cov = xs
                    .iter()
                    .map(|x| (x[c] - mean[c]) * (x[d] - mean[d]))
                    .sum::<f64>()
                    / (n - 1.0);
                assert!((s.cov_matrix()[c][d] - cov).abs() < 1e-9, "{c}{d}");
                for e in 0..3 {
                    let m3 = xs
                        .iter()
                        .map(|x| (x[c] - mean[c]) * (x[d] - mean[d]) * (x[e] - mean[e]))
                        .sum::<f64>()
                        / n;
                    assert!((s.m3[triple_index(c, d, e)] - m3).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn constant_data_have_exactly_zero_spread() {
        let mut m = Moments3::default();
        (0..1000).for_each(|_| m.push(Rgb::new(0.1, 0.2, 0.3)));
        let s = m.summary();
        assert_eq!(s.cov, [0.0; 6]);
        assert_eq!(s.m3, [0.0; 10]);
        assert_eq!(s.stderr(), Rgb([0.0; 3]));
        assert_eq!(s.nonzero, 1000);
    }
}
