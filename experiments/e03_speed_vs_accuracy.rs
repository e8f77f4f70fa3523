//! e03_speed_vs_accuracy — which method gives the most accuracy per second
//! of wall time on the Cornell box?
//!
//! Every method is scored on one quantity that does not depend on its mesh:
//! the **surface-averaged radiance per scene surface** (the area-weighted
//! mean over the patches of each of the scene's surfaces, per channel), and
//! its error is the area-weighted relative L2 over surfaces and channels,
//! √(Σₛ Aₛ |xₛ − rₛ|²) / √(Σₛ Aₛ |rₛ|²). Methods, each a curve of error
//! against wall time (log–log):
//! - (a) `path tracer`: the continuous patch probe (TraceConfig default, MIS)
//!   on a fixed mesh over a range of samples per patch; the error is the RMS
//!   over `pt_replicates` independent seeds (so a single lucky or unlucky
//!   run does not set the slope), the time the mean per run;
//! - (b) `operator (patches)`: assemble T with default settings, estimate
//!   ρ(K), Gauss–Seidel to residual `solve_tol`, over a range of patch counts;
//! - (c) `operator (order_scale)` / `operator (vis rays)`: the same at a fixed
//!   mesh over the form-factor quadrature order and the visibility rays;
//! - (d) `MC form factors`: Fᵢⱼ estimated by casting M cosine-distributed
//!   rays from uniform points of patch i (closest hit, the patch located on
//!   the surface hit; back faces absorb), then the same solve;
//! - (e) each solver at the fixed mesh at several residual tolerances: its
//!   own figure, time = the solve alone (the assembly is shared).
//!
//! The reference is the operator at `ref_patches` with tight settings
//! (order_scale 6, max_order 12, visibility rays 1024), solved with LU. It
//! is checked against a long continuous path-tracer run; the summary reports
//! their difference and the part of it the tracer's standard error explains
//! (the reference still carries its own discretisation error, which the
//! continuous tracer does not have: measured in the quick setting at
//! ≈ 2.2e-3 against a tracer standard error of ≈ 4e-4, so errors much
//! below ≈ 2e-3 are not resolved by this reference; the figure draws that
//! level). Every point therefore also carries `error_vs_tracer`, its error
//! against the long tracer run, and the tracer's convergence rate
//! (`pt_slope`) is fitted on that one, since the operator reference's floor
//! is not the tracer's. The Pareto front over (a)–(d) (points no other
//! point beats in both time and error against the reference) is its own
//! series; the summary also gives the front for the errors against the
//! tracer run, which does not favour the operator's discretisation.
//!
//! Writes into `results/e03_speed_vs_accuracy/` (or `--out DIR`):
//! `config.json`, `run.json`, `results.csv` (every point: seconds and error
//! per method and setting; the reference check; the Pareto front),
//! `summary.json` (the [`Summary`]), `speed_vs_accuracy.{svg,png}` and
//! `solvers.{svg,png}`. Times are wall times on the machine that ran it
//! (see `run.json` for its thread count); compare them only within a run.
//!
//! Regenerate: `cargo run --release --example e03_speed_vs_accuracy`
//! (add `--quick` for the CI setting, `--out DIR`, `--seed N`).

use neumann::accel::offset_point;
use neumann::camera::scene_accel;
use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::operator::form_factor::FormFactorConfig;
use neumann::operator::visibility::VisibilityConfig;
use neumann::operator::{Operator, OperatorConfig, TransportMatrix};
use neumann::output::write_json;
use neumann::patches::{discretise, Discretisation, PatchId, PatchSet};
use neumann::plot::{line_chart, Axes, Series};
use neumann::radiance::Rgb;
use neumann::run::{area_norm, prepare};
use neumann::sampling::{sample_cosine_hemisphere, Pcg32, RandomStream};
use neumann::scene::{load_scene, Scene, SurfaceId};
use neumann::solve::{solve, SolveConfig, Solver};
use neumann::stats::accum::Welford;
use neumann::stats::fit::ls_slope;
use neumann::stats::norms::rel_area_diff;
use neumann::trace::probe::probe_patches;
use neumann::trace::{PathStats, TraceConfig, Tracer};
use rayon::prelude::*;
use std::time::Instant;

