//! e05_mesh_refinement: the continuous path tracer against the operator,
//! bounce by bounce, as the patches of the Cornell box are refined.
//!
//! Research question: the continuous tracer solves the rendering equation,
//! the operator its piecewise-constant discretisation (DESIGN "The
//! bounce-by-bounce cross-check"). Bounces 0 and 1 must agree exactly
//! (emission and albedo are constant per patch, so the operator's K Le is
//! the exact patch average of the direct light): their differences stay at
//! the Monte Carlo level and the χ² test passes at every mesh. Bounces
//! k ≥ 2 differ by the discretisation error — does it fall as the mesh is
//! refined, and at what order p (difference ∝ hᵖ, h ∝ N^(-1/2))?
//!
//! Per level and bounce k = 0..5 it records the noise-debiased relative L2
//! difference (`BounceCheck::rel_diff_debiased`), the Monte Carlo noise
//! level √(Σ stderr² / Σ op²) beside it, the χ² p-value, max |z| and the
//! verdict; per k ≥ 2 the least-squares slope of ln(difference) against
//! ln(h).
//!
//! Outputs in the results folder: `config.json`, `run.json`,
//! `results.csv`, `summary.json`, `refinement.svg` + `.png` (one curve per
//! bounce, log–log).
//!
//! Regenerate: `cargo run --release --example e05_mesh_refinement --
//! [--quick] [--out results/e05_mesh_refinement] [--seed 1]`.

use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::operator::OperatorConfig;
use neumann::patches::Discretisation;
use neumann::plot::{line_chart, Axes, Series};
use neumann::run::prepare;
use neumann::scene::builtin;
use neumann::solve::{bounce_terms_with_direct, Solver};
use neumann::stats::fit::log_log_slope;
use neumann::trace::probe::probe_patches;
use neumann::trace::{Mode, TraceConfig, Tracer};
use neumann::verify::cross_check;
use std::error::Error;

const NAME: &str = "e05_mesh_refinement";

/// The resolved configuration.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Requested patch counts per level (the mesh planner rounds them).
    pub levels: Vec<usize>,
    /// Paths per patch of the continuous probe.
    pub samples: usize,
    /// Bounces compared, k = 0..=bounces.
    pub bounces: usize,
    /// Shadow segments per partly visible pair: the operator must be more
    /// accurate than the tracer it is compared with.
    pub visibility_rays: usize,
    /// Multiplier of `visibility_rays` for pairs with an emitter: those
    /// alone make bounce 1, the exact comparison. Measured 2026-12-12 at 62
    /// patches × 8000 paths: 256 × 16 segments fail bounce 1's χ² (p =
    /// 3e-4, the operator's visibility noise), × 64 pass narrowly (p =
    /// 0.013 against 0.0025), × 256 pass clearly (p = 0.13).
    pub emitter_boost: usize,
    /// Family-wise false-alarm rate of the bounce-0/1 verdict.
    pub alpha: f64,
}

impl Config {
    /// CI setting (~20 s on 2 cores): 50 → 800 patches in 4 levels.
    pub fn quick() -> Self {
        Config {
            levels: vec![50, 126, 317, 800],
            samples: 8000,
            bounces: 5,
            visibility_rays: 256,
            emitter_boost: 256,
            alpha: 0.01,
        }
    }

    /// The full setting (a few minutes): 50 → 3200 patches in 7 levels,
    /// with enough paths that the noise level stays below the bounce-2
    /// difference at the finest mesh (10,000 patches would need ~60,000
    /// paths per patch for that: over 10 minutes on 2 cores).
    pub fn full() -> Self {
        Config {
            levels: vec![50, 100, 200, 400, 800, 1600, 3200],
            samples: 32000,
            ..Config::quick()
        }
    }
}

/// One mesh level.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Level {
    /// Patches built.
    pub n_patches: usize,
    /// h = N^(-1/2) (relative patch size).
    pub h: f64,
    /// Noise-debiased relative L2 difference per bounce k.
    pub rel_diff: Vec<f64>,
    /// Monte Carlo noise level √(Σ stderr² / Σ op²) per bounce k.
    pub noise: Vec<f64>,
    /// χ² p-value per bounce.
    pub p_value: Vec<f64>,
    /// Largest |z| per bounce.
    pub max_abs_z: Vec<f64>,
    /// Bounces 0 and 1 both pass the cross-check.
    pub bounces01_pass: bool,
    /// Seconds: operator assembly, probe.
    pub seconds: [f64; 2],
}

