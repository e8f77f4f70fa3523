//! e04_stability: where the methods fail, measured (DESIGN "Stability is a
//! feature").
//!
//! Research question: at which albedo, quadrature order, ray offset, light
//! type and Russian-roulette setting do the operator and the path tracer
//! stop giving trustworthy answers, how does the failure show, and does the
//! tool say so instead of printing garbage?
//!
//! Parts (each writes rows tagged `solver = <part>` and a plot):
//! - (a) `albedo`: closed furnace, albedo 0.5 … 0.9999: Neumann terms to a
//!   relative residual of 1e-6 (DESIGN (5): ≈ ln 1e-6 / ln ρ), condition
//!   number of I − K (SVD and 1-norm), the path tracer's per-path variance
//!   and mean path length at a fixed sample count; albedo 1 (singular) and
//!   1.2 with `allow_nonphysical` (divergent) must be refused — the
//!   messages are recorded in `summary.json`.
//! - (b) `quadrature`: form factors of adjacent patches as the quadrature
//!   falls to one Gauss point per cell without refinement: the largest row
//!   sum of the closed furnace above 1, the corner's factor against its
//!   closed form, and ρ(K) at albedo 0.9999 (refused or not).
//! - (c) `acne`: shadow rays between mutually visible points on the floor
//!   and the back wall of the furnace (half of them within 1e-6 … 1 of the
//!   shared edge), scene scaled by 1, 1e3, 1e5, in f32: the fraction
//!   wrongly occluded with a fixed offset ε = 1e-7 … 1e-1, against the
//!   robust offset (32 ulps of the coordinates' magnitude).
//! - (d) `point_light`: a closed cube lit only by a point light: BRDF-only
//!   sampling (cosine, uniform hemisphere) gives exactly 0; light sampling
//!   and MIS match the operator's first bounce E₁ within Monte Carlo error.
//! - (e) `roulette`: furnace probe total with Russian roulette from depth
//!   `rr_depth` and a minimum continuation probability `rr_min_q`:
//!   efficiency 1/(variance × time) per path.
//!
//! Outputs in the results folder: `config.json`, `run.json`,
//! `results.csv`, `summary.json`, and `a_albedo`, `b_quadrature`,
//! `c_acne`, `d_point_light`, `e_rr_depth`, `e_rr_min_q` (`.svg` + `.png`).
//!
//! Regenerate: `cargo run --release --example e04_stability -- [--quick]
//! [--out results/e04_stability] [--seed 1]`.

use glam::DVec3;
use neumann::accel::{offset_point, offset_point_fixed, Accel};
use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::operator::form_factor::FormFactorConfig;
use neumann::operator::OperatorConfig;
use neumann::patches::{discretise, Discretisation, PatchId, PatchSet};
use neumann::plot::{line_chart, Axes, Series};
use neumann::run::prepare;
use neumann::sampling::Pcg32;
use neumann::scene::{builtin, load_scene, PointLight, Scene, Shape};
use neumann::solve::{
    bounce_terms_with_direct, check_convergent, is_closed_unit_albedo, solve, SolveConfig, Solver,
};
use neumann::trace::probe::probe_patches;
use neumann::trace::{DirectStrategy, Mode, PathStats, TraceConfig, Tracer};
use neumann::verify::cross_check;
use std::error::Error;
use std::time::Instant;

const NAME: &str = "e04_stability";

/// Closed form of the form factor between two unit squares at a right
/// angle sharing an edge (README "Measured figures", Howell's catalogue).
const CORNER_EXACT: f64 = 0.20004378;

/// The resolved configuration of all five parts.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Part (a).
    pub albedo: AlbedoConfig,
    /// Part (b).
    pub quadrature: QuadratureConfig,
    /// Part (c).
    pub acne: AcneConfig,
    /// Part (d).
    pub point_light: PointLightConfig,
    /// Part (e).
    pub roulette: RouletteConfig,
}

/// Part (a): albedo → 1 in the closed furnace.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AlbedoConfig {
    /// Albedos swept (all < 1).
    pub albedos: Vec<f64>,
    /// Patches of the furnace (small: the SVD of I − K is O(N³)).
    pub patches: usize,
    /// Neumann stopping residual ‖L_{n+1}‖/‖Le‖.
    pub tol: f64,
    /// Paths of the tracer per albedo (spread over the patches).
    pub pt_samples: usize,
    /// Path cap of the tracer (high: the cap must not end the paths).
    pub pt_max_depth: usize,
}

/// Part (b): coarse quadrature of adjacent patches.
#[derive(Clone, Debug, serde::Serialize)]
pub struct QuadratureConfig {
    /// Patches of the furnace.
    pub furnace_patches: usize,
    /// Gauss–Legendre orders tried with `max_depth` 0 and `refine_ratio` 0.
    pub orders: Vec<usize>,
    /// Albedo of the closed boxes whose series is tested.
    pub albedo: f64,
    /// Per-axis stretch of the second closed box (breaks the cube's symmetry).
    pub box_stretch: [f64; 3],
}

/// Part (c): shadow acne.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AcneConfig {
    /// Scene scale factors.
    pub scales: Vec<f64>,
    /// Fixed offsets ε (absolute units).
    pub epsilons: Vec<f32>,
    /// Point pairs per (scale, offset).
    pub pairs: usize,
}

/// Part (d): a point light and BRDF-only sampling.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PointLightConfig {
    /// Patches of the cube.
    pub patches: usize,
    /// Paths per patch.
    pub samples: usize,
    /// Albedo of the walls.
    pub albedo: f64,
    /// Intensity of the light at the centre, W/sr.
    pub intensity: [f64; 3],
    /// Bounces binned.
    pub bounces: usize,
}