const NAME: &str = "e03_speed_vs_accuracy";

type BoxError = Box<dyn std::error::Error>;

/// Settings of the experiment.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Mesh of the path-tracer probe (its surface averages do not depend on it).
    pub pt_patches: usize,
    /// Samples per patch of the path tracer (a).
    pub pt_spp: Vec<usize>,
    /// Independent runs (seeds) per sample count; the error is their RMS.
    pub pt_replicates: usize,
    /// Patch counts of the operator (b).
    pub op_patches: Vec<usize>,
    /// The fixed mesh of (c), (d), (e).
    pub fixed_patches: usize,
    /// Form-factor `order_scale` values of (c) (visibility at its default).
    pub order_scales: Vec<f64>,
    /// Visibility rays of (c) (quadrature at its default).
    pub vis_rays: Vec<usize>,
    /// Rays per patch M of the Monte Carlo form factors (d).
    pub mc_rays: Vec<usize>,
    /// Residual tolerances of the solver comparison (e).
    pub solver_tols: Vec<f64>,
    /// Gauss–Seidel residual tolerance of (b)–(d).
    pub solve_tol: f64,
    /// Patch count of the reference.
    pub ref_patches: usize,
    /// Quadrature of the reference.
    pub ref_form_factors: FormFactorConfig,
    /// Visibility of the reference.
    pub ref_visibility: VisibilityConfig,
    /// Samples per patch of the path-tracer check of the reference (on `pt_patches`).
    pub check_spp: usize,
}

impl Config {
    /// CI setting (≈ 20 s on 2 cores).
    pub fn quick() -> Self {
        Config {
            pt_spp: vec![16, 32, 64, 128, 256],
            op_patches: vec![50, 100, 200],
            fixed_patches: 100,
            mc_rays: vec![16, 64, 256, 1024],
            ref_patches: 400,
            check_spp: 16384,
            ..Config::full()
        }
    }

    /// Figures (a few minutes).
    pub fn full() -> Self {
        Config {
            pt_patches: 100,
            pt_spp: vec![16, 32, 64, 128, 256, 512, 1024, 2048, 4096],
            pt_replicates: 4,
            op_patches: vec![50, 100, 200, 400, 800],
            fixed_patches: 200,
            order_scales: vec![1.0, 2.0, 3.0, 5.0],
            vis_rays: vec![4, 16, 64, 256],
            mc_rays: vec![16, 64, 256, 1024, 4096, 16384],
            solver_tols: vec![1e-2, 1e-4, 1e-6, 1e-9],
            solve_tol: 1e-10,
            ref_patches: 1600,
            ref_form_factors: FormFactorConfig {
                order_scale: 6.0,
                max_order: 12,
                ..FormFactorConfig::default()
            },
            ref_visibility: VisibilityConfig {
                rays: 1024,
                ..VisibilityConfig::default()
            },
            check_spp: 131072,
        }
    }
}

/// One measured point.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Point {
    /// Method (series) label.
    pub method: String,
    /// Its setting (`spp=64`, `N=200`, `order_scale=2`, …).
    pub setting: String,
    /// Patches of the mesh it used.
    pub n_patches: usize,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Relative L2 error of the surface-averaged radiance against the reference.
    pub error: f64,
    /// The same against the long path-tracer run instead (unbiased for the
    /// continuous answer, but with its own noise `reference.rel_stderr`).
    pub error_vs_tracer: f64,
}

/// The reference and its check against the path tracer.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ReferenceCheck {
    /// Patches of the reference operator.
    pub n_patches: usize,
    /// Seconds to build and solve it.
    pub seconds: f64,
    /// ρ(K) of the reference.
    pub spectral_radius: f64,
    /// Samples per patch of the check run.
    pub pt_spp: usize,
    /// Patches of the check run.
    pub pt_patches: usize,
    /// Relative L2 difference of the surface averages (tracer vs reference).
    pub rel_diff: f64,
    /// The relative L2 norm of the tracer's standard errors: what the
    /// difference would be from noise alone (its expected size).
    pub rel_stderr: f64,
    /// Largest |difference| / stderr over surfaces and channels.
    pub max_abs_z: f64,
    /// Seconds of the check run.
    pub pt_seconds: f64,
}

