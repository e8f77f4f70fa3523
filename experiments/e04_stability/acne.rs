//! Part (c) of e04: shadow acne — shadow rays between mutually visible
//! points on the floor and the back wall of the furnace, scaled by 1, 1e3,
//! 1e5, in f32: the fraction wrongly occluded with a fixed offset ε against
//! the robust offset (32 ulps of the coordinates' magnitude).

use super::{row, stretched_furnace};
use glam::DVec3;
use neumann::accel::{offset_point, offset_point_fixed, Accel};
use neumann::experiment::RunDir;
use neumann::plot::{line_chart, Axes, Series};
use neumann::sampling::{Pcg32, RandomStream};
use neumann::scene::Scene;
use std::error::Error;

/// Part (c): shadow acne.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AcneConfig {
    /// Scene scale factors.
    pub scales: Vec<f64>,
    /// Fixed offsets ε (absolute units).
    pub epsilons: Vec<f32>,
    /// Point pairs per (scale, offset).
    pub pairs: usize,
}

/// Part (c): how a shadow ray leaves its surfaces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AcneMethod {
    /// A fixed offset ε along the normal.
    Fixed,
    /// The robust offset only (`offset_point`).
    Robust,
    /// The robust offset and the two end surfaces excluded
    /// (`Accel::occluded_between`).
    RobustExcluding,
}

impl AcneMethod {
    /// Its label in results (as serialised).
    pub fn label(self) -> &'static str {
        match self {
            AcneMethod::Fixed => "fixed",
            AcneMethod::Robust => "robust",
            AcneMethod::RobustExcluding => "robust_excluding",
        }
    }
}

impl std::fmt::Display for AcneMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.label())
    }
}

/// Part (c), one (scale, offset).
#[derive(Clone, Debug, serde::Serialize)]
pub struct AcnePoint {
    /// Scene scale.
    pub scale: f64,
    /// How the ray leaves its surfaces.
    pub method: AcneMethod,
    /// ε for `fixed` (0 otherwise).
    pub epsilon: f64,
    /// Fraction of all pairs wrongly occluded.
    pub fraction: f64,
    /// Fraction of the near-edge pairs wrongly occluded.
    pub fraction_near_edge: f64,
}

/// The furnace with every coordinate multiplied by `s`.
fn scaled_furnace(s: f64) -> Scene {
    stretched_furnace(0.5, DVec3::splat(s))
}

/// The surface whose front normal is closest to `n`.
fn surface_facing(scene: &Scene, n: DVec3) -> (u32, DVec3) {
    let mut best = (0u32, DVec3::ZERO, f64::MIN);
    for (k, s) in scene.surfaces.iter().enumerate() {
        let m = s.shape.try_normal().unwrap_or(DVec3::ZERO);
        if m.dot(n) > best.2 {
            best = (k as u32, m, m.dot(n));
        }
    }
    (best.0, best.1)
}

/// A pair of mutually visible points, floor and back wall of the cube of
/// half-size `s`; `near`: both within 1e-6 … 1 (× s) of the shared edge
/// (log-uniform), otherwise uniform.
fn acne_pair(s: f64, near: bool, rng: &mut Pcg32) -> (DVec3, DVec3) {
    let mut coord = |near: bool| {
        if near {
            -1.0 + 10f64.powf(-6.0 * rng.next_f64())
        } else {
            -1.0 + 2.0 * rng.next_f64()
        }
    };
    let (z, y) = (coord(near), coord(near));
    let (x1, x2) = (coord(false), coord(false));
    // Floor y = −s (normal +y); back wall z = −s (normal +z).
    (DVec3::new(x1, -1.0, z) * s, DVec3::new(x2, y, -1.0) * s)
}

