//! Piecewise-constant distributions on [0, 1) and [0, 1)²: tabulated
//! weights turned into a sampler and its density, for importance sampling
//! from a grid of values (the environment map's cells,
//! `docs/environment.md` (E6)–(E9)).
//!
//! Input: non-negative, finite weights, one per bin (1-D) or per cell of a
//! `cols × rows` grid (2-D, row-major). Output: a continuous sample — the
//! bin chosen with probability ∝ its weight, then a uniform position inside
//! it — and the matching density per unit length (1-D) or per unit area of
//! the unit square (2-D). The 2-D sampler picks a row from the marginal
//! (row sums) and a column from that row's conditional, so its density is
//! p(x, y) = w_ij · cols · rows / Σw, piecewise constant.
//!
//! The uniform number that chose a bin is reused for the position inside
//! it (its remainder, rescaled), so one sample costs two uniforms.

/// A piecewise-constant density on [0, 1) with `n` equal bins, the mass
/// of bin i proportional to its weight.
#[derive(Clone, Debug, PartialEq)]
pub struct Distribution1D {
    /// Cumulative masses, cdf[0] = 0 ≤ … ≤ cdf[n] = 1 exactly.
    cdf: Vec<f64>,
    /// Bin masses wᵢ/Σw.
    pmf: Vec<f64>,
    /// Σw.
    total: f64,
}

/// Largest f64 below 1: the upper end of a remainder in [0, 1).
const ONE_MINUS_EPS: f64 = 1.0 - f64::EPSILON / 2.0;

impl Distribution1D {
    /// The distribution of `weights`; `None` when there are no bins or
    /// every weight is zero (nothing to sample).
    ///
    /// # Panics
    /// If a weight is negative or not finite (a programmer error: callers
    /// tabulate magnitudes).
    pub fn new(weights: &[f64]) -> Option<Self> {
        assert!(
            weights.iter().all(|w| w.is_finite() && *w >= 0.0),
            "weights must be finite and non-negative"
        );
        let total: f64 = weights.iter().sum();
        if weights.is_empty() || total <= 0.0 || !total.is_finite() {
            return None;
        }
        let mut cdf = Vec::with_capacity(weights.len() + 1);
        let mut acc = 0.0;
        cdf.push(0.0);
        for &w in weights {
            acc += w;
            cdf.push(acc / total);
        }
        // Exactly 1 at the end, so every u in [0, 1) falls in a bin; bins
        // after the last non-zero one keep cdf = 1 and are never chosen.
        let last = weights.iter().rposition(|&w| w > 0.0).unwrap_or(0);
        for c in &mut cdf[last + 1..] {
            *c = 1.0;
        }
        let pmf = weights.iter().map(|w| w / total).collect();
        Some(Distribution1D { cdf, pmf, total })
    }

    /// Number of bins.
    pub fn len(&self) -> usize {
        self.pmf.len()
    }

    /// Always false: a distribution has at least one bin.
    pub fn is_empty(&self) -> bool {
        self.pmf.is_empty()
    }

    /// Σ of the weights it was built from.
    pub fn total(&self) -> f64 {
        self.total
    }

    /// Probability of bin i.
    pub fn pmf(&self, i: usize) -> f64 {
        self.pmf[i]
    }

    /// The bin that u ∈ [0, 1) falls in (`cdf[i] ≤ u < cdf[i+1]`, so a bin of
    /// zero mass is never returned) and the remainder t ∈ [0, 1), uniform
    /// and independent of the bin: u's position inside the bin's share.
    pub fn sample_bin(&self, u: f64) -> (usize, f64) {
        let n = self.len();
        let i = self.cdf[1..].partition_point(|&c| c <= u).min(n - 1);
        let (lo, hi) = (self.cdf[i], self.cdf[i + 1]);
        let t = if hi > lo { (u - lo) / (hi - lo) } else { 0.0 };
        (i, t.clamp(0.0, ONE_MINUS_EPS))
    }