/// The key numbers (also `summary.json`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// The quantity every error is measured on.
    pub quantity: String,
    /// What the reference is, and its check.
    pub reference: ReferenceCheck,
    /// Points of (a)–(d).
    pub points: Vec<Point>,
    /// Points of (e) (time = solve only).
    pub solvers: Vec<Point>,
    /// Pareto front of (a)–(d), (seconds, error), time increasing.
    pub pareto: Vec<(f64, f64)>,
    /// The method and setting of each Pareto point.
    pub pareto_labels: Vec<String>,
    /// The Pareto front when errors are taken against the long tracer run
    /// (`error_vs_tracer`): (seconds, error), time increasing.
    pub pareto_vs_tracer: Vec<(f64, f64)>,
    /// Its method and setting labels.
    pub pareto_vs_tracer_labels: Vec<String>,
    /// Least-squares slope of ln(error) against ln(spp) of the path tracer,
    /// the error taken against the long tracer run: the rate of its noise.
    /// (Against the operator reference the curve flattens at the
    /// reference's own discretisation error, `reference.rel_diff`, which is
    /// not the tracer's.)
    pub pt_slope: f64,
    /// The same slope with the error against the operator reference.
    pub pt_slope_vs_reference: f64,
    /// (patches, error) of the operator at default settings, (b).
    pub op_by_patches: Vec<(usize, f64)>,
}

/// Area-weighted mean of per-patch values over each scene surface.
fn surface_means(scene: &Scene, patches: &PatchSet, vals: &[Rgb]) -> Vec<Rgb> {
    (0..scene.surfaces.len())
        .map(|s| {
            let mut acc = Rgb::ZERO;
            let mut area = 0.0;
            for i in patches.of_surface(SurfaceId(s as u32)) {
                let a = patches.patches[i].area;
                area += a;
                acc += a * vals[i];
            }
            acc.map(|v| v / area.max(1e-300))
        })
        .collect()
}

/// T by Monte Carlo: M cosine rays from uniform points of each patch,
/// Fᵢⱼ = (rays of i landing on the front of j) / M — an unbiased estimate
/// of DESIGN (2) (cosine sampling makes each ray's weight exactly 1/M).
fn mc_transport(scene: &Scene, patches: &PatchSet, m: usize, seed: u64) -> TransportMatrix {
    let accel = scene_accel(scene);
    let n = patches.len();
    let rows: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let p = &patches.patches[i];
            let mut row = vec![0.0; n];
            for s in 0..m {
                let mut rng = Pcg32::for_item(seed, i as u64, s as u64);
                let x = p.point_at(rng.next_f64(), rng.next_f64());
                let d = sample_cosine_hemisphere(p.normal, rng.next_f64(), rng.next_f64());
                let o = offset_point(x, p.normal, d);
                let Some(hit) = accel.closest_hit(o, d.as_vec3a(), f32::INFINITY, p.surface.0)
                else {
                    continue;
                };
                if hit.front {
                    let PatchId(j) =
                        patches.locate(SurfaceId(hit.id), hit.s as f64, hit.t_param as f64);
                    row[j as usize] += 1.0 / m as f64;
                }
            }
            row
        })
        .collect();
    TransportMatrix::from_row_major(n, rows.concat())
}

/// The patch probe of [`probe_patches`] (same streams, same integrator),
/// keeping the total of each sample's bins so that the standard error of
/// the total includes the covariances between bounces (the probe reports
/// each bin's alone): (mean, stderr) per patch.
fn probe_total(tracer: &Tracer, spp: usize) -> (Vec<Rgb>, Vec<Rgb>) {
    let nb = tracer.cfg.max_bounces + 2;
    (0..tracer.patches.len())
        .into_par_iter()
        .map(|i| {
            let mut total = [Welford::new(); 3];
            let mut bins = vec![Rgb::ZERO; nb];
            let mut stats = PathStats::default();
            for s in 0..spp {
                let mut rng = Pcg32::for_item(tracer.cfg.seed, i as u64, s as u64);
                bins.iter_mut().for_each(|b| *b = Rgb::ZERO);
                let v = tracer.uniform_point_on_patch(PatchId(i as u32), &mut rng);
                tracer.trace_from(v, &mut rng, &mut bins, &mut stats);
                for (c, w) in total.iter_mut().enumerate() {
                    w.push(bins.iter().map(|b| b[c]).sum());
                }
            }
            (Rgb(total.map(|w| w.mean())), Rgb(total.map(|w| w.stderr())))
        })
        .unzip()
}

