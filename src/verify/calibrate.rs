//! Running the cross-check on a scene, and measuring its false-alarm rate
//! (`neumann calibrate`): N independent cross-checks of the correct tracer,
//! each with its own seed (operator and paths), counted against α.
//!
//! The count of failures among N independent checks is Binomial(N, p) with
//! p the true false-alarm rate; its Clopper–Pearson interval is exact. The
//! per-bounce p-values of a calibrated test are uniform: their
//! Kolmogorov–Smirnov distance from U(0, 1) and its p-value say how far
//! they are, and a QQ plot shows where (docs/verdict.md).

use super::{cross_check, operator_noise, CrossCheckReport, Outcome, VerdictConfig};
use crate::operator::hierarchical::{HierarchicalConfig, HierarchicalStats};
use crate::operator::OperatorConfig;
use crate::patches::Discretisation;
use crate::radiance::Rgb;
use crate::run::{prepare, Prepared};
use crate::scene::Scene;
use crate::solve::{bounce_terms_with_direct, Solver};
use crate::stats::dist::{clopper_pearson, ks_uniform, ks_uniform_p};
use crate::trace::cells::CellChain;
use crate::trace::hierarchical::{check_trace_config, HierarchicalChain};
use crate::trace::probe::{probe_patches, ProbeResult};
use crate::trace::{Mode, TraceConfig, Tracer};
use crate::Result;

/// Most bounces a cross-check bins: at ρ(K) ≤ 0.9 the 64th term is below
/// 1e-3 of the first, and Russian roulette leaves few paths that long.
pub const MAX_BOUNCES: usize = 64;

/// Everything a cross-check run depends on (recorded in its JSON).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CrossCheckConfig {
    /// Discrete chain (every bounce exact) or continuous tracer (k ≤ 1 exact).
    pub mode: Mode,
    /// Paths per patch.
    pub samples: usize,
    /// Bounces compared, k = 0..=bounces.
    pub bounces: usize,
    /// The patches.
    pub discretisation: Discretisation,
    /// The operator's settings; its seed is the run's seed.
    pub operator: OperatorConfig,
    /// The tracer's settings apart from mode, bounces and seed.
    pub tracer: TraceConfig,
    /// The verdict's settings.
    pub verdict: VerdictConfig,
    /// Master seed of the operator's visibility and the paths.
    pub seed: u64,
    /// The hierarchical operator's settings when the check is of it
    /// (`--operator hierarchical --eps E`, checked by the chain of
    /// docs/hierarchical.md (H4)–(H8)); absent: the dense operator.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hierarchical: Option<HierarchicalConfig>,
}

/// The row noise τ of T (`VisibilityConfig::row_noise`) a cross-check at
/// `samples` paths per patch asks for: τ = 0.18 / √samples (4.0e-3 at
/// 2000, 1.0e-3 at 32 000), so T's sampling noise stays the same fraction
/// of the tracer's standard error, which falls like 1/√samples: about 3%
/// of its variance, which the verdict adds to each test (docs/verdict.md
/// V6) rather than neglects. Measured on the furnished room at 2000 paths
/// (README "Meshes"): τ = 8e-3 failed bounces 1–3 by the sum test (one
/// seed, before V6); at τ = 4e-3 with V6, 0 of 20 seeds failed.
pub fn check_row_noise(samples: usize) -> f64 {
    0.18 / (samples.max(1) as f64).sqrt()
}

impl Default for CrossCheckConfig {
    fn default() -> Self {
        let mut operator = OperatorConfig::default();
        // The operator must be more accurate than the tracer it checks:
        // 4096 segments per partly visible pair (65 536 with an emitter),
        // then as many as keep each row's sampling noise below
        // check_row_noise (adaptive segments, docs/equations.md), at most
        // 65 536. A pilot of 256 made the Cornell box's bounce 1 fail 1 of
        // 10 seeds (KS p 0.004 of its p-values): the emitter pairs' bound
        // var V̄ ≤ τ² is looser than 65 536 fixed segments.
        let samples = 32000;
        operator.visibility.rays = 4096;
        operator.visibility.row_noise = check_row_noise(samples);
        CrossCheckConfig {
            mode: Mode::Discrete,
            samples,
            bounces: 5,
            discretisation: Discretisation::Count(200),
            operator,
            tracer: TraceConfig::default(),
            verdict: VerdictConfig::default(),
            seed: 1,
            hierarchical: None,
        }
    }
}

