//! e10_directional — how fine must the direction bins be?
//!
//! On the glossy Cornell box (`scenes/cornell_materials.toml`: rough gold,
//! glass, smooth plastic floor, silver mirror) the directional operator
//! (docs/directional.md) is built at M = 1, 4, 9, … bins per hemisphere and
//! its bounce terms Lₖ (per patch, the front-hemisphere average (D8)) are
//! compared with the continuous path tracer's patch probe, bounce by bounce:
//! the relative area-weighted L2 error per bounce against M and against the
//! build time, with the observed order (log–log slope in M), the bounce
//! decomposition of the operator beside the tracer's, and the error per
//! material group at the finest M — where the method fails (glass, the
//! plastic's delta coat, a very smooth gold variant, α = 0.05) measured.
//! The tracer's own noise is reported as the floor below which no error is
//! resolved.
//!
//! Writes results/e10_directional/: config.json, run.json, results.csv
//! (metrics `rel_error`, `noise_floor`, `build_s`, `energy_share`,
//! `group_error`), summary.json, error_vs_bins.{svg,png},
//! error_vs_time.{svg,png}, shares.{svg,png}. Regenerate:
//! `cargo run --release --example e10_directional -- [--quick]`.

use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::operator::OperatorConfig;
use neumann::patches::{Discretisation, PatchSet};
use neumann::plot::{line_chart, Axes, Series};
use neumann::radiance::Rgb;
use neumann::run::prepare_directional;
use neumann::scene::{load_scene, Scene};
use neumann::solve::{bounce_terms, Solver};
use neumann::stats::fit::log_log_slope;
use neumann::trace::{Mode, TraceConfig, Tracer};
use std::collections::BTreeMap;

/// Resolved configuration (written to `config.json`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Approximate patch count.
    pub patches: usize,
    /// Bins per hemisphere M (squares).
    pub bins: Vec<usize>,
    /// Probe samples per patch of the continuous tracer.
    pub samples: usize,
    /// Bounces compared, k = 0..=K.
    pub max_bounces: usize,
    /// The scene, relative to the repository root.
    pub scene: String,
}

impl Config {
    /// CI setting: 60 patches, M up to 16, 256 samples per patch.
    pub fn quick() -> Self {
        Config {
            patches: 60,
            bins: vec![1, 4, 9, 16],
            samples: 256,
            max_bounces: 4,
            scene: "scenes/cornell_materials.toml".into(),
        }
    }

    /// Full setting: 200 patches, M up to 64, 8192 samples per patch.
    pub fn full() -> Self {
        Config {
            patches: 200,
            bins: vec![1, 4, 9, 16, 36, 64],
            samples: 8192,
            ..Config::quick()
        }
    }
}

/// One operator build and its errors.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Level {
    /// M.
    pub bins: usize,
    /// Cells (unknowns).
    pub cells: usize,
    /// Seconds to build patches, form factors and cells.
    pub build_s: f64,
    /// Relative area-weighted L2 error per bounce against the tracer.
    pub rel_error: Vec<f64>,
    /// Operator energy share per bounce (Σ A·luminance).
    pub share: Vec<f64>,
    /// Error of bounces 1..=K together per material group.
    pub group_error: BTreeMap<String, f64>,
    /// Error of bounce 1 alone per material group.
    pub group_error_1: BTreeMap<String, f64>,
}

/// The key numbers.
#[derive(Debug, serde::Serialize)]
pub struct Summary {
    /// Per M.
    pub levels: Vec<Level>,
    /// The tracer's noise floor per bounce (relative area-weighted L2 of
    /// its standard errors).
    pub noise_floor: Vec<f64>,
    /// Tracer energy share per bounce.
    pub tracer_share: Vec<f64>,
    /// Observed order per bounce: slope of log error against log M.
    pub slope: Vec<f64>,
    /// The smooth-gold variant (α = 0.05) at the finest M: group errors.
    pub smooth_gold: BTreeMap<String, f64>,
}

fn lum(v: Rgb) -> f64 {
    v.luminance()
}