    /// A continuous sample x ∈ [0, 1), its bin and its density per unit
    /// length (pmf · n).
    pub fn sample(&self, u: f64) -> (f64, usize, f64) {
        let (i, t) = self.sample_bin(u);
        let n = self.len() as f64;
        (((i as f64 + t) / n).min(ONE_MINUS_EPS), i, self.pmf[i] * n)
    }

    /// Density of [`Self::sample`] at x per unit length (0 outside [0, 1)).
    pub fn pdf(&self, x: f64) -> f64 {
        if !(0.0..1.0).contains(&x) {
            return 0.0;
        }
        let n = self.len();
        self.pmf[((x * n as f64) as usize).min(n - 1)] * n as f64
    }
}

/// A piecewise-constant density on the unit square over a `cols × rows`
/// grid of equal cells: a row from the marginal, then a column from the
/// row's conditional.
#[derive(Clone, Debug, PartialEq)]
pub struct Distribution2D {
    cols: usize,
    rows: usize,
    /// Over rows, weights Σⱼ w_ij.
    marginal: Distribution1D,
    /// Per row, over its columns; `None` for a row of zero weight (the
    /// marginal never picks it).
    conditional: Vec<Option<Distribution1D>>,
}

impl Distribution2D {
    /// The distribution of `weights` (row-major, `weights[row * cols + col]`);
    /// `None` when the grid is empty or every weight is zero.
    ///
    /// # Panics
    /// If `weights.len() != cols * rows`, or a weight is negative or not
    /// finite.
    pub fn new(weights: &[f64], cols: usize, rows: usize) -> Option<Self> {
        assert_eq!(weights.len(), cols * rows, "weights are cols × rows");
        if cols == 0 || rows == 0 {
            return None;
        }
        let conditional: Vec<Option<Distribution1D>> =
            weights.chunks(cols).map(Distribution1D::new).collect();
        let row_sums: Vec<f64> = conditional
            .iter()
            .map(|c| c.as_ref().map_or(0.0, |c| c.total()))
            .collect();
        let marginal = Distribution1D::new(&row_sums)?;
        Some(Distribution2D {
            cols,
            rows,
            marginal,
            conditional,
        })
    }

    /// Columns of the grid.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Rows of the grid.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Probability of cell (col, row).
    pub fn pmf(&self, col: usize, row: usize) -> f64 {
        self.conditional[row]
            .as_ref()
            .map_or(0.0, |c| self.marginal.pmf(row) * c.pmf(col))
    }

    /// A point [x, y] ∈ [0, 1)² (x along columns, y along rows) from two
    /// uniforms, `u[1]` choosing the row and `u[0]` the column, and its density
    /// per unit area, pmf(cell) · cols · rows.
    pub fn sample(&self, u: [f64; 2]) -> ([f64; 2], f64) {
        let (y, row, pdf_y) = self.marginal.sample(u[1]);
        // The marginal never returns a row of zero mass, whose conditional
        // is the only one that can be missing.
        let cond = self.conditional[row]
            .as_ref()
            .expect("the marginal picks rows of positive weight");
        let (x, _, pdf_x) = cond.sample(u[0]);
        ([x, y], pdf_x * pdf_y)
    }

