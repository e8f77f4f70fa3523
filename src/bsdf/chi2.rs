//! Test helpers: a χ² goodness-of-fit test of [`Bsdf::sample`] against
//! [`Bsdf::pdf`] over the whole sphere, modelled on Mitsuba 3's
//! `ChiSquareTest` (src/python/python/chi2.py) and on
//! `sampling::tests::hemisphere_chi2`; plus checks that a sample's weight is
//! eval/pdf and that eval is reciprocal.
//!
//! Cells: θ′ (angle from an axis chosen for the lobe) in `n_theta` equal
//! bands over [0, θmax], then `n_cap` equal bands over [θmax, π],
//! each cut into `n_phi` sectors of φ′ (measured in a frame of our own, not
//! the BSDF's), plus one "lost" cell for samples that produce no direction
//! or a delta lobe, whose expected count is N (1 − ∫ pdf). Each cell's
//! probability is ∫ pdf dω by composite 4-point Gauss–Legendre, its panels
//! refined per cell until the value settles. Cells expected below 5 are pooled (smallest first, as Mitsuba does); a
//! sample at a direction where pdf() is 0 fails the test outright.

use super::Bsdf;
use crate::sampling::{Pcg32, RandomStream};
use glam::DVec3;
use std::f64::consts::PI;

/// Significance of each χ² run. Each run is deterministic (fixed seed), so
/// a test always passes or always fails; a correct sampler fails one run
/// at this level for 1 seed in 10 000, and a wrong density (a missing
/// Jacobian, a wrong G₁, a swapped lobe probability) gives p ≪ 1e-10 at
/// 200 000 samples. Tests running several runs state their Bonferroni bound.
pub const CHI2_ALPHA: f64 = 1e-4;

/// How the sphere is cut into cells.
#[derive(Clone, Copy, Debug)]
pub struct Binning {
    /// Polar axis (unit), e.g. the normal or the mirror direction.
    pub axis: DVec3,
    /// Upper end of the fine θ′ bands (≤ π).
    pub theta_max: f64,
    /// Fine θ′ bands.
    pub n_theta: usize,
    /// Equal θ′ bands beyond θmax.
    pub n_cap: usize,
    /// φ′ sectors.
    pub n_phi: usize,
}

impl Binning {
    /// 10 × 20 cells on the upper hemisphere around +z, 4 × 20 below.
    pub fn hemisphere() -> Self {
        Binning {
            axis: DVec3::Z,
            theta_max: PI / 2.0,
            n_theta: 10,
            n_cap: 4,
            n_phi: 20,
        }
    }

    /// Cells around a glossy lobe's axis: 10 bands over θ′ ≤ 6α (the lobe
    /// in wo is about 2α wide), the rest of the sphere in 8 bands; 20 sectors.
    pub fn around(axis: DVec3, alpha: f64) -> Self {
        Binning {
            axis: axis.normalize(),
            theta_max: (6.0 * alpha).min(PI),
            n_theta: 10,
            n_cap: 8,
            n_phi: 20,
        }
    }

    fn n_cap(&self) -> usize {
        if self.theta_max >= PI {
            0
        } else {
            self.n_cap
        }
    }

    fn cells(&self) -> usize {
        (self.n_theta + self.n_cap()) * self.n_phi
    }

    fn frame(&self) -> (DVec3, DVec3) {
        let helper = if self.axis.x.abs() < 0.9 {
            DVec3::X
        } else {
            DVec3::Y
        };
        let t = self.axis.cross(helper).normalize();
        (t, self.axis.cross(t))
    }

    fn cell_of(&self, d: DVec3) -> usize {
        let (t, b) = self.frame();
        let c = d.dot(self.axis).clamp(-1.0, 1.0);
        let theta = c.acos();
        let phi = d.dot(b).atan2(d.dot(t)).rem_euclid(2.0 * PI);
        let ip = ((phi / (2.0 * PI) * self.n_phi as f64) as usize).min(self.n_phi - 1);
        let band = if theta < self.theta_max || self.n_cap() == 0 {
            ((theta / self.theta_max * self.n_theta as f64) as usize).min(self.n_theta - 1)
        } else {
            let f = (theta - self.theta_max) / (PI - self.theta_max);
            self.n_theta + ((f * self.n_cap() as f64) as usize).min(self.n_cap() - 1)
        };
        band * self.n_phi + ip
    }

