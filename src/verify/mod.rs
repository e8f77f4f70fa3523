//! The bounce-by-bounce cross-check (docs/verdict.md): the operator's
//! Lₖ = Kᵏ Le against the path tracer's per-patch estimates, with a verdict
//! per bounce that is `pass`, `fail` or `untestable` and a family-wise
//! false-alarm rate ≤ α that is measured, not assumed (`neumann calibrate`).
//!
//! Per bounce k and patch i the tracer gives n independent paths, each a
//! 3-channel contribution xₛ; their mean m estimates (Kᵏ Le)ᵢ = o exactly in
//! the discrete chain. The verdict, derived in docs/verdict.md:
//!
//! 1. **Channels jointly** (V1). The channels of one path are strongly
//!    correlated — at bounce 1 exactly proportional — so each patch is tested
//!    once over its channels in the eigenbasis of the sample covariance S:
//!    tᵢⱼ = wⱼᵀ(m − o)/√(λⱼ/n + wⱼᵀΣwⱼ) for the directions with
//!    λⱼ ≥ `cond_cut`·λ_max (Σ the operator's own covariance, V6).
//!    Directions with less variance than that carry ≤ `cond_cut` of it and
//!    are estimated from the colour-changing paths: their t² ran 5–11% high
//!    on the furnished room at 2000 paths (docs/verdict.md V1), so they are
//!    not tested.
//!    Directions with no variance at all (λ ≤ 1e-12 λ_max: constant
//!    emission, proportional channels) are compared exactly (V4).
//! 2. **Testability** (V2). The mean along wⱼ has skewness γⱼ/√n, γⱼ the
//!    sample skewness of wⱼᵀx. A direction enters the test only when
//!    |γⱼ|/√n ≤ `max_mean_skew`: the first-order Edgeworth term of the
//!    studentised mean, (γ/√n)(2z² + 1)/6·φ(z), is then at most 0.8 φ(z)
//!    at z = 4.5 — and only when no single path carries more than
//!    `max_sample_share` of the patch's sum (a Lindeberg-type condition,
//!    at least ~1/share effective events: the sample skewness misses rare
//!    bright paths it has seen too few of). The rest are `untestable`
//!    (reported, with the samples that would make them testable).
//! 3. **Skewness removed** (V3): Hall's (1992) monotone transformation
//!    t ↦ t + a/6 + a t²/3 + a² t³/27, a = γ/√n, removes the first-order
//!    skewness of the studentised mean, so the reference is N(0, 1) to O(1/n).
//! 4. **Two statistics per bounce**: the sum Σᵢⱼ t²ᵢⱼ against χ² with
//!    dof = the number of tested directions (a broad bias), and the largest
//!    per-patch T²ᵢ = Σⱼ t²ᵢⱼ, as min over patches of P(χ²_rᵢ ≥ T²ᵢ) with
//!    Šidák's correction over patches (one outlier). Patches use
//!    independent paths, so both references hold; the 2B tests of B bounces
//!    are joined by Bonferroni (valid under any dependence between bounces).
//! 5. **Never reached** (V4): a part of o that the paths did not show (no
//!    contributing path, or a direction with no sample variance) fails only
//!    when missing it is improbable: if no path contributes more than
//!    M = `miss_bound_factor` × the largest single contribution seen at this
//!    bounce, a mean δ needs events of probability ≥ δ/M, missed by n paths
//!    with probability ≤ exp(−n δ/M). Fail when that is below the per-test
//!    level; otherwise the comparison is untestable.
//! 6. **The operator's noise** (V6). Where T was sampled, the variance its
//!    sampling puts into o (propagated through the bounces,
//!    [`operator_noise`]) joins the tracer's in each t.
//!
//! A bounce with nothing tested is `untestable`; the check passes when no
//! bounce fails and one was tested, fails when any bounce fails, and is
//! untestable otherwise.

use crate::radiance::{Rgb, CHANNELS};
use crate::stats::dist::{chi2_upper, sidak_per_test};
pub use crate::stats::dist::{gamma_q, normal_quantile_upper, normal_upper_tail, sidak_z};
use crate::stats::moments::MomentSummary;
use crate::trace::probe::ProbeResult;
use crate::trace::Mode;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

