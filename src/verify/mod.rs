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

/// Two-sided threshold z* with P(max of n |N(0,1)| > z*) = a (Šidák).
pub fn sidak_z(a: f64, n: usize) -> f64 {
    let per = 1.0 - (1.0 - a).powf(1.0 / n as f64);
    normal_quantile_upper(per / 2.0)
}

/// z with P(N(0,1) > z) = p, by bisection on the complementary error function.
pub fn normal_quantile_upper(p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if normal_upper_tail(mid) > p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// P(N(0,1) > z) = Q(1/2, z²/2)/2 for z ≥ 0.
pub fn normal_upper_tail(z: f64) -> f64 {
    if z < 0.0 {
        1.0 - normal_upper_tail(-z)
    } else {
        0.5 * gamma_q(0.5, 0.5 * z * z)
    }
}

/// ln Γ(x), Lanczos (g = 7, n = 9), |error| < 1e-13 for x > 0.
pub fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.5203681218851,
        -1259.1392167224028,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507343278686905,
        -0.13857109526572012,
        9.984_369_578_019_572e-6,
        1.5056327351493116e-7,
    ];
    if x < 0.5 {
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Upper regularised incomplete gamma Q(a, x) = Γ(a, x)/Γ(a): series for
/// x < a + 1, Lentz continued fraction otherwise (Numerical Recipes §6.2).
pub fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let ln_pre = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        let (mut sum, mut term, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..10_000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (1.0 - sum * ln_pre.exp()).clamp(0.0, 1.0)
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (ln_pre.exp() * h).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gamma_q_matches_known_chi2_tail_values() {
        // χ² with 1 dof: P(X > 3.841459) = 0.05; with 10 dof: P(X > 23.20925) = 0.01.
        assert!((gamma_q(0.5, 3.841459 / 2.0) - 0.05).abs() < 1e-6);
        assert!((gamma_q(5.0, 23.20925 / 2.0) - 0.01).abs() < 1e-6);
        // Large dof: P(X > 1000) with 1000 dof ≈ 0.4941
        assert!((gamma_q(500.0, 500.0) - 0.49405).abs() < 1e-3);
    }

    #[test]
    fn normal_tail_and_sidak() {
        assert!((normal_upper_tail(1.959964) - 0.025).abs() < 1e-6);
        assert!((normal_quantile_upper(0.00135) - 3.0).abs() < 1e-3);
        // One comparison: Šidák is the plain two-sided quantile.
        assert!((sidak_z(0.05, 1) - 1.959964).abs() < 1e-5);
        assert!(sidak_z(0.01, 1000) > sidak_z(0.01, 10));
    }
}