    /// ∫ g over cell `cell` (dω): composite 4-point Gauss–Legendre on
    /// 4 × 4 panels, the panels doubled per axis until the first component
    /// changes by less than 1e-10 (absolute) or 128 × 128 is reached — the
    /// cells the horizon cuts through need many panels, smooth ones none.
    fn integrate(&self, cell: usize, g: &mut impl FnMut(DVec3) -> (f64, f64)) -> (f64, f64) {
        let mut sub = 4;
        let mut prev = self.integrate_with(cell, sub, g);
        while sub < 128 {
            sub *= 2;
            let next = self.integrate_with(cell, sub, g);
            let done = (next.0 - prev.0).abs() < 1e-10 && (next.1 - prev.1).abs() < 1e-10;
            prev = next;
            if done {
                break;
            }
        }
        prev
    }

    fn integrate_with(
        &self,
        cell: usize,
        sub: usize,
        g: &mut impl FnMut(DVec3) -> (f64, f64),
    ) -> (f64, f64) {
        let (t, b) = self.frame();
        let (band, ip) = (cell / self.n_phi, cell % self.n_phi);
        let dphi = 2.0 * PI / self.n_phi as f64;
        let phi0 = ip as f64 * dphi;
        // The band as an interval of θ′ (dω = sin θ′ dθ′ dφ′).
        let (x0, x1) = if band < self.n_theta {
            let h = self.theta_max / self.n_theta as f64;
            (band as f64 * h, (band + 1) as f64 * h)
        } else {
            let k = band - self.n_theta;
            let h = (PI - self.theta_max) / self.n_cap() as f64;
            let a = self.theta_max + k as f64 * h;
            (a, a + h)
        };
        let (xs, ws) = GL4;
        let (mut s0, mut s1) = (0.0, 0.0);
        for px in 0..sub {
            let (a, bb) = (
                x0 + (x1 - x0) * px as f64 / sub as f64,
                x0 + (x1 - x0) * (px + 1) as f64 / sub as f64,
            );
            for (kx, &nx) in xs.iter().enumerate() {
                let x = 0.5 * (a + bb) + 0.5 * (bb - a) * nx;
                let wx = 0.5 * (bb - a).abs() * ws[kx];
                let (cos, jac) = (x.cos(), x.sin());
                let sin = (1.0 - cos * cos).max(0.0).sqrt();
                for pp in 0..sub {
                    for (kp, &np) in xs.iter().enumerate() {
                        let phi = phi0 + dphi * (pp as f64 + 0.5 + 0.5 * np) / sub as f64;
                        let wp = 0.5 * dphi / sub as f64 * ws[kp];
                        let d = self.axis * cos + (t * phi.cos() + b * phi.sin()) * sin;
                        let (v0, v1) = g(d);
                        s0 += wx * wp * jac * v0;
                        s1 += wx * wp * jac * v1;
                    }
                }
            }
        }
        (s0, s1)
    }
}

/// 4-point Gauss–Legendre nodes and weights on [−1, 1].
const GL4: ([f64; 4], [f64; 4]) = (
    [
        -0.861_136_311_594_052_6,
        -0.339_981_043_584_856_3,
        0.339_981_043_584_856_3,
        0.861_136_311_594_052_6,
    ],
    [
        0.347_854_845_137_453_8,
        0.652_145_154_862_546_2,
        0.652_145_154_862_546_2,
        0.347_854_845_137_453_8,
    ],
);