pub mod calibrate;
pub mod command;
pub mod images;
pub mod operator_noise;
pub mod pixel_reference;

use operator_noise::Cov3;

/// Fewest contributing samples for a pixel of the camera check (its home is
/// the renderer that computes the check).
pub use crate::trace::render::MIN_EVENTS;

/// The settings of the verdict (recorded in every cross-check JSON).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VerdictConfig {
    /// Family-wise false-alarm rate α of the whole check.
    pub alpha: f64,
    /// Channel directions with sample variance below `cond_cut` × the
    /// largest are not tested (V1); typical 0.1.
    pub cond_cut: f64,
    /// Largest |skewness of the mean| γ/√n of a tested direction (V2);
    /// typical 0.1.
    pub max_mean_skew: f64,
    /// M = this × the largest single contribution seen at a bounce bounds
    /// one path's contribution in the never-reached rule (V4); typical 10.
    pub miss_bound_factor: f64,
    /// Largest share of the sum that one path may carry for the patch to be
    /// tested (V2, a Lindeberg-type condition: at most 1/share effective
    /// events); typical 0.01.
    pub max_sample_share: f64,
    /// Replicates of the operator-noise recursion (V6); 0 leaves the
    /// operator's own noise out of the tests.
    #[serde(default = "default_noise_replicates")]
    pub operator_noise_replicates: usize,
}

fn default_noise_replicates() -> usize {
    operator_noise::DEFAULT_REPLICATES
}

impl Default for VerdictConfig {
    fn default() -> Self {
        VerdictConfig {
            alpha: 0.01,
            cond_cut: 0.1,
            max_mean_skew: 0.1,
            miss_bound_factor: 10.0,
            max_sample_share: 0.01,
            operator_noise_replicates: operator_noise::DEFAULT_REPLICATES,
        }
    }
}

/// Outcome of a bounce or of the whole check.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// Tested, and no test rejected.
    Pass,
    /// A test rejected.
    Fail,
    /// Nothing could be tested.
    Untestable,
    /// Reported, not part of the verdict (e.g. k ≥ 2 in continuous mode).
    Reported,
}

impl Outcome {
    /// Exit status of a command whose check ended so: 0 pass, 1 fail, 3 otherwise.
    pub fn exit_code(self) -> i32 {
        match self {
            Outcome::Pass => 0,
            Outcome::Fail => 1,
            _ => 3,
        }
    }

    /// Upper-case word for tables.
    pub fn label(self) -> &'static str {
        match self {
            Outcome::Pass => "pass",
            Outcome::Fail => "FAIL",
            Outcome::Untestable => "untestable",
            Outcome::Reported => "reported",
        }
    }
}

/// The verdict of one bounce.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BounceCheck {
    /// Bounce k.
    pub k: usize,
    /// pass, fail, untestable or reported.
    pub outcome: Outcome,
    /// Not failed (`outcome` is pass, untestable or reported).
    pub pass: bool,
    /// Which statistics rejected: "sum", "max", "never-reached".
    pub failed_by: Vec<String>,
    /// χ² = Σ t² over the tested directions (Hall-transformed).
    pub chi2: f64,
    /// Tested directions (the χ² degrees of freedom).
    pub dof: usize,
    /// P(χ²_dof ≥ chi2); null when nothing was tested.
    pub p_value: Option<f64>,
    /// Family p-value of the largest per-patch T² (Šidák over patches);
    /// null when nothing was tested.
    pub p_max: Option<f64>,
    /// Largest |t| of a tested direction.
    pub max_abs_z: f64,
    /// Mean over the tested directions of the operator's share of the
    /// variance, σ²ₒₚ / (λ/n + σ²ₒₚ) (V6): 0 where T was not sampled.
    pub operator_variance_share: f64,
    /// Patches with at least one tested direction.
    pub patches_tested: usize,
    /// (patch, channel) comparisons covered by a test: 3 per patch with a
    /// tested direction (its other directions, if any, are compared exactly)
    /// or with a deterministic value compared exactly.
    pub tested: usize,
    /// Directions left out as too skewed (V2).
    pub untestable: usize,
    /// Comparisons the paths never reached whose miss is not improbable (V4).
    pub unreached: usize,
    /// Never-reached parts large enough that missing them is improbable.
    pub exact_mismatches: usize,
    /// Smallest probability of a miss among never-reached parts (V4).
    pub min_miss_probability: Option<f64>,
    /// Samples per patch that would make the median untestable direction testable.
    pub samples_to_test: Option<f64>,
    /// Fraction of tested directions with |t| > 3.
    pub frac_z_above_3: f64,
    /// Mean t (signed): bias shows here first.
    pub mean_z: f64,
    /// Relative difference Σ|mc − op| / Σ|op| over patches and channels.
    pub rel_diff: f64,
    /// Relative L2 difference with the Monte Carlo noise removed:
    /// √max(0, Σ[(mc − op)² − stderr²] / Σ op²) — the continuous mode's
    /// discretisation error, without the noise floor.
    pub rel_diff_debiased: f64,
}