/// Relative area-weighted L2 of (a − b) over the patches in `sel`.
fn rel_l2(patches: &PatchSet, a: &[Rgb], b: &[Rgb], sel: &dyn Fn(usize) -> bool) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (i, p) in patches.patches.iter().enumerate() {
        if sel(i) {
            num += p.area * (lum(a[i]) - lum(b[i])).powi(2);
            den += p.area * lum(b[i]).powi(2);
        }
    }
    if den > 0.0 {
        (num / den).sqrt()
    } else {
        0.0
    }
}

fn shares(patches: &PatchSet, terms: &[Vec<Rgb>]) -> Vec<f64> {
    let e: Vec<f64> = terms
        .iter()
        .map(|t| {
            patches
                .patches
                .iter()
                .zip(t)
                .map(|(p, v)| p.area * lum(*v))
                .sum()
        })
        .collect();
    let total: f64 = e.iter().sum::<f64>().max(1e-300);
    e.iter().map(|x| x / total).collect()
}

/// Operator terms per patch, cells, build seconds, patches.
type OperatorRun = (Vec<Vec<Rgb>>, usize, f64, PatchSet);

/// Operator terms per patch at M bins, and the build time.
fn operator_terms(
    scene: &Scene,
    cfg: &Config,
    bins: usize,
) -> Result<OperatorRun, Box<dyn std::error::Error>> {
    let mut op_cfg = OperatorConfig::default();
    op_cfg.directional.bins = Some(bins);
    let t = std::time::Instant::now();
    let prep = prepare_directional(
        scene,
        Discretisation::Count(cfg.patches),
        &op_cfg,
        Solver::Neumann,
        false,
    )?;
    let build = t.elapsed().as_secs_f64();
    let terms = bounce_terms(&prep.op, &prep.le, cfg.max_bounces);
    let per = terms.iter().map(|t| prep.per_patch(t)).collect();
    Ok((per, prep.op.len(), build, prep.patches))
}

/// Material group of each patch.
fn groups(scene: &Scene, patches: &PatchSet) -> Vec<String> {
    patches
        .patches
        .iter()
        .map(|p| scene.material_of(p.surface).name.clone())
        .collect()
}

/// The continuous tracer's patch-averaged outgoing radiance per bounce:
/// uniform points on each patch and directions ∝ cos θ over its front
/// hemisphere, each traced as a camera path arriving from that direction
/// (`Tracer::trace_path` with `wi`), so a glossy patch is averaged over its
/// outgoing directions exactly as the operator's (D8). Mean and standard
/// error per patch and bounce.
fn probe(
    scene: &Scene,
    patches: &PatchSet,
    cfg: &Config,
    seed: u64,
) -> (Vec<Vec<Rgb>>, Vec<Vec<Rgb>>) {
    use neumann::sampling::{sample_cosine_hemisphere, Pcg32, RandomStream};
    use neumann::stats::moments::Moments3;
    use rayon::prelude::*;
    let trace = TraceConfig {
        mode: Mode::Continuous,
        max_bounces: cfg.max_bounces,
        seed,
        ..TraceConfig::default()
    };
    let tracer = Tracer::new(scene, patches, trace);
    let nb = cfg.max_bounces + 2;
    let per: Vec<(Vec<Rgb>, Vec<Rgb>)> = (0..patches.len())
        .into_par_iter()
        .map(|i| {
            let mut acc = vec![Moments3::default(); nb];
            let mut bins = vec![Rgb::ZERO; nb];
            let mut stats = neumann::trace::PathStats::default();
            for s in 0..cfg.samples {
                let mut rng = Pcg32::for_item(seed, i as u64, s as u64);
                bins.iter_mut().for_each(|b| *b = Rgb::ZERO);
                let v =
                    tracer.uniform_point_on_patch(neumann::patches::PatchId(i as u32), &mut rng);
                let (u1, u2) = (rng.next_f64(), rng.next_f64());
                let wi = sample_cosine_hemisphere(v.n, u1, u2);
                tracer.trace_path(v, Some(wi), &mut rng, &mut bins, &mut stats);
                for (a, b) in acc.iter_mut().zip(&bins) {
                    a.push(*b);
                }
            }
            let sum: Vec<_> = acc.iter().map(Moments3::summary).collect();
            (
                sum.iter().map(|m| m.mean).collect(),
                sum.iter().map(|m| m.stderr()).collect(),
            )
        })
        .collect();
    // [patch][k] → [k][patch].
    type MeanErr = (Vec<Rgb>, Vec<Rgb>);
    let t = |f: &dyn Fn(&MeanErr) -> &Vec<Rgb>| {
        (0..=cfg.max_bounces)
            .map(|k| per.iter().map(|p| f(p)[k]).collect())
            .collect()
    };
    (t(&|p| &p.0), t(&|p| &p.1))
}