/// The outcome of one χ² run (Mitsuba's `ChiSquareTest` keeps the same).
#[derive(Clone, Debug)]
pub struct Chi2Report {
    /// Pearson's statistic after pooling.
    pub chi2: f64,
    /// Degrees of freedom (terms − 1).
    pub dof: usize,
    /// P(χ²_dof ≥ chi2).
    pub p_value: f64,
    /// ∫ pdf dω over the sphere (cell quadrature).
    pub pdf_integral: f64,
    /// ∫ eval dω over the sphere, channel 0 (cell quadrature).
    pub eval_integral: f64,
    /// Samples drawn.
    pub n: usize,
    /// Samples with no direction or a delta lobe.
    pub lost: usize,
    /// Cells merged into pools.
    pub pooled: usize,
    /// Hard failures (samples where the pdf says none can be).
    pub failures: Vec<String>,
}

impl Chi2Report {
    /// No hard failure and p ≥ `alpha`.
    pub fn passes(&self, alpha: f64) -> bool {
        self.failures.is_empty() && self.p_value >= alpha && self.dof >= 1
    }

    /// Share of samples in the lost cell.
    pub fn lost_fraction(&self) -> f64 {
        self.lost as f64 / self.n as f64
    }
}

impl std::fmt::Display for Chi2Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "χ² = {:.1} ({} dof), p = {:.3e}, ∫pdf = {:.6}, lost {:.5} of {}, {} cells pooled",
            self.chi2,
            self.dof,
            self.p_value,
            self.pdf_integral,
            self.lost_fraction(),
            self.n,
            self.pooled
        )?;
        for e in &self.failures {
            write!(f, "; FAIL: {e}")?;
        }
        Ok(())
    }
}

/// χ² of `n` samples of `bsdf` at `wi` against its pdf (see the module docs).
pub fn sphere_chi2(bsdf: &Bsdf, wi: DVec3, binning: Binning, n: usize, seed: u64) -> Chi2Report {
    let cells = binning.cells();
    let mut observed = vec![0usize; cells + 1];
    let mut failures = Vec::new();
    let mut rng = Pcg32::for_item(seed, 0xb5df, 0);
    for _ in 0..n {
        let u_lobe = rng.next_f64();
        let u = [rng.next_f64(), rng.next_f64()];
        match bsdf.sample(wi, u_lobe, u) {
            Some(s) if !s.delta => {
                if (s.wo.length() - 1.0).abs() > 1e-9 && failures.len() < 5 {
                    failures.push(format!("|wo| = {} for wo = {}", s.wo.length(), s.wo));
                }
                if bsdf.pdf(wi, s.wo) <= 0.0 && failures.len() < 5 {
                    failures.push(format!("a sample where pdf() is 0: wo = {}", s.wo));
                }
                observed[binning.cell_of(s.wo)] += 1;
            }
            _ => observed[cells] += 1,
        }
    }
    // Expected counts per cell.
    let mut expected = vec![0.0; cells + 1];
    let (mut pdf_integral, mut eval_integral) = (0.0, 0.0);
    for (c, e) in expected.iter_mut().enumerate().take(cells) {
        let (p, v) = binning.integrate(c, &mut |d| (bsdf.pdf(wi, d), bsdf.eval(wi, d)[0]));
        *e = p * n as f64;
        pdf_integral += p;
        eval_integral += v;
    }
    expected[cells] = ((1.0 - pdf_integral) * n as f64).max(0.0);
    // Pool cells expected below 5, smallest first. A cell whose quadrature
    // gives exactly 0 but holds samples (a sliver above the horizon that no
    // node hits) is pooled too; a sample where the pdf itself is 0 was
    // caught above.
    let mut order: Vec<usize> = (0..=cells)
        .filter(|&c| expected[c] > 0.0 || observed[c] > 0)
        .collect();
    order.sort_by(|&a, &b| expected[a].total_cmp(&expected[b]));
    let mut terms: Vec<(f64, f64)> = Vec::new();
    let (mut pool_o, mut pool_e, mut pooled) = (0.0, 0.0, 0usize);
    for c in order {
        let (o, e) = (observed[c] as f64, expected[c]);
        if e < 5.0 {
            pool_o += o;
            pool_e += e;
            pooled += 1;
            if pool_e >= 5.0 {
                terms.push((pool_o, pool_e));
                (pool_o, pool_e) = (0.0, 0.0);
            }
        } else {
            terms.push((o, e));
        }
    }
    if pool_e > 0.0 {
        match terms.first_mut() {
            Some(t) => {
                t.0 += pool_o;
                t.1 += pool_e;
            }
            None => terms.push((pool_o, pool_e)),
        }
    }
    let chi2: f64 = terms.iter().map(|(o, e)| (o - e) * (o - e) / e).sum();
    let dof = terms.len().saturating_sub(1);
    let p_value = if dof == 0 {
        1.0
    } else {
        crate::stats::dist::chi2_upper(dof as f64, chi2)
    };
    Chi2Report {
        chi2,
        dof,
        p_value,
        pdf_integral,
        eval_integral,
        n,
        lost: observed[cells],
        pooled,
        failures,
    }
}