/// Points of `pts` that no other point beats in both time and the error
/// `err`, by time increasing (so their errors decrease).
fn pareto_front(pts: &[Point], err: fn(&Point) -> f64) -> Vec<&Point> {
    let mut sorted: Vec<&Point> = pts.iter().filter(|p| err(p).is_finite()).collect();
    sorted.sort_by(|a, b| {
        a.seconds
            .total_cmp(&b.seconds)
            .then(err(a).total_cmp(&err(b)))
    });
    let mut front: Vec<&Point> = Vec::new();
    for p in sorted {
        if front.last().is_none_or(|q| err(p) < err(q)) {
            front.push(p);
        }
    }
    front
}

/// A Pareto front as (seconds, error) pairs and "method [setting]" labels,
/// its points written to results.csv as `{prefix}_seconds` and
/// `{prefix}_rel_err` (patch = rank on the front).
fn record_front(
    rd: &mut RunDir,
    front: &[&Point],
    prefix: &str,
    err: fn(&Point) -> f64,
) -> (Vec<(f64, f64)>, Vec<String>) {
    let label = |p: &Point| format!("{} [{}]", p.method, p.setting);
    for (k, p) in front.iter().enumerate() {
        for (m, v) in [
            (format!("{prefix}_seconds"), p.seconds),
            (format!("{prefix}_rel_err"), err(p)),
        ] {
            rd.push(Row {
                scene: "cornell".into(),
                n_patches: Some(p.n_patches),
                solver: label(p),
                patch: Some(k),
                metric: m,
                value: v,
                ..Row::default()
            });
        }
    }
    let points = front.iter().map(|p| (p.seconds, err(p))).collect();
    (points, front.iter().map(|p| label(p)).collect())
}

/// Builds the operator (given T or the quadrature), solves it with
/// Gauss–Seidel: (seconds, surface means).
fn operator_point(
    scene: &Scene,
    n: usize,
    op_cfg: &OperatorConfig,
    tol: f64,
) -> Result<(f64, Vec<Rgb>), BoxError> {
    let t0 = Instant::now();
    let prep = prepare(
        scene,
        Discretisation::Count(n),
        op_cfg,
        Solver::GaussSeidel,
        false,
    )?;
    let r = solve(
        &prep.op,
        &prep.le,
        &prep.spectral_radius,
        &SolveConfig {
            solver: Solver::GaussSeidel,
            bounces: 0,
            tol,
            ..SolveConfig::default()
        },
    )?;
    let seconds = t0.elapsed().as_secs_f64();
    Ok((seconds, surface_means(scene, &prep.patches, &r.total)))
}

