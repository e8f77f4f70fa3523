//! The command line (CONTRACT.md "Commands"): parsing with clap, then thin
//! calls into the library. Exit status: 0 success, 1 a check failed, 2 bad
//! input (the message on stderr names what is wrong).

use clap::{Args, Parser, Subcommand};
use neumann::error::{Error, Result};
use neumann::main_job::{run_main_job, MainJobConfig, MainJobReport};
use neumann::operator::OperatorConfig;
use neumann::output::{
    check_file, check_finite_values, owned, write_json, write_matrix_market, write_patches_csv,
    ExrMeta, OutputDir, RunRecord, RunWithSettings,
};
use neumann::patches::Discretisation;
use neumann::report::write_camera_views;
use neumann::run::{
    parse_key_value, prepare_directional, run_solve, surface_limit, SolveRequest, SolveRun,
};
use neumann::scene::{load_scene_within, Scene};
use neumann::solve::{SolveConfig, Solver};
use neumann::trace::{DirectStrategy, Mode, TraceConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `println!` that ignores a closed standard output (`neumann … | head`):
/// the command goes on, writes its files and exits with its own status
/// instead of panicking on the broken pipe.
/// With `--json -` the JSON owns standard output and the summary lines go
/// to standard error instead.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if JSON_ON_STDOUT.load(std::sync::atomic::Ordering::Relaxed) {
            let _ = writeln!(std::io::stderr().lock(), $($arg)*);
        } else {
            let _ = writeln!(std::io::stdout().lock(), $($arg)*);
        }
    }};
}

/// Set when `--json -` sends the JSON to standard output.
static JSON_ON_STDOUT: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// neumann: operator-form light transport, bounce by bounce.
#[derive(Parser, Debug)]
#[command(name = "neumann", version, about, long_about = None)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    /// With no command, runs the main job: the Cornell box bounce decomposition into out/.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// The main job's scene: a built-in name (cornell, cornell-glossy, …) or a scene file with a [camera] [default: cornell]
    #[arg(long, value_name = "FILE|BUILTIN")]
    pub scene: Option<String>,
    /// The main job's output folder [default: out]
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Build T, R, K and solve L = Le + K L; per-bounce terms and the total.
    Solve(SolveArgs),
    /// Write the form factors as Matrix Market (T.mtx) and the patches as CSV.
    Operator(OperatorArgs),
    /// Path-trace the camera view, one EXR per bounce plus rest and total.
    Render(RenderArgs),
    /// Compare the operator with the path tracer per patch and per bounce.
    Crosscheck(CrosscheckArgs),
    /// Run many independent cross-checks of the correct tracer and count false alarms.
    Calibrate(CalibrateArgs),
    /// Write the scene for another renderer (Mitsuba 3 XML, pbrt-v4).
    Export(ExportArgs),
}

/// `neumann export`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    #[command(flatten)]
    common: Common,
    /// mitsuba (Mitsuba 3 XML) or pbrt (pbrt-v4).
    #[arg(long)]
    format: neumann::export::ExportFormat,
    /// The scene file to write (triangles go to side files STEM.triK.obj beside it).
    #[arg(long)]
    out: PathBuf,
    /// Scattering events per path K: Mitsuba max_depth K + 1, pbrt maxdepth K.
    #[arg(long, default_value_t = neumann::export::ExportConfig::default().max_bounces)]
    max_bounces: usize,
    /// Samples per pixel of the exported sampler.
    #[arg(long, default_value_t = neumann::export::ExportConfig::default().spp)]
    spp: usize,
    /// Russian roulette start (Mitsuba rr_depth; large = off for the K of interest).
    #[arg(long, default_value_t = neumann::export::ExportConfig::default().rr_depth)]
    rr_depth: usize,
}

/// Path-tracer options shared by render and crosscheck.
#[derive(Args, Debug, Clone)]
pub struct TraceArgs {
    /// continuous (ordinary tracer) or discrete (hit points moved to uniform points of their patch).
    #[arg(long, default_value_t = TraceConfig::default().mode)]
    mode: Mode,
    /// Russian roulette starts after this many bounces.
    #[arg(long, default_value_t = TraceConfig::default().rr_depth)]
    rr_depth: usize,
    /// Hard cap on the bounces of a path (Mitsuba's max_depth − 1); paths
    /// beyond --max-bounces and up to this cap go to rest.exr.
    #[arg(long, default_value_t = TraceConfig::default().max_depth)]
    max_depth: usize,
    /// Direct light: mis, light, cosine or uniform-hemisphere.
    #[arg(long, default_value_t = TraceConfig::default().strategy)]
    strategy: DirectStrategy,
    /// Light samples per vertex (per light with --all-lights).
    #[arg(long, default_value_t = TraceConfig::default().light_samples)]
    light_samples: usize,
    /// Sample every light at each vertex instead of one chosen ∝ power.
    #[arg(long)]
    all_lights: bool,
}

