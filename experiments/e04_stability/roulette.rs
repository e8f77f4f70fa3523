//! Part (e) of e04: Russian roulette — the furnace probe total with
//! roulette from depth `rr_depth` and a minimum continuation probability
//! `rr_min_q`: efficiency 1/(variance × time) per path.

use super::{grey, log_log, probe_total, row};
use neumann::experiment::RunDir;
use neumann::patches::{discretise, Discretisation, PatchSet};
use neumann::plot::{line_chart, Axes, Series};
use neumann::scene::builtin;
use neumann::trace::{TraceConfig, Tracer};
use std::error::Error;

/// Part (e): Russian roulette.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RouletteConfig {
    /// Albedo of the furnace.
    pub albedo: f64,
    /// Paths per setting.
    pub samples: usize,
    /// `rr_depth` values swept at `rr_min_q` 0.05.
    pub rr_depths: Vec<usize>,
    /// `rr_min_q` values swept at `rr_depth` 1.
    pub rr_min_qs: Vec<f64>,
}

/// Part (e), one setting.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RoulettePoint {
    /// Roulette start.
    pub rr_depth: usize,
    /// Minimum continuation probability.
    pub rr_min_q: f64,
    /// Mean total (exact Le/(1 − ρ)).
    pub mean: f64,
    /// Per-path variance.
    pub variance: f64,
    /// Seconds per path.
    pub seconds_per_path: f64,
    /// Mean scattering events per path.
    pub mean_path_length: f64,
    /// 1/(variance × seconds per path).
    pub efficiency: f64,
}

/// Runs part (e) over the configured settings.
pub fn part_roulette(
    c: &RouletteConfig,
    seed: u64,
    rd: &mut RunDir,
) -> Result<Vec<RoulettePoint>, Box<dyn Error>> {
    let scene = builtin::furnace(grey(c.albedo), grey(1.0));
    let patches: PatchSet = discretise(&scene, Discretisation::Count(24))?;
    let mut settings: Vec<(usize, f64)> = c.rr_depths.iter().map(|&d| (d, 0.05)).collect();
    settings.extend(c.rr_min_qs.iter().map(|&q| (1, q)));
    let mut out = Vec::new();
    for (rr_depth, rr_min_q) in settings {
        let tracer = Tracer::new(
            &scene,
            &patches,
            TraceConfig {
                rr_depth,
                rr_min_q,
                seed,
                ..Default::default()
            },
        );
        let t = rd.time("e_trace", || probe_total(&tracer, c.samples, seed));
        let spp = t.seconds / c.samples as f64;
        let p = RoulettePoint {
            rr_depth,
            rr_min_q,
            mean: t.mean,
            variance: t.variance,
            seconds_per_path: spp,
            mean_path_length: t.mean_vertices,
            efficiency: 1.0 / (t.variance * spp),
        };
        let label = format!("roulette_d{rr_depth}_q{rr_min_q}");
        for (metric, v) in [
            ("rr_depth", rr_depth as f64),
            ("rr_min_q", rr_min_q),
            ("mean", p.mean),
            ("exact", 1.0 / (1.0 - c.albedo)),
            ("variance", p.variance),
            ("seconds_per_path", p.seconds_per_path),
            ("mean_path_length", p.mean_path_length),
            ("efficiency", p.efficiency),
        ] {
            let mut r = row(&label, "furnace", Some(patches.len()), metric, v);
            r.spp = Some(c.samples);
            rd.push(r);
        }
        out.push(p);
    }
    Ok(out)
}

/// Plots `e_rr_depth` and `e_rr_min_q`: the efficiency per setting.
pub fn plot(dir: &std::path::Path, points: &[RoulettePoint]) -> Result<(), Box<dyn Error>> {
    let depth: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.rr_min_q == 0.05)
        .map(|p| (p.rr_depth as f64, p.efficiency))
        .collect();
    line_chart(
        &dir.join("e_rr_depth"),
        &log_log(
            "(e) Russian roulette start, furnace probe total",
            "rr_depth",
            "efficiency 1/(variance × s per path)",
        ),
        &[Series::new("rr_min_q = 0.05", depth)],
    )?;
    let q: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.rr_depth == 1)
        .map(|p| (p.rr_min_q, p.efficiency))
        .collect();
    line_chart(
        &dir.join("e_rr_min_q"),
        &Axes {
            title: "(e) minimum continuation probability, furnace probe total".into(),
            x_label: "rr_min_q".into(),
            y_label: "efficiency 1/(variance × s per path)".into(),
            log_x: false,
            log_y: true,
        },
        &[Series::new("rr_depth = 1", q)],
    )?;
    Ok(())
}
