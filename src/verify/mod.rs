//! The bounce-by-bounce cross-check (DESIGN "The bounce-by-bounce
//! cross-check"): the operator's Lₖ = Kᵏ Le against the path tracer's
//! per-patch estimates with their standard errors.
//!
//! Per bounce k, per patch i and channel c: z = (mc_mean − operator)/mc_stderr.
//! Per bounce: χ² = Σ z² over the n comparisons with a non-zero standard
//! error, p = Q(n/2, χ²/2) (upper regularised incomplete gamma), and max |z|.
//! A bounce passes when p ≥ α/(2B) and max |z| ≤ z* with z* the two-sided
//! Šidák threshold for n comparisons at α/(2B) (B bounces, two tests each:
//! Bonferroni across them), so the whole check has a family-wise false-alarm
//! rate ≤ α. A comparison whose standard error is 0 (no sample contributed)
//! fails only when the operator's value is large enough that the paths
//! should have found it: |Δ| > 10·scale/samples, with scale the bounce's
//! largest value (a contribution of that order would be expected in ≥ 10
//! samples); smaller values cannot be tested by that many paths.
//! A comparison enters the χ² and max |z| only when at least
//! [`MIN_EVENTS`] samples contributed to it: with fewer, the mean is a sum
//! of a few rare events, far from normal (it is usually below its
//! expectation and rarely far above), and its sample standard error is
//! unreliable; such comparisons are counted in `untestable`.
//! Channels of a patch with identical (mean, stderr, operator) — grey
//! scenes — count once, so the χ² degrees of freedom are not inflated.

pub use crate::stats::dist::{gamma_q, normal_quantile_upper, normal_upper_tail, sidak_z};
use crate::trace::probe::ProbeResult;

/// Fewest contributing samples for a comparison to enter the z-test.
pub const MIN_EVENTS: u32 = 200;

/// The verdict of one bounce.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BounceCheck {
    /// Bounce k.
    pub k: usize,
    /// χ² = Σ z².
    pub chi2: f64,
    /// Comparisons with a standard error (degrees of freedom).
    pub dof: usize,
    /// P(χ²_dof ≥ chi2).
    pub p_value: f64,
    /// Largest |z|.
    pub max_abs_z: f64,
    /// Comparisons with zero standard error that did not match exactly.
    pub exact_mismatches: usize,
    /// Comparisons left out for having fewer than MIN_EVENTS contributing samples.
    pub untestable: usize,
    /// Fraction of comparisons with |z| > 3.
    pub frac_z_above_3: f64,
    /// Mean z (signed): bias shows here first.
    pub mean_z: f64,
    /// Relative difference Σ|mc − op| / Σ|op| (area-unweighted), for the
    /// continuous mode's discretisation error.
    pub rel_diff: f64,
    /// Relative L2 difference with the Monte Carlo noise removed:
    /// √max(0, Σ[(mc − op)² − stderr²] / Σ op²) over patches and channels —
    /// the continuous mode's discretisation error, without the noise floor.
    pub rel_diff_debiased: f64,
    /// Verdict.
    pub pass: bool,
}

/// One patch in the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PatchCheck {
    /// Patch index.
    pub id: usize,
    /// Operator's Lₖ per k.
    pub operator: Vec<[f64; 3]>,
    /// Tracer's mean per k.
    pub mc_mean: Vec<[f64; 3]>,
    /// Tracer's standard error per k.
    pub mc_stderr: Vec<[f64; 3]>,
    /// Paths that contributed to each k.
    pub mc_events: Vec<u32>,
}

/// The whole cross-check (CONTRACT.md `crosscheck` JSON).
#[derive(Clone, Debug, serde::Serialize)]
pub struct CrossCheckReport {
    /// `discrete` or `continuous`.
    pub mode: String,
    /// All bounces passed.
    pub pass: bool,
    /// Family-wise false-alarm rate α.
    pub alpha: f64,
    /// Per bounce.
    pub bounces: Vec<BounceCheck>,
    /// Per patch.
    pub patches: Vec<PatchCheck>,
}

