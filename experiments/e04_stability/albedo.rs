//! Part (a) of e04: the closed furnace as albedo → 1 — Neumann terms to a
//! tolerance against DESIGN (5)'s ⌈ln tol / ln ρ⌉, the conditioning of
//! I − K, the path tracer's per-path variance and path length — and the
//! refusals of albedo 1 (singular) and 1.2 (divergent).

use super::{grey, log_log, probe_total, row, tight};
use neumann::experiment::RunDir;
use neumann::operator::OperatorConfig;
use neumann::patches::Discretisation;
use neumann::plot::{line_chart, Series};
use neumann::run::prepare;
use neumann::scene::{builtin, load_scene};
use neumann::solve::{solve, SolveConfig, Solver};
use neumann::trace::{TraceConfig, Tracer};
use std::error::Error;

/// Part (a): albedo → 1 in the closed furnace.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AlbedoConfig {
    /// Albedos swept (all < 1).
    pub albedos: Vec<f64>,
    /// Patches of the furnace (small: the SVD of I − K is O(N³)).
    pub patches: usize,
    /// Neumann stopping residual ‖L_{n+1}‖/‖Le‖.
    pub tol: f64,
    /// Paths of the tracer per albedo (spread over the patches).
    pub pt_samples: usize,
    /// Path cap of the tracer (high: the cap must not end the paths).
    pub pt_max_depth: usize,
}

/// Part (a), one albedo.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AlbedoPoint {
    /// Albedo.
    pub albedo: f64,
    /// ρ(K) estimate.
    pub spectral_radius: f64,
    /// Neumann terms to the tolerance.
    pub neumann_terms: usize,
    /// ⌈ln tol / ln ρ⌉, DESIGN (5).
    pub neumann_terms_predicted: usize,
    /// Whether the Neumann series reached the tolerance.
    pub converged: bool,
    /// σ_max/σ_min of I − K (channel 0).
    pub condition_svd: f64,
    /// ‖I − K‖₁ ‖(I − K)⁻¹‖₁.
    pub condition_1norm: f64,
    /// Tracer: mean of the per-path total (exact Le/(1 − ρ)).
    pub pt_mean: f64,
    /// Tracer: per-path variance of the total.
    pub pt_variance: f64,
    /// Tracer: variance / mean².
    pub pt_rel_variance: f64,
    /// Tracer: mean scattering events per path.
    pub pt_mean_path_length: f64,
    /// Tracer: seconds for all paths.
    pub pt_seconds: f64,
}

/// Condition numbers of I − K (channel 0): SVD and 1-norm.
fn condition_numbers(op: &neumann::operator::Operator) -> (f64, f64) {
    let m = op.i_minus_k_matrix(0);
    let sv = m.singular_values();
    let svd = sv.max() / sv.min();
    let norm1 = |a: &nalgebra::DMatrix<f64>| {
        a.column_iter()
            .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
            .fold(0.0, f64::max)
    };
    let one = match m.clone().try_inverse() {
        Some(inv) => norm1(&m) * norm1(&inv),
        None => f64::INFINITY,
    };
    (svd, one)
}

