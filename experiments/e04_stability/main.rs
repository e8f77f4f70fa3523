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
//!
//! One file per part: `albedo` (a, with the refusals), `quadrature` (b),
//! `acne` (c), `point_light` (d), `roulette` (e); this file holds the
//! configuration, the summary, the helpers the parts share, and `run`.

mod acne;
mod albedo;
mod point_light;
mod quadrature;
mod roulette;

pub use acne::AcneMethod;
use acne::{AcneConfig, AcnePoint};
use albedo::{AlbedoConfig, AlbedoPoint};
use glam::DVec3;
use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::operator::OperatorConfig;
use neumann::patches::PatchId;
use neumann::plot::Axes;
use neumann::radiance::Rgb;
use neumann::sampling::{Pcg32, RandomStream};
use neumann::scene::{builtin, Scene, Shape};
use neumann::stats::accum::Welford;
use neumann::trace::{PathStats, Tracer};
use point_light::{PointLightConfig, PointLightPoint};
use quadrature::{QuadratureConfig, QuadraturePoint};
use roulette::{RouletteConfig, RoulettePoint};
use std::error::Error;
use std::time::Instant;

const NAME: &str = "e04_stability";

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
                intensity: Rgb::new(1.0, 2.0, 3.0),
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
    let mut bins = vec![Rgb::ZERO; tracer.cfg.max_bounces + 2];
    let mut stats = PathStats::default();
    let mut total = Welford::new();
    let t0 = Instant::now();
    for s in 0..samples {
        let i = s % n;
        let mut rng = Pcg32::for_item(seed, i as u64, s as u64);
        bins.iter_mut().for_each(|b| *b = Rgb::ZERO);
        let v = tracer.uniform_point_on_patch(PatchId(i as u32), &mut rng);
        tracer.trace_from(v, &mut rng, &mut bins, &mut stats);
        total.push(bins.iter().map(|b| b[0]).sum());
    }
    TotalStats {
        mean: total.mean(),
        variance: total.variance(),
        mean_vertices: stats.vertices as f64 / samples.max(1) as f64,
        seconds: t0.elapsed().as_secs_f64(),
    }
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

/// Axes with both scales logarithmic.
fn log_log(title: &str, x: &str, y: &str) -> Axes {
    Axes {
        title: title.into(),
        x_label: x.into(),
        y_label: y.into(),
        log_x: true,
        log_y: true,
    }
}

/// Runs all five parts and writes the results folder.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn Error>> {
    let cfg = args.setting(Config::quick, Config::full);
    let mut rd = RunDir::create(NAME, args, &cfg)?;
    let seed = args.seed;
    let albedo = albedo::part_albedo(&cfg.albedo, seed, &mut rd)?;
    let [singular, divergent] = albedo::part_refusals(&mut rd)?;
    let quadrature = quadrature::part_quadrature(&cfg.quadrature, &mut rd)?;
    let acne = acne::part_acne(&cfg.acne, seed, &mut rd);
    let (point_light, point_light_operator) =
        point_light::part_point_light(&cfg.point_light, seed, &mut rd)?;
    let roulette = roulette::part_roulette(&cfg.roulette, seed, &mut rd)?;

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
    albedo::plot(&rd.dir, &summary.albedo)?;
    quadrature::plot(&rd.dir, &summary.quadrature)?;
    acne::plot(&rd.dir, &summary.acne, &summary.robust_acne_by_scale)?;
    point_light::plot(&rd.dir, &summary.point_light, &summary.point_light_operator)?;
    roulette::plot(&rd.dir, &summary.roulette)?;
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