/// Runs the experiment (see the module docs).
pub fn run(args: &ExperimentArgs) -> Result<Summary, BoxError> {
    let cfg = args.setting(Config::quick, Config::full);
    let mut rd = RunDir::create(NAME, args, &cfg)?;
    let scene = load_scene("cornell", &[], false)?;
    let surface_area: Vec<f64> = scene.surfaces.iter().map(|s| s.shape.area()).collect();
    let default_op = OperatorConfig {
        seed: args.seed,
        ..OperatorConfig::default()
    };
    let push = |rd: &mut RunDir, p: &Point| {
        for (m, v) in [
            ("seconds", p.seconds),
            ("rel_err", p.error),
            ("rel_err_vs_tracer", p.error_vs_tracer),
        ] {
            rd.push(Row {
                scene: "cornell".into(),
                n_patches: Some(p.n_patches),
                solver: format!("{} [{}]", p.method, p.setting),
                metric: m.into(),
                value: v,
                ..Row::default()
            });
        }
    };

    // The reference: finest mesh, tight settings, LU.
    let t0 = Instant::now();
    let ref_cfg = OperatorConfig {
        form_factors: cfg.ref_form_factors,
        visibility: cfg.ref_visibility,
        seed: args.seed,
        ..OperatorConfig::default()
    };
    let ref_prep = rd.time("reference", || {
        prepare(
            &scene,
            Discretisation::Count(cfg.ref_patches),
            &ref_cfg,
            Solver::Lu,
            false,
        )
    })?;
    let ref_sol = rd.time("reference", || {
        solve(
            &ref_prep.op,
            &ref_prep.le,
            &ref_prep.spectral_radius,
            &SolveConfig {
                solver: Solver::Lu,
                bounces: 0,
                ..SolveConfig::default()
            },
        )
    })?;
    let reference = surface_means(&scene, &ref_prep.patches, &ref_sol.total);
    let ref_seconds = t0.elapsed().as_secs_f64();

    // The long path-tracer run that checks the reference.
    let pt_mesh = discretise(&scene, Discretisation::Count(cfg.pt_patches))?;
    let probe = |spp: usize, seed: u64| {
        let t0 = Instant::now();
        let tracer = Tracer::new(
            &scene,
            &pt_mesh,
            TraceConfig {
                seed,
                ..TraceConfig::default()
            },
        );
        let r = probe_patches(&tracer, spp, false);
        let total: Vec<Rgb> = r
            .mean
            .iter()
            .map(|bins| bins.iter().fold(Rgb::ZERO, |a, &b| a + b))
            .collect();
        (t0.elapsed().as_secs_f64(), total)
    };
    let (pt_seconds, long, long_se) = rd.time("reference_check", || {
        let t0 = Instant::now();
        let tracer = Tracer::new(
            &scene,
            &pt_mesh,
            TraceConfig {
                seed: args.seed,
                ..TraceConfig::default()
            },
        );
        let (m, se) = probe_total(&tracer, cfg.check_spp);
        (t0.elapsed().as_secs_f64(), m, se)
    });
    let long_means = surface_means(&scene, &pt_mesh, &long);
    // stderr of a surface mean: √Σ (Aᵢ/Aₛ)² seᵢ² (patches independent).
    let long_se_s: Vec<Rgb> = (0..scene.surfaces.len())
        .map(|s| {
            let r = pt_mesh.of_surface(SurfaceId(s as u32));
            let a: f64 = r.clone().map(|i| pt_mesh.patches[i].area).sum();
            let mut v = Rgb::ZERO;
            for i in r {
                let w = pt_mesh.patches[i].area / a;
                for c in 0..3 {
                    v[c] += w * w * long_se[i][c] * long_se[i][c];
                }
            }
            v.map(f64::sqrt)
        })
        .collect();
    let mut max_abs_z = 0.0f64;
    for (s, (m, r)) in long_means.iter().zip(&reference).enumerate() {
        for c in 0..3 {
            if long_se_s[s][c] > 0.0 {
                max_abs_z = max_abs_z.max((m[c] - r[c]).abs() / long_se_s[s][c]);
            }
        }
    }
    let check = ReferenceCheck {
        n_patches: ref_prep.patches.len(),
        seconds: ref_seconds,
        spectral_radius: ref_prep.spectral_radius.max(),
        pt_spp: cfg.check_spp,
        pt_patches: pt_mesh.len(),
        rel_diff: rel_area_diff(&surface_area, &long_means, &reference),
        rel_stderr: area_norm(&surface_area, &long_se_s) / area_norm(&surface_area, &reference),
        max_abs_z,
        pt_seconds,
    };
    for (m, v) in [
        ("reference_seconds", check.seconds),
        ("reference_spectral_radius", check.spectral_radius),
        ("check_rel_diff", check.rel_diff),
        ("check_rel_stderr", check.rel_stderr),
        ("check_max_abs_z", check.max_abs_z),
        ("check_seconds", check.pt_seconds),
    ] {
        rd.push(Row {
            scene: "cornell".into(),
            n_patches: Some(check.n_patches),
            solver: "reference".into(),
            spp: Some(cfg.check_spp),
            metric: m.into(),
            value: v,
            ..Row::default()
        });
    }
    for (s, r) in reference.iter().enumerate() {
        for (c, ch) in ["r", "g", "b"].iter().enumerate() {
            let check_spp = Some(cfg.check_spp);
            for (solver, n, spp, metric, value) in [
                ("reference", check.n_patches, None, "surface_mean", r[c]),
                (
                    "path tracer check",
                    check.pt_patches,
                    check_spp,
                    "surface_mean",
                    long_means[s][c],
                ),
                (
                    "path tracer check",
                    check.pt_patches,
                    check_spp,
                    "surface_stderr",
                    long_se_s[s][c],
                ),
            ] {
                rd.push(Row {
                    scene: "cornell".into(),
                    n_patches: Some(n),
                    solver: solver.into(),
                    spp,
                    patch: Some(s),
                    metric: format!("{metric}_{ch}"),
                    value,
                    ..Row::default()
                });
            }
        }
    }

    // (a) The path tracer over samples per patch (RMS over replicates).
    let mut points = Vec::new();
    let mut pt_fit = Vec::new();
    let mut pt_fit_ref = Vec::new();
    for &spp in &cfg.pt_spp {
        let (mut secs, mut sq, mut sq_t) = (0.0, 0.0, 0.0);
        for rep in 0..cfg.pt_replicates {
            let seed = args.seed.wrapping_add(1000 * (rep as u64 + 1));
            let (s, total) = rd.time("path_tracer", || probe(spp, seed));
            let means = surface_means(&scene, &pt_mesh, &total);
            let e = rel_area_diff(&surface_area, &means, &reference);
            let et = rel_area_diff(&surface_area, &means, &long_means);
            secs += s / cfg.pt_replicates as f64;
            sq += e * e / cfg.pt_replicates as f64;
            sq_t += et * et / cfg.pt_replicates as f64;
        }
        let p = Point {
            method: "path tracer".into(),
            setting: format!("spp={spp}"),
            n_patches: pt_mesh.len(),
            seconds: secs,
            error: sq.sqrt(),
            error_vs_tracer: sq_t.sqrt(),
        };
        pt_fit.push(((spp as f64).ln(), p.error_vs_tracer.ln()));
        pt_fit_ref.push(((spp as f64).ln(), p.error.ln()));
        push(&mut rd, &p);
        points.push(p);
    }
    let pt_slope = ls_slope(&pt_fit);
    let pt_slope_vs_reference = ls_slope(&pt_fit_ref);

    // (b) The operator over patch counts, default settings.
    let mut op_by_patches = Vec::new();
    for &n in &cfg.op_patches {
        let (secs, means) = rd.time("operator_patches", || {
            operator_point(&scene, n, &default_op, cfg.solve_tol)
        })?;
        let np = discretise(&scene, Discretisation::Count(n))?.len();
        let p = Point {
            method: "operator (patches)".into(),
            setting: format!("N={np}"),
            n_patches: np,
            seconds: secs,
            error: rel_area_diff(&surface_area, &means, &reference),
            error_vs_tracer: rel_area_diff(&surface_area, &means, &long_means),
        };
        op_by_patches.push((np, p.error));
        push(&mut rd, &p);
        points.push(p);
    }

    // (c) Form-factor settings at the fixed mesh.
    let fixed_n = discretise(&scene, Discretisation::Count(cfg.fixed_patches))?.len();
    let mut settings: Vec<(String, String, OperatorConfig)> = Vec::new();
    for &o in &cfg.order_scales {
        let mut c = default_op;
        c.form_factors.order_scale = o;
        settings.push((
            "operator (order_scale)".into(),
            format!("order_scale={o}"),
            c,
        ));
    }
    for &r in &cfg.vis_rays {
        let mut c = default_op;
        c.visibility.rays = r;
        // The sweep charts sampled visibility (exact pairs cast no rays).
        c.visibility.exact_max_occluders = 0;
        settings.push(("operator (vis rays)".into(), format!("rays={r}"), c));
    }
    for (method, setting, c) in &settings {
        let (secs, means) = rd.time("operator_settings", || {
            operator_point(&scene, cfg.fixed_patches, c, cfg.solve_tol)
        })?;
        let p = Point {
            method: method.clone(),
            setting: setting.clone(),
            n_patches: fixed_n,
            seconds: secs,
            error: rel_area_diff(&surface_area, &means, &reference),
            error_vs_tracer: rel_area_diff(&surface_area, &means, &long_means),
        };
        push(&mut rd, &p);
        points.push(p);
    }

    // (d) Monte Carlo form factors at the fixed mesh.
    for &m in &cfg.mc_rays {
        let t0 = Instant::now();
        let mesh = discretise(&scene, Discretisation::Count(cfg.fixed_patches))?;
        let t = rd.time("mc_form_factors", || {
            mc_transport(&scene, &mesh, m, args.seed)
        });
        let op = Operator::new(t, &mesh);
        let sr = op.spectral_radius(1e-6, 2000);
        let le: Vec<Rgb> = mesh.patches.iter().map(|p| p.emission).collect();
        let r = solve(
            &op,
            &le,
            &sr,
            &SolveConfig {
                solver: Solver::GaussSeidel,
                bounces: 0,
                tol: cfg.solve_tol,
                ..SolveConfig::default()
            },
        )?;
        let mc_means = surface_means(&scene, &mesh, &r.total);
        let p = Point {
            method: "MC form factors".into(),
            setting: format!("M={m}"),
            n_patches: mesh.len(),
            seconds: t0.elapsed().as_secs_f64(),
            error: rel_area_diff(&surface_area, &mc_means, &reference),
            error_vs_tracer: rel_area_diff(&surface_area, &mc_means, &long_means),
        };
        push(&mut rd, &p);
        points.push(p);
    }

    // (e) Each solver at the fixed mesh: solve time only.
    let fixed = prepare(
        &scene,
        Discretisation::Count(cfg.fixed_patches),
        &default_op,
        Solver::Lu,
        false,
    )?;
    let mut solvers = Vec::new();
    for &(solver, label) in &Solver::ALL {
        for &tol in &cfg.solver_tols {
            let r = rd.time("solvers", || {
                solve(
                    &fixed.op,
                    &fixed.le,
                    &fixed.spectral_radius,
                    &SolveConfig {
                        solver,
                        bounces: 0,
                        tol,
                        ..SolveConfig::default()
                    },
                )
            })?;
            let means = surface_means(&scene, &fixed.patches, &r.total);
            let p = Point {
                method: label.into(),
                setting: format!("tol={tol:e}"),
                n_patches: fixed.patches.len(),
                seconds: r.seconds,
                error: rel_area_diff(&surface_area, &means, &reference),
                error_vs_tracer: rel_area_diff(&surface_area, &means, &long_means),
            };
            push(&mut rd, &p);
            solvers.push(p);
            if solver == Solver::Lu {
                break; // LU does not depend on the tolerance
            }
        }
    }

    // The Pareto front of (a)–(d).
    let front = pareto_front(&points, |p| p.error);
    let front_t = pareto_front(&points, |p| p.error_vs_tracer);
    let (pareto_vs_tracer, pareto_vs_tracer_labels) =
        record_front(&mut rd, &front_t, "pareto_vs_tracer", |p| p.error_vs_tracer);
    let (pareto, pareto_labels) = record_front(&mut rd, &front, "pareto", |p| p.error);

    // Figures.
    let mut series: Vec<Series> = Vec::new();
    let mut methods: Vec<String> = Vec::new();
    for p in &points {
        if !methods.contains(&p.method) {
            methods.push(p.method.clone());
        }
    }
    for m in &methods {
        let mut pts: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| &p.method == m)
            .map(|p| (p.seconds, p.error))
            .collect();
        if m.starts_with("operator (") && m != "operator (patches)" {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        series.push(Series::new(m.clone(), pts));
    }
    series.push(Series {
        label: "Pareto front".into(),
        points: pareto.clone(),
        dashed: true,
        markers: true,
    });
    // Errors much below the reference's own difference from the tracer are
    // not resolved: draw that level.
    let (t_lo, t_hi) = points.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.seconds), b.max(p.seconds))
    });
    series.push(Series::reference(
        "reference vs long path-tracer run",
        vec![(t_lo, check.rel_diff), (t_hi, check.rel_diff)],
    ));
    line_chart(
        &rd.dir.join("speed_vs_accuracy"),
        &Axes {
            title: "Cornell box: error of surface-averaged radiance vs wall time".into(),
            x_label: "wall time (s)".into(),
            y_label: "relative L2 error (area-weighted, per surface)".into(),
            log_x: true,
            log_y: true,
        },
        &series,
    )?;
    let mut solver_series = Vec::new();
    for &(_, label) in &Solver::ALL {
        let pts: Vec<(f64, f64)> = solvers
            .iter()
            .filter(|p| p.method == label)
            .map(|p| (p.seconds, p.error))
            .collect();
        solver_series.push(Series::new(label, pts));
    }
    line_chart(
        &rd.dir.join("solvers"),
        &Axes {
            title: format!(
                "Solvers at {} patches, residual tol {:?}: error vs solve time",
                fixed.patches.len(),
                cfg.solver_tols
            ),
            x_label: "solve time (s)".into(),
            y_label: "relative L2 error (area-weighted, per surface)".into(),
            log_x: true,
            log_y: true,
        },
        &solver_series,
    )?;

    let summary = Summary {
        quantity: "surface-averaged radiance per scene surface (area-weighted mean over its patches), error = area-weighted relative L2 over surfaces and channels".into(),
        reference: check,
        points,
        solvers,
        pareto,
        pareto_labels,
        pareto_vs_tracer,
        pareto_vs_tracer_labels,
        pt_slope,
        pt_slope_vs_reference,
        op_by_patches,
    };
    rd.push(Row {
        scene: "cornell".into(),
        solver: "path tracer".into(),
        metric: "slope_ln_err_vs_ln_spp".into(),
        value: summary.pt_slope,
        ..Row::default()
    });
    rd.push(Row {
        scene: "cornell".into(),
        solver: "path tracer".into(),
        metric: "slope_ln_err_vs_reference_vs_ln_spp".into(),
        value: summary.pt_slope_vs_reference,
        ..Row::default()
    });
    write_json(&rd.dir.join("summary.json"), &summary)?;
    rd.finish()?;
    Ok(summary)
}

