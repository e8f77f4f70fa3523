//! Direction cells of the directional operator (docs/directional.md).
//!
//! Input: a scene's materials and patches; output: the cells — the unknowns
//! of L = Le + K L once some surface is not diffuse — and each binned
//! material's bin-to-bin BSDF table. A diffuse patch keeps one cell; a
//! glossy, plastic or glass patch gets M bins of its outgoing hemisphere
//! (glass: both hemispheres, 2M), each of projected measure μ = π A / M
//! [directional (D1)]: the bins are an n×n grid (M = n²) of the unit square
//! carried to the disk by Shirley and Chiu's concentric map and lifted to the
//! hemisphere (Malley), so equal square area is equal projected solid angle.
//! A planar perfect or smooth mirror (`conductor`) carries no bins: its
//! cells are indexed by the patch they send light to ([`super::directional`],
//! (D5)).

use crate::bsdf::Bsdf;
use crate::radiance::Rgb;
use glam::{DVec2, DVec3};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// Shirley–Chiu concentric map, unit square [0,1]² → unit disk.
pub fn square_to_disk(u: f64, v: f64) -> DVec2 {
    let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
    if a == 0.0 && b == 0.0 {
        return DVec2::ZERO;
    }
    let (r, phi) = if a.abs() > b.abs() {
        (a, FRAC_PI_4 * (b / a))
    } else {
        (b, FRAC_PI_2 - FRAC_PI_4 * (a / b))
    };
    DVec2::new(r * phi.cos(), r * phi.sin())
}

/// The inverse of [`square_to_disk`]: unit disk → [0,1]².
pub fn disk_to_square(p: DVec2) -> (f64, f64) {
    let r = p.length();
    if r == 0.0 {
        return (0.5, 0.5);
    }
    let mut phi = p.y.atan2(p.x);
    if phi < -FRAC_PI_4 {
        phi += 2.0 * PI;
    }
    let k = 4.0 / PI;
    let (a, b) = if phi < FRAC_PI_4 {
        (r, phi * k * r)
    } else if phi < 3.0 * FRAC_PI_4 {
        ((FRAC_PI_2 - phi) * k * r, r)
    } else if phi < 5.0 * FRAC_PI_4 {
        (-r, -(phi - PI) * k * r)
    } else {
        (-(FRAC_PI_2 - (phi - PI)) * k * r, -r)
    };
    (
        ((a + 1.0) * 0.5).clamp(0.0, 1.0),
        ((b + 1.0) * 0.5).clamp(0.0, 1.0),
    )
}

/// The bins of one hemisphere: an n×n grid of the concentric square.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bins {
    /// Grid cells per axis; M = n².
    pub n: usize,
    /// Whether both hemispheres carry bins (glass): bins M..2M are the back.
    pub two_sided: bool,
}

impl Bins {
    /// Bins per hemisphere, M = n².
    pub fn per_side(&self) -> usize {
        self.n * self.n
    }

    /// All bins, M or 2M.
    pub fn count(&self) -> usize {
        self.per_side() * if self.two_sided { 2 } else { 1 }
    }

    /// The bin of a local direction (+z the normal) or `None` on a side
    /// without bins (the back of a one-sided surface) or exactly in the plane.
    pub fn bin_of(&self, w: DVec3) -> Option<usize> {
        if w.z == 0.0 || (w.z < 0.0 && !self.two_sided) {
            return None;
        }
        let (u, v) = disk_to_square(DVec2::new(w.x, w.y));
        let n = self.n;
        let iu = ((u * n as f64) as usize).min(n - 1);
        let iv = ((v * n as f64) as usize).min(n - 1);
        Some(iu * n + iv + if w.z < 0.0 { self.per_side() } else { 0 })
    }

    /// The local direction of bin `b` at parameters (s, t) ∈ [0,1]² inside
    /// it: uniform (s, t) gives a direction ∝ cos θ within the bin.
    pub fn direction(&self, b: usize, s: f64, t: f64) -> DVec3 {
        let m = self.per_side();
        let (back, k) = (b >= m, b % m);
        let (iu, iv) = (k / self.n, k % self.n);
        let n = self.n as f64;
        let d = square_to_disk((iu as f64 + s) / n, (iv as f64 + t) / n);
        let z = (1.0 - d.length_squared()).max(0.0).sqrt();
        DVec3::new(d.x, d.y, if back { -z } else { z })
    }
}