/// Part (e): Russian roulette.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RouletteConfig {
    /// Albedo of the furnace.
    pub albedo: f64,
    /// Paths per setting.
    pub samples: usize,
    /// `rr_depth` values swept at `rr_min_q` 0.05.
    pub rr_depths: Vec<usize>,
    /// `rr_min_q` values swept at `rr_depth` 1.
    pub rr_min_qs: Vec<f64>,
}

impl Config {
    /// CI setting (~20 s on 2 cores).
    pub fn quick() -> Self {
        Config {
            albedo: AlbedoConfig {
                albedos: vec![0.5, 0.9, 0.99, 0.999, 0.9999],
                patches: 24,
                tol: 1e-6,
                pt_samples: 240,
                pt_max_depth: 100_000_000,
            },
            quadrature: QuadratureConfig {
                furnace_patches: 24,
                orders: vec![1, 2, 3, 4],
                albedo: 0.9999,
                box_stretch: [1.6, 1.0, 0.7],
            },
            acne: AcneConfig {
                scales: vec![1.0, 1e3, 1e5],
                epsilons: vec![1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1],
                pairs: 20_000,
            },
            point_light: PointLightConfig {
                patches: 24,
                samples: 2000,
                albedo: 0.5,
                intensity: [1.0, 2.0, 3.0],
                bounces: 3,
            },
            roulette: RouletteConfig {
                albedo: 0.9,
                samples: 20_000,
                rr_depths: vec![1, 2, 3, 5, 10, 30],
                rr_min_qs: vec![0.5, 0.8, 0.9, 0.95, 0.99],
            },
        }
    }

    /// The full setting (a few minutes).
    pub fn full() -> Self {
        let mut c = Config::quick();
        c.albedo.patches = 54;
        c.albedo.pt_samples = 2400;
        c.quadrature.furnace_patches = 96;
        c.acne.pairs = 200_000;
        c.point_light.patches = 54;
        c.point_light.samples = 8000;
        c.roulette.samples = 200_000;
        c.roulette.rr_depths = vec![1, 2, 3, 5, 10, 30, 100];
        c
    }
}

/// Part (a), one albedo.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AlbedoPoint {
    /// Albedo.
    pub albedo: f64,
    /// ρ(K) estimate.
    pub spectral_radius: f64,
    /// Neumann terms to the tolerance.
    pub neumann_terms: usize,
    /// ⌈ln tol / ln ρ⌉, DESIGN (5).
    pub neumann_terms_predicted: usize,
    /// Whether the Neumann series reached the tolerance.
    pub converged: bool,
    /// σ_max/σ_min of I − K (channel 0).
    pub condition_svd: f64,
    /// ‖I − K‖₁ ‖(I − K)⁻¹‖₁.
    pub condition_1norm: f64,
    /// Tracer: mean of the per-path total (exact Le/(1 − ρ)).
    pub pt_mean: f64,
    /// Tracer: per-path variance of the total.
    pub pt_variance: f64,
    /// Tracer: variance / mean².
    pub pt_rel_variance: f64,
    /// Tracer: mean scattering events per path.
    pub pt_mean_path_length: f64,
    /// Tracer: seconds for all paths.
    pub pt_seconds: f64,
}

/// Part (b), one quadrature setting.
#[derive(Clone, Debug, serde::Serialize)]
pub struct QuadraturePoint {
    /// `default` or `order{k}_depth0`.
    pub label: String,
    /// Gauss order per axis (0 for the adaptive default).
    pub order: usize,
    /// `cube` (the furnace) or `box` (the stretched furnace).
    pub scene: String,
    /// max row sum − 1 (both scenes are closed: exact rows are 1).
    pub row_sum_excess: f64,
    /// Area-weighted mean row sum − 1: the energy each bounce gains.
    pub energy_gain: f64,
    /// Corner F_floor→wall / closed form − 1.
    pub corner_rel_error: f64,
    /// ρ(K) estimate at `albedo`.
    pub spectral_radius: f64,
    /// Its Collatz–Wielandt lower bound.
    pub spectral_radius_lower: f64,
    /// The series was refused.
    pub refused: bool,
    /// The refusal message, or the solve's outcome.
    pub outcome: String,
}

/// Part (c): how a shadow ray leaves its surfaces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AcneMethod {
    /// A fixed offset ε along the normal.
    Fixed,
    /// The robust offset only (`offset_point`).
    Robust,
    /// The robust offset and the two end surfaces excluded
    /// (`Accel::occluded_between`).
    RobustExcluding,
}

impl AcneMethod {
    /// Its label in results (as serialised).
    pub fn label(self) -> &'static str {
        match self {
            AcneMethod::Fixed => "fixed",
            AcneMethod::Robust => "robust",
            AcneMethod::RobustExcluding => "robust_excluding",
        }
    }
}

impl std::fmt::Display for AcneMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.label())
    }
}

/// Part (c), one (scale, offset).
#[derive(Clone, Debug, serde::Serialize)]
pub struct AcnePoint {
    /// Scene scale.
    pub scale: f64,
    /// How the ray leaves its surfaces.
    pub method: AcneMethod,
    /// ε for `fixed` (0 otherwise).
    pub epsilon: f64,
    /// Fraction of all pairs wrongly occluded.
    pub fraction: f64,
    /// Fraction of the near-edge pairs wrongly occluded.
    pub fraction_near_edge: f64,
}

/// Part (d), one strategy.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PointLightPoint {
    /// Strategy label.
    pub strategy: String,
    /// Area-weighted mean of the probe per bounce k (channel 0).
    pub mean_by_bounce: Vec<f64>,
    /// Largest |estimate| over all patches, bounces and channels.
    pub max_abs: f64,
    /// χ² p-value of bounce 1 against E₁.
    pub bounce1_p_value: f64,
    /// Bounce 1 passes the cross-check.
    pub bounce1_pass: bool,
}