impl CrossCheckConfig {
    /// The bounces that enter the verdict: all in discrete mode, k ≤ 1 in
    /// continuous mode (k ≥ 2 differ by the discretisation error).
    pub fn checked(&self) -> Vec<usize> {
        match self.mode {
            Mode::Discrete => (0..=self.bounces).collect(),
            Mode::Continuous => (0..=self.bounces.min(1)).collect(),
        }
    }

    /// The tracer's settings: `tracer` with this check's mode, bounces and seed.
    pub fn trace_config(&self) -> TraceConfig {
        TraceConfig {
            mode: self.mode,
            max_bounces: self.bounces,
            seed: self.seed,
            ..self.tracer
        }
    }
}

/// One cross-check and what it was made of.
pub struct CrossCheckRun {
    /// Scene, patches and operator.
    pub prep: Prepared,
    /// Operator terms Lₖ, k = 0..=bounces.
    pub terms: Vec<Vec<Rgb>>,
    /// The tracer's estimates.
    pub mc: ProbeResult,
    /// The verdict.
    pub report: CrossCheckReport,
}

/// Builds the operator, probes every patch and compares.
pub fn run_crosscheck(
    scene: &Scene,
    cfg: &CrossCheckConfig,
    discretisation: Discretisation,
    progress: bool,
) -> Result<CrossCheckRun> {
    let op_cfg = OperatorConfig {
        seed: cfg.seed,
        ..cfg.operator
    };
    let prep = match &cfg.hierarchical {
        Some(h) => {
            // Refused before the build: what the chain cannot check.
            check_trace_config(&cfg.trace_config())?;
            crate::run::prepare_hierarchical(
                scene,
                discretisation,
                &op_cfg,
                h,
                Solver::Neumann,
                progress,
            )?
        }
        None => prepare_for_check(scene, cfg.mode, discretisation, &op_cfg, progress)?,
    };
    crosscheck_prepared(scene, cfg, prep, progress)
}

/// The operator a cross-check compares with: in discrete mode the
/// directional one where some surface is not diffuse (its chain over cells
/// is exact, docs/directional.md (D10)); in continuous mode only diffuse
/// scenes ([`crate::run::check_operator_scene`] says why).
pub fn prepare_for_check(
    scene: &Scene,
    mode: Mode,
    discretisation: Discretisation,
    op_cfg: &OperatorConfig,
    progress: bool,
) -> Result<Prepared> {
    match mode {
        Mode::Discrete => crate::run::prepare_directional(
            scene,
            discretisation,
            op_cfg,
            Solver::Neumann,
            progress,
        ),
        Mode::Continuous => prepare(scene, discretisation, op_cfg, Solver::Neumann, progress),
    }
}

/// True when `prep`'s operator is the same for every seed: every partly
/// visible pair had exact visibility and no point light was sampled (the
/// hierarchical operator: no link's shaft was partly occluded, since its
/// counts do not say which of those were sampled).
pub fn seed_independent(scene: &Scene, prep: &Prepared) -> bool {
    let links_sampled = prep.op.hierarchical().map_or(0, |h| h.stats.links_sampled);
    prep.stats.pairs_sampled == 0 && links_sampled == 0 && scene.point_lights.is_empty()
}

/// [`run_crosscheck`] on an operator already built, each backend with its
/// own chain: the dense chain (the tracer's discrete mode), the chain over
/// cells (docs/directional.md (D10)) or the hierarchical chain
/// (docs/hierarchical.md (H4)–(H8), which refuses the continuous mode,
/// point lights and `all_lights`).
pub fn crosscheck_prepared(
    scene: &Scene,
    cfg: &CrossCheckConfig,
    prep: Prepared,
    progress: bool,
) -> Result<CrossCheckRun> {
    let terms = bounce_terms_with_direct(&prep.op, &prep.le, &prep.direct, cfg.bounces);
    let tracer = Tracer::new(scene, &prep.patches, cfg.trace_config());
    let (terms, mc) = match (prep.op.cells(), prep.op.hierarchical()) {
        // The directional operator: per-patch values (D8) and the chain
        // over its cells (D10).
        (Some(c), _) => {
            let chain = CellChain::new(&tracer, c, &prep.le);
            let mc = chain.probe(cfg.samples, progress);
            (terms.iter().map(|t| prep.per_patch(t)).collect(), mc)
        }
        (None, Some(h)) => {
            let mc = HierarchicalChain::new(&tracer, h)?.probe(cfg.samples, progress);
            (terms, mc)
        }
        (None, None) => (terms, probe_patches(&tracer, cfg.samples, progress)),
    };
    let op_cov = operator_noise::bounce_covariances(
        &prep.op,
        &terms,
        cfg.verdict.operator_noise_replicates,
        cfg.seed,
    );
    let report = cross_check(
        &terms,
        op_cov.as_deref(),
        &mc,
        cfg.mode,
        &cfg.verdict,
        &cfg.checked(),
    );
    Ok(CrossCheckRun {
        prep,
        terms,
        mc,
        report,
    })
}