/// One patch in the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PatchCheck {
    /// Patch index.
    pub id: usize,
    /// Operator's Lₖ per k.
    pub operator: Vec<Rgb>,
    /// Tracer's mean per k.
    pub mc_mean: Vec<Rgb>,
    /// Tracer's standard error per k.
    pub mc_stderr: Vec<Rgb>,
    /// Paths that contributed to each k.
    pub mc_events: Vec<u32>,
    /// Per-patch T² per k (null where nothing was tested).
    pub t2: Vec<Option<f64>>,
}

/// The whole cross-check (docs/contract.md, `crosscheck` JSON).
#[derive(Clone, Debug, serde::Serialize)]
pub struct CrossCheckReport {
    /// `discrete` or `continuous`.
    pub mode: Mode,
    /// pass, fail or untestable.
    pub outcome: Outcome,
    /// `outcome` is pass.
    pub pass: bool,
    /// Family-wise false-alarm rate α.
    pub alpha: f64,
    /// The verdict's settings.
    pub verdict: VerdictConfig,
    /// Samples per patch.
    pub samples: usize,
    /// Per bounce.
    pub bounces: Vec<BounceCheck>,
    /// Per patch.
    pub patches: Vec<PatchCheck>,
}

impl CrossCheckReport {
    /// Exit status of a command that ran this check: 0 pass, 1 fail, 3 untestable.
    pub fn exit_code(&self) -> i32 {
        self.outcome.exit_code()
    }

    /// Drops the bounces after the first one that no path reached (that one
    /// is kept: it says nothing arrived); returns the bounces kept.
    pub fn trim_unreached(&mut self) -> usize {
        let last = self
            .patches
            .iter()
            .flat_map(|p| p.mc_events.iter().rposition(|&e| e > 0))
            .max()
            .unwrap_or(0);
        let keep = (last + 2).min(self.bounces.len());
        self.bounces.truncate(keep);
        for p in &mut self.patches {
            p.operator.truncate(keep);
            p.mc_mean.truncate(keep);
            p.mc_stderr.truncate(keep);
            p.mc_events.truncate(keep);
            p.t2.truncate(keep);
        }
        keep
    }

    /// Bounces tested (pass or fail).
    pub fn bounces_tested(&self) -> usize {
        self.bounces
            .iter()
            .filter(|b| matches!(b.outcome, Outcome::Pass | Outcome::Fail))
            .count()
    }
}

/// One patch at one bounce, tested.
struct PatchTest {
    /// Σⱼ t²ⱼ over the tested directions and their count.
    t2: f64,
    r: usize,
    /// The tested t's.
    ts: Vec<f64>,
    /// Σ over the tested directions of the operator's variance share (V6).
    op_share: f64,
    /// Directions too skewed to test, with their |γ|/√n.
    skewed: Vec<f64>,
    /// Never-reached part: |δ| (largest component), if any.
    unreached: Option<f64>,
    /// A direction was tested, or a deterministic value compared exactly.
    covered: bool,
}

