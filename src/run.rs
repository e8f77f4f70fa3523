//! Run plumbing shared by the commands, the experiments and the benches:
//! scene → patches → operator with the memory check first, and the JSON
//! of `neumann solve` (CONTRACT.md).

use crate::error::{Error, Result};
use crate::operator::{
    assemble_transport, AssemblyStats, Operator, OperatorConfig, SpectralRadius,
};
use crate::patches::{build_patches, plan_patches, planned_count, Discretisation, PatchSet};
use crate::platform::available_memory;
use crate::radiance::Rgb;
use crate::scene::Scene;
use crate::solve::{check_memory, SolveConfig, SolveReport, Solver};
use std::time::Instant;

/// Scene, patches and operator, ready to solve.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The patches.
    pub patches: PatchSet,
    /// K = R∘T.
    pub op: Operator,
    /// Emission Le per patch.
    pub le: Vec<Rgb>,
    /// First-bounce source E₁ from point lights (zeros without them).
    pub direct: Vec<Rgb>,
    /// Assembly counts.
    pub stats: AssemblyStats,
    /// ρ(K).
    pub spectral_radius: SpectralRadius,
    /// Seconds: making patches.
    pub t_patches: f64,
    /// Seconds: form factors.
    pub t_form_factors: f64,
}

/// Refuses what the patch operator K = R∘T cannot represent: a material
/// with a non-diffuse BSDF on some surface, or an environment light. Only
/// `render` supports those yet (until the directional operator); a silent
/// diffuse approximation would make every comparison meaningless.
pub fn check_operator_scene(scene: &Scene) -> Result<()> {
    for s in &scene.surfaces {
        let m = &scene.materials[s.material.0 as usize];
        if let Some(b) = &m.bsdf {
            return Err(crate::Error::Scene {
                file: scene.source.clone(),
                field: format!("materials.{}.bsdf", m.name),
                reason: format!(
                    "\"{}\" (on surface `{}`) is not diffuse: the patch operator K = R∘T represents diffuse reflection only, so solve, operator, crosscheck and calibrate refuse it; only `render` supports it yet",
                    b.plugin_name(),
                    s.name
                ),
            });
        }
    }
    if scene.environment.is_some() {
        return Err(crate::Error::Scene {
            file: scene.source.clone(),
            field: "environment".into(),
            reason: "the patch operator has no environment term yet, so solve, operator, crosscheck and calibrate refuse it; only `render` supports environment light".into(),
        });
    }
    Ok(())
}

/// Plans the patches, checks memory for `solver`, builds patches and T,
/// estimates ρ(K).
pub fn prepare(
    scene: &Scene,
    disc: Discretisation,
    cfg: &OperatorConfig,
    solver: Solver,
    progress: bool,
) -> Result<Prepared> {
    check_operator_scene(scene)?;
    let t0 = Instant::now();
    let grids = plan_patches(scene, disc)?;
    check_memory(planned_count(&grids), solver, available_memory())?;
    let patches = build_patches(scene, &grids);
    let t_patches = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (t, stats) = assemble_transport(scene, &patches, cfg, progress);
    #[cfg(debug_assertions)]
    {
        let areas: Vec<f64> = patches.patches.iter().map(|p| p.area).collect();
        // Row sums may exceed 1 by the visibility sampling noise (README).
        if let Err(e) = t.validate(&areas, 1e-2) {
            debug_assert!(false, "assembled T is invalid: {e}");
        }
    }
    let t_form_factors = t1.elapsed().as_secs_f64();
    let op = Operator::new(t, &patches);
    let spectral_radius = op.spectral_radius(cfg.spectral_tol, cfg.spectral_max_iterations);
    let le = patches.patches.iter().map(|p| p.emission).collect();
    let direct = crate::operator::point_lights::direct_from_point_lights(
        scene,
        &patches,
        cfg.point_light_samples,
        cfg.seed,
    );
    Ok(Prepared {
        patches,
        op,
        le,
        direct,
        stats,
        spectral_radius,
        t_patches,
        t_form_factors,
    })
}

