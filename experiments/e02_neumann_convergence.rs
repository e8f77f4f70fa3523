//! e02_neumann_convergence — how fast does the Neumann series converge, and
//! does it converge at the rate DESIGN (5) predicts, ‖L − Sₙ‖ ≲ ρ(K)ⁿ⁺¹‖L‖?
//!
//! For the Cornell box and closed furnaces of albedo 0.5, 0.9, 0.99, 0.999,
//! the partial sums Sₙ = Σ_{k≤n} Kᵏ Le are compared with the reference
//! L = the LU solution of (I − K) L = Le (nalgebra, per channel; its own
//! error is ≲ cond(I − K)·1e-16 ≈ 1e-13 at albedo 0.999, far below the
//! 1e-9 the curves go down to). Each curve runs until its error reaches
//! `target_error` or `max_terms` terms (the cap: at albedo 0.999 the series
//! needs ≈ 20 700 terms for 1e-9, so the quick setting stops earlier; the
//! cap and whether it was hit are recorded). Beside each curve the dashed
//! line ρ(K)ⁿ⁺¹, ρ(K) from power iteration with its Collatz–Wielandt
//! bracket. For each furnace the slope of ln(error) against n is fitted by
//! least squares over the geometric part of the curve (errors inside
//! `fit_range`) and compared with ln ρ(K).
//!
//! Also measured: the iterations each solver (Neumann, Jacobi, Gauss–Seidel,
//! Southwell, LU) needs to reach relative residual ‖Le + Kx − x‖/‖Le‖ ≤
//! 1e-3, 1e-6, 1e-9, and the wall time of that solve; and the largest
//! difference of each solver's solution (tolerance `agreement_tol`) from
//! LU, max |x − x_LU| / max |x_LU| over patches and channels.
//!
//! Writes into `results/e02_neumann_convergence/` (or `--out DIR`):
//! `config.json`, `run.json`, `results.csv` (every number below, long
//! format; curves thinned to all n < 64 and then n growing by ≥ 2 %),
//! `summary.json` (the [`Summary`]), and plots `convergence.{svg,png}` (all
//! L2 curves, log–log), `convergence_<scene>.{svg,png}` (L2, L∞ and ρⁿ⁺¹
//! per scene, log y; the dot of an albedo written as p: `furnace-0p9`).
//!
//! Regenerate: `cargo run --release --example e02_neumann_convergence`
//! (add `--quick` for the CI setting, `--out DIR`, `--seed N`).

use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::operator::{Operator, OperatorConfig};
use neumann::output::write_json;
use neumann::patches::Discretisation;
use neumann::plot::{line_chart, Axes, Series};
use neumann::radiance::Rgb;
use neumann::run::{area_norm, prepare};
use neumann::scene::load_scene;
use neumann::solve::{solve, SolveConfig, Solver};
use neumann::stats::fit::ls_slope;
use std::time::Instant;

const NAME: &str = "e02_neumann_convergence";

/// Settings of the experiment.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Patches of the furnace (a cube: 6·m² patches; typical 24–216).
    pub furnace_patches: usize,
    /// Patches of the Cornell box (typical 200–1000).
    pub cornell_patches: usize,
    /// Furnace albedos (each < 1).
    pub albedos: Vec<f64>,
    /// A curve stops when ‖Sₙ − L‖/‖L‖ (area-weighted L2) reaches this.
    pub target_error: f64,
    /// …or after this many terms (the cap; recorded per curve).
    pub max_terms: usize,
    /// Errors inside [lo, hi] form the geometric part used for the slope fit:
    /// below 1e-1 the transient of the non-Perron modes has died out, and
    /// above 1e-10 rounding of the reference (≲ 1e-13) does not matter.
    pub fit_range: [f64; 2],
    /// Residual thresholds of the solver table.
    pub tolerances: Vec<f64>,
    /// Iteration budget of each solver run.
    pub max_iterations: usize,
    /// Residual tolerance of the solves compared with LU.
    pub agreement_tol: f64,
    /// Relative tolerance of the ρ(K) power iteration.
    pub spectral_tol: f64,
}

impl Config {
    /// CI setting: small meshes, 0.999 capped near 1e-6 (a few seconds).
    pub fn quick() -> Self {
        Config {
            furnace_patches: 54,
            cornell_patches: 200,
            max_terms: 15_000,
            ..Config::full()
        }
    }

    /// Figures: finer meshes, every curve to 1e-9 (0.999 needs ≈ 20 700).
    pub fn full() -> Self {
        Config {
            furnace_patches: 216,
            cornell_patches: 982,
            albedos: vec![0.5, 0.9, 0.99, 0.999],
            target_error: 1e-9,
            max_terms: 25_000,
            fit_range: [1e-10, 1e-1],
            tolerances: vec![1e-3, 1e-6, 1e-9],
            max_iterations: 100_000,
            agreement_tol: 1e-12,
            spectral_tol: 1e-10,
        }
    }
}