/// The seed of calibration run j: SplitMix64 of (base, j), never one of the
/// small seeds a default run uses (1 … 2³²).
pub fn calibration_seed(base: u64, j: u64) -> u64 {
    let mut z = base
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(j.wrapping_add(1).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    z | (1 << 40)
}

/// Per bounce: how uniform its p-values were over the seeds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BounceCalibration {
    /// Bounce k.
    pub k: usize,
    /// Seeds at which this bounce failed.
    pub failures: usize,
    /// Seeds at which it was tested.
    pub tested: usize,
    /// Kolmogorov–Smirnov distance of the sum test's p-values from U(0, 1).
    pub ks_d: Option<f64>,
    /// Its asymptotic p-value.
    pub ks_p: Option<f64>,
    /// Same for the max test's p-values.
    pub ks_d_max: Option<f64>,
    /// Median tested directions (dof) over the seeds.
    pub median_dof: usize,
    /// The sum test's p-values, one per seed where tested.
    pub p_values: Vec<f64>,
    /// The max test's p-values, one per seed where tested.
    pub p_max: Vec<f64>,
}

/// One seed of a calibration.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SeedOutcome {
    /// The seed.
    pub seed: u64,
    /// Its outcome.
    pub outcome: Outcome,
    /// Bounces that failed, with the statistic that failed.
    pub failed: Vec<(usize, Vec<String>)>,
}

/// `neumann calibrate` JSON (docs/contract.md).
#[derive(Clone, Debug, serde::Serialize)]
pub struct CalibrationReport {
    /// Scene.
    pub scene: String,
    /// Patches.
    pub n_patches: usize,
    /// Independent cross-checks run.
    pub seeds: usize,
    /// How many failed (on a correct tracer: false alarms).
    pub false_alarms: usize,
    /// How many could test nothing.
    pub untestable: usize,
    /// false_alarms / seeds.
    pub false_alarm_rate: f64,
    /// Clopper–Pearson 95% interval of the rate.
    pub ci95: [f64; 2],
    /// The α the verdict claims.
    pub alpha: f64,
    /// Per bounce.
    pub bounces: Vec<BounceCalibration>,
    /// Per seed.
    pub runs: Vec<SeedOutcome>,
    /// The cross-check's settings (its seed is the base seed).
    pub config: CrossCheckConfig,
    /// Wall time, seconds.
    pub seconds: f64,
    /// The backend of K checked: "dense", "cells" or "hierarchical".
    pub operator: &'static str,
    /// The hierarchical operator's ε and counts (the last seed's build;
    /// absent for the other backends).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hierarchical: Option<HierarchicalStats>,
}