/// One patch in the JSON of `solve` (CONTRACT.md).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PatchJson {
    /// Patch index.
    pub id: usize,
    /// Name of its surface.
    pub surface: String,
    /// Area.
    pub area: f64,
    /// Centroid.
    pub centroid: [f64; 3],
    /// Unit front normal.
    pub normal: [f64; 3],
    /// Albedo.
    pub albedo: Rgb,
    /// Emitted radiance.
    pub emission: Rgb,
}

/// Patches as CONTRACT.md writes them.
pub fn patches_json(scene: &Scene, patches: &PatchSet) -> Vec<PatchJson> {
    patches
        .patches
        .iter()
        .enumerate()
        .map(|(id, p)| PatchJson {
            id,
            surface: scene.surfaces[p.surface.0 as usize].name.clone(),
            area: p.area,
            centroid: p.centroid.to_array(),
            normal: p.normal.to_array(),
            albedo: p.albedo,
            emission: p.emission,
        })
        .collect()
}

/// The JSON of `neumann solve` (CONTRACT.md fields first, extensions after).
#[derive(Clone, Debug, serde::Serialize)]
pub struct SolveJson {
    /// Patches.
    pub patches: Vec<PatchJson>,
    /// Lₖ per k, per patch.
    pub bounces: Vec<Vec<Rgb>>,
    /// L per patch.
    pub total: Vec<Rgb>,
    /// ρ(K) estimate (largest channel).
    pub spectral_radius: f64,
    /// Smallest row sum of T.
    pub row_sum_min: f64,
    /// Largest row sum of T.
    pub row_sum_max: f64,
    /// Seconds per stage: patches, form_factors, solve.
    pub timings_s: std::collections::BTreeMap<String, f64>,
    /// Extension: the solver used.
    pub solver: Solver,
    /// Extension: iterations and convergence.
    pub iterations: usize,
    /// Extension: whether the residual reached the tolerance.
    pub converged: bool,
    /// Extension: ‖Le + K x − x‖/‖Le‖ per iteration.
    pub residual_history: Vec<f64>,
    /// Extension: ρ(K) per channel with its Collatz–Wielandt bracket.
    pub spectral_radius_channels: SpectralRadius,
    /// Extension: assembly counts.
    pub assembly: AssemblyStats,
    /// Extension: the operator configuration.
    pub operator_config: OperatorConfig,
    /// Extension: the solve configuration.
    pub solve_config: SolveConfig,
}

/// Solves a prepared operator and assembles the contract's JSON.
pub fn solve_prepared(
    scene: &Scene,
    prep: &Prepared,
    cfg: &SolveConfig,
    op_cfg: &OperatorConfig,
) -> Result<(SolveReport, SolveJson)> {
    let report = crate::solve::solve_with_direct(
        &prep.op,
        &prep.le,
        &prep.direct,
        &prep.spectral_radius,
        cfg,
    )?;
    let json = solve_json(scene, prep, &report, cfg, op_cfg);
    Ok((report, json))
}

/// The contract's JSON of a solve of `prep` done with `cfg`; `op_cfg` is the
/// configuration `prep` was built with (recorded, not re-applied).
pub fn solve_json(
    scene: &Scene,
    prep: &Prepared,
    report: &SolveReport,
    cfg: &SolveConfig,
    op_cfg: &OperatorConfig,
) -> SolveJson {
    let (lo, hi) = prep.op.row_sum_range();
    let mut timings = std::collections::BTreeMap::new();
    timings.insert("patches".into(), prep.t_patches);
    timings.insert("form_factors".into(), prep.t_form_factors);
    timings.insert("solve".into(), report.seconds);
    SolveJson {
        patches: patches_json(scene, &prep.patches),
        bounces: report.bounces.clone(),
        total: report.total.clone(),
        spectral_radius: prep.spectral_radius.max(),
        row_sum_min: lo,
        row_sum_max: hi,
        timings_s: timings,
        solver: cfg.solver,
        iterations: report.iterations,
        converged: report.converged,
        residual_history: report.residual_history.clone(),
        spectral_radius_channels: prep.spectral_radius,
        assembly: prep.stats,
        operator_config: *op_cfg,
        solve_config: *cfg,
    }
}

