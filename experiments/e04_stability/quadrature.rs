//! Part (b) of e04: form factors of adjacent patches as the quadrature
//! falls to one Gauss point per cell without refinement — the largest row
//! sum of a closed box above 1, the corner's factor against its closed
//! form, and whether the series at albedo 0.9999 is refused.

use super::{grey, row, stretched_furnace};
use glam::DVec3;
use neumann::experiment::RunDir;
use neumann::operator::form_factor::{f_perpendicular_rectangles, FormFactorConfig};
use neumann::operator::OperatorConfig;
use neumann::patches::Discretisation;
use neumann::plot::{line_chart, Axes, Series};
use neumann::run::prepare;
use neumann::scene::builtin;
use neumann::solve::{check_convergent, is_closed_unit_albedo, Solver};
use std::error::Error;

/// Part (b): coarse quadrature of adjacent patches.
#[derive(Clone, Debug, serde::Serialize)]
pub struct QuadratureConfig {
    /// Patches of the furnace.
    pub furnace_patches: usize,
    /// Gauss–Legendre orders tried with `max_depth` 0 and `refine_ratio` 0.
    pub orders: Vec<usize>,
    /// Albedo of the closed boxes whose series is tested.
    pub albedo: f64,
    /// Per-axis stretch of the second closed box (breaks the cube's symmetry).
    pub box_stretch: [f64; 3],
}

/// Part (b), one quadrature setting.
#[derive(Clone, Debug, serde::Serialize)]
pub struct QuadraturePoint {
    /// `default` or `order{k}_depth0`.
    pub label: String,
    /// Gauss order per axis (0 for the adaptive default).
    pub order: usize,
    /// `cube` (the furnace) or `box` (the stretched furnace).
    pub scene: String,
    /// max row sum − 1 (both scenes are closed: exact rows are 1).
    pub row_sum_excess: f64,
    /// Area-weighted mean row sum − 1: the energy each bounce gains.
    pub energy_gain: f64,
    /// Corner F_floor→wall / closed form − 1.
    pub corner_rel_error: f64,
    /// ρ(K) estimate at `albedo`.
    pub spectral_radius: f64,
    /// Its Collatz–Wielandt lower bound.
    pub spectral_radius_lower: f64,
    /// The series was refused.
    pub refused: bool,
    /// The refusal message, or the solve's outcome.
    pub outcome: String,
}

