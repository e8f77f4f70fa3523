//! e11_scaling — how the dense and the hierarchical operator grow with N.
//!
//! The Cornell box at N patches (quick: 100…1,000; full: 100…100,000, the
//! dense operator up to 10,000), for each backend: the seconds to build T
//! (dense) or the links (hierarchical, default ε), the bytes of T or of the
//! elements and links, the seconds of the Neumann solve, with log-log fitted
//! exponents; links per element against N at the default ε and at a
//! shrinking ε = ε₀·(N₀/N) (Garmann & Müller: links grow towards N² again);
//! and the error of the per-wall area averages of the total radiance
//! against the finest solution of the run (largest N; the dense one on a
//! tie), against build + solve time, both backends on one chart. Exponents
//! are fitted over all counts and over N ≥ 1000 (the small counts are
//! dominated by fixed costs).
//!
//! Writes results/e11_scaling/: config.json, run.json, results.csv (metrics
//! `build_seconds`, `bytes`, `solve_seconds`, `links_per_element`,
//! `wall_error`), summary.json, time_vs_n, memory_vs_n, links_per_element,
//! error_vs_time (.svg, .png). Regenerate: `cargo run --release --example
//! e11_scaling -- [--quick]`.

use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::operator::hierarchical::{HierarchicalConfig, DEFAULT_EPS};
use neumann::patches::Discretisation;
use neumann::plot::{line_chart, Axes, Series};
use neumann::radiance::Rgb;
use neumann::run::{prepare, prepare_hierarchical, Prepared};
use neumann::solve::{solve, SolveConfig, Solver};

/// The settings.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Patch counts asked for.
    pub counts: Vec<usize>,
    /// The dense operator only up to this count.
    pub dense_max: usize,
    /// ε of the hierarchical operator's fixed-ε series.
    pub eps: f64,
    /// The shrinking series: ε = eps · (counts[0] / N).
    pub shrinking: bool,
}

/// One backend at one N.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Point {
    /// "dense", "hierarchical" or "hierarchical, shrinking ε".
    pub backend: String,
    /// Patches.
    pub n: usize,
    /// ε (hierarchical).
    pub eps: Option<f64>,
    /// Seconds: T or the links.
    pub build_seconds: f64,
    /// Bytes: T (8 N²) or elements and links.
    pub bytes: f64,
    /// Seconds: Neumann solve to 1e-10.
    pub solve_seconds: f64,
    /// Links per element (hierarchical).
    pub links_per_element: Option<f64>,
    /// Per-wall area averages of the total radiance (5 walls × 3 channels).
    pub walls: Vec<f64>,
    /// Largest relative difference of `walls` from the reference.
    pub wall_error: f64,
}

/// The key numbers.
#[derive(Debug, serde::Serialize)]
pub struct Summary {
    /// Every measurement.
    pub points: Vec<Point>,
    /// Fitted log-log exponents (slope of log y on log N): (backend, metric, slope).
    pub exponents: Vec<(String, String, f64)>,
    /// The solution `wall_error` is measured against (backend, N).
    pub reference: String,
}

/// The fitted exponents are given over all counts and over N ≥ this.
const LARGE_N: f64 = 1000.0;

const WALLS: [&str; 5] = ["floor", "ceiling", "back", "green_wall", "red_wall"];

fn wall_means(scene: &neumann::scene::Scene, p: &Prepared, total: &[Rgb]) -> Vec<f64> {
    let mut out = Vec::new();
    for w in WALLS {
        let s = scene
            .surfaces
            .iter()
            .position(|s| s.name == w)
            .expect("a Cornell wall");
        let r = p.patches.of_surface(neumann::scene::SurfaceId(s as u32));
        let area: f64 = r.clone().map(|i| p.patches.patches[i].area).sum();
        let mut sum = Rgb::ZERO;
        for i in r {
            sum += p.patches.patches[i].area * total[i];
        }
        out.extend(sum.iter().map(|x| x / area));
    }
    out
}

/// Least-squares slope of log y on log x.
fn slope(pts: &[(f64, f64)]) -> f64 {
    let l: Vec<(f64, f64)> = pts.iter().map(|&(x, y)| (x.ln(), y.ln())).collect();
    let n = l.len() as f64;
    let (mx, my) = (
        l.iter().map(|p| p.0).sum::<f64>() / n,
        l.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = l.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = l.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        f64::NAN
    }
}