/// Compares operator bounce terms `op[k][i]` (k = 0..=K) with a probe.
/// `bounces_checked` lists which k enter the verdict (others are reported).
pub fn cross_check(
    op: &[Vec<[f64; 3]>],
    mc: &ProbeResult,
    mode: &str,
    alpha: f64,
    bounces_checked: &[usize],
) -> CrossCheckReport {
    let n_bounces = op.len();
    let b = bounces_checked.len().max(1) as f64;
    let alpha_each = alpha / (2.0 * b);
    let mut bounces = Vec::new();
    for (k, op_k) in op.iter().enumerate() {
        let scale = op_k
            .iter()
            .flat_map(|v| v.iter())
            .fold(0.0f64, |a, x| a.max(x.abs()));
        let (mut chi2, mut dof, mut max_z, mut exact_bad, mut above3, mut sum_z) =
            (0.0, 0usize, 0.0f64, 0usize, 0usize, 0.0);
        let (mut sum_diff, mut sum_op) = (0.0, 0.0);
        let (mut sq_excess, mut sq_op) = (0.0, 0.0);
        let untestable = 10.0 * scale / mc.samples.max(1) as f64;
        let mut n_untestable = 0usize;
        for (i, o) in op_k.iter().enumerate() {
            for c in 0..3 {
                let (m, s) = (mc.mean[i][k][c], mc.stderr[i][k][c]);
                let same_as_earlier = (0..c)
                    .any(|d| mc.mean[i][k][d] == m && mc.stderr[i][k][d] == s && o[d] == o[c]);
                if same_as_earlier {
                    continue;
                }
                sum_diff += (m - o[c]).abs();
                sum_op += o[c].abs();
                if s.is_finite() {
                    sq_excess += (m - o[c]).powi(2) - s * s;
                }
                sq_op += o[c] * o[c];
                let events = mc.nonzero[i][k];
                if s > 0.0 && s.is_finite() && events < MIN_EVENTS {
                    n_untestable += 1;
                } else if s > 0.0 && s.is_finite() {
                    let z = (m - o[c]) / s;
                    chi2 += z * z;
                    dof += 1;
                    max_z = max_z.max(z.abs());
                    sum_z += z;
                    if z.abs() > 3.0 {
                        above3 += 1;
                    }
                } else if (m - o[c]).abs() > untestable {
                    exact_bad += 1;
                }
            }
        }
        let p_value = if dof > 0 {
            gamma_q(dof as f64 / 2.0, chi2 / 2.0)
        } else {
            1.0
        };
        let z_crit = sidak_z(alpha_each, dof.max(1));
        let checked = bounces_checked.contains(&k);
        let pass = !checked || (p_value >= alpha_each && max_z <= z_crit && exact_bad == 0);
        bounces.push(BounceCheck {
            k,
            chi2,
            dof,
            p_value,
            max_abs_z: max_z,
            exact_mismatches: exact_bad,
            untestable: n_untestable,
            frac_z_above_3: above3 as f64 / dof.max(1) as f64,
            mean_z: sum_z / dof.max(1) as f64,
            rel_diff: if sum_op > 0.0 { sum_diff / sum_op } else { 0.0 },
            rel_diff_debiased: if sq_op > 0.0 {
                (sq_excess.max(0.0) / sq_op).sqrt()
            } else {
                0.0
            },
            pass,
        });
    }
    let patches = (0..mc.mean.len())
        .map(|i| PatchCheck {
            id: i,
            operator: (0..n_bounces).map(|k| op[k][i]).collect(),
            mc_mean: (0..n_bounces).map(|k| mc.mean[i][k]).collect(),
            mc_stderr: (0..n_bounces).map(|k| mc.stderr[i][k]).collect(),
            mc_events: (0..n_bounces).map(|k| mc.nonzero[i][k]).collect(),
        })
        .collect();
    CrossCheckReport {
        mode: mode.into(),
        pass: bounces.iter().all(|b| b.pass),
        alpha,
        bounces,
        patches,
    }
}