/// Runs part (b): every quadrature setting on the corner and both closed boxes.
pub fn part_quadrature(
    c: &QuadratureConfig,
    rd: &mut RunDir,
) -> Result<Vec<QuadraturePoint>, Box<dyn Error>> {
    let mut settings = vec![("default".to_string(), 0usize, FormFactorConfig::default())];
    for &k in &c.orders {
        settings.push((
            format!("order{k}_depth0"),
            k,
            FormFactorConfig {
                min_order: k,
                max_order: k,
                order_scale: 3.0,
                refine_ratio: 0.0,
                max_depth: 0,
            },
        ));
    }
    // The cube's mesh is symmetric: every pair (i, j) maps onto (j, i) by a
    // symmetry of the cube, so quadrature errors cancel in its row sums; the
    // stretched box breaks that symmetry (and is still closed: exact rows 1).
    let closed = [
        ("cube", stretched_furnace(c.albedo, DVec3::ONE)),
        (
            "box",
            stretched_furnace(c.albedo, DVec3::from_array(c.box_stretch)),
        ),
    ];
    let corner = builtin::corner(grey(0.5), grey(1.0));
    let mut out = Vec::new();
    for (label, order, ff) in settings {
        let op_cfg = OperatorConfig {
            form_factors: ff,
            ..Default::default()
        };
        let cprep = prepare(
            &corner,
            Discretisation::Count(2),
            &op_cfg,
            Solver::Neumann,
            false,
        )?;
        // The corner: two unit squares at a right angle (C-14 with W = H = 1).
        let corner_rel_error =
            cprep.op.form_factor(0, 1) / f_perpendicular_rectangles(1.0, 1.0) - 1.0;
        rd.push(row(
            &format!("quadrature_{label}"),
            "corner",
            Some(2),
            "corner_rel_error",
            corner_rel_error,
        ));
        for (scene_name, scene) in &closed {
            let prep = rd.time("b_assemble", || {
                prepare(
                    scene,
                    Discretisation::Count(c.furnace_patches),
                    &op_cfg,
                    Solver::Neumann,
                    false,
                )
            })?;
            let rows = prep.op.row_sums();
            let excess = rows.iter().copied().fold(f64::MIN, f64::max) - 1.0;
            // Area-weighted: the energy a uniform radiance gains per bounce.
            let area_total: f64 = prep.op.areas().iter().sum();
            let gain = rows
                .iter()
                .zip(prep.op.areas())
                .map(|(r, a)| r * a)
                .sum::<f64>()
                / area_total
                - 1.0;
            // The refusal test `solve` runs before iterating (the series
            // itself, ~1.4e5 terms at ρ ≈ 0.9999, is part (a)'s subject).
            let sr = &prep.spectral_radius;
            let (refused, outcome) =
                match check_convergent(sr, is_closed_unit_albedo(&prep.op, 1e-3)) {
                    Err(e) => (true, e.to_string()),
                    Ok(()) => (
                        false,
                        format!(
                            "accepted: ρ(K) = {:.7} < 1, about {:.0} terms to 1e-6",
                            sr.max(),
                            (1e-6f64).ln() / sr.max().ln()
                        ),
                    ),
                };
            let p = QuadraturePoint {
                label: label.clone(),
                order,
                scene: scene_name.to_string(),
                row_sum_excess: excess,
                energy_gain: gain,
                corner_rel_error,
                spectral_radius: prep.spectral_radius.max(),
                spectral_radius_lower: prep.spectral_radius.max_lower(),
                refused,
                outcome,
            };
            let n = Some(prep.patches.len());
            for (metric, v) in [
                ("order", order as f64),
                ("row_sum_excess", p.row_sum_excess),
                ("energy_gain", p.energy_gain),
                ("spectral_radius", p.spectral_radius),
                ("spectral_radius_lower", p.spectral_radius_lower),
                ("refused", refused as u8 as f64),
            ] {
                rd.push(row(
                    &format!("quadrature_{label}"),
                    scene_name,
                    n,
                    metric,
                    v,
                ));
            }
            out.push(p);
        }
    }
    Ok(out)
}

/// Plot `b_quadrature`: the errors against the Gauss order.
pub fn plot(dir: &std::path::Path, points: &[QuadraturePoint]) -> Result<(), Box<dyn Error>> {
    let qc = |scene: &str, f: &dyn Fn(&QuadraturePoint) -> f64| -> Vec<(f64, f64)> {
        points
            .iter()
            .filter(|p| p.order > 0 && p.scene == scene)
            .map(|p| (p.order as f64, f(p)))
            .collect()
    };
    line_chart(
        &dir.join("b_quadrature"),
        &Axes {
            title: "(b) adjacent patches, Gauss order per cell, no refinement".into(),
            x_label: "quadrature order".into(),
            y_label: "|error|".into(),
            log_x: false,
            log_y: true,
        },
        &[
            Series::new(
                "max row sum − 1 (stretched box)",
                qc("box", &|p| p.row_sum_excess),
            ),
            Series::new(
                "|mean row sum − 1| (stretched box)",
                qc("box", &|p| p.energy_gain.abs()),
            ),
            Series::new(
                "|max row sum − 1| (cube)",
                qc("cube", &|p| p.row_sum_excess.abs()),
            ),
            Series::new(
                "|F/F_exact − 1| (corner)",
                qc("cube", &|p| p.corner_rel_error.abs()),
            ),
        ],
    )?;
    Ok(())
}
