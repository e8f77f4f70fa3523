//! Light selection and sampling for next-event estimation.
//!
//! Lights are the emissive surfaces and the point lights. One is chosen with
//! probability P(s) = Φ_s / Σ Φ — Φ_s = π A_s Σ_c Le_s,c for a surface,
//! 4π Σ_c I_c for a point light — and, for a surface, a point on it
//! uniformly by area, so pdf_area(y) = P(s)/A_s; with "all lights" every
//! light is sampled and pdf_area(y) = 1/A_s. A point light is a delta light:
//! its "pdf" is the discrete choice probability, and BRDF sampling can never
//! find it (so it takes no MIS weight).

use crate::sampling::Pcg32;
use crate::scene::{Scene, Shape, SurfaceId};
use glam::DVec3;

/// A sampled point on a light.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Position.
    pub p: DVec3,
    /// Unit front normal.
    pub n: DVec3,
    /// Surface.
    pub surface: SurfaceId,
    /// The surface's own parameters of p (for the patch lookup).
    pub s: f64,
    /// Second parameter.
    pub t: f64,
    /// Density per unit area including the choice of the light.
    pub pdf_area: f64,
    /// Density per unit area given the light (1/A_s).
    pub pdf_area_given_light: f64,
    /// A point light: `pdf_area` is then the choice probability and
    /// `intensity` its radiant intensity.
    pub delta: bool,
    /// Radiant intensity of a point light (W/sr), else 0.
    pub intensity: [f64; 3],
}

/// The emissive surfaces with their selection probabilities.
#[derive(Clone, Debug)]
pub struct LightSampler {
    surfaces: Vec<(SurfaceId, Shape, f64, DVec3)>, // id, shape, area, normal
    points: Vec<(DVec3, [f64; 3])>,                // position, intensity; after the surfaces
    cdf: Vec<f64>,
    prob: Vec<f64>,
    /// prob_of[surface] (0 for non-emitters).
    prob_of: Vec<f64>,
    area_of: Vec<f64>,
}

impl LightSampler {
    /// Lights of a scene.
    pub fn new(scene: &Scene) -> Self {
        let mut surfaces = Vec::new();
        let mut power = Vec::new();
        for (k, s) in scene.surfaces.iter().enumerate() {
            let le = scene.material_of(SurfaceId(k as u32)).emission;
            let phi = std::f64::consts::PI * s.shape.area() * (le[0] + le[1] + le[2]);
            if phi > 0.0 {
                surfaces.push((
                    SurfaceId(k as u32),
                    s.shape,
                    s.shape.area(),
                    s.shape.try_normal().unwrap_or(DVec3::Z),
                ));
                power.push(phi);
            }
        }
        let points: Vec<(DVec3, [f64; 3])> = scene
            .point_lights
            .iter()
            .filter(|l| l.intensity.iter().sum::<f64>() > 0.0)
            .map(|l| (l.position, l.intensity))
            .collect();
        for (_, i) in &points {
            power.push(4.0 * std::f64::consts::PI * (i[0] + i[1] + i[2]));
        }
        let total: f64 = power.iter().sum();
        let prob: Vec<f64> = power.iter().map(|p| p / total).collect();
        let mut acc = 0.0;
        let cdf = prob
            .iter()
            .map(|p| {
                acc += p;
                acc
            })
            .collect();
        let mut prob_of = vec![0.0; scene.surfaces.len()];
        let mut area_of = vec![0.0; scene.surfaces.len()];
        for (i, (id, _, a, _)) in surfaces.iter().enumerate() {
            prob_of[id.0 as usize] = prob[i];
            area_of[id.0 as usize] = *a;
        }
        LightSampler {
            surfaces,
            points,
            cdf,
            prob,
            prob_of,
            area_of,
        }
    }

    /// Number of lights (surfaces, then point lights).
    pub fn len(&self) -> usize {
        self.surfaces.len() + self.points.len()
    }

    /// True when the scene has no light.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A point on light `which`, or on a light chosen ∝ power when `which`
    /// is `usize::MAX`. `None` when there are no lights.
    pub fn sample(&self, which: usize, rng: &mut Pcg32) -> Option<LightSample> {
        if self.is_empty() {
            return None;
        }
        let (idx, choice) = if which == usize::MAX {
            let u = rng.next_f64();
            let i = self.cdf.partition_point(|&c| c <= u).min(self.len() - 1);
            (i, self.prob[i])
        } else {
            (which, 1.0)
        };
        if idx >= self.surfaces.len() {
            let (p, intensity) = self.points[idx - self.surfaces.len()];
            return Some(LightSample {
                p,
                n: DVec3::ZERO,
                surface: SurfaceId(u32::MAX),
                s: 0.0,
                t: 0.0,
                pdf_area: choice,
                pdf_area_given_light: 1.0,
                delta: true,
                intensity,
            });
        }
        let (id, shape, area, n) = self.surfaces[idx];
        let (u1, u2) = (rng.next_f64(), rng.next_f64());
        let (p, s, t) = match shape {
            Shape::Quad { origin, u, v } => (origin + u * u1 + v * u2, u1, u2),
            Shape::Triangle {
                vertices: [a, b, c],
            } => {
                let r = u1.sqrt();
                let (s, t) = (r * (1.0 - u2), r * u2);
                (a + (b - a) * s + (c - a) * t, s, t)
            }
        };
        Some(LightSample {
            p,
            n,
            surface: id,
            s,
            t,
            pdf_area: choice / area,
            pdf_area_given_light: 1.0 / area,
            delta: false,
            intensity: [0.0; 3],
        })
    }

    /// Solid-angle density with which light sampling from x produces the
    /// point y on `surface` (normal n_y): pdf_area · r²/cos θ_y; 0 when the
    /// surface is not a light.
    pub fn pdf_solid_angle(
        &self,
        x: DVec3,
        y: DVec3,
        n_y: DVec3,
        surface: SurfaceId,
        all_lights: bool,
    ) -> f64 {
        let s = surface.0 as usize;
        let p = self.prob_of[s];
        if p == 0.0 {
            return 0.0;
        }
        let d = y - x;
        let r2 = d.length_squared();
        let cos_y = (-n_y.dot(d) / r2.sqrt()).max(1e-300);
        let pdf_area = if all_lights { 1.0 } else { p } / self.area_of[s];
        pdf_area * r2 / cos_y
    }
}