/// Part (e), one setting.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RoulettePoint {
    /// Roulette start.
    pub rr_depth: usize,
    /// Minimum continuation probability.
    pub rr_min_q: f64,
    /// Mean total (exact Le/(1 − ρ)).
    pub mean: f64,
    /// Per-path variance.
    pub variance: f64,
    /// Seconds per path.
    pub seconds_per_path: f64,
    /// Mean scattering events per path.
    pub mean_path_length: f64,
    /// 1/(variance × seconds per path).
    pub efficiency: f64,
}

/// The key numbers (what the tests assert), also `summary.json`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Part (a) per albedo.
    pub albedo: Vec<AlbedoPoint>,
    /// Albedo 1 was refused.
    pub singular_refused: bool,
    /// The message of that refusal (Display of the error).
    pub singular_message: String,
    /// Albedo 1.2 (allow_nonphysical) was refused.
    pub divergent_refused: bool,
    /// The message of that refusal.
    pub divergent_message: String,
    /// Part (b).
    pub quadrature: Vec<QuadraturePoint>,
    /// Largest row-sum excess over the coarse (depth-0) settings and both
    /// closed scenes.
    pub coarse_row_sum_excess: f64,
    /// Part (c).
    pub acne: Vec<AcnePoint>,
    /// Acne fraction with the robust offset per scale: (scale, fraction),
    /// the larger of `robust` and `robust_excluding`.
    pub robust_acne_by_scale: Vec<(f64, f64)>,
    /// Acne fraction of the smallest fixed ε at the largest scale.
    pub tiny_eps_acne_at_largest_scale: f64,
    /// Part (d).
    pub point_light: Vec<PointLightPoint>,
    /// The operator's area-mean Lₖ of the cube per bounce (channel 0).
    pub point_light_operator: Vec<f64>,
    /// Largest |estimate| of BRDF-only (cosine) sampling: exactly 0.
    pub brdf_only_point_light: f64,
    /// The exact E₁ of the cube, channel 0: (ρ/π) I (2π/3)/A.
    pub point_light_exact: f64,
    /// Part (e).
    pub roulette: Vec<RoulettePoint>,
}

fn row(part: &str, scene: &str, n: Option<usize>, metric: &str, value: f64) -> Row {
    Row {
        scene: scene.into(),
        n_patches: n,
        solver: part.into(),
        metric: metric.into(),
        value,
        ..Default::default()
    }
}

fn grey(x: f64) -> [f64; 3] {
    [x; 3]
}

/// Tight quadrature (README: rows within 1.1e-10 of 1 in the furnace).
fn tight() -> OperatorConfig {
    let mut c = OperatorConfig::default();
    c.form_factors.order_scale = 8.0;
    c.form_factors.min_order = 4;
    c.form_factors.max_order = 16;
    c
}

/// Statistics of the per-path total (all bins summed, channel 0).
struct TotalStats {
    mean: f64,
    variance: f64,
    mean_vertices: f64,
    seconds: f64,
}

/// `samples` paths from uniform points of the patches in turn (path s
/// starts on patch s mod N, stream (seed, patch, s)), single-threaded so
/// the time is per path.
fn probe_total(tracer: &Tracer, samples: usize, seed: u64) -> TotalStats {
    let n = tracer.patches.len();
    let mut bins = vec![[0.0f64; 3]; tracer.cfg.max_bounces + 2];
    let mut stats = PathStats::default();
    let (mut mean, mut m2) = (0.0, 0.0);
    let t0 = Instant::now();
    for s in 0..samples {
        let i = s % n;
        let mut rng = Pcg32::for_item(seed, i as u64, s as u64);
        bins.iter_mut().for_each(|b| *b = [0.0; 3]);
        let v = tracer.uniform_point_on_patch(PatchId(i as u32), &mut rng);
        tracer.trace_from(v, &mut rng, &mut bins, &mut stats);
        let total: f64 = bins.iter().map(|b| b[0]).sum();
        // Welford.
        let d = total - mean;
        mean += d / (s + 1) as f64;
        m2 += d * (total - mean);
    }
    TotalStats {
        mean,
        variance: m2 / (samples.max(2) - 1) as f64,
        mean_vertices: stats.vertices as f64 / samples.max(1) as f64,
        seconds: t0.elapsed().as_secs_f64(),
    }
}

/// Condition numbers of I − K (channel 0): SVD and 1-norm.
fn condition_numbers(op: &neumann::operator::Operator) -> (f64, f64) {
    let n = op.len();
    let mut m = op.k_matrix(0);
    m.neg_mut();
    for i in 0..n {
        m[(i, i)] += 1.0;
    }
    let sv = m.singular_values();
    let svd = sv.max() / sv.min();
    let norm1 = |a: &nalgebra::DMatrix<f64>| {
        a.column_iter()
            .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
            .fold(0.0, f64::max)
    };
    let one = match m.clone().try_inverse() {
        Some(inv) => norm1(&m) * norm1(&inv),
        None => f64::INFINITY,
    };
    (svd, one)
}