/// How a patch carries directions (the rule is in docs/directional.md, (D2)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CellKind {
    /// One cell: radiance independent of direction.
    Diffuse,
    /// M (or 2M) bins with the material's table (index into the tables).
    Binned {
        /// Which [`BsdfTable`].
        table: usize,
        /// The bins.
        bins: Bins,
    },
    /// A planar mirror (smooth `conductor`): cells per receiving patch.
    Mirror,
}

/// Default grid size n (M = n² bins per hemisphere) for a BSDF, (D2): a
/// GGX/Beckmann lobe of roughness α covers about α² of the projected
/// hemisphere, so n = round(1/α) clamped to 2..=8; a smooth coating
/// (plastic) or glass, whose delta lobes no bin grid resolves, n = 4.
pub fn default_grid(bsdf: &Bsdf) -> usize {
    match bsdf {
        Bsdf::RoughConductor(b) => (1.0 / b.distribution.alpha).round().clamp(2.0, 8.0) as usize,
        _ => 4,
    }
}

/// The bin-to-bin BSDF of one material, (D3):
/// R[a][a'] = (M/π) ∫_a ∫_a' f(ω', ω) cos θ' cos θ dω' dω, the outgoing
/// radiance averaged over bin a for unit radiance arriving from bin a'.
#[derive(Clone, Debug, PartialEq)]
pub struct BsdfTable {
    /// The bins.
    pub bins: Bins,
    /// Row-major count×count, per channel.
    pub r: Vec<Rgb>,
}

impl BsdfTable {
    /// Tabulates `bsdf` with q×q midpoints per bin for the smooth part
    /// (q⁴ evaluations per bin pair) and the delta lobes' exact specular
    /// directions at the q×q points of the outgoing bin. Reciprocal BSDFs
    /// (all but glass) are symmetrised, R = (R + Rᵀ)/2, so μ_a R[a][a'] =
    /// μ_a' R[a'][a] holds to rounding (equal measures).
    pub fn new(bsdf: &Bsdf, bins: Bins, q: usize) -> Self {
        let c = bins.count();
        let q = q.max(1);
        let pts: Vec<Vec<DVec3>> = (0..c)
            .map(|b| {
                (0..q * q)
                    .map(|k| {
                        let (s, t) = (
                            ((k / q) as f64 + 0.5) / q as f64,
                            ((k % q) as f64 + 0.5) / q as f64,
                        );
                        bins.direction(b, s, t)
                    })
                    .collect()
            })
            .collect();
        let mut r = vec![Rgb::ZERO; c * c];
        let w = 1.0 / (q * q) as f64;
        let scale = PI / bins.per_side() as f64;
        // Smooth part: (π/M) E[f] over point pairs, f = eval/|cos θ'|.
        if !matches!(bsdf, Bsdf::Conductor(_) | Bsdf::Dielectric(_)) {
            for a in 0..c {
                for a2 in 0..c {
                    let mut s = Rgb::ZERO;
                    for wo in &pts[a] {
                        for wi in &pts[a2] {
                            let cz = wi.z.abs();
                            if cz > 0.0 {
                                // Mitsuba: wi towards the camera = our outgoing.
                                s += bsdf.eval(*wo, *wi) * (1.0 / cz);
                            }
                        }
                    }
                    r[a * c + a2] += s * (scale * w * w);
                }
            }
        }
        // Delta lobes: the specular direction of each point of bin a.
        if bsdf.has_delta() {
            for a in 0..c {
                for wo in &pts[a] {
                    // u_lobe = 0 picks the reflection, 1 − ε the refraction
                    // (glass); each call keeps only its own lobe, so total
                    // internal reflection (R = 1, both calls reflect) counts once.
                    for (k, u_lobe) in [0.0, 1.0 - 1e-12].into_iter().enumerate() {
                        if let Some(smp) = bsdf.sample(*wo, u_lobe, [0.5, 0.5]) {
                            let reflected = smp.wo.z * wo.z > 0.0;
                            if !smp.delta || reflected != (k == 0) {
                                continue;
                            }
                            if let Some(b2) = bins.bin_of(smp.wo) {
                                r[a * c + b2] += smp.weight * (smp.pdf * w);
                            }
                        }
                        if !matches!(bsdf, Bsdf::Dielectric(_)) {
                            break;
                        }
                    }
                }
            }
        }
        if !matches!(bsdf, Bsdf::Dielectric(_)) {
            for a in 0..c {
                for b in a + 1..c {
                    let m = (r[a * c + b] + r[b * c + a]) * 0.5;
                    r[a * c + b] = m;
                    r[b * c + a] = m;
                }
            }
        }
        BsdfTable { bins, r }
    }