fn group_errors(
    names: &[String],
    patches: &PatchSet,
    op: &[Vec<Rgb>],
    pt: &[Vec<Rgb>],
    ks: std::ops::Range<usize>,
) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    let sum = |t: &[Vec<Rgb>]| -> Vec<Rgb> {
        (0..patches.len())
            .map(|i| t[ks.clone()].iter().map(|b| b[i]).sum())
            .collect()
    };
    let (a, b) = (sum(op), sum(pt));
    for g in names.iter().collect::<std::collections::BTreeSet<_>>() {
        out.insert(g.clone(), rel_l2(patches, &a, &b, &|i| &names[i] == g));
    }
    out
}

/// Runs the experiment.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let cfg = args.setting(Config::quick, Config::full);
    let mut dir = RunDir::create("e10_directional", args, &cfg)?;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = root.join(&cfg.scene);
    let scene = load_scene(path.to_str().expect("a UTF-8 path"), &[], false)?;
    let (_, _, _, patches) = operator_terms(&scene, &cfg, 1)?;
    let (pt, se) = dir.time("probe", || probe(&scene, &patches, &cfg, args.seed));
    let all = |_: usize| true;
    let zero: Vec<Rgb> = vec![Rgb::ZERO; patches.len()];
    let norm = |x: &[Rgb]| -> f64 {
        patches
            .patches
            .iter()
            .zip(x)
            .map(|(p, v)| p.area * lum(*v).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let _ = &zero;
    let noise_floor: Vec<f64> = (0..=cfg.max_bounces)
        .map(|k| norm(&se[k]) / norm(&pt[k]).max(1e-300))
        .collect();
    let names = groups(&scene, &patches);
    let mut levels = Vec::new();
    for &m in &cfg.bins {
        let (op, cells, build_s, _) = dir.time(&format!("operator_M{m}"), || {
            operator_terms(&scene, &cfg, m)
        })?;
        let rel_error = (0..=cfg.max_bounces)
            .map(|k| rel_l2(&patches, &op[k], &pt[k], &all))
            .collect();
        levels.push(Level {
            bins: m,
            cells,
            build_s,
            rel_error,
            share: shares(&patches, &op),
            group_error: group_errors(&names, &patches, &op, &pt, 1..cfg.max_bounces + 1),
            group_error_1: group_errors(&names, &patches, &op, &pt, 1..2),
        });
    }
    let slope = (0..=cfg.max_bounces)
        .map(|k| {
            log_log_slope(
                &levels
                    .iter()
                    .map(|l| (l.bins as f64, l.rel_error[k]))
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    // Where it fails: a nearly smooth gold (α = 0.05), finest M.
    let text = std::fs::read_to_string(&path)?.replace("alpha = 0.2", "alpha = 0.05");
    let smooth = neumann::scene::file::parse_scene(&text, "smooth gold")?;
    let m_max = *cfg.bins.last().expect("some bins");
    let (op_s, _, _, _) = operator_terms(&smooth, &cfg, m_max)?;
    let (pt_s, _) = probe(&smooth, &patches, &cfg, args.seed);
    let smooth_gold = group_errors(&names, &patches, &op_s, &pt_s, 1..cfg.max_bounces + 1);
    let tracer_share = shares(&patches, &pt);

    // Rows.
    for l in &levels {
        let row = |metric: &str, bounce: Option<usize>, value: f64| Row {
            scene: "cornell_materials".into(),
            n_patches: Some(patches.len()),
            solver: format!("bins={}", l.bins),
            bounce,
            metric: metric.into(),
            value,
            ..Default::default()
        };
        for (k, &e) in l.rel_error.iter().enumerate() {
            dir.push(row("rel_error", Some(k), e));
            dir.push(row("energy_share", Some(k), l.share[k]));
        }
        dir.push(row("build_s", None, l.build_s));
        for (g, &e) in &l.group_error {
            dir.push(Row {
                solver: format!("bins={} {g}", l.bins),
                ..row("group_error", None, e)
            });
        }
    }
    for (k, &f) in noise_floor.iter().enumerate() {
        dir.push(Row {
            scene: "cornell_materials".into(),
            solver: "tracer".into(),
            bounce: Some(k),
            spp: Some(cfg.samples),
            metric: "noise_floor".into(),
            value: f,
            ..Default::default()
        });
        dir.push(Row {
            scene: "cornell_materials".into(),
            solver: "tracer".into(),
            bounce: Some(k),
            spp: Some(cfg.samples),
            metric: "energy_share".into(),
            value: tracer_share[k],
            ..Default::default()
        });
    }

    // Charts.
    let per_bounce = |x: &dyn Fn(&Level) -> f64| -> Vec<Series> {
        (1..=cfg.max_bounces)
            .map(|k| {
                Series::new(
                    format!("bounce {k}"),
                    levels
                        .iter()
                        .map(|l| (x(l), l.rel_error[k].max(1e-12)))
                        .collect(),
                )
            })
            .collect()
    };
    let mut s = per_bounce(&|l| l.bins as f64);
    let floor = noise_floor[2.min(cfg.max_bounces)];
    s.push(Series {
        dashed: true,
        ..Series::new(
            "tracer noise (bounce 2)",
            cfg.bins
                .iter()
                .map(|&m| (m as f64, floor.max(1e-12)))
                .collect(),
        )
    });
    line_chart(
        &dir.dir.join("error_vs_bins"),
        &Axes {
            title: "directional operator vs continuous tracer, per bounce".into(),
            x_label: "bins per hemisphere M".into(),
            y_label: "relative area-weighted L2 error".into(),
            log_x: true,
            log_y: true,
        },
        &s,
    )?;
    line_chart(
        &dir.dir.join("error_vs_time"),
        &Axes {
            title: "error against build time".into(),
            x_label: "build time, s".into(),
            y_label: "relative area-weighted L2 error".into(),
            log_x: true,
            log_y: true,
        },
        &per_bounce(&|l| l.build_s.max(1e-6)),
    )?;
    let last = levels.last().expect("some levels");
    line_chart(
        &dir.dir.join("shares"),
        &Axes {
            title: "bounce decomposition: operator (finest M) and tracer".into(),
            x_label: "bounce k".into(),
            y_label: "share of Σ A·L".into(),
            log_x: false,
            log_y: true,
        },
        &[
            Series::new(
                format!("operator, M = {}", last.bins),
                last.share
                    .iter()
                    .enumerate()
                    .map(|(k, &v)| (k as f64, v.max(1e-12)))
                    .collect(),
            ),
            Series::new(
                "continuous tracer",
                tracer_share
                    .iter()
                    .enumerate()
                    .map(|(k, &v)| (k as f64, v.max(1e-12)))
                    .collect(),
            ),
        ],
    )?;
    let summary = Summary {
        levels,
        noise_floor,
        tracer_share,
        slope,
        smooth_gold,
    };
    neumann::output::write_json(&dir.dir.join("summary.json"), &summary)?;
    dir.finish()?;
    Ok(summary)
}

fn main() {
    neumann::experiment::main_with("e10_directional", run, |s| {
        println!(
            "{:>6} {:>7} {:>9} rel error k = 0..",
            "M", "cells", "build s"
        );
        for l in &s.levels {
            let e: Vec<String> = l.rel_error.iter().map(|e| format!("{e:.4}")).collect();
            println!(
                "{:>6} {:>7} {:>9.2} {}",
                l.bins,
                l.cells,
                l.build_s,
                e.join(" ")
            );
        }
        let f: Vec<String> = s.noise_floor.iter().map(|e| format!("{e:.4}")).collect();
        println!("tracer noise floor: {}", f.join(" "));
        let sl: Vec<String> = s.slope.iter().map(|e| format!("{e:.2}")).collect();
        println!("observed order (slope in M): {}", sl.join(" "));
        println!(
            "error per group at the finest M: {:?}",
            s.levels.last().map(|l| &l.group_error)
        );
        println!(
            "bounce 1 error per group at the finest M: {:?}",
            s.levels.last().map(|l| &l.group_error_1)
        );
        println!("smooth gold (alpha 0.05): {:?}", s.smooth_gold);
    });
}