fn part_albedo(
    c: &AlbedoConfig,
    seed: u64,
    rd: &mut RunDir,
) -> Result<Vec<AlbedoPoint>, Box<dyn Error>> {
    let mut out = Vec::new();
    for &a in &c.albedos {
        let scene = builtin::furnace(grey(a), grey(1.0));
        let prep = rd.time("a_prepare", || {
            prepare(
                &scene,
                Discretisation::Count(c.patches),
                &tight(),
                Solver::Neumann,
                false,
            )
        })?;
        let n = prep.patches.len();
        let scfg = SolveConfig {
            solver: Solver::Neumann,
            bounces: 0,
            tol: c.tol,
            max_iterations: 100_000_000,
            ..SolveConfig::default()
        };
        let report = rd.time("a_solve", || {
            solve(&prep.op, &prep.le, &prep.spectral_radius, &scfg)
        })?;
        let (condition_svd, condition_1norm) =
            rd.time("a_condition", || condition_numbers(&prep.op));
        let tracer = Tracer::new(
            &scene,
            &prep.patches,
            TraceConfig {
                max_depth: c.pt_max_depth,
                seed,
                ..Default::default()
            },
        );
        let pt = rd.time("a_trace", || probe_total(&tracer, c.pt_samples, seed));
        let p = AlbedoPoint {
            albedo: a,
            spectral_radius: prep.spectral_radius.max(),
            neumann_terms: report.iterations,
            neumann_terms_predicted: (c.tol.ln() / a.ln()).ceil() as usize,
            converged: report.converged,
            condition_svd,
            condition_1norm,
            pt_mean: pt.mean,
            pt_variance: pt.variance,
            pt_rel_variance: pt.variance / (pt.mean * pt.mean),
            pt_mean_path_length: pt.mean_vertices,
            pt_seconds: pt.seconds,
        };
        let nn = Some(n);
        let sc = format!("furnace_albedo_{a}");
        for (metric, v) in [
            ("albedo", a),
            ("spectral_radius", p.spectral_radius),
            ("neumann_terms", p.neumann_terms as f64),
            ("neumann_terms_predicted", p.neumann_terms_predicted as f64),
            ("converged", p.converged as u8 as f64),
            ("condition_svd", condition_svd),
            ("condition_1norm", condition_1norm),
            ("pt_mean", p.pt_mean),
            ("pt_exact", 1.0 / (1.0 - a)),
            ("pt_variance", p.pt_variance),
            ("pt_rel_variance", p.pt_rel_variance),
            ("pt_mean_path_length", p.pt_mean_path_length),
            ("pt_seconds", p.pt_seconds),
        ] {
            let mut r = row("albedo", &sc, nn, metric, v);
            if metric.starts_with("pt_") {
                r.spp = Some(c.pt_samples);
            }
            rd.push(r);
        }
        out.push(p);
    }
    Ok(out)
}

/// Albedo 1 (singular) and 1.2 (divergent): the tool's refusal messages.
fn part_refusals(rd: &mut RunDir) -> Result<[(bool, String); 2], Box<dyn Error>> {
    let mut out = [(false, String::new()), (false, String::new())];
    for (k, (albedo, nonphysical)) in [("1", false), ("1.2", true)].into_iter().enumerate() {
        let scene = load_scene("furnace", &[("albedo".into(), albedo.into())], nonphysical)?;
        let prep = prepare(
            &scene,
            Discretisation::Count(24),
            &OperatorConfig::default(),
            Solver::Neumann,
            false,
        )?;
        let cfg = SolveConfig {
            max_iterations: 1000,
            ..Default::default()
        };
        out[k] = match solve(&prep.op, &prep.le, &prep.spectral_radius, &cfg) {
            Err(e) => (true, e.to_string()),
            Ok(r) => (
                false,
                format!(
                    "not refused: {} iterations, converged {}",
                    r.iterations, r.converged
                ),
            ),
        };
        let sc = format!("furnace_albedo_{albedo}");
        rd.push(row(
            "refusal",
            &sc,
            Some(24),
            "refused",
            out[k].0 as u8 as f64,
        ));
        rd.push(row(
            "refusal",
            &sc,
            Some(24),
            "spectral_radius",
            prep.spectral_radius.max(),
        ));
    }
    Ok(out)
}

fn part_quadrature(
    c: &QuadratureConfig,
    rd: &mut RunDir,
) -> Result<Vec<QuadraturePoint>, Box<dyn Error>> {
    let mut settings = vec![("default".to_string(), 0usize, FormFactorConfig::default())];
    for &k in &c.orders {
        settings.push((
            format!("order{k}_depth0"),
            k,
            FormFactorConfig {
                min_order: k,
                max_order: k,
                order_scale: 3.0,
                refine_ratio: 0.0,
                max_depth: 0,
            },
        ));
    }
    // The cube's mesh is symmetric: every pair (i, j) maps onto (j, i) by a
    // symmetry of the cube, so quadrature errors cancel in its row sums; the
    // stretched box breaks that symmetry (and is still closed: exact rows 1).
    let closed = [
        ("cube", stretched_furnace(c.albedo, DVec3::ONE)),
        (
            "box",
            stretched_furnace(c.albedo, DVec3::from_array(c.box_stretch)),
        ),
    ];
    let corner = builtin::corner(grey(0.5), grey(1.0));
    let mut out = Vec::new();
    for (label, order, ff) in settings {
        let op_cfg = OperatorConfig {
            form_factors: ff,
            ..Default::default()
        };
        let cprep = prepare(
            &corner,
            Discretisation::Count(2),
            &op_cfg,
            Solver::Neumann,
            false,
        )?;
        let corner_rel_error = cprep.op.form_factor(0, 1) / CORNER_EXACT - 1.0;
        rd.push(row(
            &format!("quadrature_{label}"),
            "corner",
            Some(2),
            "corner_rel_error",
            corner_rel_error,
        ));
        for (scene_name, scene) in &closed {
            let prep = rd.time("b_assemble", || {
                prepare(
                    scene,
                    Discretisation::Count(c.furnace_patches),
                    &op_cfg,
                    Solver::Neumann,
                    false,
                )
            })?;
            let rows = prep.op.row_sums();
            let excess = rows.iter().copied().fold(f64::MIN, f64::max) - 1.0;
            // Area-weighted: the energy a uniform radiance gains per bounce.
            let area_total: f64 = prep.op.areas().iter().sum();
            let gain = rows
                .iter()
                .zip(prep.op.areas())
                .map(|(r, a)| r * a)
                .sum::<f64>()
                / area_total
                - 1.0;
            // The refusal test `solve` runs before iterating (the series
            // itself, ~1.4e5 terms at ρ ≈ 0.9999, is part (a)'s subject).
            let sr = &prep.spectral_radius;
            let (refused, outcome) =
                match check_convergent(sr, is_closed_unit_albedo(&prep.op, 1e-3)) {
                    Err(e) => (true, e.to_string()),
                    Ok(()) => (
                        false,
                        format!(
                            "accepted: ρ(K) = {:.7} < 1, about {:.0} terms to 1e-6",
                            sr.max(),
                            (1e-6f64).ln() / sr.max().ln()
                        ),
                    ),
                };
            let p = QuadraturePoint {
                label: label.clone(),
                order,
                scene: scene_name.to_string(),
                row_sum_excess: excess,
                energy_gain: gain,
                corner_rel_error,
                spectral_radius: prep.spectral_radius.max(),
                spectral_radius_lower: prep.spectral_radius.max_lower(),
                refused,
                outcome,
            };
            let n = Some(prep.patches.len());
            for (metric, v) in [
                ("order", order as f64),
                ("row_sum_excess", p.row_sum_excess),
                ("energy_gain", p.energy_gain),
                ("spectral_radius", p.spectral_radius),
                ("spectral_radius_lower", p.spectral_radius_lower),
                ("refused", refused as u8 as f64),
            ] {
                rd.push(row(
                    &format!("quadrature_{label}"),
                    scene_name,
                    n,
                    metric,
                    v,
                ));
            }
            out.push(p);
        }
    }
    Ok(out)
}