/// Relative eigenvalue below which a direction has no sample variance.
const NULL_EIGEN: f64 = 1e-12;

/// Tests one patch's mean against the operator at one bounce (V1–V4, V6:
/// `op_cov` the operator's own covariance of `o`, if known).
fn test_patch(m: &MomentSummary, o: Rgb, op_cov: Option<&Cov3>, cfg: &VerdictConfig) -> PatchTest {
    let n = m.n as f64;
    let d = Vector3::new(m.mean[0] - o[0], m.mean[1] - o[1], m.mean[2] - o[2]);
    let mut out = PatchTest {
        t2: 0.0,
        r: 0,
        ts: Vec::new(),
        op_share: 0.0,
        skewed: Vec::new(),
        unreached: None,
        covered: false,
    };
    let c = m.cov_matrix();
    let cov = Matrix3::from_fn(|r, col| c[r][col]);
    let finite = cov.iter().all(|x| x.is_finite());
    let eig = if finite && m.n > 1 {
        Some(SymmetricEigen::new(cov))
    } else {
        None
    };
    let lam_max = eig.as_ref().map_or(0.0, |e| e.eigenvalues.max().max(0.0));
    // V2, Lindeberg-type: the share of the sum carried by the largest path.
    let level = m.mean.iter().fold(0.0f64, |a, &x| a.max(x));
    let share = if level > 0.0 {
        m.max / (n * level)
    } else {
        0.0
    };
    let too_few_events = share > cfg.max_sample_share;
    // The part of d in directions without sample variance (V4).
    let mut d_null = d;
    if let Some(e) = &eig {
        for j in 0..3 {
            let (lam, w) = (e.eigenvalues[j], e.eigenvectors.column(j).into_owned());
            if lam <= NULL_EIGEN * lam_max || lam_max == 0.0 {
                continue;
            }
            d_null -= w * w.dot(&d);
            if lam < cfg.cond_cut * lam_max {
                continue; // V1: too little variance to estimate; not tested
            }
            // V2: skewness of the mean along w.
            let wa = [w[0], w[1], w[2]];
            let gamma = m.m3_along(wa) / lam.powf(1.5);
            let a = gamma / n.sqrt();
            if too_few_events {
                // Recorded as the skewness that needs the same growth of n
                // (share ∝ 1/n, a² ∝ 1/n), for `samples_to_test`.
                out.skewed
                    .push(cfg.max_mean_skew * (share / cfg.max_sample_share).sqrt());
                continue;
            }
            if !a.is_finite() || a.abs() > cfg.max_mean_skew {
                out.skewed.push(a.abs());
                continue;
            }
            // V6: the operator's own variance along w joins the tracer's;
            // the difference's skewness is the mean's, diluted by it.
            let var_mc = lam / n;
            let var_op = op_cov.map_or(0.0, |c| {
                (0..3)
                    .map(|r| (0..3).map(|q| wa[r] * c[r][q] * wa[q]).sum::<f64>())
                    .sum::<f64>()
                    .max(0.0)
            });
            let var = var_mc + var_op;
            let a = a * (var_mc / var).powf(1.5);
            // V3: Hall's transformation of the studentised mean.
            let t = w.dot(&d) / var.sqrt();
            let t = t + a / 6.0 + a * t * t / 3.0 + a * a * t * t * t / 27.0;
            out.op_share += var_op / var;
            out.t2 += t * t;
            out.r += 1;
            out.ts.push(t);
            out.covered = true;
        }
    }
    // Exact comparison of the rest: rounding-level agreement is a match.
    let scale = o
        .iter()
        .chain(m.mean.iter())
        .fold(0.0f64, |s, x| s.max(x.abs()));
    let delta = d_null.amax();
    if delta > 1e-9 * scale && delta > 0.0 {
        out.unreached = Some(delta);
    } else if lam_max == 0.0 && scale > 0.0 {
        // Deterministic and equal (bounce 0's emission): an exact test.
        out.covered = true;
    }
    out
}