/// Runs part (c): every (scale, offset) on the same point pairs.
pub fn part_acne(c: &AcneConfig, seed: u64, rd: &mut RunDir) -> Vec<AcnePoint> {
    let mut out = Vec::new();
    for &s in &c.scales {
        let scene = scaled_furnace(s);
        let accel: Accel = neumann::camera::scene_accel(&scene);
        let (id_f, n_f) = surface_facing(&scene, DVec3::Y);
        let (id_b, n_b) = surface_facing(&scene, DVec3::Z);
        let mut methods: Vec<(AcneMethod, f64)> = c
            .epsilons
            .iter()
            .map(|&e| (AcneMethod::Fixed, e as f64))
            .collect();
        methods.push((AcneMethod::Robust, 0.0));
        methods.push((AcneMethod::RobustExcluding, 0.0));
        for (method, eps) in methods {
            let (bad, bad_near) = rd.time("c_acne", || {
                let (mut bad, mut bad_near) = (0usize, 0usize);
                // The same pairs for every method (one stream per scale).
                let mut rng = Pcg32::new(seed, 0xac4e);
                for k in 0..c.pairs {
                    let near = k % 2 == 1;
                    let (p, q) = acne_pair(s, near, &mut rng);
                    let occluded = if method == AcneMethod::RobustExcluding {
                        accel.occluded_between(p, n_f, id_f, q, n_b, id_b)
                    } else {
                        // No surface excluded: the offset alone must clear
                        // the ray's own surfaces.
                        let (a, b) = if method == AcneMethod::Fixed {
                            (
                                offset_point_fixed(p, n_f, q - p, eps as f32),
                                offset_point_fixed(q, n_b, p - q, eps as f32),
                            )
                        } else {
                            (offset_point(p, n_f, q - p), offset_point(q, n_b, p - q))
                        };
                        let d = b - a;
                        let len = d.length();
                        len > 0.0 && accel.occluded(a, d / len, len, u32::MAX, u32::MAX)
                    };
                    if occluded {
                        bad += 1;
                        bad_near += near as usize;
                    }
                }
                (bad, bad_near)
            });
            let p = AcnePoint {
                scale: s,
                method,
                epsilon: eps,
                fraction: bad as f64 / c.pairs as f64,
                fraction_near_edge: bad_near as f64 / (c.pairs / 2).max(1) as f64,
            };
            let sc = format!("furnace_x{s:e}");
            let label = if method == AcneMethod::Fixed {
                format!("acne_fixed_{eps:e}")
            } else {
                format!("acne_{method}")
            };
            rd.push(row(&label, &sc, None, "epsilon", eps));
            rd.push(row(&label, &sc, None, "acne_fraction", p.fraction));
            rd.push(row(
                &label,
                &sc,
                None,
                "acne_fraction_near_edge",
                p.fraction_near_edge,
            ));
            out.push(p);
        }
    }
    out
}

/// Plot `c_acne`: the fraction wrongly occluded against the fixed ε, per
/// scale, with the robust offset's fraction as reference lines.
pub fn plot(
    dir: &std::path::Path,
    points: &[AcnePoint],
    robust_by_scale: &[(f64, f64)],
) -> Result<(), Box<dyn Error>> {
    let mut series = Vec::new();
    for &scale in robust_by_scale.iter().map(|(sc, _)| sc) {
        let pts: Vec<(f64, f64)> = points
            .iter()
            .filter(|p| p.scale == scale && p.method == AcneMethod::Fixed)
            .map(|p| (p.epsilon, p.fraction))
            .collect();
        series.push(Series::new(format!("fixed ε, scale {scale:e}"), pts));
    }
    let (e0, e1) = points
        .iter()
        .filter(|p| p.method == AcneMethod::Fixed)
        .fold((f64::MAX, f64::MIN), |(a, b), p| {
            (a.min(p.epsilon), b.max(p.epsilon))
        });
    for &(scale, f) in robust_by_scale {
        series.push(Series::reference(
            format!("robust offset, scale {scale:e}"),
            vec![(e0, f), (e1, f)],
        ));
    }
    line_chart(
        &dir.join("c_acne"),
        &Axes {
            title: "(c) shadow acne, floor ↔ back wall, f32".into(),
            x_label: "fixed ray offset ε".into(),
            y_label: "fraction wrongly occluded".into(),
            log_x: true,
            log_y: false,
        },
        &series,
    )?;
    Ok(())
}
