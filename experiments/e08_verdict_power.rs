//! e08_verdict_power — how large a fault does the verdict catch?
//!
//! The cross-check of the Cornell box (discrete mode, every bounce exact)
//! against four planted faults of graded size ε, at several sample counts
//! per patch, with R independent seeds each: the detection probability per
//! bounce (that bounce fails) and for the whole check, with Clopper–Pearson
//! 95% intervals, against ε. ε = 0 is the correct tracer: its row is the
//! false-alarm rate, drawn on the same chart.
//!
//! Faults (docs/verdict.md "Power"):
//! - `t_scale`: the operator's T × (1 + ε), so Lₖ × (1 + ε)ᵏ;
//! - `albedo`: the operator's albedo of the red wall × (1 + ε);
//! - `pdf_mix`: the tracer weights cosine directions with (1 − ε) + ε·2cos θ
//!   (the uniform pdf mixed in with weight ε; bias 1 + ε/3 per bounce);
//! - `roulette_at_3`: Russian roulette from event 3 with the continuation
//!   probability q = max(max β, q_min) forgets its 1/q at event 3 only (the
//!   roulette after event 3's light sample), so bounces ≥ 4 are scaled by
//!   about q_min (β is below q_min there): its size is ε = 1 − q_min.
//!
//! The operator side is built once (T does not depend on the seed when
//! visibility is exact, and its sampling noise is part of the false-alarm
//! measurement otherwise); operator-side faults reuse each seed's probe.
//!
//! Writes results/e08_verdict_power/: config.json, run.json, results.csv
//! (metric `detected` per fault, ε, samples, bounce; bounce empty = the
//! whole check), summary.json (detection table, smallest ε detected with
//! probability ≥ 0.9 per fault and bounce at the default samples),
//! power_<fault>.{svg,png}. Needs the `faults` feature:
//! `cargo run --release --features faults --example e08_verdict_power -- [--quick]`.

use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::operator::{assemble_transport, Operator, OperatorConfig};
use neumann::patches::{discretise, Discretisation};
use neumann::plot::{line_chart, Axes, Series};
use neumann::radiance::Rgb;
use neumann::scene::{load_scene, Scene};
use neumann::solve::bounce_terms_with_direct;
use neumann::stats::dist::clopper_pearson;
use neumann::trace::probe::probe_patches;
use neumann::trace::{Fault, Mode, TraceConfig, Tracer};
use neumann::verify::calibrate::calibration_seed;
use neumann::verify::{cross_check, CrossCheckReport, Outcome, VerdictConfig};

/// Operator terms Lₖ per bounce and patch.
type Terms = Vec<Vec<Rgb>>;

/// Settings.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Patches (approximate).
    pub patches: usize,
    /// Bounces compared.
    pub bounces: usize,
    /// Paths per patch, one curve each.
    pub samples: Vec<usize>,
    /// Independent seeds per point.
    pub seeds: usize,
    /// ε of the operator-side faults.
    pub eps_operator: Vec<f64>,
    /// ε of the pdf-mix fault.
    pub eps_pdf: Vec<f64>,
    /// Continuation-probability floors q of the roulette fault (its size is 1 − q).
    pub roulette_q: Vec<f64>,
    /// Shadow segments per partly visible pair.
    pub visibility_rays: usize,
    /// Master seed.
    pub seed: u64,
}

impl Config {
    fn new(quick: bool, seed: u64) -> Self {
        if quick {
            Config {
                patches: 60,
                bounces: 4,
                samples: vec![2000],
                seeds: 4,
                eps_operator: vec![0.0, 0.01, 0.05],
                eps_pdf: vec![0.05, 0.3],
                roulette_q: vec![0.5],
                visibility_rays: 1024,
                seed,
            }
        } else {
            Config {
                patches: 200,
                bounces: 5,
                samples: vec![4000, 32000],
                seeds: 12,
                eps_operator: vec![0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05],
                eps_pdf: vec![0.01, 0.02, 0.05, 0.1],
                roulette_q: vec![0.9, 0.7],
                visibility_rays: 4096,
                seed,
            }
        }
    }
}