/// Compares operator bounce terms `op[k][i]` (k = 0..=K) with a probe.
/// `bounces_checked` lists which k enter the verdict (others are reported);
/// `op_cov[k][i]`, when given, is the operator's own covariance of
/// `op[k][i]` (V6, [`operator_noise::bounce_covariances`]).
pub fn cross_check(
    op: &[Vec<Rgb>],
    op_cov: Option<&[Vec<Cov3>]>,
    mc: &ProbeResult,
    mode: Mode,
    cfg: &VerdictConfig,
    bounces_checked: &[usize],
) -> CrossCheckReport {
    let n_bounces = op.len();
    let n_patches = mc.moments.len();
    let alpha_each = cfg.alpha / (2.0 * bounces_checked.len().max(1) as f64);
    let mut t2_table = vec![vec![None; n_bounces]; n_patches];
    let mut bounces = Vec::new();
    for (k, op_k) in op.iter().enumerate() {
        let tests: Vec<PatchTest> = (0..n_patches)
            .map(|i| {
                let cov = op_cov.and_then(|c| c.get(k)).map(|c| &c[i]);
                test_patch(&mc.moments[i][k], op_k[i], cov, cfg)
            })
            .collect();
        for (i, t) in tests.iter().enumerate() {
            if t.r > 0 {
                t2_table[i][k] = Some(t.t2);
            }
        }
        let checked = bounces_checked.contains(&k);
        bounces.push(check_bounce(k, op_k, &tests, mc, cfg, alpha_each, checked));
    }
    let patches = (0..n_patches)
        .map(|i| PatchCheck {
            id: i,
            operator: (0..n_bounces).map(|k| op[k][i]).collect(),
            mc_mean: (0..n_bounces).map(|k| mc.mean[i][k]).collect(),
            mc_stderr: (0..n_bounces).map(|k| mc.stderr[i][k]).collect(),
            mc_events: (0..n_bounces).map(|k| mc.nonzero[i][k]).collect(),
            t2: t2_table[i].clone(),
        })
        .collect();
    let outcome = overall(&bounces);
    CrossCheckReport {
        mode,
        outcome,
        pass: outcome == Outcome::Pass,
        alpha: cfg.alpha,
        verdict: *cfg,
        samples: mc.samples,
        bounces,
        patches,
    }
}

/// The never-reached parts of one bounce, docs/verdict.md (5).
struct Misses {
    /// Parts whose miss is improbable (a failure).
    improbable: usize,
    /// Parts whose miss is not improbable (reported).
    unreached: usize,
    /// Smallest miss probability.
    min_probability: Option<f64>,
}

/// Classifies each part no path reached by P(miss) = exp(−nδ/M), with M
/// bounding one path's contribution at bounce k.
fn never_reached(
    tests: &[PatchTest],
    mc: &ProbeResult,
    k: usize,
    cfg: &VerdictConfig,
    alpha_each: f64,
) -> Misses {
    let n = mc.samples as f64;
    let biggest = mc.moments.iter().map(|m| m[k].max).fold(0.0f64, f64::max);
    let m_bound = cfg.miss_bound_factor * biggest;
    let per_test = sidak_per_test(alpha_each, mc.moments.len().max(1));
    let mut out = Misses {
        improbable: 0,
        unreached: 0,
        min_probability: None,
    };
    for delta in tests.iter().filter_map(|t| t.unreached) {
        let p_miss = if m_bound > 0.0 {
            (-n * delta / m_bound).exp()
        } else if k == 0 {
            0.0 // bounce 0 is deterministic: any difference is a mismatch
        } else {
            1.0 // nothing seen anywhere: no bound, nothing to say
        };
        out.min_probability = Some(out.min_probability.map_or(p_miss, |m| m.min(p_miss)));
        if p_miss < per_test {
            out.improbable += 1;
        } else {
            out.unreached += 1;
        }
    }
    out
}