/// `neumann render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    trace: TraceArgs,
    /// Samples per pixel.
    #[arg(long, default_value_t = 64)]
    spp: usize,
    /// Bounces binned separately, k = 0..=K; longer paths go to rest.exr.
    #[arg(long, default_value_t = TraceConfig::default().max_bounces)]
    max_bounces: usize,
    /// Output folder.
    #[arg(long, required_unless_present = "images_protocol")]
    out: Option<PathBuf>,
    /// Instead of --out: render --seeds independent images into this folder as
    /// maxbounces_K_seed_S.exr, K = 0..=--max-bounces (docs/contract.md image protocol).
    #[arg(long, conflicts_with = "out")]
    images_protocol: Option<PathBuf>,
    /// Seeds of --images-protocol (tracer seeds --seed, --seed + 1, …; files S = 1..=N).
    #[arg(long, default_value_t = 8)]
    seeds: usize,
}

/// `neumann crosscheck`.
#[derive(Args, Debug)]
pub struct CrosscheckArgs {
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    check: CheckArgs,
    /// Also render the camera view (discrete mode) and check it pixel by pixel
    /// against the operator's camera image.
    #[arg(long)]
    camera: bool,
    /// Samples per pixel of the camera check (many: a pixel's z needs enough
    /// contributing paths at every bounce).
    #[arg(long, default_value_t = 4096)]
    spp: usize,
    /// Width and height of the camera check's image (the scene camera's
    /// field of view at this resolution).
    #[arg(long, default_value_t = 48)]
    camera_resolution: u32,
    /// Continuous mode: mesh levels (each 4× the patches of the last) for the
    /// discretisation error of bounces k ≥ 2 and its observed order.
    #[arg(long, default_value_t = 1)]
    levels: usize,
    /// Check another renderer's images in this folder (maxbounces_K_seed_S.exr)
    /// against the operator's per-pixel reference, bounce by bounce.
    #[arg(long)]
    images: Option<PathBuf>,
    /// --images: tile side in pixels (standard errors per tile from the seeds).
    #[arg(long, default_value_t = neumann::verify::images::ImageCheckConfig::default().tile)]
    tile: u32,
    /// --images: footprint points per pixel axis of the reference's coarse level (fine: 2×).
    #[arg(long, default_value_t = neumann::verify::pixel_reference::PixelReferenceConfig::default().footprint)]
    footprint: u32,
    /// --images: read the reference from this folder (an earlier report) instead of computing it.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// --images: report folder [default: IMAGES/crosscheck].
    #[arg(long)]
    report: Option<PathBuf>,
}

/// What one cross-check compares (crosscheck and calibrate).
#[derive(Args, Debug)]
pub struct CheckArgs {
    /// discrete (exact comparison) or continuous (bounces 0 and 1 exact, k ≥ 2 discretisation error).
    #[arg(long, default_value = "discrete")]
    mode: String,
    /// Paths per patch (rare paths need many: docs/verdict.md V2 says how
    /// many when a comparison is untestable).
    #[arg(long, default_value_t = 32000)]
    samples: usize,
    /// Bounces compared, k = 0..=K.
    #[arg(long, default_value_t = 5)]
    bounces: usize,
    /// Family-wise false-alarm rate of the verdict.
    #[arg(long, default_value_t = 0.01)]
    alpha: f64,
    /// The backend of K checked: dense, or hierarchical (its own discrete chain,
    /// docs/hierarchical.md (H4)–(H8); --mode discrete only).
    #[arg(long, default_value = "dense", value_parser = ["dense", "hierarchical"])]
    operator: String,
    /// Link error tolerance ε of --operator hierarchical [default: 2e-4].
    #[arg(long)]
    eps: Option<f64>,
}

/// `neumann calibrate`.
#[derive(Args, Debug)]
pub struct CalibrateArgs {
    #[command(flatten)]
    common: Common,
    /// Independent cross-checks (seeds derived from --seed, none a default run's).
    #[arg(long, default_value_t = 40)]
    seeds: usize,
    #[command(flatten)]
    check: CheckArgs,
    /// Folder for the QQ plot of the p-values and calibrate.json.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Options every command shares.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// Scene file (TOML) or built-in name: cornell, furnace, plates, corner, cornell-glossy.
    pub scene: String,
    /// Master seed of every random stream.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the machine-readable result here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Approximate total number of patches [default: solve: about 1000, render: about 1000,
    /// operator: about 1000, crosscheck: about 200, calibrate: about 200; at least one per
    /// surface].
    #[arg(long, conflicts_with = "patch_size")]
    pub patches: Option<usize>,
    /// Largest patch edge length (scene units).
    #[arg(long)]
    pub patch_size: Option<f64>,
    /// Parameter of a built-in scene, key=value (repeatable), e.g. albedo=0.99.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Allow albedo above 1 (divergent scenes, for stability experiments).
    #[arg(long)]
    pub allow_nonphysical: bool,
    /// Run a scene with coincident surfaces (overlapping in one plane, fronts on the same
    /// side, or back to back with glass) with a warning, instead of refusing it (exit 2).
    #[arg(long)]
    pub allow_coincident: bool,
    /// Shadow segments per partly visible pair of patches [default: 64; for crosscheck 4096,
    /// the pilot of adaptive segments (--visibility-noise), whose operator must be more
    /// accurate than the tracer it checks].
    #[arg(long)]
    pub visibility_rays: Option<usize>,
    /// Partly visible pairs with at most this many candidate occluder surfaces get exact
    /// visibility: no rays, no noise, the same T for every seed [default: 0 = sample every
    /// pair with --visibility-rays (exact visibility's tolerance is relative to the
    /// unoccluded factor, too loose for mostly hidden pairs; src/operator/visibility/mod.rs);
    /// at most 64; given, it holds at any patch count].
    #[arg(long)]
    pub exact_occluders: Option<usize>,
    /// Adaptive shadow segments (operator, crosscheck, calibrate): the standard deviation
    /// asked of each row of T from its sampled pairs; --visibility-rays becomes each pair's
    /// pilot [default: 0 = off; 0.18/√samples for crosscheck and calibrate, 1e-3 at
    /// 32000 paths; docs/equations.md "Adaptive segments"].
    #[arg(long)]
    pub visibility_noise: Option<f64>,
    /// Direction bins per hemisphere M (a square n², e.g. 16, 25, 64) for every glossy,
    /// plastic or glass material [default: per material, docs/directional.md (D2)].
    #[arg(long)]
    pub bins: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

impl Common {
    /// Loads the scene for a command without a dense operator (render).
    fn load(&self) -> Result<Scene> {
        self.load_for(None)
    }