/// Detection counts of one (fault, ε, samples) point.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Point {
    /// Fault name.
    pub fault: String,
    /// Its size ε.
    pub eps: f64,
    /// Paths per patch.
    pub samples: usize,
    /// Seeds run.
    pub seeds: usize,
    /// Seeds at which the whole check failed.
    pub detected: usize,
    /// Per bounce k: seeds at which bounce k failed.
    pub detected_per_bounce: Vec<usize>,
}

/// The key numbers.
#[derive(Debug, serde::Serialize)]
pub struct Summary {
    /// Every point.
    pub points: Vec<Point>,
    /// False alarms (ε = 0) per sample count: (samples, false alarms, seeds, ci95).
    pub false_alarms: Vec<(usize, usize, usize, [f64; 2])>,
    /// Smallest ε with detection ≥ 0.9 at the largest sample count, per fault
    /// (null if none of the grid reached it).
    pub smallest_eps_90: Vec<(String, Option<f64>)>,
    /// Same per bounce: (fault, k, ε).
    pub smallest_eps_90_per_bounce: Vec<(String, usize, Option<f64>)>,
    /// Patches.
    pub n_patches: usize,
}

fn tally(fault: &str, eps: f64, samples: usize, reports: &[CrossCheckReport]) -> Point {
    let nb = reports.first().map_or(0, |r| r.bounces.len());
    Point {
        fault: fault.into(),
        eps,
        samples,
        seeds: reports.len(),
        detected: reports
            .iter()
            .filter(|r| r.outcome == Outcome::Fail)
            .count(),
        detected_per_bounce: (0..nb)
            .map(|k| {
                reports
                    .iter()
                    .filter(|r| r.bounces[k].outcome == Outcome::Fail)
                    .count()
            })
            .collect(),
    }
}