/// One bounce's verdict from its per-patch tests: the sum and max
/// statistics (4), the never-reached rule (5), the outcome.
fn check_bounce(
    k: usize,
    op_k: &[Rgb],
    tests: &[PatchTest],
    mc: &ProbeResult,
    cfg: &VerdictConfig,
    alpha_each: f64,
    checked: bool,
) -> BounceCheck {
    let n = mc.samples as f64;
    let dof: usize = tests.iter().map(|t| t.r).sum();
    let chi2: f64 = tests.iter().map(|t| t.t2).sum();
    let ts: Vec<f64> = tests.iter().flat_map(|t| t.ts.iter().copied()).collect();
    let patch_p: Vec<f64> = tests
        .iter()
        .filter(|t| t.r > 0)
        .map(|t| chi2_upper(t.r as f64, t.t2))
        .collect();
    let p_value = (dof > 0).then(|| chi2_upper(dof as f64, chi2));
    let p_max = patch_p
        .iter()
        .copied()
        .reduce(f64::min)
        .map(|p| -((patch_p.len() as f64) * (-p).ln_1p()).exp_m1());
    let misses = never_reached(tests, mc, k, cfg, alpha_each);
    let skews: Vec<f64> = tests
        .iter()
        .flat_map(|t| t.skewed.iter().copied())
        .collect();
    let samples_to_test = median(&skews).map(|a| n * (a / cfg.max_mean_skew).powi(2));
    let tested = 3 * tests.iter().filter(|t| t.covered).count();
    let mut failed_by = Vec::new();
    if checked {
        if p_value.is_some_and(|p| p < alpha_each) {
            failed_by.push("sum".to_string());
        }
        if p_max.is_some_and(|p| p < alpha_each) {
            failed_by.push("max".to_string());
        }
        if misses.improbable > 0 {
            failed_by.push("never-reached".to_string());
        }
    }
    let outcome = if !checked {
        Outcome::Reported
    } else if !failed_by.is_empty() {
        Outcome::Fail
    } else if dof == 0 && (tested == 0 || k > 0) {
        // Nothing tested, or at k ≥ 1 only exact agreement on zero-variance
        // parts: no statistical evidence (e.g. bounce 1 of a patch that sees
        // no light).
        Outcome::Untestable
    } else {
        Outcome::Pass
    };
    let (diff, noise) = relative_differences(op_k, mc, k);
    BounceCheck {
        k,
        outcome,
        pass: outcome != Outcome::Fail,
        failed_by,
        chi2,
        dof,
        p_value,
        p_max,
        max_abs_z: ts.iter().fold(0.0f64, |a, t| a.max(t.abs())),
        operator_variance_share: tests.iter().map(|t| t.op_share).sum::<f64>()
            / ts.len().max(1) as f64,
        patches_tested: tests.iter().filter(|t| t.r > 0).count(),
        tested,
        untestable: skews.len(),
        unreached: misses.unreached,
        exact_mismatches: misses.improbable,
        min_miss_probability: misses.min_probability,
        samples_to_test,
        frac_z_above_3: ts.iter().filter(|t| t.abs() > 3.0).count() as f64 / ts.len().max(1) as f64,
        mean_z: ts.iter().sum::<f64>() / ts.len().max(1) as f64,
        rel_diff: diff,
        rel_diff_debiased: noise,
    }
}

/// The whole check: fail if any bounce failed, pass if one was tested
/// (bounce 0's exact comparison alone does not count), else untestable.
pub fn overall(bounces: &[BounceCheck]) -> Outcome {
    overall_of(bounces.iter().map(|b| (b.k, b.outcome)))
}

/// [`overall`] over (bounce, outcome) pairs: the rule every check's
/// verdict follows (the patch cross-check and `crosscheck --images`).
pub fn overall_of(bounces: impl Iterator<Item = (usize, Outcome)> + Clone) -> Outcome {
    if bounces.clone().any(|(_, o)| o == Outcome::Fail) {
        Outcome::Fail
    } else if bounces
        .into_iter()
        .any(|(k, o)| o == Outcome::Pass && k > 0)
    {
        Outcome::Pass
    } else {
        Outcome::Untestable
    }
}

fn median(v: &[f64]) -> Option<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(f64::total_cmp);
    Some(s[s.len() / 2])
}