/// One convergence curve.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Curve {
    /// Scene label (`cornell`, `furnace-0.9`, …).
    pub scene: String,
    /// Furnace albedo (None for the Cornell box).
    pub albedo: Option<f64>,
    /// Patch count.
    pub n_patches: usize,
    /// ρ(K) (largest channel).
    pub spectral_radius: f64,
    /// Its Collatz–Wielandt bracket [lower, upper].
    pub spectral_bracket: [f64; 2],
    /// ln ρ(K): the slope DESIGN (5) predicts.
    pub log_rho: f64,
    /// Least-squares slope of ln(error L2) against n over `fit_range`.
    pub fitted_slope: f64,
    /// |fitted_slope − ln ρ| / |ln ρ|.
    pub slope_rel_diff: f64,
    /// Points in the fit.
    pub fit_points: usize,
    /// Terms summed (largest n).
    pub terms: usize,
    /// True when the curve stopped at `max_terms` before `target_error`.
    pub cap_hit: bool,
    /// Final ‖Sₙ − L‖/‖L‖ (area-weighted L2).
    pub final_error_l2: f64,
    /// Final max |Sₙ − L| / max |L|.
    pub final_error_linf: f64,
    /// Seconds: operator assembly (patches, form factors, ρ).
    pub seconds_operator: f64,
}

/// One entry of the solver table.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SolverRun {
    /// Scene label.
    pub scene: String,
    /// Solver label.
    pub solver: String,
    /// Residual threshold.
    pub tol: f64,
    /// Iterations (terms for Neumann, sweeps for Gauss–Seidel and Southwell
    /// (N shots each), 1 for LU).
    pub iterations: usize,
    /// Whether the threshold was reached within the budget.
    pub converged: bool,
    /// Wall time of the solve, seconds.
    pub seconds: f64,
}

/// One solver's agreement with LU.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Agreement {
    /// Scene label.
    pub scene: String,
    /// Solver label.
    pub solver: String,
    /// max |x − x_LU| / max |x_LU|.
    pub max_rel_diff: f64,
}

/// The key numbers (also `summary.json`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// What L is.
    pub reference: String,
    /// One per scene.
    pub curves: Vec<Curve>,
    /// Solver × threshold × scene.
    pub solver_table: Vec<SolverRun>,
    /// Solver × scene.
    pub agreement: Vec<Agreement>,
    /// Largest max_rel_diff of Neumann, Jacobi and Gauss–Seidel over all scenes.
    pub max_rel_diff_vs_lu: f64,
    /// Plot stems written (without extension).
    pub plots: Vec<String>,
}

/// max |a − b| / max |b| over patches and channels.
fn max_rel_diff(a: &[Rgb], b: &[Rgb]) -> f64 {
    let scale = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let d = a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    d / scale.max(1e-300)
}

/// Errors of Sₙ for n = 0, 1, … (L2, L∞), until `target` or `max_terms`.
fn neumann_curve(op: &Operator, le: &[Rgb], l: &[Rgb], cfg: &Config) -> Vec<(f64, f64)> {
    let n = op.len();
    let l_norm = area_norm(op.areas(), l);
    let l_max = l.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut term = le.to_vec();
    let mut sum = le.to_vec();
    let mut next = vec![Rgb::ZERO; n];
    let mut diff = vec![Rgb::ZERO; n];
    let mut out = Vec::new();
    for k in 0..=cfg.max_terms {
        if k > 0 {
            // DESIGN (4): Lₖ = K Lₖ₋₁, Sₖ = Sₖ₋₁ + Lₖ.
            op.apply_k(&term, &mut next);
            std::mem::swap(&mut term, &mut next);
            for (s, t) in sum.iter_mut().zip(&term) {
                *s += *t;
            }
        }
        for i in 0..n {
            diff[i] = sum[i] - l[i];
        }
        let e2 = area_norm(op.areas(), &diff) / l_norm;
        let einf = diff.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs())) / l_max;
        out.push((e2, einf));
        if e2 <= cfg.target_error {
            break;
        }
    }
    out
}

/// Curve indices written to the CSV and plots: every n < 64, then n growing
/// by at least 2 %, and the last.
fn thin(len: usize) -> Vec<usize> {
    let mut keep = Vec::new();
    for n in 0..len {
        let last = keep.last().copied().unwrap_or(0) as f64;
        if n < 64 || n as f64 >= last * 1.02 || n + 1 == len {
            keep.push(n);
        }
    }
    keep
}

fn row(scene: &str, n_patches: usize, solver: &str, metric: &str, value: f64) -> Row {
    Row {
        scene: scene.into(),
        n_patches: Some(n_patches),
        solver: solver.into(),
        metric: metric.into(),
        value,
        ..Row::default()
    }
}

