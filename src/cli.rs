//! The command line (CONTRACT.md "Commands"): parsing with clap, then thin
//! calls into the library. Exit status: 0 success, 1 a check failed, 2 bad
//! input (the message on stderr names what is wrong).

use clap::{Args, Parser, Subcommand};
use neumann::camera::view_patch_values;
use neumann::error::{Error, Result};
use neumann::operator::OperatorConfig;
use neumann::output::{
    create_dir, write_exr, write_json, write_matrix_market, write_patches_csv, write_png, RunRecord,
};
use neumann::patches::Discretisation;
use neumann::run::{area_norm, parse_key_value, prepare, solve_prepared};
use neumann::scene::{load_scene, Scene};
use neumann::solve::{SolveConfig, Solver};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// neumann: operator-form light transport, bounce by bounce.
#[derive(Parser, Debug)]
#[command(name = "neumann", version, about, long_about = None)]
pub struct Cli {
    /// With no command, runs the main job: the Cornell box bounce decomposition into out/.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Build T, R, K and solve L = Le + K L; per-bounce terms and the total.
    Solve(SolveArgs),
    /// Write the form factors as Matrix Market (T.mtx) and the patches as CSV.
    Operator(OperatorArgs),
}

/// Options every command shares.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// Scene file (TOML) or built-in name: cornell, furnace, plates, corner.
    pub scene: String,
    /// Master seed of every random stream.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the machine-readable result here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Approximate total number of patches.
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
    /// Shadow segments per partly visible pair of patches.
    #[arg(long, default_value_t = neumann::operator::visibility::VisibilityConfig::default().rays)]
    pub visibility_rays: usize,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

impl Common {
    fn load(&self) -> Result<Scene> {
        let params = self
            .set
            .iter()
            .map(|s| parse_key_value(s))
            .collect::<Result<Vec<_>>>()?;
        load_scene(&self.scene, &params, self.allow_nonphysical)
    }

    fn discretisation(&self, default: usize) -> Result<Discretisation> {
        match (self.patches, self.patch_size) {
            (_, Some(h)) if !(h.is_finite() && h > 0.0) => Err(Error::config(
                "--patch-size",
                format!("{h} is not a positive length"),
            )),
            (_, Some(h)) => Ok(Discretisation::Size(h)),
            (Some(0), _) => Err(Error::config("--patches", "must be at least 1")),
            (Some(n), _) => Ok(Discretisation::Count(n)),
            (None, None) => Ok(Discretisation::Count(default)),
        }
    }

    fn operator_config(&self) -> Result<OperatorConfig> {
        if self.visibility_rays == 0 {
            return Err(Error::config("--visibility-rays", "must be at least 1"));
        }
        let mut cfg = OperatorConfig {
            seed: self.seed,
            ..Default::default()
        };
        cfg.visibility.rays = self.visibility_rays;
        Ok(cfg)
    }
}