    /// Loads the scene. `operator`: the solver of a command that builds the
    /// dense operator, whose memory bounds the surfaces a scene file may
    /// have (refused while it is read); `None` for render.
    fn load_for(&self, operator: Option<Solver>) -> Result<Scene> {
        let params = self
            .set
            .iter()
            .map(|s| parse_key_value(s))
            .collect::<Result<Vec<_>>>()?;
        let limit = operator.map(surface_limit);
        let scene =
            load_scene_within(&self.scene, &params, self.allow_nonphysical, limit.as_ref())?;
        if let Some(n) = self.patches {
            let surfaces = scene.surfaces.len();
            if n < surfaces {
                eprintln!(
                    "note: --patches {n} is below the {surfaces} surfaces of {}: every surface is at least one patch, so there are at least {surfaces}",
                    scene.source
                );
            }
        }
        for w in neumann::run::coincident_check(&scene, self.allow_coincident)? {
            eprintln!("warning: {w}");
        }
        Ok(scene)
    }

    /// Checks `--json` before any work (CONTRACT.md: `-` is standard output).
    fn check_json(&self) -> Result<()> {
        match &self.json {
            Some(p) if p.as_os_str() == "-" => {
                JSON_ON_STDOUT.store(true, std::sync::atomic::Ordering::Relaxed);
                Ok(())
            }
            Some(p) => check_file("--json", p),
            None => Ok(()),
        }
    }

    fn discretisation(&self, default: usize) -> Result<Discretisation> {
        neumann::run::discretisation(self.patches, self.patch_size, default)
    }

    fn operator_config(&self) -> Result<OperatorConfig> {
        self.operator_config_with(neumann::operator::visibility::VisibilityConfig::default().rays)
    }

    fn operator_config_with(&self, default_rays: usize) -> Result<OperatorConfig> {
        let mut cfg = neumann::run::operator_config(
            self.seed,
            self.visibility_rays,
            self.exact_occluders,
            default_rays,
        )?;
        cfg.directional.bins = self.bins;
        self.adaptive_visibility(&mut cfg)?;
        Ok(cfg)
    }