/// Runs the experiment (see the module docs).
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let cfg = args.setting(Config::quick, Config::full);
    let mut rd = RunDir::create(NAME, args, &cfg)?;
    let op_cfg = OperatorConfig {
        seed: args.seed,
        ..OperatorConfig::default()
    };
    let mut scenes: Vec<(String, Option<f64>, usize)> =
        vec![("cornell".into(), None, cfg.cornell_patches)];
    for &a in &cfg.albedos {
        scenes.push((format!("furnace-{a}"), Some(a), cfg.furnace_patches));
    }
    let mut summary = Summary {
        reference: "LU solve of (I − K) L = Le (nalgebra, per channel)".into(),
        curves: Vec::new(),
        solver_table: Vec::new(),
        agreement: Vec::new(),
        max_rel_diff_vs_lu: 0.0,
        plots: Vec::new(),
    };
    let mut overview = Vec::new();
    for (label, albedo, n_req) in &scenes {
        // Operator, ρ(K) and the LU reference.
        let t0 = Instant::now();
        let scene = match albedo {
            Some(a) => load_scene("furnace", &[("albedo".into(), a.to_string())], false)?,
            None => load_scene("cornell", &[], false)?,
        };
        let prep = rd.time("operator", || {
            prepare(
                &scene,
                Discretisation::Count(*n_req),
                &op_cfg,
                Solver::Lu,
                false,
            )
        })?;
        let sr = rd.time("spectral_radius", || {
            prep.op.spectral_radius(cfg.spectral_tol, 1_000_000)
        });
        let seconds_operator = t0.elapsed().as_secs_f64();
        let np = prep.patches.len();
        let solve_with = |solver, tol| {
            solve(
                &prep.op,
                &prep.le,
                &sr,
                &SolveConfig {
                    solver,
                    bounces: 0,
                    tol,
                    max_iterations: cfg.max_iterations,
                    ..SolveConfig::default()
                },
            )
        };
        let lu = rd.time("lu", || solve_with(Solver::Lu, cfg.agreement_tol))?;

        // The convergence curve and its fitted slope.
        let curve = rd.time("curves", || {
            neumann_curve(&prep.op, &prep.le, &lu.total, &cfg)
        });
        let rho = sr.max();
        let fit: Vec<(f64, f64)> = curve
            .iter()
            .enumerate()
            .filter(|(_, e)| e.0 >= cfg.fit_range[0] && e.0 <= cfg.fit_range[1])
            .map(|(n, e)| (n as f64, e.0.ln()))
            .collect();
        let slope = if fit.len() >= 2 {
            ls_slope(&fit)
        } else {
            f64::NAN
        };
        let last = *curve.last().expect("the curve has n = 0");
        let c = Curve {
            scene: label.clone(),
            albedo: *albedo,
            n_patches: np,
            spectral_radius: rho,
            spectral_bracket: [sr.max_lower(), sr.max_upper()],
            log_rho: rho.ln(),
            fitted_slope: slope,
            slope_rel_diff: (slope - rho.ln()).abs() / rho.ln().abs(),
            fit_points: fit.len(),
            terms: curve.len() - 1,
            cap_hit: last.0 > cfg.target_error,
            final_error_l2: last.0,
            final_error_linf: last.1,
            seconds_operator,
        };
        for (m, v) in [
            ("spectral_radius", c.spectral_radius),
            ("spectral_radius_lower", c.spectral_bracket[0]),
            ("spectral_radius_upper", c.spectral_bracket[1]),
            ("log_rho", c.log_rho),
            ("fitted_slope", c.fitted_slope),
            ("slope_rel_diff", c.slope_rel_diff),
            ("fit_points", c.fit_points as f64),
            ("terms", c.terms as f64),
            ("terms_cap", cfg.max_terms as f64),
            ("cap_hit", f64::from(u8::from(c.cap_hit))),
            ("final_error_l2", c.final_error_l2),
            ("final_error_linf", c.final_error_linf),
            ("seconds_operator", c.seconds_operator),
        ] {
            rd.push(row(label, np, "neumann", m, v));
        }
        let keep = thin(curve.len());
        let mut s2 = Vec::new();
        let mut sinf = Vec::new();
        let mut sref = Vec::new();
        for &n in &keep {
            let (e2, einf) = curve[n];
            let pred = rho.powi(n as i32 + 1);
            for (m, v) in [
                ("rel_err_l2", e2),
                ("rel_err_linf", einf),
                ("rho_pow_n1", pred),
            ] {
                rd.push(Row {
                    bounce: Some(n),
                    ..row(label, np, "neumann", m, v)
                });
            }
            s2.push((n as f64, e2));
            sinf.push((n as f64, einf));
            sref.push((n as f64, pred));
        }
        // Path::with_extension would cut a stem at its dot: 0.9 → 0p9.
        let stem = format!("convergence_{}", label.replace('.', "p"));
        line_chart(
            &rd.dir.join(&stem),
            &Axes {
                title: format!("{label} ({np} patches): ‖Sₙ − L‖/‖L‖, ρ(K) = {rho:.6}"),
                x_label: "n (terms of the Neumann series)".into(),
                y_label: "relative error".into(),
                log_x: false,
                log_y: true,
            },
            &[
                Series::new("area-weighted L2", s2.clone()),
                Series::new("L∞", sinf),
                Series::reference("ρ(K)ⁿ⁺¹", sref),
            ],
        )?;
        summary.plots.push(stem);
        overview.push(Series::new(
            format!("{label} (ρ = {rho:.4})"),
            s2.iter().map(|&(n, e)| (n + 1.0, e)).collect(),
        ));

        // Iterations and time of each solver to each residual threshold.
        for &(solver, sl) in &Solver::ALL {
            for &tol in &cfg.tolerances {
                let r = rd.time("solver_table", || solve_with(solver, tol))?;
                let e = SolverRun {
                    scene: label.clone(),
                    solver: sl.into(),
                    tol,
                    iterations: r.iterations,
                    converged: r.converged,
                    seconds: r.seconds,
                };
                for (m, v) in [
                    ("iterations", e.iterations as f64),
                    ("converged", f64::from(u8::from(e.converged))),
                    ("seconds", e.seconds),
                ] {
                    rd.push(row(label, np, sl, &format!("{m}_tol_{tol:e}"), v));
                }
                summary.solver_table.push(e);
            }
            // Agreement with LU at the tight tolerance.
            if solver != Solver::Lu {
                let r = rd.time("agreement", || solve_with(solver, cfg.agreement_tol))?;
                let d = max_rel_diff(&r.total, &lu.total);
                rd.push(row(label, np, sl, "max_rel_diff_vs_lu", d));
                if matches!(
                    solver,
                    Solver::Neumann | Solver::Jacobi | Solver::GaussSeidel
                ) {
                    summary.max_rel_diff_vs_lu = summary.max_rel_diff_vs_lu.max(d);
                }
                summary.agreement.push(Agreement {
                    scene: label.clone(),
                    solver: sl.into(),
                    max_rel_diff: d,
                });
            }
        }
        summary.curves.push(c);
    }
    line_chart(
        &rd.dir.join("convergence"),
        &Axes {
            title: "Neumann series: ‖Sₙ − L‖/‖L‖ (area-weighted L2) vs LU".into(),
            x_label: "n + 1 (terms)".into(),
            y_label: "relative error".into(),
            log_x: true,
            log_y: true,
        },
        &overview,
    )?;
    summary.plots.push("convergence".into());
    write_json(&rd.dir.join("summary.json"), &summary)?;
    rd.finish()?;
    Ok(summary)
}

