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

/// The most surfaces an operator for `solver` can take in the memory
/// available ([`check_memory`]'s budget, 90%): one patch per surface at
/// least, so a scene file with more is refused while it is read
/// ([`crate::scene::load_scene_within`]).
pub fn surface_limit(solver: Solver) -> crate::scene::SurfaceLimit {
    let available = available_memory();
    let budget = available / 10 * 9;
    let max = Operator::max_patches_within(budget, solver.dense_views());
    let need = Operator::memory_needed(max as usize + 1, solver.dense_views());
    crate::scene::SurfaceLimit {
        max: max.min(usize::MAX as u128) as usize,
        why: format!(
            "{} patches need {:.1} GiB for {} ({} solver), but only {:.1} GiB is available",
            max + 1,
            need.bytes as f64 / (1u128 << 30) as f64,
            need.describe(),
            solver.label(),
            available as f64 / (1u128 << 30) as f64
        ),
    }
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

/// How far a row sum of T may exceed 1 before it is reported: the
/// visibility sampling noise of a partly visible row (64 rays per pair: a
/// few 1e-3; the debug check of assembly uses the same 1e-2) and the
/// quadrature error (≤ 1e-4), with a margin. A patch cannot see more than
/// its whole hemisphere, so a row above 1 + this means surfaces that
/// coincide or overlap.
pub const ROW_SUM_TOLERANCE: f64 = 1e-2;

/// Rows of T summing above 1 + `tol`: (patch, row sum), largest first.
pub fn rows_above_one(op: &Operator, tol: f64) -> Vec<(usize, f64)> {
    let mut rows: Vec<(usize, f64)> = op
        .row_sums()
        .into_iter()
        .enumerate()
        .filter(|&(_, r)| r > 1.0 + tol)
        .collect();
    rows.sort_by(|a, b| b.1.total_cmp(&a.1));
    rows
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