/// The furnace (uniform albedo, emission 1) with coordinates multiplied
/// per axis by `stretch`: still a closed box.
fn stretched_furnace(albedo: f64, stretch: DVec3) -> Scene {
    let mut scene = builtin::furnace(grey(albedo), grey(1.0));
    for surf in &mut scene.surfaces {
        if let Shape::Quad { origin, u, v } = surf.shape {
            surf.shape = Shape::Quad {
                origin: origin * stretch,
                u: u * stretch,
                v: v * stretch,
            };
        }
    }
    scene
}

/// The furnace with every coordinate multiplied by `s`.
fn scaled_furnace(s: f64) -> Scene {
    stretched_furnace(0.5, DVec3::splat(s))
}

/// The surface whose front normal is closest to `n`.
fn surface_facing(scene: &Scene, n: DVec3) -> (u32, DVec3) {
    let mut best = (0u32, DVec3::ZERO, f64::MIN);
    for (k, s) in scene.surfaces.iter().enumerate() {
        let m = s.shape.try_normal().unwrap_or(DVec3::ZERO);
        if m.dot(n) > best.2 {
            best = (k as u32, m, m.dot(n));
        }
    }
    (best.0, best.1)
}

/// A pair of mutually visible points, floor and back wall of the cube of
/// half-size `s`; `near`: both within 1e-6 … 1 (× s) of the shared edge
/// (log-uniform), otherwise uniform.
fn acne_pair(s: f64, near: bool, rng: &mut Pcg32) -> (DVec3, DVec3) {
    let mut coord = |near: bool| {
        if near {
            -1.0 + 10f64.powf(-6.0 * rng.next_f64())
        } else {
            -1.0 + 2.0 * rng.next_f64()
        }
    };
    let (z, y) = (coord(near), coord(near));
    let (x1, x2) = (coord(false), coord(false));
    // Floor y = −s (normal +y); back wall z = −s (normal +z).
    (DVec3::new(x1, -1.0, z) * s, DVec3::new(x2, y, -1.0) * s)
}

fn part_acne(c: &AcneConfig, seed: u64, rd: &mut RunDir) -> Vec<AcnePoint> {
    let mut out = Vec::new();
    for &s in &c.scales {
        let scene = scaled_furnace(s);
        let accel: Accel = neumann::camera::scene_accel(&scene);
        let (id_f, n_f) = surface_facing(&scene, DVec3::Y);
        let (id_b, n_b) = surface_facing(&scene, DVec3::Z);
        let mut methods: Vec<(AcneMethod, f64)> = c
            .epsilons
            .iter()
            .map(|&e| (AcneMethod::Fixed, e as f64))
            .collect();
        methods.push((AcneMethod::Robust, 0.0));
        methods.push((AcneMethod::RobustExcluding, 0.0));
        for (method, eps) in methods {
            let (bad, bad_near) = rd.time("c_acne", || {
                let (mut bad, mut bad_near) = (0usize, 0usize);
                // The same pairs for every method (one stream per scale).
                let mut rng = Pcg32::new(seed, 0xac4e);
                for k in 0..c.pairs {
                    let near = k % 2 == 1;
                    let (p, q) = acne_pair(s, near, &mut rng);
                    let occluded = if method == AcneMethod::RobustExcluding {
                        accel.occluded_between(p, n_f, id_f, q, n_b, id_b)
                    } else {
                        // No surface excluded: the offset alone must clear
                        // the ray's own surfaces.
                        let (a, b) = if method == AcneMethod::Fixed {
                            (
                                offset_point_fixed(p, n_f, q - p, eps as f32),
                                offset_point_fixed(q, n_b, p - q, eps as f32),
                            )
                        } else {
                            (offset_point(p, n_f, q - p), offset_point(q, n_b, p - q))
                        };
                        let d = b - a;
                        let len = d.length();
                        len > 0.0 && accel.occluded(a, d / len, len, u32::MAX, u32::MAX)
                    };
                    if occluded {
                        bad += 1;
                        bad_near += near as usize;
                    }
                }
                (bad, bad_near)
            });
            let p = AcnePoint {
                scale: s,
                method,
                epsilon: eps,
                fraction: bad as f64 / c.pairs as f64,
                fraction_near_edge: bad_near as f64 / (c.pairs / 2).max(1) as f64,
            };
            let sc = format!("furnace_x{s:e}");
            let label = if method == AcneMethod::Fixed {
                format!("acne_fixed_{eps:e}")
            } else {
                format!("acne_{method}")
            };
            rd.push(row(&label, &sc, None, "epsilon", eps));
            rd.push(row(&label, &sc, None, "acne_fraction", p.fraction));
            rd.push(row(
                &label,
                &sc,
                None,
                "acne_fraction_near_edge",
                p.fraction_near_edge,
            ));
            out.push(p);
        }
    }
    out
}