pub use crate::stats::norms::area_norm;

/// Parses `key=value` (for `--set`).
pub fn parse_key_value(s: &str) -> Result<(String, String)> {
    match s.split_once('=') {
        Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().to_string(), v.trim().to_string())),
        _ => Err(Error::config(
            "--set",
            format!("`{s}` is not key=value (e.g. --set albedo=0.9)"),
        )),
    }
}

/// The warnings a loaded scene deserves before any work (today: coincident
/// surfaces whose first hit is decided by rounding), one line each, without
/// the `warning: ` prefix. The command line prints them on stderr; the
/// Python bindings raise them as Python warnings.
pub fn scene_warnings(scene: &Scene) -> Vec<String> {
    let name = |s: crate::scene::SurfaceId| &scene.surfaces[s.0 as usize].name;
    scene
        .ambiguous_surfaces()
        .into_iter()
        .map(|p| {
            format!(
                "{}: surfaces `{}` and `{}` are coincident ({:.3e} units² in one plane, fronts {}): which one a ray meets first is decided by rounding, so results there depend on the renderer; move one off the other (e.g. by 1e-3)",
                scene.source,
                name(p.a),
                name(p.b),
                p.overlap,
                if p.same_side { "on the same side" } else { "back to back, one of them transmissive" }
            )
        })
        .collect()
}

