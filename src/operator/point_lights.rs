//! Direct light from point lights, the source term of bounce 1.
//!
//! A point light is not a patch, so it enters L = Le + K L as a first-bounce
//! source: E₁ᵢ = (ρᵢ/π)(1/Aᵢ) Σ_l I_l ∫_{Aᵢ} V(x, l) cos θₓ / r² dx. The
//! unoccluded integral is exact: cos θₓ dA / r² is the solid angle element
//! seen from the light, so ∫ cos θₓ / r² dA = Ωᵢ, the solid angle of patch i
//! at the light (Van Oosterom & Strackee 1983 per triangle). Occluders get
//! the exact shaft test of [`super::visibility::classify`] (the pyramid from
//! the light to the patch); a patch left partly lit is sampled at stratified
//! points with the kernel-weighted ratio estimator Ω · Σ k V / Σ k.

use super::visibility::{classify, occluders_of, ShaftClass};
use crate::patches::PatchSet;
use crate::radiance::Rgb;
use crate::sampling::{Pcg32, RandomStream};
use crate::scene::Scene;
use glam::DVec3;
use std::f64::consts::PI;

/// Solid angle of triangle (a, b, c) seen from the origin (unsigned).
fn triangle_solid_angle(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let num = a.dot(b.cross(c)).abs();
    let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
    2.0 * num.atan2(den)
}

/// Solid angle of a convex planar polygon seen from point `l`, counting only
/// a polygon whose front side faces `l` (one-sided surfaces).
pub fn polygon_solid_angle(vertices: &[DVec3], normal: DVec3, l: DVec3) -> f64 {
    if normal.dot(l - vertices[0]) <= 0.0 {
        return 0.0;
    }
    (1..vertices.len() - 1)
        .map(|k| triangle_solid_angle(vertices[0] - l, vertices[k] - l, vertices[k + 1] - l))
        .sum()
}

/// E₁ per patch and channel (zeros without point lights); `samples` points
/// per partly lit patch (a square number works best; typical 1024–4096).
pub fn direct_from_point_lights(
    scene: &Scene,
    patches: &PatchSet,
    samples: usize,
    seed: u64,
) -> Vec<Rgb> {
    let mut out = vec![Rgb::ZERO; patches.len()];
    if scene.point_lights.is_empty() {
        return out;
    }
    let occ = occluders_of(scene);
    let m = (samples as f64).sqrt().ceil().max(1.0) as usize;
    for (i, p) in patches.patches.iter().enumerate() {
        for (li, light) in scene.point_lights.iter().enumerate() {
            let omega = polygon_solid_angle(p.vertices(), p.normal, light.position);
            if omega <= 0.0 {
                continue;
            }
            // Exact shaft tests; sample only when something stays partial.
            let mut partial = Vec::new();
            let mut blocked = false;
            for (s, o) in occ.iter().enumerate() {
                if s as u32 == p.surface.0 {
                    continue;
                }
                match classify(o, p.vertices(), &[light.position]) {
                    ShaftClass::Clear => {}
                    ShaftClass::Blocked => blocked = true,
                    ShaftClass::Partial => partial.push(s),
                }
            }
            if blocked {
                continue;
            }
            let visible = if partial.is_empty() {
                1.0
            } else {
                let mut rng = Pcg32::for_item(seed, i as u64, 0x9017 + li as u64);
                let (mut sk, mut skv) = (0.0, 0.0);
                for a in 0..m {
                    for b in 0..m {
                        let x = p.point_at(
                            (a as f64 + rng.next_f64()) / m as f64,
                            (b as f64 + rng.next_f64()) / m as f64,
                        );
                        let d = light.position - x;
                        let r2 = d.length_squared();
                        let k = p.normal.dot(d).max(0.0) / (r2 * r2.sqrt());
                        sk += k;
                        if !partial.iter().any(|&s| occ[s].blocks(x, light.position)) {
                            skv += k;
                        }
                    }
                }
                if sk > 0.0 {
                    skv / sk
                } else {
                    0.0
                }
            };
            for (c, o) in out[i].0.iter_mut().enumerate() {
                *o += p.albedo[c] / PI * light.intensity[c] * omega * visible / p.area;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solid_angle_of_a_cube_face_is_a_sixth_of_the_sphere() {
        // From the centre of the cube [-1,1]³ each face subtends 4π/6.
        let face = [
            DVec3::new(-1.0, -1.0, 1.0),
            DVec3::new(1.0, -1.0, 1.0),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(-1.0, 1.0, 1.0),
        ];
        let omega = polygon_solid_angle(&face, -DVec3::Z, DVec3::ZERO);
        assert!((omega - 4.0 * PI / 6.0).abs() < 1e-12, "{omega}");
        // Seen from behind: nothing (one-sided).
        assert_eq!(polygon_solid_angle(&face, DVec3::Z, DVec3::ZERO), 0.0);
    }
}