/// Runs `seeds` independent cross-checks with seeds derived from `cfg.seed`.
pub fn calibrate(
    scene: &Scene,
    cfg: &CrossCheckConfig,
    seeds: usize,
    progress: bool,
) -> Result<CalibrationReport> {
    let start = std::time::Instant::now();
    let bar = crate::progress::progress_bar(progress, seeds as u64, "calibration");
    let mut reports = Vec::with_capacity(seeds);
    let mut n_patches = 0;
    let mut backend = ("dense", None);
    // An exact operator is the same for every seed: built once.
    let mut shared: Option<Prepared> = None;
    for j in 0..seeds {
        let run_cfg = CrossCheckConfig {
            seed: calibration_seed(cfg.seed, j as u64),
            ..cfg.clone()
        };
        let run = match &shared {
            Some(prep) => crosscheck_prepared(scene, &run_cfg, prep.clone(), false)?,
            None => run_crosscheck(scene, &run_cfg, cfg.discretisation, false)?,
        };
        if shared.is_none() && seed_independent(scene, &run.prep) {
            shared = Some(run.prep.clone());
        }
        n_patches = run.prep.patches.len();
        backend = (
            run.prep.op.backend(),
            run.prep.op.hierarchical().map(|h| h.stats),
        );
        reports.push((run_cfg.seed, run.report));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mut r = summarise(
        scene,
        cfg,
        n_patches,
        &reports,
        start.elapsed().as_secs_f64(),
    );
    (r.operator, r.hierarchical) = backend;
    Ok(r)
}

fn summarise(
    scene: &Scene,
    cfg: &CrossCheckConfig,
    n_patches: usize,
    reports: &[(u64, CrossCheckReport)],
    seconds: f64,
) -> CalibrationReport {
    let n = reports.len();
    let false_alarms = reports
        .iter()
        .filter(|(_, r)| r.outcome == Outcome::Fail)
        .count();
    let untestable = reports
        .iter()
        .filter(|(_, r)| r.outcome == Outcome::Untestable)
        .count();
    let n_bounces = reports.first().map_or(0, |(_, r)| r.bounces.len());
    let bounces = (0..n_bounces)
        .map(|k| {
            let at_k = || reports.iter().map(|(_, r)| &r.bounces[k]);
            let p_values: Vec<f64> = at_k().filter_map(|b| b.p_value).collect();
            let p_max: Vec<f64> = at_k().filter_map(|b| b.p_max).collect();
            let mut dofs: Vec<usize> = at_k().map(|b| b.dof).collect();
            dofs.sort_unstable();
            let ks = |p: &[f64]| (!p.is_empty()).then(|| ks_uniform(p));
            BounceCalibration {
                k,
                failures: at_k().filter(|b| b.outcome == Outcome::Fail).count(),
                tested: p_values.len(),
                ks_d: ks(&p_values),
                ks_p: ks(&p_values).map(|d| ks_uniform_p(d, p_values.len())),
                ks_d_max: ks(&p_max),
                median_dof: dofs.get(dofs.len() / 2).copied().unwrap_or(0),
                p_values,
                p_max,
            }
        })
        .collect();
    CalibrationReport {
        scene: scene.source.clone(),
        n_patches,
        seeds: n,
        false_alarms,
        untestable,
        false_alarm_rate: false_alarms as f64 / n.max(1) as f64,
        ci95: clopper_pearson(false_alarms, n, 0.05),
        alpha: cfg.verdict.alpha,
        bounces,
        runs: reports
            .iter()
            .map(|(seed, r)| SeedOutcome {
                seed: *seed,
                outcome: r.outcome,
                failed: r
                    .bounces
                    .iter()
                    .filter(|b| b.outcome == Outcome::Fail)
                    .map(|b| (b.k, b.failed_by.clone()))
                    .collect(),
            })
            .collect(),
        config: cfg.clone(),
        seconds,
        operator: "dense",
        hierarchical: None,
    }
}

/// Writes `stem.svg`/`stem.png`: per bounce, the sorted p-values against
/// the uniform quantiles (a calibrated test lies on the diagonal).
pub fn write_qq_plot(stem: &std::path::Path, report: &CalibrationReport) -> Result<()> {
    use crate::plot::{line_chart, Axes, Series};
    let mut series = vec![Series::reference("uniform", vec![(0.0, 0.0), (1.0, 1.0)])];
    for b in &report.bounces {
        if b.p_values.is_empty() {
            continue;
        }
        let mut p = b.p_values.clone();
        p.sort_by(f64::total_cmp);
        let m = p.len() as f64;
        let pts = p
            .iter()
            .enumerate()
            .map(|(i, &x)| ((i as f64 + 0.5) / m, x))
            .collect();
        series.push(Series::new(format!("k = {}", b.k), pts));
    }
    let axes = Axes {
        title: format!(
            "{}: p-values of the sum test over {} seeds ({} false alarms)",
            report.scene, report.seeds, report.false_alarms
        ),
        x_label: "uniform quantile".into(),
        y_label: "p-value".into(),
        log_x: false,
        log_y: false,
    };
    line_chart(stem, &axes, &series)
}