/// Mean of channel 0 of the sample weights over `n` samples (a lost sample
/// weighs 0) and the standard error of that mean.
pub fn mean_weight(bsdf: &Bsdf, wi: DVec3, n: usize, seed: u64) -> (f64, f64) {
    let mut rng = Pcg32::for_item(seed, 0x3e19, 0);
    let (mut s, mut s2) = (0.0, 0.0);
    for _ in 0..n {
        let u_lobe = rng.next_f64();
        let u = [rng.next_f64(), rng.next_f64()];
        let w = bsdf.sample(wi, u_lobe, u).map_or(0.0, |s| s.weight[0]);
        s += w;
        s2 += w * w;
    }
    let mean = s / n as f64;
    let var = (s2 / n as f64 - mean * mean).max(0.0);
    (mean, (var / n as f64).sqrt())
}

/// Relative closeness: |a − b| ≤ tol·max(|a|, |b|), or both below 1e-300.
fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs()) || (a.abs() < 1e-300 && b.abs() < 1e-300)
}

/// For 2 000 samples at `wi`: a non-delta sample's `pdf` is `pdf(wi, wo)`
/// and its weight is eval/pdf; with `reciprocal`, eval(wi, wo)/cos θo =
/// eval(wo, wi)/cos θi. Tolerance 1e-9 relative: the two sides differ only
/// by the rounding of the half vector (~1e-16), amplified by at most ~1e3
/// by the steepest lobe here (α = 0.05).
pub fn check_sample_matches_eval(bsdf: &Bsdf, wi: DVec3, seed: u64, reciprocal: bool) {
    const TOL: f64 = 1e-9;
    let mut rng = Pcg32::for_item(seed, 0x77, 0);
    let mut checked = 0;
    for _ in 0..2000 {
        let u_lobe = rng.next_f64();
        let u = [rng.next_f64(), rng.next_f64()];
        let Some(s) = bsdf.sample(wi, u_lobe, u) else {
            continue;
        };
        if s.delta {
            continue;
        }
        let pdf = bsdf.pdf(wi, s.wo);
        assert!(
            close(s.pdf, pdf, TOL),
            "sample pdf {} vs pdf() {pdf}",
            s.pdf
        );
        assert!(pdf > 0.0, "a sample where pdf() is 0: wo = {}", s.wo);
        let f = bsdf.eval(wi, s.wo);
        for c in 0..3 {
            assert!(
                close(s.weight[c], f[c] / pdf, TOL),
                "channel {c}: weight {} vs eval/pdf {} (wo = {})",
                s.weight[c],
                f[c] / pdf,
                s.wo
            );
        }
        if reciprocal {
            let back = bsdf.eval(s.wo, wi);
            for c in 0..3 {
                let (a, b) = (f[c] / s.wo.z, back[c] / wi.z);
                assert!(close(a, b, TOL), "reciprocity, channel {c}: {a} vs {b}");
            }
        }
        checked += 1;
    }
    assert!(checked > 100, "only {checked} non-delta samples checked");
}
