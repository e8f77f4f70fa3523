//! Light selection and sampling for next-event estimation.
//!
//! Lights are the emissive surfaces and the point lights. One is chosen with
//! probability P(s) = Φ_s / Σ Φ — Φ_s = π A_s Σ_c Le_s,c for a surface,
//! 4π Σ_c I_c for a point light — and, for a surface, a point on it
//! uniformly by area, so pdf_area(y) = P(s)/A_s; with "all lights" every
//! light is sampled and pdf_area(y) = 1/A_s. A point light is a delta light:
//! its "pdf" is the discrete choice probability, and BRDF sampling can never
//! find it (so it takes no MIS weight).

use crate::radiance::Rgb;
use crate::sampling::{sample_uniform_planar, Pcg32, RandomStream};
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
    pub intensity: Rgb,
}

/// The emissive surfaces with their selection probabilities.
#[derive(Clone, Debug)]
pub struct LightSampler {
    surfaces: Vec<(SurfaceId, Shape, f64, DVec3)>, // id, shape, area, normal
    points: Vec<(DVec3, Rgb)>,                     // position, intensity; after the surfaces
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
        let points: Vec<(DVec3, Rgb)> = scene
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
            let i = self.choose(rng.next_f64());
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
            Shape::Quad { origin, u, v } => sample_uniform_planar(origin, u, v, false, u1, u2),
            Shape::Triangle {
                vertices: [a, b, c],
            } => sample_uniform_planar(a, b - a, c - a, true, u1, u2),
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
            intensity: Rgb::ZERO,
        })
    }

    /// The light chosen ∝ power by u ∈ [0, 1) (an index of
    /// [`LightSampler::area_lights`] while below their count).
    pub(super) fn choose(&self, u: f64) -> usize {
        self.cdf.partition_point(|&c| c <= u).min(self.len() - 1)
    }

    /// Whether any point light is among the lights.
    pub(super) fn has_point_lights(&self) -> bool {
        !self.points.is_empty()
    }

    /// The area lights in choice order: (surface, shape, area, unit
    /// normal, choice probability P(s)).
    pub(super) fn area_lights(
        &self,
    ) -> impl Iterator<Item = (SurfaceId, Shape, f64, DVec3, f64)> + '_ {
        self.surfaces
            .iter()
            .zip(&self.prob)
            .map(|(&(id, shape, area, n), &p)| (id, shape, area, n, p))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Material, MaterialId, PointLight, Surface};
    use std::f64::consts::PI;

    /// Two area lights of different power (a quad and a triangle), a dark
    /// quad and a point light.
    fn lit_scene() -> Scene {
        let material = |name: &str, emission: Rgb| Material {
            name: name.into(),
            albedo: Rgb([0.5; 3]),
            emission,
            bsdf: None,
        };
        let surface = |name: &str, shape: Shape, m: u32| Surface {
            name: name.into(),
            shape,
            material: MaterialId(m),
        };
        Scene {
            source: "test:lights".into(),
            materials: vec![
                material("dark", Rgb::ZERO),
                material("warm", Rgb([1.0, 0.5, 0.25])),
                material("hot", Rgb([3.0, 0.0, 1.0])),
            ],
            surfaces: vec![
                surface(
                    "panel",
                    Shape::Quad {
                        origin: DVec3::new(-1.0, 1.0, -0.5),
                        u: DVec3::new(2.0, 0.0, 0.0),
                        v: DVec3::new(0.0, 0.0, 1.0),
                    },
                    1,
                ),
                surface(
                    "floor",
                    Shape::Quad {
                        origin: DVec3::new(-1.0, -1.0, -1.0),
                        u: DVec3::Z * 2.0,
                        v: DVec3::X * 2.0,
                    },
                    0,
                ),
                surface(
                    "shard",
                    Shape::Triangle {
                        vertices: [
                            DVec3::new(0.0, 0.0, 1.0),
                            DVec3::new(0.5, 0.2, 1.0),
                            DVec3::new(0.1, 0.6, 1.1),
                        ],
                    },
                    2,
                ),
            ],
            camera: None,
            point_lights: vec![PointLight {
                position: DVec3::ZERO,
                intensity: Rgb([0.1, 0.2, 0.05]),
            }],
            environment: None,
        }
    }

    /// Light choice and the point on the light, sample against pdf: the
    /// counts over cells of equal area on each light (a 4×4 grid of the
    /// quad's parameters; for the triangle, 4 bands of equal area in
    /// (s + t)² cut by the median into halves) and the point light's count,
    /// against N × pdf_area × cell area — with pdf_area, the density the
    /// sampler reports, checked against P(s)/A_s from the powers
    /// Φ = π A Σ Le and 4π Σ I.
    #[test]
    fn light_sampler_chi2_against_its_pdf() {
        let scene = lit_scene();
        let ls = LightSampler::new(&scene);
        assert_eq!(ls.len(), 3);
        let area_panel = 2.0;
        let area_shard = scene.surfaces[2].shape.area();
        let phi = [
            PI * area_panel * 1.75,
            PI * area_shard * 4.0,
            4.0 * PI * 0.35,
        ];
        let total_phi: f64 = phi.iter().sum();
        let prob: Vec<f64> = phi.iter().map(|p| p / total_phi).collect();
        let mut rng = Pcg32::for_item(5, 0, 0);
        let n = 200_000;
        // Cells: 16 on the panel, 8 on the shard, 1 for the point light.
        let mut counts = vec![0usize; 25];
        for _ in 0..n {
            let s = ls.sample(usize::MAX, &mut rng).expect("lights");
            let cell = if s.delta {
                assert!((s.pdf_area - prob[2]).abs() < 1e-15);
                24
            } else if s.surface == SurfaceId(0) {
                // Float bound: a probability divided by an area.
                assert!((s.pdf_area - prob[0] / area_panel).abs() < 1e-14);
                let (i, j) = ((s.s * 4.0) as usize, (s.t * 4.0) as usize);
                j.min(3) * 4 + i.min(3)
            } else {
                assert_eq!(s.surface, SurfaceId(2), "a dark surface was sampled");
                assert!((s.pdf_area - prob[1] / area_shard).abs() < 1e-12);
                let r = s.s + s.t;
                let band = ((r * r * 4.0) as usize).min(3);
                let half = (s.t >= s.s) as usize;
                16 + band * 2 + half
            };
            counts[cell] += 1;
        }
        let mut expected = vec![n as f64 * prob[0] / area_panel * (area_panel / 16.0); 16];
        expected.extend([n as f64 * prob[1] / area_shard * (area_shard / 8.0); 8]);
        expected.push(n as f64 * prob[2]);
        let chi2: f64 = counts
            .iter()
            .zip(&expected)
            .map(|(&o, &e)| (o as f64 - e).powi(2) / e)
            .sum();
        let p = crate::stats::dist::chi2_upper(24.0, chi2);
        // α = 1e-4 on a fixed stream (deterministic): a correct sampler
        // fails for 1 seed in 10 000; a light chosen ∝ area instead of
        // power, or a triangle point without the √ warp, gives p < 1e-50.
        assert!(p > 1e-4, "χ² = {chi2} (24 dof), p = {p}, counts {counts:?}");
    }
}