/// Runs the experiment.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let cfg = Config::new(args.quick, args.seed);
    let mut dir = RunDir::create("e08_verdict_power", args, &cfg)?;
    let scene: Scene = load_scene("cornell", &[], false)?;
    let patches = discretise(&scene, Discretisation::Count(cfg.patches))?;
    let mut op_cfg = OperatorConfig {
        seed: cfg.seed,
        ..Default::default()
    };
    op_cfg.visibility.rays = cfg.visibility_rays;
    let (t, _) = dir.time("operator", || {
        assemble_transport(&scene, &patches, &op_cfg, false)
    });
    let le: Vec<Rgb> = patches.patches.iter().map(|p| p.emission).collect();
    let direct = vec![Rgb::ZERO; patches.len()];
    let terms_for = |patches: &neumann::patches::PatchSet| {
        let op = Operator::new(t.clone(), patches);
        bounce_terms_with_direct(&op, &le, &direct, cfg.bounces)
    };
    let terms = terms_for(&patches);
    // Operator-side faults: faulted terms, computed once per ε.
    let red = scene
        .surfaces
        .iter()
        .position(|s| s.name == "red_wall")
        .ok_or("the Cornell box has no red_wall")?;
    let t_scaled = |eps: f64| -> Terms {
        terms
            .iter()
            .enumerate()
            .map(|(k, tk)| {
                let f = (1.0 + eps).powi(k as i32);
                tk.iter().map(|v| v.map(|x| x * f)).collect()
            })
            .collect()
    };
    let albedo_scaled = |eps: f64| {
        let mut p = patches.clone();
        for q in &mut p.patches {
            if q.surface.0 as usize == red {
                q.albedo = q.albedo.map(|a| (a * (1.0 + eps)).min(1.0));
            }
        }
        terms_for(&p)
    };
    let op_faults: Vec<(&str, f64, Terms)> = cfg
        .eps_operator
        .iter()
        .flat_map(|&e| [("t_scale", e, t_scaled(e)), ("albedo", e, albedo_scaled(e))])
        .collect();
    let verdict = VerdictConfig::default();
    let checked: Vec<usize> = (0..=cfg.bounces).collect();
    let tracer_cfg = |seed: u64, fault: Option<Fault>| TraceConfig {
        mode: Mode::Discrete,
        max_bounces: cfg.bounces,
        seed,
        fault,
        ..Default::default()
    };
    let mut points = Vec::new();
    let total = cfg.samples.len() * cfg.seeds * (1 + cfg.eps_pdf.len() + cfg.roulette_q.len());
    let bar = neumann::progress::progress_bar(!args.quick, total as u64, "e08 probes");
    for &samples in &cfg.samples {
        let seeds: Vec<u64> = (0..cfg.seeds)
            .map(|j| calibration_seed(cfg.seed, j as u64))
            .collect();
        // Correct tracer: every operator-side fault (ε = 0 is the false-alarm row).
        let mut by_fault: Vec<Vec<CrossCheckReport>> = vec![Vec::new(); op_faults.len()];
        for &s in &seeds {
            let tracer = Tracer::new(&scene, &patches, tracer_cfg(s, None));
            let mc = dir.time("probe", || probe_patches(&tracer, samples, false));
            for (f, (_, _, ft)) in op_faults.iter().enumerate() {
                by_fault[f].push(cross_check(
                    ft,
                    None,
                    &mc,
                    Mode::Discrete,
                    &verdict,
                    &checked,
                ));
            }
            bar.inc(1);
        }
        for ((name, eps, _), reports) in op_faults.iter().zip(&by_fault) {
            points.push(tally(name, *eps, samples, reports));
        }
        // Tracer-side faults.
        let tracer_faults: Vec<(&str, f64, Fault, Option<f64>)> = cfg
            .eps_pdf
            .iter()
            .map(|&e| ("pdf_mix", e, Fault::PdfMix(e), None))
            .chain(cfg.roulette_q.iter().map(|&q| {
                (
                    "roulette_at_3",
                    1.0 - q,
                    Fault::RouletteNoReweightAt(3),
                    Some(q),
                )
            }))
            .collect();
        for (name, eps, fault, q) in tracer_faults {
            let mut reports = Vec::new();
            for &s in &seeds {
                let mut tc = tracer_cfg(s, Some(fault));
                if let Some(q) = q {
                    // Roulette from event 3 with the floor q: forgetting 1/q
                    // there scales bounces ≥ 4 by about q.
                    tc.rr_depth = 3;
                    tc.rr_min_q = q;
                }
                let tracer = Tracer::new(&scene, &patches, tc);
                let mc = dir.time("probe", || probe_patches(&tracer, samples, false));
                reports.push(cross_check(
                    &terms,
                    None,
                    &mc,
                    Mode::Discrete,
                    &verdict,
                    &checked,
                ));
                bar.inc(1);
            }
            points.push(tally(name, eps, samples, &reports));
        }
    }
    bar.finish_and_clear();
    for p in &points {
        let mut row = |bounce: Option<usize>, detected: usize| {
            dir.push(Row {
                scene: "cornell".into(),
                n_patches: Some(patches.len()),
                solver: format!("{}:{}", p.fault, p.eps),
                bounce,
                spp: Some(p.samples),
                metric: "detected".into(),
                value: detected as f64 / p.seeds as f64,
                ..Default::default()
            })
        };
        row(None, p.detected);
        for (k, &d) in p.detected_per_bounce.iter().enumerate() {
            row(Some(k), d);
        }
    }
    let summary = summarise(&cfg, &points, patches.len());
    plot_power(&dir, &cfg, &points, &summary)?;
    neumann::output::write_json(&dir.dir.join("summary.json"), &summary)?;
    dir.finish()?;
    Ok(summary)
}