    /// Density of [`Self::sample`] at [x, y] per unit area (0 outside the
    /// unit square).
    pub fn pdf(&self, p: [f64; 2]) -> f64 {
        if !(0.0..1.0).contains(&p[0]) || !(0.0..1.0).contains(&p[1]) {
            return 0.0;
        }
        let col = ((p[0] * self.cols as f64) as usize).min(self.cols - 1);
        let row = ((p[1] * self.rows as f64) as usize).min(self.rows - 1);
        self.pmf(col, row) * (self.cols * self.rows) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::{Pcg32, RandomStream};

    /// A correct sampler fails at this level for 1 seed in 10 000; the
    /// tests run on fixed streams, so they are deterministic.
    const CHI2_ALPHA: f64 = 1e-4;

    #[test]
    fn distribution1d_skips_zero_bins_and_reuses_the_remainder() {
        let d = Distribution1D::new(&[0.0, 1.0, 0.0, 3.0, 0.0]).expect("non-zero");
        // u below the first positive bin's share lands in bin 1, above in bin 3.
        assert_eq!(d.sample_bin(0.0).0, 1);
        assert_eq!(d.sample_bin(0.2).0, 1);
        assert_eq!(d.sample_bin(0.25).0, 3);
        assert_eq!(d.sample_bin(ONE_MINUS_EPS).0, 3);
        // Remainder: 0.125 is half-way through bin 1's share [0, 0.25).
        assert!((d.sample_bin(0.125).1 - 0.5).abs() < 1e-15);
        // Density per unit length: pmf · n.
        assert!((d.pdf(0.3) - 0.25 * 5.0).abs() < 1e-15);
        assert_eq!(d.pdf(0.5), 0.0);
        assert_eq!(d.pdf(1.0), 0.0);
        assert!(Distribution1D::new(&[0.0, 0.0]).is_none());
        assert!(Distribution1D::new(&[]).is_none());
    }

    /// Samples of a 7 × 5 grid with a zero row and zero cells, binned on a
    /// finer 21 × 15 grid of our own (each cell split 3 × 3), against the
    /// density integrated over each bin (exact: the density is constant on
    /// each bin); bins of zero expectation must stay empty.
    #[test]
    fn distribution2d_chi2_against_its_pdf() {
        let (cols, rows) = (7, 5);
        let mut weights: Vec<f64> = (0..cols * rows)
            .map(|k| ((k * 37 % 11) as f64).powi(2))
            .collect();
        for c in 0..cols {
            weights[2 * cols + c] = 0.0; // a black row
        }
        let d = Distribution2D::new(&weights, cols, rows).expect("non-zero");
        let (bx, by, total) = (3 * cols, 3 * rows, 400_000);
        let mut counts = vec![0usize; bx * by];
        let mut rng = Pcg32::for_item(21, 0, 0);
        for _ in 0..total {
            let (p, pdf) = d.sample([rng.next_f64(), rng.next_f64()]);
            // The returned density is the one pdf() gives at the point.
            assert!(
                (pdf - d.pdf(p)).abs() <= 1e-12 * pdf,
                "{pdf} vs {}",
                d.pdf(p)
            );
            assert!(pdf > 0.0, "sampled a cell of zero weight at {p:?}");
            let (i, j) = ((p[0] * bx as f64) as usize, (p[1] * by as f64) as usize);
            counts[j * bx + i] += 1;
        }
        let area = 1.0 / (bx * by) as f64;
        let expected: Vec<f64> = (0..bx * by)
            .map(|k| {
                let (i, j) = (k % bx, k / bx);
                let centre = [(i as f64 + 0.5) / bx as f64, (j as f64 + 0.5) / by as f64];
                total as f64 * d.pdf(centre) * area
            })
            .collect();
        // Σ pdf · area = 1 to rounding (a sum of 315 terms).
        let mass: f64 = expected.iter().sum::<f64>() / total as f64;
        assert!((mass - 1.0).abs() < 1e-12, "pdf integrates to {mass}");
        let (mut chi2, mut cells) = (0.0, 0usize);
        for (&o, &e) in counts.iter().zip(&expected) {
            if e == 0.0 {
                assert_eq!(o, 0, "samples in a bin of zero density");
                continue;
            }
            chi2 += (o as f64 - e).powi(2) / e;
            cells += 1;
        }
        let p = crate::stats::dist::chi2_upper((cells - 1) as f64, chi2);
        assert!(p > CHI2_ALPHA, "χ² = {chi2} ({} dof), p = {p}", cells - 1);
    }
}
