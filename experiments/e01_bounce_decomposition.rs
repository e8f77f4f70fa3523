//! e01_bounce_decomposition — what does each bounce contribute?
//!
//! The Cornell box's terms Lₖ = Kᵏ Le for k = 0..8 (…16) and their partial
//! sums Σ_{k≤n} Lₖ, from the operator (camera view of the patch values) and
//! from the path tracer (continuous mode, per-bounce bins) side by side as
//! one contact sheet, with each bounce's share of the energy. Any scene with
//! a camera: `--scene FILE|NAME` (default the Cornell box).
//!
//! Writes results/e01_bounce_decomposition/: config.json, run.json,
//! results.csv (metrics `energy_share` for solver `operator` and
//! `path_tracer`, `partial_sum_error` for the operator), summary.json,
//! contact_sheet.png, energy_share.{svg,png}, operator_bounce_K.exr and
//! path_tracer_bounce_K.exr. Regenerate: `cargo run --release --example
//! e01_bounce_decomposition -- [--quick]`.

use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::output::ExrMeta;
use neumann::plot::{line_chart, Axes, Series};
use neumann::report::{bounce_decomposition, write_contact_sheet, DecompositionConfig};

/// The key numbers.
#[derive(Debug, serde::Serialize)]
pub struct Summary {
    /// Share of the energy per bounce, operator.
    pub operator_share: Vec<f64>,
    /// Share per bounce, path tracer.
    pub path_tracer_share: Vec<f64>,
    /// ‖Sₙ − L‖/‖L‖ per n.
    pub partial_sum_error: Vec<f64>,
    /// ρ(K).
    pub spectral_radius: f64,
    /// Patches.
    pub patches: usize,
}

/// Runs the experiment.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let mut cfg = args.setting(DecompositionConfig::quick, DecompositionConfig::full);
    cfg.seed = args.seed;
    let mut dir = RunDir::create("e01_bounce_decomposition", args, &cfg)?;
    // `--scene S` decomposes any scene with a camera.
    let scene_name = args.scene_or("cornell");
    let scene = neumann::scene::load_scene(&scene_name, &[], false)?;
    let d = dir.time("decomposition", || {
        bounce_decomposition(&scene, &cfg, false)
    })?;
    let rows: Vec<usize> = (0..=8.min(cfg.max_bounce))
        .chain((cfg.max_bounce > 8).then_some(cfg.max_bounce))
        .collect();
    let out = dir.dir.clone();
    let n_patches = d.prep.patches.len();
    let op_meta = ExrMeta::operator(
        &scene,
        &cfg.operator_config(),
        cfg.solve_config().solver,
        cfg.max_bounce,
    )
    .with("patches", n_patches);
    let pt_meta = ExrMeta::traced(&scene, &cfg.trace_config(), cfg.spp).with("patches", n_patches);
    dir.time("images", || -> neumann::Result<()> {
        write_contact_sheet(&out.join("contact_sheet.png"), &d, &rows)?;
        for k in 0..d.op_terms.len() {
            neumann::output::write_exr(
                &out.join(format!("operator_bounce_{k}.exr")),
                &d.op_terms[k],
                &op_meta.bounce(k),
            )?;
            neumann::output::write_exr(
                &out.join(format!("path_tracer_bounce_{k}.exr")),
                &d.pt_terms[k],
                &pt_meta.bounce(k),
            )?;
        }
        Ok(())
    })?;
    let n = d.prep.patches.len();
    for (method, shares) in [("operator", &d.op_share), ("path_tracer", &d.pt_share)] {
        for (k, &v) in shares.iter().enumerate() {
            dir.push(Row {
                scene: scene_name.clone(),
                n_patches: Some(n),
                solver: method.into(),
                bounce: Some(k),
                spp: (method == "path_tracer").then_some(cfg.spp),
                metric: "energy_share".into(),
                value: v,
                ..Default::default()
            });
        }
    }
    for (k, &e) in d.partial_sum_error.iter().enumerate() {
        dir.push(Row {
            scene: scene_name.clone(),
            n_patches: Some(n),
            solver: "operator".into(),
            bounce: Some(k),
            metric: "partial_sum_error".into(),
            value: e,
            ..Default::default()
        });
    }
    let pts = |v: &[f64]| {
        v.iter()
            .enumerate()
            .map(|(k, &x)| (k as f64, x))
            .collect::<Vec<_>>()
    };
    line_chart(
        &dir.dir.join("energy_share"),
        &Axes {
            title: format!("{scene_name}: share of the energy per bounce"),
            x_label: "bounce k".into(),
            y_label: "share".into(),
            log_x: false,
            log_y: true,
        },
        &[
            Series::new("operator (power)", pts(&d.op_share)),
            Series::new("path tracer (image mean)", pts(&d.pt_share)),
            Series::new("operator ‖Sₙ − L‖/‖L‖", pts(&d.partial_sum_error)),
        ],
    )?;
    let summary = Summary {
        operator_share: d.op_share.clone(),
        path_tracer_share: d.pt_share.clone(),
        partial_sum_error: d.partial_sum_error.clone(),
        spectral_radius: d.spectral_radius,
        patches: n,
    };
    neumann::output::write_json(&dir.dir.join("summary.json"), &summary)?;
    dir.finish()?;
    Ok(summary)
}

fn main() {
    neumann::experiment::main_with("e01_bounce_decomposition", run, |s| {
        println!(
            "{:>3} {:>12} {:>12} {:>12}",
            "k", "operator", "path tracer", "‖Sₖ−L‖/‖L‖"
        );
        for k in 0..s.operator_share.len() {
            println!(
                "{k:>3} {:>11.4}% {:>11.4}% {:>12.3e}",
                100.0 * s.operator_share[k],
                100.0 * s.path_tracer_share[k],
                s.partial_sum_error[k]
            );
        }
    });
}