fn main() {
    neumann::experiment::main_with(NAME, run, |s| {
        let r = &s.reference;
        println!("quantity: {}", s.quantity);
        println!(
        "reference: operator at {} patches ({:.2} s), ρ(K) = {:.4}; path tracer ({} spp × {} patches, {:.2} s) differs by {:.2e} (stderr {:.2e}, max |z| {:.1})\n",
        r.n_patches, r.seconds, r.spectral_radius, r.pt_spp, r.pt_patches, r.pt_seconds, r.rel_diff, r.rel_stderr, r.max_abs_z
    );
        println!(
            "{:<24} {:<18} {:>6} {:>10} {:>10} {:>10}",
            "method", "setting", "N", "seconds", "error", "vs tracer"
        );
        for p in s.points.iter().chain(&s.solvers) {
            println!(
                "{:<24} {:<18} {:>6} {:>10.4} {:>10.3e} {:>10.3e}",
                p.method, p.setting, p.n_patches, p.seconds, p.error, p.error_vs_tracer
            );
        }
        println!(
        "\npath tracer: slope of ln(error) vs ln(spp) = {:.3} against the long tracer run, {:.3} against the operator reference",
        s.pt_slope, s.pt_slope_vs_reference
    );
        println!("Pareto front (seconds, error):");
        for ((t, e), l) in s.pareto.iter().zip(&s.pareto_labels) {
            println!("  {t:>10.4} {e:>10.3e}  {l}");
        }
        println!("Pareto front with errors against the long tracer run:");
        for ((t, e), l) in s.pareto_vs_tracer.iter().zip(&s.pareto_vs_tracer_labels) {
            println!("  {t:>10.4} {e:>10.3e}  {l}");
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(seconds: f64, error: f64) -> Point {
        Point {
            method: "m".into(),
            setting: String::new(),
            n_patches: 1,
            seconds,
            error,
            error_vs_tracer: error,
        }
    }

    #[test]
    fn pareto_front_keeps_the_undominated_points_by_time() {
        let pts = [
            point(1.0, 0.5),
            point(2.0, 0.6), // slower and worse than (1.0, 0.5)
            point(3.0, 0.1),
            point(0.5, 0.9),
            point(3.5, 0.1), // slower, not better
            point(4.0, f64::NAN),
        ];
        let front: Vec<(f64, f64)> = pareto_front(&pts, |p| p.error)
            .iter()
            .map(|p| (p.seconds, p.error))
            .collect();
        assert_eq!(front, vec![(0.5, 0.9), (1.0, 0.5), (3.0, 0.1)]);
    }
}
