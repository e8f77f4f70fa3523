//! Part (d) of e04: a closed cube lit only by a point light — BRDF-only
//! sampling (cosine, uniform hemisphere) gives exactly 0; light sampling and
//! MIS match the operator's first bounce E₁ within Monte Carlo error.

use super::{grey, row};
use glam::DVec3;
use neumann::experiment::RunDir;
use neumann::operator::OperatorConfig;
use neumann::patches::Discretisation;
use neumann::plot::{line_chart, Axes, Series};
use neumann::radiance::Rgb;
use neumann::run::prepare;
use neumann::scene::{builtin, PointLight};
use neumann::solve::{bounce_terms_with_direct, Solver};
use neumann::trace::probe::probe_patches;
use neumann::trace::{DirectStrategy, Mode, TraceConfig, Tracer};
use neumann::verify::cross_check;
use std::error::Error;

/// Part (d): a point light and BRDF-only sampling.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PointLightConfig {
    /// Patches of the cube.
    pub patches: usize,
    /// Paths per patch.
    pub samples: usize,
    /// Albedo of the walls.
    pub albedo: f64,
    /// Intensity of the light at the centre, W/sr.
    pub intensity: Rgb,
    /// Bounces binned.
    pub bounces: usize,
}

/// Part (d), one strategy.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PointLightPoint {
    /// Strategy label.
    pub strategy: String,
    /// Area-weighted mean of the probe per bounce k (channel 0).
    pub mean_by_bounce: Vec<f64>,
    /// Largest |estimate| over all patches, bounces and channels.
    pub max_abs: f64,
    /// χ² p-value of bounce 1 against E₁.
    pub bounce1_p_value: f64,
    /// Bounce 1 passes the cross-check.
    pub bounce1_pass: bool,
}

/// Runs part (d): the operator's terms, then the probe per strategy.
pub fn part_point_light(
    c: &PointLightConfig,
    seed: u64,
    rd: &mut RunDir,
) -> Result<(Vec<PointLightPoint>, Vec<f64>), Box<dyn Error>> {
    let mut scene = builtin::furnace(grey(c.albedo), grey(0.0));
    scene.point_lights.push(PointLight {
        position: DVec3::ZERO,
        intensity: c.intensity,
    });
    scene.validate(false)?;
    let prep = prepare(
        &scene,
        Discretisation::Count(c.patches),
        &OperatorConfig::default(),
        Solver::Neumann,
        false,
    )?;
    let terms = bounce_terms_with_direct(&prep.op, &prep.le, &prep.direct, c.bounces);
    let area: Vec<f64> = prep.patches.patches.iter().map(|p| p.area).collect();
    let a_total: f64 = area.iter().sum();
    let n = Some(prep.patches.len());
    let mut operator = Vec::new();
    for (k, t) in terms.iter().enumerate() {
        let m = t.iter().zip(&area).map(|(v, a)| v[0] * a).sum::<f64>() / a_total;
        let mut r = row("point_light_operator", "point_cube", n, "area_mean", m);
        r.bounce = Some(k);
        rd.push(r);
        operator.push(m);
    }
    let mut out = Vec::new();
    for (strategy, label) in [
        (DirectStrategy::Cosine, "cosine"),
        (DirectStrategy::UniformHemisphere, "uniform-hemisphere"),
        (DirectStrategy::Light, "light"),
        (DirectStrategy::Mis, "mis"),
    ] {
        let tracer = Tracer::new(
            &scene,
            &prep.patches,
            TraceConfig {
                mode: Mode::Continuous,
                max_bounces: c.bounces,
                strategy,
                seed,
                ..Default::default()
            },
        );
        let mc = rd.time("d_probe", || probe_patches(&tracer, c.samples, false));
        let report = cross_check(
            &terms,
            None,
            &mc,
            Mode::Continuous,
            &neumann::verify::VerdictConfig::default(),
            &[1],
        );
        let mean_by_bounce: Vec<f64> = (0..=c.bounces)
            .map(|k| {
                mc.mean
                    .iter()
                    .zip(&area)
                    .map(|(m, a)| m[k][0] * a)
                    .sum::<f64>()
                    / a_total
            })
            .collect();
        let max_abs = mc
            .mean
            .iter()
            .flat_map(|m| m.iter().flat_map(|b| b.iter()))
            .fold(0.0f64, |a, x| a.max(x.abs()));
        let b1 = &report.bounces[1];
        for (k, m) in mean_by_bounce.iter().enumerate() {
            let mut r = row(
                &format!("point_light_{label}"),
                "point_cube",
                n,
                "area_mean",
                *m,
            );
            r.bounce = Some(k);
            r.spp = Some(c.samples);
            rd.push(r);
        }
        for (metric, v) in [
            ("max_abs", max_abs),
            ("bounce1_p_value", b1.p_value.unwrap_or(f64::NAN)),
            ("bounce1_max_abs_z", b1.max_abs_z),
            ("bounce1_pass", b1.pass as u8 as f64),
        ] {
            let mut r = row(&format!("point_light_{label}"), "point_cube", n, metric, v);
            r.spp = Some(c.samples);
            r.bounce = Some(1);
            rd.push(r);
        }
        out.push(PointLightPoint {
            strategy: label.into(),
            mean_by_bounce,
            max_abs,
            bounce1_p_value: b1.p_value.unwrap_or(f64::NAN),
            bounce1_pass: b1.pass,
        });
    }
    Ok((out, operator))
}

/// Plot `d_point_light`: the probe per bounce and strategy against the operator.
pub fn plot(
    dir: &std::path::Path,
    points: &[PointLightPoint],
    operator: &[f64],
) -> Result<(), Box<dyn Error>> {
    let mut series: Vec<Series> = points
        .iter()
        .map(|p| {
            Series::new(
                p.strategy.clone(),
                p.mean_by_bounce
                    .iter()
                    .enumerate()
                    .map(|(k, &m)| (k as f64, m))
                    .collect(),
            )
        })
        .collect();
    series.push(Series::reference(
        "operator Lₖ (E₁ at k = 1)",
        operator
            .iter()
            .enumerate()
            .map(|(k, &m)| (k as f64, m))
            .collect(),
    ));
    line_chart(
        &dir.join("d_point_light"),
        &Axes {
            title: "(d) point light in a closed cube: probe per bounce".into(),
            x_label: "bounce k".into(),
            y_label: "area-mean radiance (red)".into(),
            log_x: false,
            log_y: false,
        },
        &series,
    )?;
    Ok(())
}
