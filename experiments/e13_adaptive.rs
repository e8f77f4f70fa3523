//! e13_adaptive — does adaptive refinement pay at equal element count?
//!
//! The Cornell box. A coarse uniform mesh of N₀ patches is the base; the
//! reference is the base split `ref_levels` times (4^ref_levels · N₀
//! patches, uniform). Against it, by the area-weighted relative L2 of the
//! piecewise-constant total radiance evaluated on the reference's patches
//! (each reference patch lies in exactly one patch of every mesh compared,
//! since all are sub-trees of the reference's nested family):
//!
//! - uniform: the base split 0, 1, …, ref_levels − 1 times;
//! - adaptive: `solve --adapt 0` from the base with the patch budget N
//!   (counts between N₀ and the finest uniform one), at most
//!   ref_levels − 1 splits deep, `rounds` refinement steps — so at the
//!   budget of a uniform mesh it has at most that mesh's patches.
//!
//! Writes results/e13_adaptive/: config.json, run.json, results.csv
//! (metrics `error`, `estimate`), summary.json, error_vs_patches (.svg,
//! .png). Regenerate: `cargo run --release --example e13_adaptive --
//! [--quick]`.

use neumann::adaptive::{refine, refine_uniformly, AdaptConfig};
use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::patches::{plan_patches, CellAddress, Discretisation, PatchSet};
use neumann::plot::{line_chart, Axes, Series};
use neumann::radiance::Rgb;
use neumann::run::prepare_patches;
use neumann::solve::{solve, SolveConfig, Solver};
use std::collections::HashMap;

/// The settings.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Patches asked for the base mesh.
    pub base_patches: usize,
    /// Splits of the base that make the reference.
    pub ref_levels: u32,
    /// Adaptive patch budgets, as multiples of the base count.
    pub budgets: Vec<f64>,
    /// Refinement steps of each adaptive run.
    pub rounds: usize,
}

/// One mesh compared with the reference.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Point {
    /// "uniform" or "adaptive".
    pub mesh: String,
    /// Patches.
    pub n: usize,
    /// Area-weighted relative L2 of the total radiance against the reference.
    pub error: f64,
    /// The final round's √(Σ eᵢ²) (adaptive; docs/equations.md (A3)).
    pub estimate: Option<f64>,
    /// Deepest split below the base.
    pub max_depth: u8,
}

/// The key numbers.
#[derive(Debug, serde::Serialize)]
pub struct Summary {
    /// Base and reference patch counts.
    pub base_patches: usize,
    /// Patches of the reference.
    pub reference_patches: usize,
    /// Every mesh.
    pub points: Vec<Point>,
    /// At the budget of each uniform mesh finer than the base:
    /// (uniform N, uniform error, adaptive N, adaptive error).
    pub equal_count: Vec<(usize, f64, usize, f64)>,
}

/// Builds T on `mesh` and solves it (Neumann series to the default tol).
fn solve_mesh(
    scene: &neumann::scene::Scene,
    mesh: PatchSet,
    op_cfg: &neumann::operator::OperatorConfig,
) -> neumann::Result<(Vec<Rgb>, PatchSet)> {
    let cfg = SolveConfig {
        solver: Solver::Neumann,
        ..Default::default()
    };
    let p = prepare_patches(scene, mesh, 0.0, op_cfg, cfg.solver, false)?;
    let r = solve(&p.op, &p.le, &p.spectral_radius, &cfg)?;
    Ok((r.total, p.patches))
}

/// ‖x − ref‖/‖ref‖ (area-weighted L2 on the reference's patches), x the
/// piecewise-constant solution on `mesh`: each reference cell takes the
/// value of the mesh patch that contains it (its ancestor in `mesh`).
fn error_against(mesh: &PatchSet, x: &[Rgb], reference: &PatchSet, r: &[Rgb]) -> f64 {
    let cells = neumann::adaptive::cells(mesh);
    let index: HashMap<CellAddress, usize> =
        cells.iter().enumerate().map(|(i, c)| (*c, i)).collect();
    let on_ref: Vec<Rgb> = neumann::adaptive::cells(reference)
        .iter()
        .map(|c| {
            let g = reference.grids[c.surface as usize];
            let i = (0..=c.depth)
                .rev()
                .find_map(|d| index.get(&c.ancestor(d, g)))
                .expect("the meshes are nested: every reference cell has an ancestor in the mesh");
            x[*i]
        })
        .collect();
    let areas: Vec<f64> = reference.patches.iter().map(|p| p.area).collect();
    neumann::stats::norms::rel_area_diff(&areas, &on_ref, r)
}

pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let cfg = args.setting(
        || Config {
            base_patches: 30,
            ref_levels: 3,
            budgets: vec![2.0, 4.0, 8.0],
            rounds: 3,
        },
        || Config {
            base_patches: 30,
            ref_levels: 4,
            budgets: vec![2.0, 4.0, 8.0, 16.0, 32.0],
            rounds: 4,
        },
    );
    let mut dir = RunDir::create("e13_adaptive", args, &cfg)?;
    let scene = neumann::scene::builtin::cornell();
    let op_cfg = neumann::operator::OperatorConfig {
        seed: args.seed,
        ..Default::default()
    };
    let grids = plan_patches(&scene, Discretisation::Count(cfg.base_patches))?;
    let base = neumann::adaptive::initial_mesh(&scene, &grids);
    let n0 = base.len();
    let (ref_total, reference) = dir.time("reference", || {
        solve_mesh(
            &scene,
            refine_uniformly(&scene, &base, cfg.ref_levels),
            &op_cfg,
        )
    })?;
    let mut points = Vec::new();
    for l in 0..cfg.ref_levels {
        let (x, mesh) = dir.time(&format!("uniform level {l}"), || {
            solve_mesh(&scene, refine_uniformly(&scene, &base, l), &op_cfg)
        })?;
        points.push(Point {
            mesh: "uniform".into(),
            n: mesh.len(),
            error: error_against(&mesh, &x, &reference, &ref_total),
            estimate: None,
            max_depth: l as u8,
        });
    }
    for &b in &cfg.budgets {
        let budget = (b * n0 as f64).round() as usize;
        let a = AdaptConfig {
            tol: 0.0,
            max_patches: Some(budget),
            rounds: cfg.rounds,
            max_depth: (cfg.ref_levels - 1) as u8,
        };
        let ((x, mesh), json) = dir.time(&format!("adaptive {budget}"), || {
            refine(&scene, &grids, &a, false, |m| {
                let (x, mesh) = solve_mesh(&scene, m, &op_cfg)?;
                Ok(((x.clone(), mesh.clone()), x, mesh))
            })
        })?;
        points.push(Point {
            mesh: "adaptive".into(),
            n: mesh.len(),
            error: error_against(&mesh, &x, &reference, &ref_total),
            estimate: json.rounds.last().map(|r| r.estimate_total),
            max_depth: json.patch_depth.iter().copied().max().unwrap_or(0),
        });
    }
    // Equal count: the adaptive run whose budget was a uniform mesh's count.
    let mut equal_count = Vec::new();
    let adaptive: Vec<(usize, &Point)> = cfg
        .budgets
        .iter()
        .map(|b| (b * n0 as f64).round() as usize)
        .zip(points.iter().filter(|p| p.mesh == "adaptive"))
        .collect();
    for u in points.iter().filter(|p| p.mesh == "uniform" && p.n > n0) {
        if let Some((_, a)) = adaptive.iter().find(|(budget, _)| *budget == u.n) {
            equal_count.push((u.n, u.error, a.n, a.error));
        }
    }
    for p in &points {
        for (metric, v) in [("error", Some(p.error)), ("estimate", p.estimate)] {
            if let Some(value) = v {
                dir.push(Row {
                    scene: "cornell".into(),
                    n_patches: Some(p.n),
                    solver: p.mesh.clone(),
                    metric: metric.into(),
                    value,
                    ..Default::default()
                });
            }
        }
    }
    let series = |m: &str| {
        Series::new(
            m,
            points
                .iter()
                .filter(|p| p.mesh == m)
                .map(|p| (p.n as f64, p.error))
                .collect(),
        )
    };
    let estimate = Series::reference(
        "adaptive: its estimate √Σeᵢ² (A3)",
        points
            .iter()
            .filter_map(|p| p.estimate.map(|e| (p.n as f64, e)))
            .collect(),
    );
    line_chart(
        &dir.dir.join("error_vs_patches"),
        &Axes {
            title: format!(
                "Cornell box: total radiance against uniform {} patches",
                reference.len()
            ),
            x_label: "patches N".into(),
            y_label: "area-weighted relative L2 error".into(),
            log_x: true,
            log_y: true,
        },
        &[series("uniform"), series("adaptive"), estimate],
    )?;
    let summary = Summary {
        base_patches: n0,
        reference_patches: reference.len(),
        points,
        equal_count,
    };
    neumann::output::write_json(&dir.dir.join("summary.json"), &summary)?;
    dir.finish()?;
    Ok(summary)
}

fn main() {
    neumann::experiment::main_with("e13_adaptive", run, |s| {
        println!(
            "base {} patches, reference {} (uniform)",
            s.base_patches, s.reference_patches
        );
        println!(
            "{:>9} {:>7} {:>10} {:>10} {:>6}",
            "mesh", "N", "error", "estimate", "depth"
        );
        for p in &s.points {
            println!(
                "{:>9} {:>7} {:>10.3e} {:>10} {:>6}",
                p.mesh,
                p.n,
                p.error,
                p.estimate.map_or("-".into(), |e| format!("{e:.3e}")),
                p.max_depth
            );
        }
        for (nu, eu, na, ea) in &s.equal_count {
            println!(
                "equal count: uniform {nu} patches {eu:.3e}, adaptive {na} patches {ea:.3e} (ratio {:.3})",
                ea / eu
            );
        }
    });
}