    /// R[a][a'].
    pub fn get(&self, a: usize, a2: usize) -> Rgb {
        self.r[a * self.bins.count() + a2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concentric_map_round_trips() {
        // Float bound: atan2/cos/sin to a few ulps, 1e-12 is generous.
        for k in 0..400 {
            let (u, v) = ((k / 20) as f64 / 19.0, (k % 20) as f64 / 19.0);
            let (u2, v2) = disk_to_square(square_to_disk(u, v));
            assert!(
                (u - u2).abs() < 1e-12 && (v - v2).abs() < 1e-12,
                "{u} {v} {u2} {v2}"
            );
        }
    }

    #[test]
    fn bins_find_their_own_directions() {
        let bins = Bins {
            n: 5,
            two_sided: true,
        };
        for b in 0..bins.count() {
            for (s, t) in [(0.5, 0.5), (0.01, 0.99), (0.99, 0.02)] {
                assert_eq!(bins.bin_of(bins.direction(b, s, t)), Some(b));
            }
        }
    }

    #[test]
    fn glass_table_counts_total_internal_reflection_once() {
        // Inside, a bin whose q² directions all lie beyond the critical
        // angle reflects totally: its row sums to R = 1 exactly (not 2: both
        // lobe choices reflect there). Outside, R + T/η² = 1 bounds a row.
        let eta = 1.5;
        let bsdf = Bsdf::Dielectric(crate::bsdf::Dielectric {
            eta,
            ..Default::default()
        });
        let (bins, q) = (
            Bins {
                n: 8,
                two_sided: true,
            },
            4,
        );
        let t = BsdfTable::new(&bsdf, bins, q);
        let m = bins.per_side();
        let mut tir = 0;
        for a in 0..2 * m {
            let row: f64 = (0..2 * m).map(|b| t.get(a, b)[0]).sum();
            if a < m {
                assert!(row <= 1.0 + 1e-12, "front row {a} sums to {row}");
                continue;
            }
            let all_tir = (0..q * q).all(|k| {
                let d = bins.direction(
                    a,
                    ((k / q) as f64 + 0.5) / q as f64,
                    ((k % q) as f64 + 0.5) / q as f64,
                );
                (1.0 - d.z * d.z) * eta * eta > 1.0
            });
            if all_tir {
                tir += 1;
                assert!((row - 1.0).abs() < 1e-12, "TIR row {a} sums to {row}");
            }
        }
        assert!(tir > 0, "some back bin lies beyond the critical angle");
    }

    #[test]
    fn diffuse_table_is_albedo_over_bins() {
        // f = ρ/π: R[a][a'] = (π/M)(ρ/π) = ρ/M exactly (constant integrand),
        // so every row sums to ρ.
        let bsdf = Bsdf::Diffuse(crate::bsdf::Diffuse {
            reflectance: Rgb::splat(0.6),
        });
        let t = BsdfTable::new(
            &bsdf,
            Bins {
                n: 3,
                two_sided: false,
            },
            3,
        );
        for a in 0..9 {
            let s: f64 = (0..9).map(|b| t.get(a, b)[0]).sum();
            assert!((s - 0.6).abs() < 1e-12, "{s}");
        }
    }
}