/// Runs the experiment.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let cfg = args.setting(
        || Config {
            counts: vec![100, 300, 1000],
            dense_max: 1000,
            eps: DEFAULT_EPS,
            shrinking: true,
        },
        || Config {
            counts: vec![100, 300, 1000, 3000, 10_000, 30_000, 100_000],
            dense_max: 10_000,
            eps: DEFAULT_EPS,
            shrinking: true,
        },
    );
    let mut dir = RunDir::create("e11_scaling", args, &cfg)?;
    let scene = neumann::scene::builtin::cornell();
    let op_cfg = neumann::operator::OperatorConfig {
        seed: args.seed,
        ..Default::default()
    };
    let solve_cfg = SolveConfig::default();
    let mut points = Vec::new();
    let run_one = |backend: &str, n: usize, eps: Option<f64>| -> neumann::Result<Point> {
        let disc = Discretisation::Count(n);
        let p = match eps {
            None => prepare(&scene, disc, &op_cfg, Solver::Neumann, false)?,
            Some(e) => prepare_hierarchical(
                &scene,
                disc,
                &op_cfg,
                &HierarchicalConfig { eps: e },
                Solver::Neumann,
                false,
            )?,
        };
        let r = solve(&p.op, &p.le, &p.spectral_radius, &solve_cfg)?;
        let n = p.patches.len();
        let (bytes, lpe) = match p.op.hierarchical() {
            Some(h) => (
                h.stats.bytes as f64,
                Some(h.stats.links as f64 / h.stats.elements as f64),
            ),
            None => (8.0 * (n as f64).powi(2), None),
        };
        Ok(Point {
            backend: backend.into(),
            n,
            eps,
            build_seconds: p.t_form_factors,
            bytes,
            solve_seconds: r.seconds,
            links_per_element: lpe,
            walls: wall_means(&scene, &p, &r.total),
            wall_error: 0.0,
        })
    };
    for &n in &cfg.counts {
        if n <= cfg.dense_max {
            points.push(dir.time(&format!("dense {n}"), || run_one("dense", n, None))?);
        }
        points.push(dir.time(&format!("hierarchical {n}"), || {
            run_one("hierarchical", n, Some(cfg.eps))
        })?);
        if cfg.shrinking && n <= cfg.dense_max {
            let e = cfg.eps * cfg.counts[0] as f64 / n as f64;
            points.push(dir.time(&format!("hierarchical shrinking {n}"), || {
                run_one("hierarchical, shrinking ε", n, Some(e))
            })?);
        }
    }
    // The reference is the finest solution of the run (the dense one
    // where a dense and a hierarchical run share the largest N): at the
    // full run's 99,776 hierarchical patches the dense operator at 9,981
    // carries a discretisation error of its own (2.5e-3 per wall), so a
    // dense reference would make the finer solutions look worse.
    let finest = points
        .iter()
        .filter(|p| p.backend != "hierarchical, shrinking ε")
        .max_by_key(|p| (p.n, p.backend == "dense"))
        .expect("a run");
    let (reference, reference_label) = (
        finest.walls.clone(),
        format!("{}, N = {}", finest.backend, finest.n),
    );
    for p in &mut points {
        p.wall_error = p
            .walls
            .iter()
            .zip(&reference)
            .map(|(a, b)| ((a - b) / b).abs())
            .fold(0.0, f64::max);
    }
    let backends = ["dense", "hierarchical", "hierarchical, shrinking ε"];
    let series = |f: &dyn Fn(&Point) -> Option<f64>, which: &[&str]| -> Vec<Series> {
        which
            .iter()
            .map(|b| {
                Series::new(
                    *b,
                    points
                        .iter()
                        .filter(|p| p.backend == *b)
                        .filter_map(|p| f(p).map(|y| (p.n as f64, y)))
                        .collect(),
                )
            })
            .collect()
    };
    let mut exponents = Vec::new();
    for b in backends {
        for (metric, f) in [
            (
                "build_seconds",
                (|p: &Point| p.build_seconds) as fn(&Point) -> f64,
            ),
            ("bytes", |p: &Point| p.bytes),
            ("solve_seconds", |p: &Point| p.solve_seconds),
        ] {
            let pts: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| p.backend == b)
                .map(|p| (p.n as f64, f(p)))
                .collect();
            if pts.len() >= 2 {
                exponents.push((b.to_string(), metric.to_string(), slope(&pts)));
            }
            // The small counts are dominated by fixed costs (the scene's
            // set-up, the emitters' columns); the slope above LARGE_N is
            // the growth that matters.
            let large: Vec<(f64, f64)> = pts.iter().copied().filter(|p| p.0 >= LARGE_N).collect();
            if large.len() >= 2 {
                exponents.push((
                    b.to_string(),
                    format!("{metric}, N ≥ {LARGE_N}"),
                    slope(&large),
                ));
            }
        }
    }
    for p in &points {
        for (metric, v) in [
            ("build_seconds", Some(p.build_seconds)),
            ("bytes", Some(p.bytes)),
            ("solve_seconds", Some(p.solve_seconds)),
            ("links_per_element", p.links_per_element),
            ("wall_error", Some(p.wall_error)),
        ] {
            if let Some(value) = v {
                dir.push(Row {
                    scene: "cornell".into(),
                    n_patches: Some(p.n),
                    solver: p.backend.clone(),
                    metric: metric.into(),
                    value,
                    ..Default::default()
                });
            }
        }
    }
    let fit = |b: &str, m: &str| {
        let get = |m: &str| exponents.iter().find(|e| e.0 == b && e.1 == m).map(|e| e.2);
        match (get(m), get(&format!("{m}, N ≥ {LARGE_N}"))) {
            (Some(all), Some(large)) => format!("{all:.2}; N ≥ 10³: {large:.2}"),
            (Some(all), None) => format!("{all:.2}"),
            _ => "?".into(),
        }
    };
    let log_axes = |title: String, y: &str| Axes {
        title,
        x_label: "patches N".into(),
        y_label: y.into(),
        log_x: true,
        log_y: true,
    };
    let mut time_series = series(&|p| Some(p.build_seconds), &backends[..2]);
    for s in &mut time_series {
        s.label = format!("{} T/links (N^{})", s.label, fit(&s.label, "build_seconds"));
    }
    let mut solve_series = series(&|p| Some(p.solve_seconds), &backends[..2]);
    for s in &mut solve_series {
        s.label = format!("{} solve (N^{})", s.label, fit(&s.label, "solve_seconds"));
    }
    time_series.extend(solve_series);
    line_chart(
        &dir.dir.join("time_vs_n"),
        &log_axes("Cornell box: seconds against N".into(), "seconds"),
        &time_series,
    )?;
    let mut mem = series(&|p| Some(p.bytes), &backends[..2]);
    for s in &mut mem {
        s.label = format!("{} (N^{})", s.label, fit(&s.label, "bytes"));
    }
    line_chart(
        &dir.dir.join("memory_vs_n"),
        &log_axes("Cornell box: bytes of T or of the links".into(), "bytes"),
        &mem,
    )?;
    line_chart(
        &dir.dir.join("links_per_element"),
        &Axes {
            log_y: false,
            ..log_axes(
                format!("links per element (ε = {:e}, and ε·N₀/N)", cfg.eps),
                "links / element",
            )
        },
        &series(&|p| p.links_per_element, &backends[1..]),
    )?;
    let err: Vec<Series> = backends[..2]
        .iter()
        .map(|b| {
            Series::new(
                *b,
                points
                    .iter()
                    .filter(|p| p.backend == *b && p.wall_error > 0.0)
                    .map(|p| (p.build_seconds + p.solve_seconds, p.wall_error))
                    .collect(),
            )
        })
        .collect();
    line_chart(
        &dir.dir.join("error_vs_time"),
        &Axes {
            title: format!("per-wall averages: error against the finest ({reference_label})"),
            x_label: "seconds (build + solve)".into(),
            y_label: "largest relative error".into(),
            log_x: true,
            log_y: true,
        },
        &err,
    )?;
    let summary = Summary {
        points,
        exponents,
        reference: reference_label,
    };
    neumann::output::write_json(&dir.dir.join("summary.json"), &summary)?;
    dir.finish()?;
    Ok(summary)
}

fn main() {
    neumann::experiment::main_with("e11_scaling", run, |s| {
        println!(
            "{:>28} {:>7} {:>10} {:>12} {:>10} {:>8} {:>10}",
            "backend", "N", "build s", "bytes", "solve s", "links/e", "wall err"
        );
        for p in &s.points {
            println!(
                "{:>28} {:>7} {:>10.3} {:>12.3e} {:>10.3} {:>8} {:>10.2e}",
                p.backend,
                p.n,
                p.build_seconds,
                p.bytes,
                p.solve_seconds,
                p.links_per_element
                    .map_or("-".into(), |l| format!("{l:.1}")),
                p.wall_error
            );
        }
        println!("wall err: against {}", s.reference);
        for (b, m, e) in &s.exponents {
            println!("{b} {m}: N^{e:.2}");
        }
    });
}
