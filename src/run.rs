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
/// operator ([`check_directional_scene`]), and so do crosscheck and
/// calibrate in discrete mode (the chain over cells, docs/directional.md
/// (D10)); in continuous mode they refuse them: a silent diffuse
/// approximation would make every comparison meaningless.
pub fn check_operator_scene(scene: &Scene) -> Result<()> {
    for s in &scene.surfaces {
        let m = &scene.materials[s.material.0 as usize];
        if let Some(b) = &m.bsdf {
            return Err(crate::Error::Scene {
                file: scene.source.clone(),
                field: format!("materials.{}.bsdf", m.name),
                reason: format!(
                    "\"{}\" (on surface `{}`) is not diffuse: the patch operator K = R∘T represents diffuse reflection only, so crosscheck and calibrate in continuous mode refuse it (the patch probe has no patch-averaged outgoing radiance to estimate on it, and every bounce from the first on would differ from the binned operator by the bins' discretisation, not by a bug); use --mode discrete, whose chain over direction cells is exact for the directional operator; `solve`, `operator` and `render` support it",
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

/// Refuses a scene with a non-diffuse material for `flag`, which works on
/// diffuse scenes only: `why` says why, `fix` what to do instead.
fn require_all_diffuse(scene: &Scene, flag: &str, why: &str, fix: &str) -> Result<()> {
    if crate::operator::directional::all_diffuse(scene) {
        return Ok(());
    }
    Err(Error::config(
        flag,
        format!(
            "{why}, and {} has a glossy, plastic, glass or mirror material; {fix}",
            scene.source
        ),
    ))
}

/// [`prepare`] with the hierarchical operator (docs/hierarchical.md) in
/// place of the dense T: the same patches as leaves, links refined to
/// `hcfg.eps`. Only diffuse scenes (the directional operator has no
/// hierarchical form). Memory: LU materialises the dense leaf matrix, so it
/// keeps the dense guard; the other solvers are refused only when the
/// elements, or the links while they are refined, outgrow the memory.
pub fn prepare_hierarchical(
    scene: &Scene,
    disc: Discretisation,
    cfg: &OperatorConfig,
    hcfg: &crate::operator::hierarchical::HierarchicalConfig,
    solver: Solver,
    progress: bool,
) -> Result<Prepared> {
    use crate::operator::hierarchical::{assemble_hierarchical, ELEMENT_BYTES};
    require_all_diffuse(
        scene,
        "--operator",
        "hierarchical needs every surface diffuse",
        "use --operator dense (the directional operator)",
    )?;
    check_operator_scene(scene)?;
    let t0 = Instant::now();
    let grids = plan_patches(scene, disc)?;
    let n = planned_count(&grids);
    let available = available_memory();
    let budget = available / 10 * 9;
    if solver == Solver::Lu {
        check_memory(n, solver, available)?;
    } else {
        let need = (n as u128 * 2) * ELEMENT_BYTES as u128;
        if need > budget {
            return Err(Error::refused(format!(
                "{n} patches need {:.1} GiB for the hierarchical elements alone, but only {:.1} GiB is available; use fewer --patches",
                need as f64 / (1u128 << 30) as f64,
                available as f64 / (1u128 << 30) as f64
            )));
        }
    }
    let patches = build_patches(scene, &grids);
    let t_patches = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let h = assemble_hierarchical(scene, &patches, cfg, hcfg, budget, progress)?;
    let op = Operator::from_hierarchical(h, &patches);
    let (le, direct) = patch_sources(scene, &patches, cfg);
    let t_form_factors = t1.elapsed().as_secs_f64();
    let spectral_radius = op.spectral_radius(cfg.spectral_tol, cfg.spectral_max_iterations);
    Ok(Prepared {
        patches,
        op,
        le,
        direct,
        stats: AssemblyStats::default(),
        spectral_radius,
        t_patches,
        t_form_factors,
    })
}

/// The sources of a one-cell-per-patch operator: the emission Le of each
/// patch and the point lights' first-bounce source E₁.
fn patch_sources(scene: &Scene, patches: &PatchSet, cfg: &OperatorConfig) -> (Vec<Rgb>, Vec<Rgb>) {
    let le = patches.patches.iter().map(|p| p.emission).collect();
    let direct = crate::operator::point_lights::direct_from_point_lights(
        scene,
        patches,
        cfg.point_light_samples,
        cfg.seed,
    );
    (le, direct)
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
    prepare_patches(scene, patches, t_patches, cfg, solver, progress)
}

/// [`prepare_directional`] on given patches (an adaptive mesh,
/// src/adaptive.rs): checks memory, builds T (and the cells of a
/// non-diffuse scene), estimates ρ(K). `t_patches` is recorded as the
/// seconds of making them.
pub fn prepare_patches(
    scene: &Scene,
    patches: PatchSet,
    t_patches: f64,
    cfg: &OperatorConfig,
    solver: Solver,
    progress: bool,
) -> Result<Prepared> {
    check_memory(patches.len(), solver, available_memory())?;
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
        let (le, direct) = patch_sources(scene, &patches, cfg);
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
    /// Extension: the directional operator (absent for an all-diffuse scene,
    /// whose `bounces` and `total` are the operator's own vectors; with it,
    /// they are each patch's front-hemisphere average of its cells).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub directional: Option<DirectionalJson>,
    /// Extension: the backend of K, "dense", "cells" or "hierarchical"
    /// (`--operator`).
    pub operator: &'static str,
    /// Extension: the hierarchical operator's ε and counts (absent for the
    /// other backends).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hierarchical: Option<crate::operator::hierarchical::HierarchicalStats>,
    /// Extension: `--adapt`'s rounds and final mesh (docs/contract.md;
    /// absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<crate::adaptive::AdaptiveJson>,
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
            mirror_cells: c.layout.mirror_cells(),
            transport_nonzeros: c.t_nonzeros().count(),
            build_seconds: c.seconds,
            cell_total: report.total.clone(),
        }),
        operator: prep.op.backend(),
        hierarchical: prep.op.hierarchical().map(|h| h.stats),
        adaptive: None,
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

/// The coincident surfaces of `scene` (`Scene::ambiguous_surfaces`): an
/// error naming the first pair unless `allow` (`--allow-coincident`), else
/// one warning line per pair, naming both surfaces.
pub fn coincident_check(scene: &Scene, allow: bool) -> Result<Vec<String>> {
    let pairs = scene.ambiguous_surfaces();
    let name = |s: crate::scene::SurfaceId| &scene.surfaces[s.0 as usize].name;
    let describe = |p: &crate::scene::coincident::CoincidentPair| {
        format!(
            "surfaces `{}` and `{}` are coincident ({:.3e} units² in one plane, fronts {})",
            name(p.a),
            name(p.b),
            p.overlap,
            if p.same_side {
                "on the same side"
            } else {
                "back to back, one of them transmissive"
            }
        )
    };
    let why = "which one a ray meets first is decided by rounding, so results there depend on the renderer (and the operator counts the light they see twice)";
    if let (Some(first), false) = (pairs.first(), allow) {
        let more = match pairs.len() {
            1 => String::new(),
            n => format!(" ({} more pairs)", n - 1),
        };
        return Err(Error::Scene {
            file: scene.source.clone(),
            field: format!("{} / {}", name(first.a), name(first.b)),
            reason: format!("{}{more}: {why}; move one off the other (e.g. by 1e-3), or pass --allow-coincident to run anyway", describe(first)),
        });
    }
    Ok(pairs
        .iter()
        .map(|p| {
            format!(
                "{}: {}: {why}; move one off the other (e.g. by 1e-3)",
                scene.source,
                describe(p)
            )
        })
        .collect())
}

/// The warning for rows of T that sum above 1 + [`ROW_SUM_TOLERANCE`]
/// ([`rows_above_one`]), naming up to five of them, or `None`.
pub fn row_sum_warning(scene: &Scene, prep: &Prepared) -> Option<String> {
    let rows = rows_above_one(&prep.op, ROW_SUM_TOLERANCE);
    if rows.is_empty() {
        return None;
    }
    let surface = |p: usize| &scene.surfaces[prep.patches.patches[p].surface.0 as usize].name;
    let cells = prep.op.cells();
    // Row i is patch i, or with the directional backend cell i (its owner).
    let row = |i: usize| match cells.map(|c| c.layout.owner[i]) {
        None => format!("patch {i} (`{}`)", surface(i)),
        Some(crate::operator::directional::CellOwner::Patch { patch, bin }) => {
            format!("patch {patch} bin {bin} (`{}`)", surface(patch as usize))
        }
        Some(crate::operator::directional::CellOwner::Mirror { surface: m, target }) => format!(
            "mirror `{}` towards patch {target}",
            scene.surfaces[m as usize].name
        ),
    };
    let shown: Vec<String> = rows
        .iter()
        .take(5)
        .map(|&(i, r)| format!("{} {r:.4}", row(i)))
        .collect();
    let why = if prep.op.hierarchical().is_some() {
        "with the hierarchical operator a leaf takes its coarse elements' average of each far link, so a leaf at a corner or edge of a coarse element can sum above 1 (docs/hierarchical.md); a smaller --eps links it more finely"
    } else if cells.is_some() {
        "a cell cannot see more than its measure; where patches nearly touch, the fit that splits each pair's transport among bins cannot reach its targets (docs/directional.md), or surfaces there coincide or overlap, and the results count some light twice"
    } else {
        "a patch cannot see more than its hemisphere, so surfaces there coincide or overlap and the results count some light twice"
    };
    Some(format!(
        "{}: {} rows of T sum above 1 + {ROW_SUM_TOLERANCE} ({}{}); {why}",
        scene.source,
        rows.len(),
        shown.join(", "),
        if rows.len() > 5 { ", …" } else { "" }
    ))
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
    /// `--bins`: direction bins per hemisphere of every non-diffuse
    /// material (docs/directional.md); `None`: from each lobe's width.
    pub bins: Option<usize>,
    /// `--bounces`, `--solver`, `--tol`, `--max-iterations`.
    pub solve: SolveConfig,
    /// `--operator hierarchical --eps E`: the hierarchical operator
    /// (docs/hierarchical.md); `None`: dense (`--operator dense`).
    pub hierarchical: Option<crate::operator::hierarchical::HierarchicalConfig>,
    /// `--adapt TOL` and its settings: adaptive refinement of the patches
    /// (src/adaptive.rs); `None`: the uniform mesh.
    pub adapt: Option<crate::adaptive::AdaptConfig>,
}

impl Default for SolveRequest {
    fn default() -> Self {
        SolveRequest {
            patches: None,
            patch_size: None,
            seed: 1,
            visibility_rays: None,
            exact_occluders: None,
            bins: None,
            solve: SolveConfig::default(),
            hierarchical: None,
            adapt: None,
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
    let mut op_cfg = operator_config(
        req.seed,
        req.visibility_rays,
        req.exact_occluders,
        crate::operator::visibility::VisibilityConfig::default().rays,
    )?;
    op_cfg.directional.bins = req.bins;
    let disc = discretisation(req.patches, req.patch_size, DEFAULT_PATCHES)?;
    if let Some(a) = &req.adapt {
        let (prep, report, json) = solve_adaptive(scene, disc, &op_cfg, &cfg, a, req, progress)?;
        let note = bounces_note(&cfg, &report);
        return Ok(SolveRun {
            prep,
            report,
            json,
            operator_config: op_cfg,
            note,
        });
    }
    let prep = match &req.hierarchical {
        Some(h) => prepare_hierarchical(scene, disc, &op_cfg, h, cfg.solver, progress)?,
        None => prepare_directional(scene, disc, &op_cfg, cfg.solver, progress)?,
    };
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

/// `solve --adapt`: the refinement loop of src/adaptive.rs on the dense
/// operator of an all-diffuse scene, each round built by
/// [`prepare_patches`] and solved with `cfg`; the JSON of the final round
/// with its `adaptive` block. Refuses the hierarchical operator (its
/// quadtree is built from uniform grids, docs/hierarchical.md) and
/// non-diffuse scenes ((A1) gathers diffuse reflection), and a patch budget
/// whose T would not fit in memory.
fn solve_adaptive(
    scene: &Scene,
    disc: Discretisation,
    op_cfg: &OperatorConfig,
    cfg: &SolveConfig,
    a: &crate::adaptive::AdaptConfig,
    req: &SolveRequest,
    progress: bool,
) -> Result<(Prepared, SolveReport, SolveJson)> {
    crate::adaptive::check_config(a)?;
    if req.hierarchical.is_some() {
        return Err(Error::config(
            "--adapt",
            "works with the dense operator only: the hierarchical operator builds its quadtree from the uniform grid of each surface (docs/hierarchical.md); drop --operator hierarchical, or --adapt",
        ));
    }
    require_all_diffuse(
        scene,
        "--adapt",
        "the refinement estimate (docs/equations.md (A1)) gathers diffuse reflection only",
        "use --adapt on all-diffuse scenes",
    )?;
    check_operator_scene(scene)?;
    let t0 = Instant::now();
    let grids = plan_patches(scene, disc)?;
    let n0 = planned_count(&grids);
    if let Some(m) = a.max_patches {
        check_memory(m.max(n0), cfg.solver, available_memory())
            .map_err(|e| Error::config("--adapt-max-patches", format!("{m}: {e}")))?;
    }
    let t_patches = t0.elapsed().as_secs_f64();
    let ((prep, report), adaptive) = crate::adaptive::refine(scene, &grids, a, progress, |mesh| {
        let prep = prepare_patches(scene, mesh, t_patches, op_cfg, cfg.solver, progress)?;
        let report = crate::solve::solve_with_direct(
            &prep.op,
            &prep.le,
            &prep.direct,
            &prep.spectral_radius,
            cfg,
        )?;
        let l = report.total.clone();
        let mesh = prep.patches.clone();
        Ok(((prep, report), l, mesh))
    })?;
    let mut json = solve_json(scene, &prep, &report, cfg, op_cfg);
    json.adaptive = Some(adaptive);
    Ok((prep, report, json))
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
/// (returned) and `--spp`, then [`check_trace`], then the images' memory
/// (`check_render_memory`); each error names its flag.
/// The Python bindings make the same.
pub fn check_render(
    scene: &Scene,
    spp: usize,
    cfg: &crate::trace::TraceConfig,
) -> Result<crate::scene::Camera> {
    let Some(cam) = scene.camera.clone() else {
        let fix = if scene.source.starts_with("builtin:") {
            let with: Vec<&str> = crate::scene::builtin::Builtin::NAMES
                .into_iter()
                .filter(|n| {
                    crate::scene::builtin::Builtin::from_name(n)
                        .and_then(|b| b.build(&[]).ok())
                        .is_some_and(|s| s.camera.is_some())
                })
                .collect();
            format!("the built-ins with a camera are {}; or write a scene file with the same surfaces and a [camera] section (docs/contract.md \"Scene files\")", with.join(", "))
        } else {
            "add a [camera] section to the file (docs/contract.md \"Scene files\")".to_string()
        };
        return Err(Error::config(
            "camera",
            format!(
                "{} has no camera, so there is no view to render; {fix}",
                scene.source
            ),
        ));
    };
    if spp == 0 {
        return Err(Error::config("--spp", "must be at least 1"));
    }
    check_trace(cfg)?;
    crate::trace::render::check_render_memory(
        cam.resolution,
        cfg.max_bounces + 2,
        false,
        crate::platform::available_memory(),
        "camera.resolution",
    )?;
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