fn main() {
    neumann::experiment::main_with(NAME, run, |s| {
        println!("reference: {}", s.reference);
        println!(
            "{:<15} {:>6} {:>10} {:>11} {:>11} {:>8} {:>7} {:>10}",
            "scene", "N", "rho(K)", "ln rho", "slope", "rel.diff", "terms", "final L2"
        );
        for c in &s.curves {
            println!(
                "{:<15} {:>6} {:>10.6} {:>11.4e} {:>11.4e} {:>8.2e} {:>7}{} {:>10.2e}",
                c.scene,
                c.n_patches,
                c.spectral_radius,
                c.log_rho,
                c.fitted_slope,
                c.slope_rel_diff,
                c.terms,
                if c.cap_hit { "*" } else { " " },
                c.final_error_l2
            );
        }
        println!("(* = stopped at the cap on terms)\n");
        println!(
            "{:<15} {:<13} {:>16} {:>16} {:>16}",
            "scene", "solver", "1e-3 it / ms", "1e-6 it / ms", "1e-9 it / ms"
        );
        for chunk in s.solver_table.chunks(3) {
            let cell = |r: &SolverRun| {
                if r.converged {
                    format!("{} / {:.2}", r.iterations, r.seconds * 1e3)
                } else {
                    format!(">{} / {:.2}", r.iterations, r.seconds * 1e3)
                }
            };
            let cells: Vec<String> = chunk.iter().map(cell).collect();
            println!(
                "{:<15} {:<13} {:>16} {:>16} {:>16}",
                chunk[0].scene,
                chunk[0].solver,
                cells.first().cloned().unwrap_or_default(),
                cells.get(1).cloned().unwrap_or_default(),
                cells.get(2).cloned().unwrap_or_default()
            );
        }
        println!(
            "\nmax relative difference of Neumann / Jacobi / Gauss–Seidel from LU: {:.2e}",
            s.max_rel_diff_vs_lu
        );
    });
}