/// `neumann solve`.
#[derive(Args, Debug)]
pub struct SolveArgs {
    #[command(flatten)]
    common: Common,
    /// Bounce terms kept, k = 0..=K.
    #[arg(long, default_value_t = 8)]
    bounces: usize,
    /// neumann, jacobi, gauss-seidel, southwell or lu.
    #[arg(long, default_value = "neumann")]
    solver: String,
    /// Relative residual at which iteration stops.
    #[arg(long, default_value_t = 1e-10)]
    tol: f64,
    /// Iteration budget.
    #[arg(long, default_value_t = 100_000)]
    max_iterations: usize,
    /// Write the camera view of each bounce and the total (EXR) here.
    #[arg(long)]
    out: Option<PathBuf>,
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

/// Runs the parsed command line; returns the exit status.
pub fn run(cli: Cli) -> Result<i32> {
    match cli.command {
        None => main_job(Path::new("out")),
        Some(Command::Solve(a)) => cmd_solve(a),
        Some(Command::Operator(a)) => cmd_operator(a),
    }
}

fn cmd_solve(a: SolveArgs) -> Result<i32> {
    let scene = a.common.load()?;
    let solver: Solver = a.solver.parse()?;
    if !(a.tol > 0.0 && a.tol.is_finite()) {
        return Err(Error::config(
            "--tol",
            format!("{} must be a positive number", a.tol),
        ));
    }
    let op_cfg = a.common.operator_config()?;
    let prep = prepare(
        &scene,
        a.common.discretisation(1000)?,
        &op_cfg,
        solver,
        !a.common.quiet,
    )?;
    let cfg = SolveConfig {
        solver,
        bounces: a.bounces,
        tol: a.tol,
        max_iterations: a.max_iterations,
    };
    let (report, json) = solve_prepared(&scene, &prep, &cfg, &op_cfg)?;
    println!(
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
    if let Some(path) = &a.common.json {
        write_json(path, &json)?;
    }
    if let Some(dir) = &a.out {
        create_dir(dir)?;
        write_json(&dir.join("solve.json"), &json)?;
        write_camera_views(&scene, &prep.patches, &report.bounces, &report.total, dir)?;
        write_json(
            &dir.join("run.json"),
            &RunRecord::current(json.timings_s.clone()),
        )?;
    }
    Ok(if report.converged { 0 } else { 1 })
}

/// bounce_k.exr for every kept term and total.exr, when the scene has a camera.
fn write_camera_views(
    scene: &Scene,
    patches: &neumann::patches::PatchSet,
    bounces: &[Vec<[f64; 3]>],
    total: &[[f64; 3]],
    dir: &Path,
) -> Result<()> {
    let Some(cam) = &scene.camera else {
        eprintln!("note: {} has no [camera]; no images written", scene.source);
        return Ok(());
    };
    for (k, b) in bounces.iter().enumerate() {
        write_exr(
            &dir.join(format!("bounce_{k}.exr")),
            &view_patch_values(scene, cam, patches, b, 2),
        )?;
    }
    let img = view_patch_values(scene, cam, patches, total, 2);
    write_exr(&dir.join("total.exr"), &img)?;
    write_png(&dir.join("preview.png"), &img, 1.0)
}

fn cmd_operator(a: OperatorArgs) -> Result<i32> {
    let scene = a.common.load()?;
    let op_cfg = a.common.operator_config()?;
    let prep = prepare(
        &scene,
        a.common.discretisation(1000)?,
        &op_cfg,
        Solver::Neumann,
        !a.common.quiet,
    )?;
    create_dir(&a.out)?;
    write_matrix_market(&a.out.join("T.mtx"), &prep.op.t)?;
    write_patches_csv(&a.out.join("patches.csv"), &scene, &prep.patches)?;
    let rows = prep.op.t.row_sums();
    println!(
        "{}: {} patches, T in {:.2} s, row sums in [{:.6}, {:.6}], written to {}",
        scene.source,
        prep.patches.len(),
        prep.t_form_factors,
        rows.iter().copied().fold(f64::INFINITY, f64::min),
        rows.iter().copied().fold(f64::NEG_INFINITY, f64::max),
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
        write_json(
            path,
            &OpJson {
                patches: prep.patches.len(),
                row_sum_min: rows.iter().copied().fold(f64::INFINITY, f64::min),
                row_sum_max: rows.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                spectral_radius: prep.spectral_radius.max(),
                assembly: prep.stats,
            },
        )?;
    }
    Ok(0)
}

/// The main job: the Cornell box solved bounce by bounce, the per-bounce
/// table (share of the energy, cumulative error of Σ Kⁱ Le against LU),
/// images and JSON in `dir`.
pub fn main_job(dir: &Path) -> Result<i32> {
    let scene = load_scene("cornell", &[], false)?;
    let op_cfg = OperatorConfig::default();
    let prep = prepare(
        &scene,
        Discretisation::Count(1000),
        &op_cfg,
        Solver::Lu,
        true,
    )?;
    let k_max = 16;
    let cfg = SolveConfig {
        solver: Solver::Neumann,
        bounces: k_max,
        ..Default::default()
    };
    let (report, json) = solve_prepared(&scene, &prep, &cfg, &op_cfg)?;
    let lu = neumann::solve::solve(
        &prep.op,
        &prep.le,
        &prep.spectral_radius,
        &SolveConfig {
            solver: Solver::Lu,
            bounces: 0,
            ..cfg
        },
    )?;
    // Table: share of energy (power Φ = Σ Aᵢ π Lᵢ, summed over channels) and
    // the cumulative error ‖Sₙ − L_LU‖/‖L_LU‖ (area-weighted L2).
    let area = &prep.op.area;
    let power = |x: &[[f64; 3]]| {
        x.iter()
            .zip(area)
            .map(|(v, a)| a * (v[0] + v[1] + v[2]))
            .sum::<f64>()
    };
    let p_total = power(&lu.total);
    let lu_norm = area_norm(area, &lu.total);
    let mut partial = vec![[0.0; 3]; prep.patches.len()];
    let mut rows = Vec::new();
    println!(
        "Cornell box, {} patches, ρ(K) = {:.6} (T in {:.2} s)",
        prep.patches.len(),
        prep.spectral_radius.max(),
        prep.t_form_factors
    );
    println!(
        "{:>6} {:>14} {:>22}",
        "bounce", "energy share", "‖Σ_{k≤n} Lk − L‖/‖L‖"
    );
    for (k, term) in report.bounces.iter().enumerate() {
        for (s, t) in partial.iter_mut().zip(term) {
            for c in 0..3 {
                s[c] += t[c];
            }
        }
        let diff: Vec<[f64; 3]> = partial
            .iter()
            .zip(&lu.total)
            .map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]])
            .collect();
        let share = power(term) / p_total;
        let err = area_norm(area, &diff) / lu_norm;
        println!("{k:>6} {:>13.4}% {err:>22.3e}", 100.0 * share);
        rows.push(serde_json::json!({"bounce": k, "energy_share": share, "cumulative_error": err}));
    }
    let agree = area_norm(
        area,
        &report
            .total
            .iter()
            .zip(&lu.total)
            .map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]])
            .collect::<Vec<_>>(),
    ) / lu_norm;
    println!(
        "Neumann to convergence ({} terms) vs LU: {agree:.2e} relative",
        report.iterations + 1
    );
    create_dir(dir)?;
    write_json(&dir.join("solve.json"), &json)?;
    write_json(&dir.join("bounce_table.json"), &rows)?;
    write_camera_views(
        &scene,
        &prep.patches,
        &report.bounces[..=8.min(k_max)],
        &report.total,
        dir,
    )?;
    let mut timings = BTreeMap::new();
    timings.insert("form_factors".to_string(), prep.t_form_factors);
    timings.insert("solve".to_string(), report.seconds);
    timings.insert("lu".to_string(), lu.seconds);
    write_json(&dir.join("run.json"), &RunRecord::current(timings))?;
    println!("wrote {}/", dir.display());
    Ok(0)
}