/// Σ|mc − op|/Σ|op| and the noise-debiased relative L2 difference at bounce k.
#[allow(clippy::needless_range_loop)] // three channels indexed alike in three arrays
fn relative_differences(op_k: &[Rgb], mc: &ProbeResult, k: usize) -> (f64, f64) {
    let (mut sum_diff, mut sum_op, mut sq_excess, mut sq_op) = (0.0, 0.0, 0.0, 0.0);
    for (i, o) in op_k.iter().enumerate() {
        for c in 0..CHANNELS {
            let (m, s) = (mc.mean[i][k][c], mc.stderr[i][k][c]);
            sum_diff += (m - o[c]).abs();
            sum_op += o[c].abs();
            if s.is_finite() {
                sq_excess += (m - o[c]).powi(2) - s * s;
            }
            sq_op += o[c] * o[c];
        }
    }
    (
        if sum_op > 0.0 { sum_diff / sum_op } else { 0.0 },
        if sq_op > 0.0 {
            (sq_excess.max(0.0) / sq_op).sqrt()
        } else {
            0.0
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::moments::Moments3;

    fn summary(xs: &[Rgb]) -> MomentSummary {
        let mut m = Moments3::default();
        xs.iter().for_each(|&x| m.push(x));
        m.summary()
    }

    #[test]
    fn proportional_channels_count_once_and_exact_directions_are_compared() {
        // x = s·(1, 2, 3): rank 1. The operator on the line passes with one
        // dof; off the line it is a never-reached part.
        let xs: Vec<Rgb> = (0..1000)
            .map(|i| {
                let s = 1.0 + ((i * 7919) % 1000) as f64 / 1000.0;
                Rgb::new(s, 2.0 * s, 3.0 * s)
            })
            .collect();
        let m = summary(&xs);
        let mean = m.mean;
        let t = test_patch(&m, mean, None, &VerdictConfig::default());
        assert_eq!(t.r, 1);
        assert!(t.t2.abs() < 1e-6, "{}", t.t2);
        assert!(t.unreached.is_none());
        let t = test_patch(
            &m,
            Rgb::new(mean[0] * 1.01, mean[1], mean[2]),
            None,
            &VerdictConfig::default(),
        );
        assert!(t.unreached.is_some());
    }

    #[test]
    fn the_operators_own_variance_widens_the_test() {
        // V6: grey samples, symmetric about their mean (no skewness), one
        // direction (1, 1, 1)/√3 with variance λ; the operator off by
        // 3 standard errors along it. Without the operator's noise t² = 9;
        // with an operator covariance whose variance along w equals the
        // tracer's λ/n, t² = 9/2 and its share is 1/2.
        let xs: Vec<Rgb> = (0..4000)
            .map(|i| Rgb::from(1.0 + if i % 2 == 0 { 0.5 } else { -0.5 }))
            .collect();
        let m = summary(&xs);
        let lam_over_n = m.cov_matrix()[0][0] * 3.0 / m.n as f64;
        let off = 3.0 * lam_over_n.sqrt() / 3f64.sqrt();
        let o = m.mean - Rgb::from(off);
        let cfg = VerdictConfig::default();
        let t = test_patch(&m, o, None, &cfg);
        assert_eq!(t.r, 1);
        assert!((t.t2 - 9.0).abs() < 1e-9, "{}", t.t2);
        // Σ = c·𝟙𝟙ᵀ: wᵀΣw = 3c = λ/n.
        let c = lam_over_n / 3.0;
        let cov = [[c; 3]; 3];
        let t = test_patch(&m, o, Some(&cov), &cfg);
        assert!((t.t2 - 4.5).abs() < 1e-9, "{}", t.t2);
        assert!((t.op_share - 0.5).abs() < 1e-12, "{}", t.op_share);
    }

    #[test]
    fn a_single_event_is_too_skewed_to_test() {
        let mut xs = vec![Rgb::ZERO; 10_000];
        xs[17] = Rgb([5.0, 4.0, 3.0]);
        xs[18] = Rgb([1e-3, 2e-3, 3e-3]);
        let m = summary(&xs);
        let t = test_patch(&m, Rgb([1e-4, 1e-4, 1e-4]), None, &VerdictConfig::default());
        assert_eq!(t.r, 0);
        assert!(!t.skewed.is_empty());
    }
}