    /// `--visibility-noise` into the operator's configuration.
    fn adaptive_visibility(&self, cfg: &mut OperatorConfig) -> Result<()> {
        match self.visibility_noise {
            Some(t) if !(t.is_finite() && t >= 0.0) => Err(Error::config(
                "--visibility-noise",
                format!("{t} is not a non-negative number (0 turns adaptive segments off)"),
            )),
            Some(t) => {
                cfg.visibility.row_noise = t;
                Ok(())
            }
            None => Ok(()),
        }
    }
}

/// `neumann solve`.
#[derive(Args, Debug)]
pub struct SolveArgs {
    #[command(flatten)]
    common: Common,
    /// Bounce terms kept, k = 0..=K.
    #[arg(long, default_value_t = SolveConfig::default().bounces)]
    bounces: usize,
    /// neumann, jacobi, gauss-seidel, southwell or lu.
    #[arg(long, default_value_t = SolveConfig::default().solver)]
    solver: Solver,
    /// Relative residual at which iteration stops.
    #[arg(long, default_value_t = SolveConfig::default().tol)]
    tol: f64,
    /// Iteration budget.
    #[arg(long, default_value_t = SolveConfig::default().max_iterations)]
    max_iterations: usize,
    /// Write the camera view of each bounce and the total (EXR) here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The backend of K: dense (the N×N form factors) or hierarchical (element quadtrees
    /// with links refined to --eps, docs/hierarchical.md; diffuse scenes).
    #[arg(long, default_value = "dense", value_parser = ["dense", "hierarchical"])]
    operator: String,
    /// Link error tolerance ε of the hierarchical operator (typical 1e-5–1e-3; 0 = every
    /// pair of leaves, the dense T) [default: 2e-4].
    #[arg(long)]
    eps: Option<f64>,
    /// Adaptive refinement: solve, split the patches whose error estimate eᵢ
    /// (docs/equations.md (A3)) exceeds TOL, solve again (dense operator,
    /// diffuse scenes; 0 = split the worst until --adapt-max-patches).
    #[arg(long, value_name = "TOL")]
    adapt: Option<f64>,
    /// Patch budget of --adapt [default: 4× the initial mesh].
    #[arg(long, value_name = "N")]
    adapt_max_patches: Option<usize>,
    /// Refinement steps of --adapt (each one more solve) [default: 3].
    #[arg(long, value_name = "R")]
    adapt_rounds: Option<usize>,
    /// Most splits of a patch below the initial mesh [default: 4].
    #[arg(long, value_name = "D")]
    adapt_max_depth: Option<u8>,
}

/// `neumann operator`.
#[derive(Args, Debug)]
pub struct OperatorArgs {
    #[command(flatten)]
    common: Common,
    /// Folder for T.mtx and patches.csv.
    #[arg(long)]
    out: PathBuf,
}

/// Checks an optional `--out` folder before any work.
fn check_out(out: Option<&Path>, owns: fn(&str) -> bool) -> Result<Option<OutputDir>> {
    out.map(|d| OutputDir::check("--out", d, owns)).transpose()
}

/// A command's JSON result with its run record added as `run` (CONTRACT.md
/// "Run records"), for the JSON files that have no run.json beside them.
fn with_run<T: serde::Serialize>(
    path: &Path,
    value: &T,
    timings_s: BTreeMap<String, f64>,
) -> Result<serde_json::Value> {
    let encode = |e: serde_json::Error| Error::Encode {
        path: path.into(),
        message: e.to_string(),
    };
    let mut v = serde_json::to_value(value).map_err(encode)?;
    if let Some(map) = v.as_object_mut() {
        let run = serde_json::to_value(RunRecord::current(timings_s)).map_err(encode)?;
        map.insert("run".into(), run);
    }
    Ok(v)
}

/// Runs the parsed command line; returns the exit status.
pub fn run(cli: Cli) -> Result<i32> {
    match cli.command {
        None => main_job(cli.scene.as_deref(), cli.out.as_deref()),
        Some(Command::Solve(a)) => cmd_solve(a),
        Some(Command::Operator(a)) => cmd_operator(a),
        Some(Command::Render(a)) => cmd_render(a),
        Some(Command::Crosscheck(a)) => cmd_crosscheck(a),
        Some(Command::Calibrate(a)) => cmd_calibrate(a),
        Some(Command::Export(a)) => {
            let cfg = neumann::export::ExportConfig {
                max_bounces: a.max_bounces,
                spp: a.spp,
                seed: a.common.seed,
                rr_depth: a.rr_depth,
            };
            neumann::export::export_command(&a.common.load()?, a.format, &cfg, &a.out)
        }
    }
}

fn cmd_solve(a: SolveArgs) -> Result<i32> {
    a.common.check_json()?;
    let out = check_out(a.out.as_deref(), owned::solve)?;
    let solver = a.solver;
    let scene = a.common.load_for(Some(solver))?;
    if let (Some(_), Some(cam)) = (&out, &scene.camera) {
        // One camera view at a time, as an image and its encodings.
        neumann::trace::render::check_render_memory(
            cam.resolution,
            0,
            false,
            neumann::platform::available_memory(),
            "camera.resolution",
        )?;
    }
    let hierarchical = match (a.operator.as_str(), a.eps) {
        ("hierarchical", eps) => Some(neumann::operator::hierarchical::HierarchicalConfig {
            eps: eps.unwrap_or(neumann::operator::hierarchical::DEFAULT_EPS),
        }),
        (_, Some(_)) => {
            return Err(Error::config(
                "--eps",
                "applies to the hierarchical operator only; add --operator hierarchical",
            ))
        }
        _ => None,
    };
    let adapt = match a.adapt {
        Some(tol) => {
            let d = neumann::adaptive::AdaptConfig::default();
            Some(neumann::adaptive::AdaptConfig {
                tol,
                max_patches: a.adapt_max_patches,
                rounds: a.adapt_rounds.unwrap_or(d.rounds),
                max_depth: a.adapt_max_depth.unwrap_or(d.max_depth),
            })
        }
        None => {
            let given = [
                ("--adapt-max-patches", a.adapt_max_patches.is_some()),
                ("--adapt-rounds", a.adapt_rounds.is_some()),
                ("--adapt-max-depth", a.adapt_max_depth.is_some()),
            ];
            if let Some((flag, _)) = given.iter().find(|g| g.1) {
                return Err(Error::config(
                    *flag,
                    "applies to adaptive refinement only; add --adapt TOL",
                ));
            }
            None
        }
    };
    let request = SolveRequest {
        patches: a.common.patches,
        patch_size: a.common.patch_size,
        seed: a.common.seed,
        visibility_rays: a.common.visibility_rays,
        exact_occluders: a.common.exact_occluders,
        bins: a.common.bins,
        solve: SolveConfig {
            solver,
            bounces: a.bounces,
            tol: a.tol,
            max_iterations: a.max_iterations,
            ..Default::default()
        },
        hierarchical,
        adapt,
    };
    let SolveRun {
        prep,
        report,
        json,
        operator_config: op_cfg,
        note,
    } = run_solve(&scene, &request, !a.common.quiet)?;
    if let Some(w) = neumann::run::row_sum_warning(&scene, &prep) {
        eprintln!("warning: {w}");
    }
    // The last guard: no NaN or infinity reaches a file (exit 1 if one did).
    let dest = a
        .common
        .json
        .clone()
        .or(a.out.clone())
        .unwrap_or_else(|| PathBuf::from("(solve)"));
    check_finite_values(&dest, "total", &report.total)?;
    for (k, b) in report.bounces.iter().enumerate() {
        check_finite_values(&dest, &format!("bounces[{k}]"), b)?;
    }
    if let Some(r) = report.residual_history.iter().find(|r| !r.is_finite()) {
        return Err(Error::NonFinite {
            path: dest,
            what: format!("a residual ({r})"),
        });
    }
    let cfg = request.solve;
    if let Some(note) = note {
        eprintln!("note: {note}");
    }
    say!(
        "{}: {} patches, T in {:.2} s, ρ(K) = {:.6}, {} {} iterations in {:.3} s, residual {:.2e}{}",
        scene.source,
        prep.patches.len(),
        prep.t_form_factors,
        prep.spectral_radius.max(),
        solver.label(),
        report.iterations,
        report.seconds,
        report.residual_history.last().copied().unwrap_or(0.0),
        if report.converged { "" } else { " (NOT converged: raise --max-iterations)" }
    );
    if let Some(out) = &out {
        let staged = out.stage()?;
        let dir = staged.path();
        write_json(&dir.join("solve.json"), &json)?;
        let meta = ExrMeta::operator(&scene, &op_cfg, solver, cfg.bounces)
            .with("patches", prep.patches.len());
        if !write_camera_views(&scene, &prep, &report.bounces, &report.total, dir, &meta)? {
            eprintln!("note: {} has no [camera]; no images written", scene.source);
        }
        write_json(
            &dir.join("run.json"),
            &RunWithSettings {
                run: RunRecord::current(json.timings_s.clone()),
                settings: serde_json::json!({ "operator_config": op_cfg, "solve_config": cfg, "operator": json.operator, "eps": request.hierarchical.map(|h| h.eps) }),
            },
        )?;
        staged.commit()?;
    }
    if let Some(path) = &a.common.json {
        write_json(path, &with_run(path, &json, json.timings_s.clone())?)?;
    }
    Ok(if report.converged { 0 } else { 1 })
}

fn cmd_operator(a: OperatorArgs) -> Result<i32> {
    a.common.check_json()?;
    let out = OutputDir::check("--out", &a.out, owned::operator)?;
    let scene = a.common.load_for(Some(Solver::Neumann))?;
    let op_cfg = a.common.operator_config()?;
    let prep = prepare_directional(
        &scene,
        a.common.discretisation(1000)?,
        &op_cfg,
        Solver::Neumann,
        !a.common.quiet,
    )?;
    if let Some(w) = neumann::run::row_sum_warning(&scene, &prep) {
        eprintln!("warning: {w}");
    }
    let staged = out.stage()?;
    let dir = staged.path();
    write_matrix_market(&dir.join("T.mtx"), &prep.op)?;
    write_patches_csv(&dir.join("patches.csv"), &scene, &prep.patches)?;
    let mut timings = BTreeMap::new();
    timings.insert("patches".to_string(), prep.t_patches);
    timings.insert("form_factors".to_string(), prep.t_form_factors);
    write_json(
        &dir.join("run.json"),
        &serde_json::json!({ "run": RunRecord::current(timings.clone()), "operator_config": op_cfg, "assembly": prep.stats, "patches": prep.patches.len(), "cells": prep.op.len(), "backend": prep.op.backend() }),
    )?;
    staged.commit()?;
    let (row_min, row_max) = prep.op.row_sum_range();
    say!(
        "{}: {} patches, T in {:.2} s, row sums in [{:.6}, {:.6}], written to {}",
        scene.source,
        prep.patches.len(),
        prep.t_form_factors,
        row_min,
        row_max,
        a.out.display()
    );
    if let Some(path) = &a.common.json {
        #[derive(serde::Serialize)]
        struct OpJson {
            patches: usize,
            row_sum_min: f64,
            row_sum_max: f64,
            spectral_radius: f64,
            assembly: neumann::operator::AssemblyStats,
        }
        let op = OpJson {
            patches: prep.patches.len(),
            row_sum_min: row_min,
            row_sum_max: row_max,
            spectral_radius: prep.spectral_radius.max(),
            assembly: prep.stats,
        };
        write_json(path, &with_run(path, &op, timings)?)?;
    }
    Ok(0)
}

/// The main job ([`neumann::main_job`]): the Cornell box (or `--scene`)
/// solved bounce by bounce, its tables printed and its files written to
/// `--out` (default out/; report.html).
pub fn main_job(scene: Option<&str>, out: Option<&Path>) -> Result<i32> {
    // Fail on an unwritable or foreign folder before a minute of work; the
    // files are staged and replace an earlier run's folder whole.
    let (label, dir) = match out {
        Some(d) => ("--out", d),
        None => ("out/", Path::new("out")),
    };
    let out = OutputDir::check(label, dir, owned::experiment)?;
    let cfg = scene.map_or_else(MainJobConfig::default, MainJobConfig::for_scene);
    let r = run_main_job(&cfg, true)?;
    print_main_job(&r);
    let staged = out.stage()?;
    r.write(staged.path())?;
    staged.commit()?;
    say!("wrote {}/ (report.html)", dir.display());
    Ok(r.crosscheck.exit_code())
}

/// The main job's tables on stdout: per bounce the energy share and the
/// cumulative error, Neumann against LU, the cross-check.
fn print_main_job(r: &MainJobReport) {
    let prep = &r.decomposition.prep;
    let cells = r
        .directional
        .as_ref()
        .map_or(String::new(), |d| format!(" ({} cells)", d.cells));
    say!(
        "{}, {} patches{cells}, ρ(K) = {:.6} (T in {:.2} s)",
        r.scene_title(),
        prep.patches.len(),
        prep.spectral_radius.max(),
        prep.t_form_factors
    );
    say!(
        "{:>6} {:>14} {:>22}",
        "bounce",
        "energy share",
        "‖Σ_{k≤n} Lk − L‖/‖L‖"
    );
    for row in &r.table {
        say!(
            "{:>6} {:>13.4}% {:>22.3e}",
            row.bounce,
            100.0 * row.energy_share,
            row.cumulative_error
        );
    }
    say!(
        "Neumann to convergence ({} terms) vs {}: {:.2e} relative",
        r.decomposition.solve.iterations + 1,
        r.reference_name(),
        r.neumann_vs_lu
    );
    say!(
        "discrete cross-check, {} patches × {} paths:",
        r.crosscheck_patches,
        r.config.crosscheck.samples
    );
    print_crosscheck_table(&r.crosscheck);
    say!("verdict: {}", r.crosscheck.outcome.label().to_uppercase());
}

fn cmd_render(a: RenderArgs) -> Result<i32> {
    use neumann::trace::{render::render, Tracer};
    a.common.check_json()?;
    let out = check_out(a.out.as_deref(), owned::render)?;
    let scene = a.common.load()?;
    let cfg = TraceConfig {
        mode: a.trace.mode,
        max_bounces: a.max_bounces,
        rr_depth: a.trace.rr_depth,
        max_depth: a.trace.max_depth,
        strategy: a.trace.strategy,
        light_samples: a.trace.light_samples,
        all_lights: a.trace.all_lights,
        seed: a.common.seed,
        ..Default::default()
    };
    let cam = neumann::run::check_render(&scene, a.spp, &cfg)?;
    let grids = neumann::patches::plan_patches(&scene, a.common.discretisation(1000)?)?;
    let patches = neumann::patches::build_patches(&scene, &grids);
    if let Some(dir) = &a.images_protocol {
        let s = neumann::verify::images::write_image_protocol(
            &scene,
            &patches,
            &cfg,
            a.spp,
            a.seeds,
            dir,
            !a.common.quiet,
        )?;
        println!(
            "{}: {} seeds × {} spp, K = 0..={} in {s:.1} s → {}",
            scene.source,
            a.seeds,
            a.spp,
            a.max_bounces,
            dir.display()
        );
        return Ok(0);
    }
    let Some(out) = out else {
        unreachable!("clap requires --out without --images-protocol")
    };
    let tracer = Tracer::new(&scene, &patches, cfg);
    let r = render(&tracer, &cam, a.spp, !a.common.quiet);
    let staged = out.stage()?;
    let info = neumann::output::write_render(
        staged.path(),
        &scene,
        &cfg,
        &r,
        patches.len(),
        &a.common.set,
    )?;
    staged.commit()?;
    if let Some(p) = &a.common.json {
        write_json(p, &info)?;
    }
    say!(
        "{}: {}×{} at {} spp in {:.2} s: {:.2} M paths/s, {:.2} M rays/s → {}",
        scene.source,
        cam.resolution[0],
        cam.resolution[1],
        a.spp,
        r.seconds,
        r.paths as f64 / r.seconds / 1e6,
        r.rays as f64 / r.seconds / 1e6,
        out.path().display()
    );
    Ok(0)
}

/// The cross-check's configuration from the command line (library defaults
/// where a flag is absent).
fn crosscheck_config(
    common: &Common,
    check: &CheckArgs,
) -> Result<neumann::verify::calibrate::CrossCheckConfig> {
    let mut cfg = neumann::verify::command::crosscheck_config(
        &neumann::verify::command::CheckFlags {
            mode: &check.mode,
            samples: check.samples,
            bounces: check.bounces,
            alpha: check.alpha,
            patches: common.patches,
            patch_size: common.patch_size,
            seed: common.seed,
            visibility_rays: common.visibility_rays,
            exact_occluders: common.exact_occluders,
        },
        |note| eprintln!("note: {note}"),
    )?;
    common.adaptive_visibility(&mut cfg.operator)?;
    neumann::verify::command::with_operator(cfg, &check.operator, check.eps)
}

fn cmd_crosscheck(a: CrosscheckArgs) -> Result<i32> {
    use neumann::verify::command::{crosscheck_command, CameraRequest, CrossCheckRequest};
    use neumann::verify::Outcome;
    let started = std::time::Instant::now();
    a.common.check_json()?;
    if a.levels > 1 && a.check.mode != "continuous" {
        return Err(Error::config(
            "--levels",
            format!("{} applies to --mode continuous only (the discretisation error of bounces k ≥ 2 and its order under refinement); --mode {} compares the tracer with the same discretised model, which has no discretisation error to refine", a.levels, a.check.mode),
        ));
    }
    let scene = a.common.load_for(Some(Solver::Neumann))?;
    if let Some(dir) = &a.images {
        use neumann::verify::images::{crosscheck_images_command, ImageCheckConfig, ImagesRequest};
        use neumann::verify::pixel_reference::PixelReferenceConfig;
        let d = PixelReferenceConfig::default();
        let req = ImagesRequest {
            dir: dir.clone(),
            check: ImageCheckConfig {
                tile: a.tile,
                alpha: a.check.alpha,
                ..Default::default()
            },
            reference: PixelReferenceConfig {
                footprint: a.footprint,
                patches: a.common.patches.unwrap_or(d.patches),
                visibility_rays: a.common.visibility_rays.unwrap_or(d.visibility_rays),
                seed: a.common.seed,
                ..d
            },
            reference_dir: a.reference.clone(),
            report_dir: a.report.clone().unwrap_or_else(|| dir.join("crosscheck")),
        };
        let r = crosscheck_images_command(&scene, &req, !a.common.quiet)?;
        if let Some(p) = &a.common.json {
            write_json(
                p,
                &with_run(
                    p,
                    &r,
                    BTreeMap::from([("total".to_string(), started.elapsed().as_secs_f64())]),
                )?,
            )?;
        }
        return Ok(r.exit_code());
    }
    let request = CrossCheckRequest {
        config: crosscheck_config(&a.common, &a.check)?,
        levels: a.levels,
        camera: a.camera.then_some(CameraRequest {
            resolution: a.camera_resolution,
            spp: a.spp,
        }),
    }
    .checked()?;
    if let Some(c) = &request.camera {
        neumann::trace::render::check_render_memory(
            [c.resolution, c.resolution],
            request.config.bounces + 2,
            true,
            neumann::platform::available_memory(),
            "--camera-resolution",
        )?;
    }
    let r = crosscheck_command(&scene, &request, !a.common.quiet, |level, camera| {
        let kept = level.report.bounces.len();
        if kept < level.bounces_before_trim {
            eprintln!(
                "note: no path reached bounce {} or beyond; reporting k = 0..={} of the {} requested",
                kept - 1,
                kept - 1,
                a.check.bounces
            );
        }
        say!(
            "{} crosscheck, {}: {} patches × {} paths ({:.2} s), α = {}",
            a.check.mode,
            scene.source,
            level.patches,
            a.check.samples,
            level.mc_seconds,
            a.check.alpha
        );
        print_crosscheck_table(&level.report);
        if let Some(c) = camera {
            print_camera_check(c);
        }
    })?;
    let levels = r.level_summaries();
    if a.levels > 1 {
        print_levels(&levels, r.levels[0].report.bounces.len());
    }
    say!(
        "verdict: {} ({} of {} bounces tested)",
        r.outcome.label().to_uppercase(),
        r.bounces_tested,
        r.bounces_total
    );
    if r.outcome == Outcome::Untestable {
        if r.samples_to_test.is_finite() {
            say!("nothing could be tested: about {:.0} paths per patch (--samples) would make comparisons testable", r.samples_to_test);
        } else {
            say!("nothing could be tested: no path contributed beyond bounce 0; raise --samples (now {})", a.check.samples);
        }
    }
    if let Some(p) = &a.common.json {
        let encode = |e: serde_json::Error| Error::Encode {
            path: p.clone(),
            message: e.to_string(),
        };
        let mut v = r.to_json(&request.config).map_err(encode)?;
        let total = started.elapsed().as_secs_f64();
        v["run"] = serde_json::to_value(RunRecord::current(BTreeMap::from([(
            "total".to_string(),
            total,
        )])))
        .map_err(encode)?;
        write_json(p, &v)?;
    }
    Ok(r.exit_code())
}

fn print_camera_check(c: &neumann::verify::command::CameraRun) {
    say!("camera check ({}×{} at {} spp; reported beside the verdict, not part of it): per bounce, z of (render − operator image) per pixel", c.resolution[0], c.resolution[1], c.spp);
    say!(
        "{:>3} {:>8} {:>9} {:>9} {:>9}",
        "k",
        "pixels",
        "mean z",
        "mean z²",
        "|z|>3"
    );
    for c in &c.checks {
        say!(
            "{:>3} {:>8} {:>9.3} {:>9.3} {:>8.3}%",
            c.k,
            c.pixels,
            c.mean_z,
            c.mean_z2,
            100.0 * c.frac_abs_z_above_3
        );
    }
    if c.checks.iter().all(|c| c.pixels == 0) {
        say!("camera check: untestable — no pixel had enough contributing paths; raise --spp");
    }
}

/// Continuous mode over mesh levels: the debiased discretisation error and
/// its observed order p (error ∝ h^p, h ∝ N^(−1/2): p = log₂(e_l/e_{l+1})).
fn print_levels(levels: &[neumann::verify::command::LevelSummary], n_bounces: usize) {
    use neumann::stats::fit::log_log_slope;
    say!("discretisation error of bounce k (noise-debiased relative L2) per mesh level, and observed order p:");
    for k in 0..n_bounces {
        let e: Vec<f64> = levels
            .iter()
            .map(|l| l.rel_diff_debiased.get(k).copied().unwrap_or(0.0))
            .collect();
        // Level l has edges h ∝ 2⁻ˡ: p is the log-log slope of e against h
        // between neighbouring levels, the definition e05 fits.
        let orders: Vec<String> = e
            .windows(2)
            .map(|w| {
                if w[0] > 0.0 && w[1] > 0.0 {
                    format!("{:.2}", log_log_slope(&[(1.0, w[0]), (0.5, w[1])]))
                } else {
                    "-".into()
                }
            })
            .collect();
        say!(
            "  k={k}: {}  p: {}",
            e.iter()
                .map(|x| format!("{x:.3e}"))
                .collect::<Vec<_>>()
                .join(" → "),
            orders.join(", ")
        );
    }
}

fn cmd_calibrate(a: CalibrateArgs) -> Result<i32> {
    use neumann::verify::calibrate::{calibrate, write_qq_plot};
    a.common.check_json()?;
    let out = check_out(a.out.as_deref(), owned::calibrate)?;
    let scene = a.common.load_for(Some(Solver::Neumann))?;
    let cfg = crosscheck_config(&a.common, &a.check)?;
    if a.seeds == 0 {
        return Err(Error::config("--seeds", "must be at least 1"));
    }
    let r = calibrate(&scene, &cfg, a.seeds, !a.common.quiet)?;
    say!(
        "calibrate {}, {} mode: {} patches × {} paths, {} independent seeds ({:.1} s)",
        r.scene,
        a.check.mode,
        r.n_patches,
        a.check.samples,
        r.seeds,
        r.seconds
    );
    say!(
        "{:>3} {:>9} {:>7} {:>10} {:>8} {:>10}",
        "k",
        "failures",
        "tested",
        "KS D (sum)",
        "KS p",
        "KS D (max)"
    );
    let opt = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.3}"));
    for b in &r.bounces {
        say!(
            "{:>3} {:>9} {:>7} {:>10} {:>8} {:>10}",
            b.k,
            b.failures,
            b.tested,
            opt(b.ks_d),
            opt(b.ks_p),
            opt(b.ks_d_max)
        );
    }
    say!(
        "false alarms: {} of {} (rate {:.3}, 95% interval [{:.3}, {:.3}]) against α = {}; untestable: {}",
        r.false_alarms, r.seeds, r.false_alarm_rate, r.ci95[0], r.ci95[1], r.alpha, r.untestable
    );
    let timings = || BTreeMap::from([("calibrate".to_string(), r.seconds)]);
    if let Some(out) = &out {
        let staged = out.stage()?;
        let dir = staged.path();
        write_qq_plot(&dir.join("qq_p_values"), &r)?;
        let path = dir.join("calibrate.json");
        write_json(&path, &with_run(&path, &r, timings())?)?;
        staged.commit()?;
        say!(
            "wrote {}/qq_p_values.{{svg,png}} and calibrate.json",
            out.path().display()
        );
    }
    if let Some(p) = &a.common.json {
        write_json(p, &with_run(p, &r, timings())?)?;
    }
    // A calibration measures; its exit status says whether the rate is
    // consistent with α (the interval's lower end not above it).
    Ok(if r.ci95[0] > r.alpha { 1 } else { 0 })
}