/// The key numbers (what the tests assert), also `summary.json`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Per level, coarsest first.
    pub levels: Vec<Level>,
    /// Fitted order p per bounce k ≥ 2: (k, p), difference ∝ hᵖ.
    pub fitted_order: Vec<(usize, f64)>,
    /// Bounces 0 and 1 pass at every level.
    pub bounces01_pass_everywhere: bool,
}

fn row(n: usize, k: Option<usize>, spp: usize, metric: &str, value: f64) -> Row {
    Row {
        scene: "cornell".into(),
        n_patches: Some(n),
        solver: "continuous_vs_operator".into(),
        bounce: k,
        spp: Some(spp),
        metric: metric.into(),
        value,
        ..Default::default()
    }
}

/// Runs every level and writes the results folder.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn Error>> {
    let cfg = args.setting(Config::quick, Config::full);
    let mut rd = RunDir::create(NAME, args, &cfg)?;
    let scene = builtin::cornell();
    let mut op_cfg = OperatorConfig {
        seed: args.seed,
        ..Default::default()
    };
    op_cfg.visibility.rays = cfg.visibility_rays;
    op_cfg.visibility.emitter_boost = cfg.emitter_boost;
    let checked = [0, 1];
    let mut levels = Vec::new();
    for &n_req in &cfg.levels {
        // Operator bounce terms (point lights: none in the Cornell box).
        let prep = rd.time("operator", || {
            prepare(
                &scene,
                Discretisation::Count(n_req),
                &op_cfg,
                Solver::Neumann,
                false,
            )
        })?;
        let terms = bounce_terms_with_direct(&prep.op, &prep.le, &prep.direct, cfg.bounces);
        let n = prep.patches.len();
        // Continuous probe of the same patches.
        let tracer = Tracer::new(
            &scene,
            &prep.patches,
            TraceConfig {
                mode: Mode::Continuous,
                max_bounces: cfg.bounces,
                seed: args.seed,
                ..Default::default()
            },
        );
        let mc = rd.time("probe", || probe_patches(&tracer, cfg.samples, false));
        let report = cross_check(
            &terms,
            None,
            &mc,
            Mode::Continuous,
            &neumann::verify::VerdictConfig {
                alpha: cfg.alpha,
                ..Default::default()
            },
            &checked,
        );
        // Noise level per bounce, comparable to rel_diff_debiased.
        let noise: Vec<f64> = (0..=cfg.bounces)
            .map(|k| {
                let (mut se2, mut op2) = (0.0, 0.0);
                for (se, op) in mc.stderr.iter().zip(&terms[k]) {
                    for c in 0..3 {
                        let s = se[k][c];
                        if s.is_finite() {
                            se2 += s * s;
                        }
                        op2 += op[c] * op[c];
                    }
                }
                if op2 > 0.0 {
                    (se2 / op2).sqrt()
                } else {
                    0.0
                }
            })
            .collect();
        let level = Level {
            n_patches: n,
            h: (n as f64).powf(-0.5),
            rel_diff: report.bounces.iter().map(|b| b.rel_diff_debiased).collect(),
            noise,
            p_value: report
                .bounces
                .iter()
                .map(|b| b.p_value.unwrap_or(f64::NAN))
                .collect(),
            max_abs_z: report.bounces.iter().map(|b| b.max_abs_z).collect(),
            bounces01_pass: checked.iter().all(|&k| report.bounces[k].pass),
            seconds: [prep.t_form_factors, mc.seconds],
        };
        rd.push(row(n, None, cfg.samples, "h", level.h));
        rd.push(row(
            n,
            None,
            cfg.samples,
            "bounces01_pass",
            level.bounces01_pass as u8 as f64,
        ));
        rd.push(row(
            n,
            None,
            cfg.samples,
            "seconds_operator",
            level.seconds[0],
        ));
        rd.push(row(n, None, cfg.samples, "seconds_probe", level.seconds[1]));
        for b in &report.bounces {
            let k = Some(b.k);
            for (metric, v) in [
                ("rel_diff_debiased", b.rel_diff_debiased),
                ("rel_diff", b.rel_diff),
                ("noise_rel", level.noise[b.k]),
                ("chi2", b.chi2),
                ("dof", b.dof as f64),
                ("p_value", b.p_value.unwrap_or(f64::NAN)),
                ("max_abs_z", b.max_abs_z),
                ("mean_z", b.mean_z),
                ("untestable", b.untestable as f64),
                ("pass", b.pass as u8 as f64),
            ] {
                rd.push(row(n, k, cfg.samples, metric, v));
            }
        }
        levels.push(level);
    }
    // Observed order per bounce k ≥ 2: difference ∝ hᵖ.
    let fitted_order: Vec<(usize, f64)> = (2..=cfg.bounces)
        .map(|k| {
            let pts: Vec<(f64, f64)> = levels.iter().map(|l| (l.h, l.rel_diff[k])).collect();
            (k, log_log_slope(&pts))
        })
        .collect();
    for &(k, p) in &fitted_order {
        let mut r = row(
            levels.last().map_or(0, |l| l.n_patches),
            Some(k),
            cfg.samples,
            "fitted_order",
            p,
        );
        r.n_patches = None;
        rd.push(r);
    }
    let summary = Summary {
        bounces01_pass_everywhere: levels.iter().all(|l| l.bounces01_pass),
        levels,
        fitted_order,
    };
    // One curve per bounce; the noise level of bounce 2 and an order-1 slope
    // as references.
    let mut series: Vec<Series> = (0..=cfg.bounces)
        .map(|k| {
            Series::new(
                format!("bounce {k}"),
                summary
                    .levels
                    .iter()
                    .map(|l| (l.h, l.rel_diff[k]))
                    .collect(),
            )
        })
        .collect();
    series.push(Series::reference(
        "MC noise level, bounce 2",
        summary.levels.iter().map(|l| (l.h, l.noise[2])).collect(),
    ));
    if let Some(first) = summary.levels.first() {
        let d0 = first.rel_diff[2];
        series.push(Series::reference(
            "∝ h (order 1)",
            summary
                .levels
                .iter()
                .map(|l| (l.h, d0 * l.h / first.h))
                .collect(),
        ));
    }
    line_chart(
        &rd.dir.join("refinement"),
        &Axes {
            title: "Cornell box: continuous tracer vs operator per bounce".into(),
            x_label: "h = N^(-1/2)".into(),
            y_label: "relative L2 difference (noise-debiased)".into(),
            log_x: true,
            log_y: true,
        },
        &series,
    )?;
    neumann::output::write_json(&rd.dir.join("summary.json"), &summary)?;
    rd.finish()?;
    Ok(summary)
}

fn print_summary(s: &Summary) {
    println!("noise-debiased relative L2 difference, continuous tracer vs operator");
    print!("{:>7} {:>7}", "N", "h");
    let nb = s.levels.first().map_or(0, |l| l.rel_diff.len());
    for k in 0..nb {
        print!(" {:>10}", format!("k={k}"));
    }
    println!(" {:>11} {:>10} {:>8}", "noise k=2", "k≤1 pass", "probe s");
    for l in &s.levels {
        print!("{:>7} {:>7.4}", l.n_patches, l.h);
        for d in &l.rel_diff {
            print!(" {d:>10.3e}");
        }
        println!(
            " {:>11.3e} {:>10} {:>8.1}",
            l.noise[2], l.bounces01_pass, l.seconds[1]
        );
    }
    for (k, p) in &s.fitted_order {
        println!("bounce {k}: fitted order p = {p:.2} (difference ∝ h^p)");
    }
    println!(
        "bounces 0 and 1 pass at every level: {}",
        s.bounces01_pass_everywhere
    );
}

fn main() {
    neumann::experiment::main_with(NAME, run, |s| {
        print_summary(s);
    });
}
