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
    /// Emission Le per patch (per cell for the directional operator).
    pub le: Vec<Rgb>,
    /// First-bounce source E₁ from point lights (zeros without them; per cell).
    pub direct: Vec<Rgb>,
    /// Assembly counts.
    pub stats: AssemblyStats,
    /// ρ(K).
    pub spectral_radius: SpectralRadius,
    /// Seconds: making patches.
    pub t_patches: f64,
    /// Seconds: form factors (and the directional cells, when built).
    pub t_form_factors: f64,
}

impl Prepared {
    /// Per-patch values of an operator vector: the vector itself for the
    /// dense operator, each patch's front-hemisphere average of its cells
    /// for the directional one (docs/directional.md (D8)).
    pub fn per_patch(&self, x: &[Rgb]) -> Vec<Rgb> {
        match self.op.cells() {
            None => x.to_vec(),
            Some(c) => c.layout.patch_average(&self.patches, x),
        }
    }
}

/// What the directional operator was built with, in the JSON of `solve`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DirectionalJson {
    /// Number of cells (unknowns).
    pub cells: usize,
    /// Bins per hemisphere M of each binned material (glass: 2M cells).
    pub bins: std::collections::BTreeMap<String, usize>,
    /// Cells of planar mirrors (one per mirror surface and receiving patch).
    pub mirror_cells: usize,
    /// Non-zeros of the cell transport T.
    pub transport_nonzeros: usize,
    /// Seconds to build the cells' K (inside `form_factors`).
    pub build_seconds: f64,
    /// Per cell: owner and total radiance L.
    pub cell_total: Vec<Rgb>,
}

/// Refuses what the patch operator K = R∘T cannot represent: a material
/// with a non-diffuse BSDF on some surface, or an environment light.
/// `solve` and `operator` carry non-diffuse surfaces on the directional
/// operator ([`check_directional_scene`]); crosscheck and calibrate refuse
/// them until the discrete chain for cells exists; a silent diffuse
/// approximation would make every comparison meaningless.
pub fn check_operator_scene(scene: &Scene) -> Result<()> {
    for s in &scene.surfaces {
        let m = &scene.materials[s.material.0 as usize];
        if let Some(b) = &m.bsdf {
            return Err(crate::Error::Scene {
                file: scene.source.clone(),
                field: format!("materials.{}.bsdf", m.name),
                reason: format!(
                    "\"{}\" (on surface `{}`) is not diffuse: the patch operator K = R∘T represents diffuse reflection only, so crosscheck and calibrate refuse it (their discrete chain for direction cells does not exist yet); `solve`, `operator` and `render` support it",
                    b.plugin_name(),
                    s.name
                ),
            });
        }
    }
    check_environment(scene)
}

/// Refuses what the directional operator (docs/directional.md) cannot
/// represent yet: the environment light, and point lights together with a
/// non-diffuse surface (their first-bounce source per cell is not built).
pub fn check_directional_scene(scene: &Scene) -> Result<()> {
    if !crate::operator::directional::all_diffuse(scene) && !scene.point_lights.is_empty() {
        return Err(crate::Error::Scene {
            file: scene.source.clone(),
            field: "point_light".into(),
            reason: "point lights with non-diffuse surfaces: the directional operator has no first-bounce source per direction cell yet; use an emitting quad instead, or only diffuse materials".into(),
        });
    }
    check_environment(scene)
}

fn check_environment(scene: &Scene) -> Result<()> {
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
    prepare_checked(scene, disc, cfg, solver, progress)
}

/// [`prepare`] for `solve` and `operator`: a scene with glossy, plastic,
/// glass or mirror surfaces gets the directional operator over cells
/// (docs/directional.md); `le` and the solution are then per cell, and an
/// all-diffuse scene builds exactly [`prepare`]'s operator.
pub fn prepare_directional(
    scene: &Scene,
    disc: Discretisation,
    cfg: &OperatorConfig,
    solver: Solver,
    progress: bool,
) -> Result<Prepared> {
    check_directional_scene(scene)?;
    prepare_checked(scene, disc, cfg, solver, progress)
}

fn prepare_checked(
    scene: &Scene,
    disc: Discretisation,
    cfg: &OperatorConfig,
    solver: Solver,
    progress: bool,
) -> Result<Prepared> {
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
    let (op, le, direct) = if crate::operator::directional::all_diffuse(scene) {
        let op = Operator::new(t, &patches);
        let le = patches.patches.iter().map(|p| p.emission).collect();
        let direct = crate::operator::point_lights::direct_from_point_lights(
            scene,
            &patches,
            cfg.point_light_samples,
            cfg.seed,
        );
        (op, le, direct)
    } else {
        let c = crate::operator::directional::assemble_cells(scene, &patches, &t, cfg)?;
        check_memory(c.len(), solver, available_memory())?;
        let le = c.layout.emission(scene, &patches);
        let direct = vec![Rgb::ZERO; c.len()];
        (Operator::from_cells(c), le, direct)
    };
    let t_form_factors = t1.elapsed().as_secs_f64();
    let spectral_radius = op.spectral_radius(cfg.spectral_tol, cfg.spectral_max_iterations);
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
    /// Extension: the directional operator (absent for an all-diffuse scene,
    /// whose `bounces` and `total` are the operator's own vectors; with it,
    /// they are each patch's front-hemisphere average of its cells).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub directional: Option<DirectionalJson>,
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
        bounces: report.bounces.iter().map(|b| prep.per_patch(b)).collect(),
        total: prep.per_patch(&report.total),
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
        directional: prep.op.cells().map(|c| DirectionalJson {
            cells: c.len(),
            bins: c.layout.bins_by_material(scene, &prep.patches),
            mirror_cells: c
                .layout
                .owner
                .iter()
                .filter(|o| matches!(o, crate::operator::directional::CellOwner::Mirror { .. }))
                .count(),
            transport_nonzeros: c.t_nonzeros().count(),
            build_seconds: c.seconds,
            cell_total: report.total.clone(),
        }),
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