fn fmt_p(p: Option<f64>) -> String {
    p.map_or("-".into(), |p| format!("{p:.4}"))
}

fn print_crosscheck_table(report: &neumann::verify::CrossCheckReport) {
    say!(
        "{:>3} {:>11} {:>5} {:>8} {:>8} {:>7} {:>6} {:>6} {:>6} {:>9}  verdict",
        "k",
        "chi2",
        "dof",
        "p(sum)",
        "p(max)",
        "max|t|",
        "tested",
        "untest",
        "unreac",
        "rel.L2"
    );
    for b in &report.bounces {
        let why = if b.failed_by.is_empty() {
            String::new()
        } else {
            format!(" ({})", b.failed_by.join(", "))
        };
        say!(
            "{:>3} {:>11.2} {:>5} {:>8} {:>8} {:>7.3} {:>6} {:>6} {:>6} {:>9.2e}  {}{why}",
            b.k,
            b.chi2,
            b.dof,
            fmt_p(b.p_value),
            fmt_p(b.p_max),
            b.max_abs_z,
            b.tested,
            b.untestable,
            b.unreached,
            b.rel_diff_debiased,
            b.outcome.label()
        );
    }
    say!("tested: (patch, channel) comparisons covered; dof: channel directions tested; untest: directions too skewed to test; unreac: parts no path reached (not improbable); rel.L2: noise-debiased relative L2 difference (continuous mode: the discretisation error)");
}