fn part_point_light(
    c: &PointLightConfig,
    seed: u64,
    rd: &mut RunDir,
) -> Result<(Vec<PointLightPoint>, Vec<f64>), Box<dyn Error>> {
    let mut scene = builtin::furnace(grey(c.albedo), grey(0.0));
    scene.point_lights.push(PointLight {
        position: DVec3::ZERO,
        intensity: c.intensity,
    });
    scene.validate(false)?;
    let prep = prepare(
        &scene,
        Discretisation::Count(c.patches),
        &OperatorConfig::default(),
        Solver::Neumann,
        false,
    )?;
    let terms = bounce_terms_with_direct(&prep.op, &prep.le, &prep.direct, c.bounces);
    let area: Vec<f64> = prep.patches.patches.iter().map(|p| p.area).collect();
    let a_total: f64 = area.iter().sum();
    let n = Some(prep.patches.len());
    let mut operator = Vec::new();
    for (k, t) in terms.iter().enumerate() {
        let m = t.iter().zip(&area).map(|(v, a)| v[0] * a).sum::<f64>() / a_total;
        let mut r = row("point_light_operator", "point_cube", n, "area_mean", m);
        r.bounce = Some(k);
        rd.push(r);
        operator.push(m);
    }
    let mut out = Vec::new();
    for (strategy, label) in [
        (DirectStrategy::Cosine, "cosine"),
        (DirectStrategy::UniformHemisphere, "uniform-hemisphere"),
        (DirectStrategy::Light, "light"),
        (DirectStrategy::Mis, "mis"),
    ] {
        let tracer = Tracer::new(
            &scene,
            &prep.patches,
            TraceConfig {
                mode: Mode::Continuous,
                max_bounces: c.bounces,
                strategy,
                seed,
                ..Default::default()
            },
        );
        let mc = rd.time("d_probe", || probe_patches(&tracer, c.samples, false));
        let report = cross_check(
            &terms,
            &mc,
            Mode::Continuous,
            &neumann::verify::VerdictConfig::default(),
            &[1],
        );
        let mean_by_bounce: Vec<f64> = (0..=c.bounces)
            .map(|k| {
                mc.mean
                    .iter()
                    .zip(&area)
                    .map(|(m, a)| m[k][0] * a)
                    .sum::<f64>()
                    / a_total
            })
            .collect();
        let max_abs = mc
            .mean
            .iter()
            .flat_map(|m| m.iter().flat_map(|b| b.iter()))
            .fold(0.0f64, |a, x| a.max(x.abs()));
        let b1 = &report.bounces[1];
        for (k, m) in mean_by_bounce.iter().enumerate() {
            let mut r = row(
                &format!("point_light_{label}"),
                "point_cube",
                n,
                "area_mean",
                *m,
            );
            r.bounce = Some(k);
            r.spp = Some(c.samples);
            rd.push(r);
        }
        for (metric, v) in [
            ("max_abs", max_abs),
            ("bounce1_p_value", b1.p_value.unwrap_or(f64::NAN)),
            ("bounce1_max_abs_z", b1.max_abs_z),
            ("bounce1_pass", b1.pass as u8 as f64),
        ] {
            let mut r = row(&format!("point_light_{label}"), "point_cube", n, metric, v);
            r.spp = Some(c.samples);
            r.bounce = Some(1);
            rd.push(r);
        }
        out.push(PointLightPoint {
            strategy: label.into(),
            mean_by_bounce,
            max_abs,
            bounce1_p_value: b1.p_value.unwrap_or(f64::NAN),
            bounce1_pass: b1.pass,
        });
    }
    Ok((out, operator))
}

fn part_roulette(
    c: &RouletteConfig,
    seed: u64,
    rd: &mut RunDir,
) -> Result<Vec<RoulettePoint>, Box<dyn Error>> {
    let scene = builtin::furnace(grey(c.albedo), grey(1.0));
    let patches: PatchSet = discretise(&scene, Discretisation::Count(24))?;
    let mut settings: Vec<(usize, f64)> = c.rr_depths.iter().map(|&d| (d, 0.05)).collect();
    settings.extend(c.rr_min_qs.iter().map(|&q| (1, q)));
    let mut out = Vec::new();
    for (rr_depth, rr_min_q) in settings {
        let tracer = Tracer::new(
            &scene,
            &patches,
            TraceConfig {
                rr_depth,
                rr_min_q,
                seed,
                ..Default::default()
            },
        );
        let t = rd.time("e_trace", || probe_total(&tracer, c.samples, seed));
        let spp = t.seconds / c.samples as f64;
        let p = RoulettePoint {
            rr_depth,
            rr_min_q,
            mean: t.mean,
            variance: t.variance,
            seconds_per_path: spp,
            mean_path_length: t.mean_vertices,
            efficiency: 1.0 / (t.variance * spp),
        };
        let label = format!("roulette_d{rr_depth}_q{rr_min_q}");
        for (metric, v) in [
            ("rr_depth", rr_depth as f64),
            ("rr_min_q", rr_min_q),
            ("mean", p.mean),
            ("exact", 1.0 / (1.0 - c.albedo)),
            ("variance", p.variance),
            ("seconds_per_path", p.seconds_per_path),
            ("mean_path_length", p.mean_path_length),
            ("efficiency", p.efficiency),
        ] {
            let mut r = row(&label, "furnace", Some(patches.len()), metric, v);
            r.spp = Some(c.samples);
            rd.push(r);
        }
        out.push(p);
    }
    Ok(out)
}