/// The discretisation asked for by `--patches N` or `--patch-size H` (at
/// most one; `default` patches when neither), or the error naming the flag.
pub fn discretisation(
    patches: Option<usize>,
    patch_size: Option<f64>,
    default: usize,
) -> Result<Discretisation> {
    match (patches, patch_size) {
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

/// The operator configuration of `--seed`, `--visibility-rays` (`rays`,
/// or `default_rays` when absent) and `--exact-occluders`, or the error
/// naming the flag.
pub fn operator_config(
    seed: u64,
    rays: Option<usize>,
    exact_occluders: Option<usize>,
    default_rays: usize,
) -> Result<OperatorConfig> {
    let rays = rays.unwrap_or(default_rays);
    if rays == 0 {
        return Err(Error::config("--visibility-rays", "must be at least 1"));
    }
    let mut cfg = OperatorConfig {
        seed,
        ..Default::default()
    };
    cfg.visibility.rays = rays;
    if let Some(m) = exact_occluders {
        let most = crate::operator::exact_visibility::MAX_OCCLUDERS;
        if m > most {
            return Err(Error::config(
                "--exact-occluders",
                format!("{m} is more than {most}; use at most {most}, or 0 to sample"),
            ));
        }
        cfg.visibility.exact_max_occluders = m;
        // Asked for explicitly: at any patch count.
        cfg.visibility.exact_max_patches = usize::MAX;
    }
    Ok(cfg)
}

/// What `neumann solve` is asked: its flags (the Python bindings'
/// keywords), unchecked. [`SolveRequest::default`] is the command's
/// defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveRequest {
    /// `--patches`: approximate total number of patches.
    pub patches: Option<usize>,
    /// `--patch-size`: largest patch edge, scene units.
    pub patch_size: Option<f64>,
    /// `--seed`: master seed of every random stream.
    pub seed: u64,
    /// `--visibility-rays`: shadow segments per partly visible pair.
    pub visibility_rays: Option<usize>,
    /// `--exact-occluders`: see [`operator_config`].
    pub exact_occluders: Option<usize>,
    /// `--bounces`, `--solver`, `--tol`, `--max-iterations`.
    pub solve: SolveConfig,
}

impl Default for SolveRequest {
    fn default() -> Self {
        SolveRequest {
            patches: None,
            patch_size: None,
            seed: 1,
            visibility_rays: None,
            exact_occluders: None,
            solve: SolveConfig::default(),
        }
    }
}

/// Patches when neither `--patches` nor `--patch-size` is given (solve, operator).
pub const DEFAULT_PATCHES: usize = 1000;

/// Everything one `neumann solve` computed.
#[derive(Clone, Debug)]
pub struct SolveRun {
    /// Patches and operator.
    pub prep: Prepared,
    /// The solve.
    pub report: SolveReport,
    /// The contract's JSON (without the run record).
    pub json: SolveJson,
    /// The operator configuration used.
    pub operator_config: OperatorConfig,
    /// A note when `bounces` holds fewer terms than asked (the series
    /// reached the tolerance first), for stderr or a Python warning.
    pub note: Option<String>,
}

/// `neumann solve` as a library function: checks the request (in the
/// command's order, so the first error is the command's), builds the
/// operator and solves. The command line and the Python bindings both call
/// it, so their numbers are the same bits.
pub fn run_solve(scene: &Scene, req: &SolveRequest, progress: bool) -> Result<SolveRun> {
    let cfg = req.solve;
    check_solve_config(&cfg)?;
    let op_cfg = operator_config(
        req.seed,
        req.visibility_rays,
        req.exact_occluders,
        crate::operator::visibility::VisibilityConfig::default().rays,
    )?;
    let disc = discretisation(req.patches, req.patch_size, DEFAULT_PATCHES)?;
    let prep = prepare(scene, disc, &op_cfg, cfg.solver, progress)?;
    let (report, json) = solve_prepared(scene, &prep, &cfg, &op_cfg)?;
    let note = bounces_note(&cfg, &report);
    Ok(SolveRun {
        prep,
        report,
        json,
        operator_config: op_cfg,
        note,
    })
}

/// The checks of `--tol` and `--max-iterations` that `neumann solve` makes
/// before any work.
pub fn check_solve_config(cfg: &SolveConfig) -> Result<()> {
    if !(cfg.tol > 0.0 && cfg.tol.is_finite()) {
        return Err(Error::config(
            "--tol",
            format!("{} must be a positive number", cfg.tol),
        ));
    }
    if cfg.max_iterations == 0 {
        return Err(Error::config(
            "--max-iterations",
            "must be at least 1 (LU ignores it; the iterative solvers need one step)",
        ));
    }
    Ok(())
}

/// The note when `report.bounces` holds fewer terms than `cfg` asked for
/// (the series reached the tolerance first).
pub fn bounces_note(cfg: &SolveConfig, report: &SolveReport) -> Option<String> {
    (report.bounces.len() < cfg.bounces + 1).then(|| {
        format!(
            "--bounces {} asked for more terms than the Neumann series needed: it reached --tol after {} terms, so `bounces` holds k = 0..={} (later terms are below the tolerance)",
            cfg.bounces,
            report.bounces.len(),
            report.bounces.len().saturating_sub(1)
        )
    })
}

/// The checks `neumann render` makes before any work: the scene's camera
/// (returned) and `--spp`, then [`check_trace`]; each error names its flag.
/// The Python bindings make the same.
pub fn check_render(
    scene: &Scene,
    spp: usize,
    cfg: &crate::trace::TraceConfig,
) -> Result<crate::scene::Camera> {
    let Some(cam) = scene.camera.clone() else {
        return Err(Error::config(
            "camera",
            format!(
                "{} has no [camera] section; add one to render",
                scene.source
            ),
        ));
    };
    if spp == 0 {
        return Err(Error::config("--spp", "must be at least 1"));
    }
    check_trace(cfg)?;
    Ok(cam)
}

/// The tracer settings' checks (`--light-samples`, `--max-depth`,
/// `--max-bounces`), each error naming its flag.
pub fn check_trace(cfg: &crate::trace::TraceConfig) -> Result<()> {
    if cfg.light_samples == 0 {
        return Err(Error::config(
            "--light-samples",
            "must be at least 1 (light samples per vertex); use --strategy cosine for no light sampling",
        ));
    }
    if cfg.max_depth == 0 {
        return Err(Error::config(
            "--max-depth",
            "must be at least 1 (scattering events per path); every image past bounce 0 would be black",
        ));
    }
    let cap = crate::verify::calibrate::MAX_BOUNCES;
    if cfg.max_bounces > cap {
        return Err(Error::config(
            "--max-bounces",
            format!(
                "{} is above {cap}: each bounce is three images per pixel in memory and two EXR files; longer paths are summed in rest.exr anyway",
                cfg.max_bounces
            ),
        ));
    }
    Ok(())
}