fn summarise(cfg: &Config, points: &[Point], n_patches: usize) -> Summary {
    let top = *cfg.samples.iter().max().expect("a sample count");
    let false_alarms = cfg
        .samples
        .iter()
        .filter_map(|&s| {
            points
                .iter()
                .find(|p| p.fault == "t_scale" && p.eps == 0.0 && p.samples == s)
                .map(|p| {
                    (
                        s,
                        p.detected,
                        p.seeds,
                        clopper_pearson(p.detected, p.seeds, 0.05),
                    )
                })
        })
        .collect();
    let names = ["t_scale", "albedo", "pdf_mix", "roulette_at_3"];
    let smallest = |name: &str, k: Option<usize>| {
        let mut pts: Vec<&Point> = points
            .iter()
            .filter(|p| p.fault == name && p.samples == top && p.eps > 0.0)
            .collect();
        pts.sort_by(|a, b| a.eps.total_cmp(&b.eps));
        pts.iter()
            .find(|p| {
                let d = k.map_or(p.detected, |k| {
                    p.detected_per_bounce.get(k).copied().unwrap_or(0)
                });
                d as f64 >= 0.9 * p.seeds as f64
            })
            .map(|p| p.eps)
    };
    Summary {
        false_alarms,
        smallest_eps_90: names
            .iter()
            .map(|n| (n.to_string(), smallest(n, None)))
            .collect(),
        smallest_eps_90_per_bounce: names
            .iter()
            .flat_map(|n| (1..=cfg.bounces).map(move |k| (n.to_string(), k, smallest(n, Some(k)))))
            .collect(),
        points: points.to_vec(),
        n_patches,
    }
}

fn plot_power(
    dir: &RunDir,
    cfg: &Config,
    points: &[Point],
    summary: &Summary,
) -> Result<(), Box<dyn std::error::Error>> {
    let top = *cfg.samples.iter().max().expect("a sample count");
    for name in ["t_scale", "albedo", "pdf_mix", "roulette_at_3"] {
        let mut series = Vec::new();
        for &s in &cfg.samples {
            let mut pts: Vec<&Point> = points
                .iter()
                .filter(|p| p.fault == name && p.samples == s && p.eps > 0.0)
                .collect();
            pts.sort_by(|a, b| a.eps.total_cmp(&b.eps));
            if pts.is_empty() {
                continue;
            }
            series.push(Series::new(
                format!("whole check, {s} paths/patch"),
                pts.iter()
                    .map(|p| (p.eps, p.detected as f64 / p.seeds as f64))
                    .collect(),
            ));
            if s == top {
                for k in 1..=cfg.bounces {
                    series.push(Series::new(
                        format!("bounce {k}, {s} paths/patch"),
                        pts.iter()
                            .map(|p| (p.eps, p.detected_per_bounce[k] as f64 / p.seeds as f64))
                            .collect(),
                    ));
                }
            }
        }
        if series.is_empty() {
            continue;
        }
        // The false-alarm rate (ε = 0) and α, as horizontal lines.
        let (lo, hi) = series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
        for (s, fa, n, _) in &summary.false_alarms {
            series.push(Series::reference(
                format!("false alarms, {s} paths/patch ({fa}/{n})"),
                vec![(lo, *fa as f64 / *n as f64), (hi, *fa as f64 / *n as f64)],
            ));
        }
        series.push(Series::reference("90%", vec![(lo, 0.9), (hi, 0.9)]));
        line_chart(
            &dir.dir.join(format!("power_{name}")),
            &Axes {
                title: format!(
                    "cornell, {name}: probability of detection against ε ({} seeds)",
                    cfg.seeds
                ),
                x_label: "fault size ε".into(),
                y_label: "P(detected)".into(),
                log_x: true,
                log_y: false,
            },
            &series,
        )?;
    }
    Ok(())
}

fn main() {
    neumann::experiment::main_with("e08_verdict_power", run, |s| {
        for (samples, fa, n, ci) in &s.false_alarms {
            println!(
                "false alarms at {samples} paths/patch: {fa} of {n} (95% [{:.3}, {:.3}])",
                ci[0], ci[1]
            );
        }
        println!(
            "{:>14} {:>8} {:>8} {:>9}  per bounce",
            "fault", "eps", "samples", "detected"
        );
        for p in &s.points {
            println!(
                "{:>14} {:>8} {:>8} {:>6}/{:<3} {:?}",
                p.fault, p.eps, p.samples, p.detected, p.seeds, p.detected_per_bounce
            );
        }
        for (name, e) in &s.smallest_eps_90 {
            println!("smallest ε detected with ≥ 90%: {name}: {e:?}");
        }
    });
}