fn plots(dir: &std::path::Path, s: &Summary) -> Result<(), Box<dyn Error>> {
    let log_log = |title: &str, x: &str, y: &str| Axes {
        title: title.into(),
        x_label: x.into(),
        y_label: y.into(),
        log_x: true,
        log_y: true,
    };
    // (a)
    let xs: Vec<f64> = s.albedo.iter().map(|p| 1.0 - p.albedo).collect();
    let curve = |f: &dyn Fn(&AlbedoPoint) -> f64| -> Vec<(f64, f64)> {
        xs.iter().zip(&s.albedo).map(|(&x, p)| (x, f(p))).collect()
    };
    line_chart(
        &dir.join("a_albedo"),
        &log_log(
            "(a) closed furnace as albedo → 1",
            "1 − albedo",
            "terms / condition / path length / rel. variance",
        ),
        &[
            Series::new("Neumann terms to 1e-6", curve(&|p| p.neumann_terms as f64)),
            Series::reference(
                "ln 1e-6 / ln ρ",
                curve(&|p| p.neumann_terms_predicted as f64),
            ),
            Series::new("cond₂(I − K)", curve(&|p| p.condition_svd)),
            Series::new("tracer mean path length", curve(&|p| p.pt_mean_path_length)),
            Series::reference("1/(1 − ρ)", curve(&|p| 1.0 / (1.0 - p.albedo))),
            Series::new("tracer variance / mean²", curve(&|p| p.pt_rel_variance)),
        ],
    )?;
    // (b)
    let qc = |scene: &str, f: &dyn Fn(&QuadraturePoint) -> f64| -> Vec<(f64, f64)> {
        s.quadrature
            .iter()
            .filter(|p| p.order > 0 && p.scene == scene)
            .map(|p| (p.order as f64, f(p)))
            .collect()
    };
    line_chart(
        &dir.join("b_quadrature"),
        &Axes {
            title: "(b) adjacent patches, Gauss order per cell, no refinement".into(),
            x_label: "quadrature order".into(),
            y_label: "|error|".into(),
            log_x: false,
            log_y: true,
        },
        &[
            Series::new(
                "max row sum − 1 (stretched box)",
                qc("box", &|p| p.row_sum_excess),
            ),
            Series::new(
                "|mean row sum − 1| (stretched box)",
                qc("box", &|p| p.energy_gain.abs()),
            ),
            Series::new(
                "|max row sum − 1| (cube)",
                qc("cube", &|p| p.row_sum_excess.abs()),
            ),
            Series::new(
                "|F/F_exact − 1| (corner)",
                qc("cube", &|p| p.corner_rel_error.abs()),
            ),
        ],
    )?;
    // (c)
    let mut series = Vec::new();
    for &scale in s.robust_acne_by_scale.iter().map(|(sc, _)| sc) {
        let pts: Vec<(f64, f64)> = s
            .acne
            .iter()
            .filter(|p| p.scale == scale && p.method == AcneMethod::Fixed)
            .map(|p| (p.epsilon, p.fraction))
            .collect();
        series.push(Series::new(format!("fixed ε, scale {scale:e}"), pts));
    }
    let (e0, e1) = s
        .acne
        .iter()
        .filter(|p| p.method == AcneMethod::Fixed)
        .fold((f64::MAX, f64::MIN), |(a, b), p| {
            (a.min(p.epsilon), b.max(p.epsilon))
        });
    for &(scale, f) in &s.robust_acne_by_scale {
        series.push(Series::reference(
            format!("robust offset, scale {scale:e}"),
            vec![(e0, f), (e1, f)],
        ));
    }
    line_chart(
        &dir.join("c_acne"),
        &Axes {
            title: "(c) shadow acne, floor ↔ back wall, f32".into(),
            x_label: "fixed ray offset ε".into(),
            y_label: "fraction wrongly occluded".into(),
            log_x: true,
            log_y: false,
        },
        &series,
    )?;
    // (d)
    let mut series: Vec<Series> = s
        .point_light
        .iter()
        .map(|p| {
            Series::new(
                p.strategy.clone(),
                p.mean_by_bounce
                    .iter()
                    .enumerate()
                    .map(|(k, &m)| (k as f64, m))
                    .collect(),
            )
        })
        .collect();
    series.push(Series::reference(
        "operator Lₖ (E₁ at k = 1)",
        s.point_light_operator
            .iter()
            .enumerate()
            .map(|(k, &m)| (k as f64, m))
            .collect(),
    ));
    line_chart(
        &dir.join("d_point_light"),
        &Axes {
            title: "(d) point light in a closed cube: probe per bounce".into(),
            x_label: "bounce k".into(),
            y_label: "area-mean radiance (red)".into(),
            log_x: false,
            log_y: false,
        },
        &series,
    )?;
    // (e)
    let depth: Vec<(f64, f64)> = s
        .roulette
        .iter()
        .filter(|p| p.rr_min_q == 0.05)
        .map(|p| (p.rr_depth as f64, p.efficiency))
        .collect();
    line_chart(
        &dir.join("e_rr_depth"),
        &log_log(
            "(e) Russian roulette start, furnace probe total",
            "rr_depth",
            "efficiency 1/(variance × s per path)",
        ),
        &[Series::new("rr_min_q = 0.05", depth)],
    )?;
    let q: Vec<(f64, f64)> = s
        .roulette
        .iter()
        .filter(|p| p.rr_depth == 1)
        .map(|p| (p.rr_min_q, p.efficiency))
        .collect();
    line_chart(
        &dir.join("e_rr_min_q"),
        &Axes {
            title: "(e) minimum continuation probability, furnace probe total".into(),
            x_label: "rr_min_q".into(),
            y_label: "efficiency 1/(variance × s per path)".into(),
            log_x: false,
            log_y: true,
        },
        &[Series::new("rr_depth = 1", q)],
    )?;
    Ok(())
}