/// Runs part (a) over the configured albedos.
pub fn part_albedo(
    c: &AlbedoConfig,
    seed: u64,
    rd: &mut RunDir,
) -> Result<Vec<AlbedoPoint>, Box<dyn Error>> {
    let mut out = Vec::new();
    for &a in &c.albedos {
        let scene = builtin::furnace(grey(a), grey(1.0));
        let prep = rd.time("a_prepare", || {
            prepare(
                &scene,
                Discretisation::Count(c.patches),
                &tight(),
                Solver::Neumann,
                false,
            )
        })?;
        let n = prep.patches.len();
        let scfg = SolveConfig {
            solver: Solver::Neumann,
            bounces: 0,
            tol: c.tol,
            max_iterations: 100_000_000,
            ..SolveConfig::default()
        };
        let report = rd.time("a_solve", || {
            solve(&prep.op, &prep.le, &prep.spectral_radius, &scfg)
        })?;
        let (condition_svd, condition_1norm) =
            rd.time("a_condition", || condition_numbers(&prep.op));
        let tracer = Tracer::new(
            &scene,
            &prep.patches,
            TraceConfig {
                max_depth: c.pt_max_depth,
                seed,
                ..Default::default()
            },
        );
        let pt = rd.time("a_trace", || probe_total(&tracer, c.pt_samples, seed));
        let p = AlbedoPoint {
            albedo: a,
            spectral_radius: prep.spectral_radius.max(),
            neumann_terms: report.iterations,
            neumann_terms_predicted: (c.tol.ln() / a.ln()).ceil() as usize,
            converged: report.converged,
            condition_svd,
            condition_1norm,
            pt_mean: pt.mean,
            pt_variance: pt.variance,
            pt_rel_variance: pt.variance / (pt.mean * pt.mean),
            pt_mean_path_length: pt.mean_vertices,
            pt_seconds: pt.seconds,
        };
        let nn = Some(n);
        let sc = format!("furnace_albedo_{a}");
        for (metric, v) in [
            ("albedo", a),
            ("spectral_radius", p.spectral_radius),
            ("neumann_terms", p.neumann_terms as f64),
            ("neumann_terms_predicted", p.neumann_terms_predicted as f64),
            ("converged", p.converged as u8 as f64),
            ("condition_svd", condition_svd),
            ("condition_1norm", condition_1norm),
            ("pt_mean", p.pt_mean),
            ("pt_exact", 1.0 / (1.0 - a)),
            ("pt_variance", p.pt_variance),
            ("pt_rel_variance", p.pt_rel_variance),
            ("pt_mean_path_length", p.pt_mean_path_length),
            ("pt_seconds", p.pt_seconds),
        ] {
            let mut r = row("albedo", &sc, nn, metric, v);
            if metric.starts_with("pt_") {
                r.spp = Some(c.pt_samples);
            }
            rd.push(r);
        }
        out.push(p);
    }
    Ok(out)
}

/// Albedo 1 (singular) and 1.2 (divergent): the tool's refusal messages.
pub fn part_refusals(rd: &mut RunDir) -> Result<[(bool, String); 2], Box<dyn Error>> {
    let mut out = [(false, String::new()), (false, String::new())];
    for (k, (albedo, nonphysical)) in [("1", false), ("1.2", true)].into_iter().enumerate() {
        let scene = load_scene("furnace", &[("albedo".into(), albedo.into())], nonphysical)?;
        let prep = prepare(
            &scene,
            Discretisation::Count(24),
            &OperatorConfig::default(),
            Solver::Neumann,
            false,
        )?;
        let cfg = SolveConfig {
            max_iterations: 1000,
            ..Default::default()
        };
        out[k] = match solve(&prep.op, &prep.le, &prep.spectral_radius, &cfg) {
            Err(e) => (true, e.to_string()),
            Ok(r) => (
                false,
                format!(
                    "not refused: {} iterations, converged {}",
                    r.iterations, r.converged
                ),
            ),
        };
        let sc = format!("furnace_albedo_{albedo}");
        rd.push(row(
            "refusal",
            &sc,
            Some(24),
            "refused",
            out[k].0 as u8 as f64,
        ));
        rd.push(row(
            "refusal",
            &sc,
            Some(24),
            "spectral_radius",
            prep.spectral_radius.max(),
        ));
    }
    Ok(out)
}

/// Plot `a_albedo`: terms, conditioning, path length and variance against 1 − albedo.
pub fn plot(dir: &std::path::Path, points: &[AlbedoPoint]) -> Result<(), Box<dyn Error>> {
    let xs: Vec<f64> = points.iter().map(|p| 1.0 - p.albedo).collect();
    let curve = |f: &dyn Fn(&AlbedoPoint) -> f64| -> Vec<(f64, f64)> {
        xs.iter().zip(points).map(|(&x, p)| (x, f(p))).collect()
    };
    line_chart(
        &dir.join("a_albedo"),
        &log_log(
            "(a) closed furnace as albedo → 1",
            "1 − albedo",
            "terms / condition / path length / rel. variance",
        ),
        &[
            Series::new("Neumann terms to 1e-6", curve(&|p| p.neumann_terms as f64)),
            Series::reference(
                "ln 1e-6 / ln ρ",
                curve(&|p| p.neumann_terms_predicted as f64),
            ),
            Series::new("cond₂(I − K)", curve(&|p| p.condition_svd)),
            Series::new("tracer mean path length", curve(&|p| p.pt_mean_path_length)),
            Series::reference("1/(1 − ρ)", curve(&|p| 1.0 / (1.0 - p.albedo))),
            Series::new("tracer variance / mean²", curve(&|p| p.pt_rel_variance)),
        ],
    )?;
    Ok(())
}