/// Runs all five parts and writes the results folder.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn Error>> {
    let cfg = if args.quick {
        Config::quick()
    } else {
        Config::full()
    };
    let mut rd = RunDir::create(NAME, args, &cfg)?;
    let seed = args.seed;
    let albedo = part_albedo(&cfg.albedo, seed, &mut rd)?;
    let [singular, divergent] = part_refusals(&mut rd)?;
    let quadrature = part_quadrature(&cfg.quadrature, &mut rd)?;
    let acne = part_acne(&cfg.acne, seed, &mut rd);
    let (point_light, point_light_operator) = part_point_light(&cfg.point_light, seed, &mut rd)?;
    let roulette = part_roulette(&cfg.roulette, seed, &mut rd)?;

    let coarse_row_sum_excess = quadrature
        .iter()
        .filter(|p| p.order > 0)
        .map(|p| p.row_sum_excess)
        .fold(f64::MIN, f64::max);
    let robust_acne_by_scale = cfg
        .acne
        .scales
        .iter()
        .map(|&s| {
            let f = acne
                .iter()
                .filter(|p| p.scale == s && p.method != AcneMethod::Fixed)
                .map(|p| p.fraction)
                .fold(0.0, f64::max);
            (s, f)
        })
        .collect();
    let tiny = cfg.acne.epsilons.iter().copied().fold(f32::MAX, f32::min) as f64;
    let largest = cfg.acne.scales.iter().copied().fold(f64::MIN, f64::max);
    let tiny_eps_acne_at_largest_scale = acne
        .iter()
        .find(|p| p.method == AcneMethod::Fixed && p.scale == largest && p.epsilon == tiny)
        .map_or(f64::NAN, |p| p.fraction);
    let brdf_only_point_light = point_light
        .iter()
        .find(|p| p.strategy == "cosine")
        .map_or(f64::NAN, |p| p.max_abs);
    // Each wall subtends 4π/6 from the centre: E₁ = (ρ/π) I (2π/3) / A, A = 4.
    let point_light_exact = cfg.point_light.albedo / std::f64::consts::PI
        * cfg.point_light.intensity[0]
        * (2.0 * std::f64::consts::PI / 3.0)
        / 4.0;
    let summary = Summary {
        albedo,
        singular_refused: singular.0,
        singular_message: singular.1,
        divergent_refused: divergent.0,
        divergent_message: divergent.1,
        quadrature,
        coarse_row_sum_excess,
        acne,
        robust_acne_by_scale,
        tiny_eps_acne_at_largest_scale,
        point_light,
        point_light_operator,
        brdf_only_point_light,
        point_light_exact,
        roulette,
    };
    plots(&rd.dir, &summary)?;
    neumann::output::write_json(&rd.dir.join("summary.json"), &summary)?;
    rd.finish()?;
    Ok(summary)
}

fn print_summary(s: &Summary) {
    println!("(a) closed furnace, albedo → 1");
    println!(
        "{:>8} {:>9} {:>9} {:>11} {:>10} {:>10} {:>10}",
        "albedo", "terms", "predicted", "cond2(I-K)", "PT mean", "rel var", "path len"
    );
    for p in &s.albedo {
        println!(
            "{:>8} {:>9} {:>9} {:>11.3e} {:>10.4e} {:>10.3e} {:>10.1}",
            p.albedo,
            p.neumann_terms,
            p.neumann_terms_predicted,
            p.condition_svd,
            p.pt_mean,
            p.pt_rel_variance,
            p.pt_mean_path_length
        );
    }
    println!("albedo 1:   {}", s.singular_message);
    println!("albedo 1.2: {}", s.divergent_message);
    println!("(b) quadrature of adjacent patches (closed boxes at the albedo of the config)");
    for p in &s.quadrature {
        println!(
            "  {:<14} {:<4} row sum −1 {:>10.3e}  mean gain {:>10.3e}  corner {:>10.3e}  ρ(K) {:.6}  {}",
            p.label,
            p.scene,
            p.row_sum_excess,
            p.energy_gain,
            p.corner_rel_error,
            p.spectral_radius,
            if p.refused { "REFUSED" } else { "accepted" }
        );
    }
    println!("(c) shadow acne fraction");
    for p in &s.acne {
        println!(
            "  scale {:>7.0e} {:<17} ε {:>7.0e}: {:.4} (near edge {:.4})",
            p.scale, p.method, p.epsilon, p.fraction, p.fraction_near_edge
        );
    }
    println!(
        "(d) point light, exact E₁ (red) = {:.6}",
        s.point_light_exact
    );
    for p in &s.point_light {
        println!(
            "  {:<19} per bounce {:?}  bounce-1 p {:.3} {}",
            p.strategy,
            p.mean_by_bounce
                .iter()
                .map(|m| format!("{m:.5}"))
                .collect::<Vec<_>>(),
            p.bounce1_p_value,
            if p.bounce1_pass { "pass" } else { "FAIL" }
        );
    }
    println!("(e) Russian roulette (furnace probe total)");
    for p in &s.roulette {
        println!(
            "  rr_depth {:>3} min q {:>4}: mean {:.4} var {:.3e} path {:.2} eff {:.3e}",
            p.rr_depth, p.rr_min_q, p.mean, p.variance, p.mean_path_length, p.efficiency
        );
    }
}

fn main() {
    neumann::experiment::main_with(NAME, run, |s| {
        print_summary(s);
    });
}
