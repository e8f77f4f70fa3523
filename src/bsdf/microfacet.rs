//! Isotropic microfacet distributions (Beckmann and GGX), Smith masking and
//! normal sampling, in the local frame (normal +z): docs/bsdf.md (B7)–(B13).
//!
//! Input: a roughness α and a direction; output: densities D(m), masking
//! G₁(v, m), sampled microfacet normals and their solid-angle densities.
//! Walter et al. 2007 ("Microfacet models for refraction through rough
//! surfaces") for D and G; Heitz 2014 ("Understanding the masking-shadowing
//! function") for the distribution of visible normals; Heitz 2018 ("Sampling
//! the GGX distribution of visible normals", JCGT 7(4)) for GGX sampling and
//! Jakob 2014 ("An improved visible normal sampling routine for the Beckmann
//! distribution") for the Beckmann slope inversion.

use glam::DVec3;
use std::f64::consts::PI;

/// Which normal distribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MicrofacetType {
    /// Beckmann: Gaussian random slopes, std. dev. α/√2 per axis (B7).
    Beckmann,
    /// GGX / Trowbridge–Reitz: long-tailed (B8).
    Ggx,
}

impl MicrofacetType {
    /// Mitsuba's name (`distribution = "…"`).
    pub fn label(self) -> &'static str {
        match self {
            MicrofacetType::Beckmann => "beckmann",
            MicrofacetType::Ggx => "ggx",
        }
    }
}

/// An isotropic microfacet distribution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Microfacet {
    /// Beckmann or GGX.
    pub kind: MicrofacetType,
    /// Roughness α (Beckmann: RMS slope), at least [`Microfacet::MIN_ALPHA`].
    pub alpha: f64,
    /// Sample visible normals (B11) instead of D(m) cos θm (B12).
    pub sample_visible: bool,
}

/// Below this product D(m)·cos θm the density is taken as 0, as Mitsuba 3
/// does, so that nearly-impossible normals cannot produce inf/NaN later.
const D_FLOOR: f64 = 1e-20;

impl Microfacet {
    /// Smallest roughness: Mitsuba 3 clamps α to 10⁻⁴ (a smooth surface
    /// should use the smooth plugin instead).
    pub const MIN_ALPHA: f64 = 1e-4;

    /// A distribution with roughness `alpha`, clamped to at least
    /// [`Microfacet::MIN_ALPHA`].
    pub fn new(kind: MicrofacetType, alpha: f64, sample_visible: bool) -> Self {
        Microfacet {
            kind,
            alpha: alpha.max(Self::MIN_ALPHA),
            sample_visible,
        }
    }

    /// Normal distribution D(m) per unit solid angle of m (unit), (B7)/(B8);
    /// zero for m below the surface. ∫ D(m) cos θm dωm = 1.
    pub fn d(&self, m: DVec3) -> f64 {
        let cos = m.z;
        if cos <= 0.0 {
            return 0.0;
        }
        let a2 = self.alpha * self.alpha;
        let xy2 = m.x * m.x + m.y * m.y;
        let cos2 = cos * cos;
        let d = match self.kind {
            MicrofacetType::Beckmann => (-xy2 / (a2 * cos2)).exp() / (PI * a2 * cos2 * cos2),
            MicrofacetType::Ggx => {
                let t = xy2 / a2 + cos2;
                1.0 / (PI * a2 * t * t)
            }
        };
        if d * cos > D_FLOOR {
            d
        } else {
            0.0
        }
    }

    /// Smith's masking function G₁(v, m) (B9)/(B10): the fraction of
    /// microfacets with normal m visible from v. Zero when v sees the back
    /// of m or m lies on the other side of the surface from v.
    pub fn smith_g1(&self, v: DVec3, m: DVec3) -> f64 {
        if v.dot(m) * v.z <= 0.0 {
            return 0.0;
        }
        let xy2 = self.alpha * self.alpha * (v.x * v.x + v.y * v.y);
        if xy2 == 0.0 {
            return 1.0; // perpendicular incidence: nothing is masked
        }
        // α² tan²θv
        let t2 = xy2 / (v.z * v.z);
        match self.kind {
            MicrofacetType::Ggx => 2.0 / (1.0 + (1.0 + t2).sqrt()),
            MicrofacetType::Beckmann => {
                // Walter et al. 2007 eq. (27): rational fit in a = 1/(α tan θ),
                // relative error < 0.35 %; exactly 1 from a = 1.6 on.
                let a = 1.0 / t2.sqrt();
                if a >= 1.6 {
                    1.0
                } else {
                    (3.535 * a + 2.181 * a * a) / (1.0 + 2.276 * a + 2.577 * a * a)
                }
            }
        }
    }

    /// The exact Smith G₁ that normalises the visible-normal density (B11):
    /// for GGX the closed form of [`Microfacet::smith_g1`] itself; for
    /// Beckmann 2 / (1 + erf(a) + e^{−a²}/(a√π)), a = 1/(α tan θ) (Walter et
    /// al. 2007 eq. (25) through Λ). Mitsuba 3 normalises its Beckmann pdf
    /// with the rational fit instead, which leaves its pdf up to 0.35 % off
    /// the density its sampler actually draws (a bias of that size in
    /// BSDF-sampled estimates); with the exact normaliser our pdf is the
    /// sampler's density and eval — Mitsuba's, fit included — is unchanged.
    pub fn smith_g1_exact(&self, v: DVec3, m: DVec3) -> f64 {
        if self.kind == MicrofacetType::Ggx {
            return self.smith_g1(v, m);
        }
        if v.dot(m) * v.z <= 0.0 {
            return 0.0;
        }
        let xy2 = self.alpha * self.alpha * (v.x * v.x + v.y * v.y);
        if xy2 == 0.0 {
            return 1.0;
        }
        let a = v.z.abs() / xy2.sqrt();
        let erf = statrs::function::erf::erf(a);
        2.0 / (1.0 + erf + (-a * a).exp() / (a * PI.sqrt()))
    }

    /// Separable shadowing–masking G(wi, wo, m) = G₁(wi, m) G₁(wo, m) (B10).
    pub fn g(&self, wi: DVec3, wo: DVec3, m: DVec3) -> f64 {
        self.smith_g1(wi, m) * self.smith_g1(wo, m)
    }

    /// Density per unit solid angle of m of [`Microfacet::sample_normal`]:
    /// the visible-normal density D_wi(m) = G₁(wi, m) |wi·m| D(m) / cos θi
    /// with the exact G₁ (B11), or D(m) cos θm (B12).
    pub fn pdf_normal(&self, wi: DVec3, m: DVec3) -> f64 {
        let d = self.d(m);
        if self.sample_visible {
            d * self.smith_g1_exact(wi, m) * wi.dot(m).abs() / wi.z
        } else {
            d * m.z
        }
    }

    /// A microfacet normal for the view direction `wi` (cos θi > 0) from
    /// two uniform numbers in [0, 1); its density is [`Microfacet::pdf_normal`].
    pub fn sample_normal(&self, wi: DVec3, u: [f64; 2]) -> DVec3 {
        if !self.sample_visible {
            return self.sample_all_normals(u);
        }
        match self.kind {
            MicrofacetType::Ggx => self.sample_visible_ggx(wi, u),
            MicrofacetType::Beckmann => self.sample_visible_beckmann(wi, u),
        }
    }

    /// m with density D(m) cos θm: φ uniform, tan²θm by inverting the
    /// radial CDF, (B12).
    fn sample_all_normals(&self, u: [f64; 2]) -> DVec3 {
        let a2 = self.alpha * self.alpha;
        let tan2 = match self.kind {
            // P(tan²θ ≤ x) = 1 − exp(−x/α²)
            MicrofacetType::Beckmann => -a2 * (-u[0]).ln_1p(),
            // P(tan²θ ≤ x) = x / (α² + x)
            MicrofacetType::Ggx => a2 * u[0] / (1.0 - u[0]),
        };
        let cos = 1.0 / (1.0 + tan2).sqrt();
        let sin = (1.0 - cos * cos).max(0.0).sqrt();
        let phi = 2.0 * PI * u[1];
        DVec3::new(sin * phi.cos(), sin * phi.sin(), cos)
    }

    /// GGX visible normals by Heitz 2018 (B13): in the stretched
    /// configuration (α = 1) the visible normals are the projection of a
    /// uniformly sampled disk onto the hemisphere around the view, the disk
    /// being cut by the horizon; un-stretching gives m.
    fn sample_visible_ggx(&self, wi: DVec3, u: [f64; 2]) -> DVec3 {
        let a = self.alpha;
        let v = DVec3::new(a * wi.x, a * wi.y, wi.z).normalize();
        // An orthonormal basis (t1, t2, v) with t1 horizontal.
        let len2 = v.x * v.x + v.y * v.y;
        let t1 = if len2 > 0.0 {
            DVec3::new(-v.y, v.x, 0.0) / len2.sqrt()
        } else {
            DVec3::X
        };
        let t2 = v.cross(t1);
        // A uniform point of the unit disk, its second coordinate squeezed
        // into the part of the disk not hidden behind the horizon.
        let r = u[0].sqrt();
        let phi = 2.0 * PI * u[1];
        let p1 = r * phi.cos();
        let mut p2 = r * phi.sin();
        let s = 0.5 * (1.0 + v.z);
        p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * p2;
        // Lift onto the hemisphere around v, then un-stretch.
        let h = p1 * t1 + p2 * t2 + (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt() * v;
        DVec3::new(a * h.x, a * h.y, h.z.max(0.0)).normalize()
    }

    /// Beckmann visible normals (B13): stretch the view to α = 1, sample the
    /// visible slopes there (the slope across the plane of incidence is an
    /// independent Gaussian; the one along it is found by inverting its CDF
    /// C(x) (B13) with a bracketed Newton iteration), rotate to the view's
    /// azimuth and un-stretch. Mitsuba 3 inverts C with three Newton steps
    /// from an analytic first guess (Jakob 2014); we iterate to convergence,
    /// so the density is the same and exact to f64 rounding.
    fn sample_visible_beckmann(&self, wi: DVec3, u: [f64; 2]) -> DVec3 {
        let a = self.alpha;
        let v = DVec3::new(a * wi.x, a * wi.y, wi.z).normalize();
        // Keep u away from 0 and 1, where the inverse error functions diverge
        // (a truncation of probability 2·10⁻¹², far below any test's power;
        // Mitsuba clamps at 10⁻⁶).
        const U_EPS: f64 = 1e-12;
        let u0 = u[0].clamp(U_EPS, 1.0 - U_EPS);
        let u1 = u[1].clamp(U_EPS, 1.0 - U_EPS);
        let x = beckmann_visible_slope_x(v.z, u0);
        let y = statrs::function::erf::erf_inv(2.0 * u1 - 1.0);
        // Rotate the slopes to the azimuth of the view, then un-stretch.
        let len = (v.x * v.x + v.y * v.y).sqrt();
        let (cos_phi, sin_phi) = if len > 0.0 {
            (v.x / len, v.y / len)
        } else {
            (1.0, 0.0)
        };
        let sx = (cos_phi * x - sin_phi * y) * a;
        let sy = (sin_phi * x + cos_phi * y) * a;
        DVec3::new(-sx, -sy, 1.0).normalize()
    }
}

/// GGX's D(m) (B8) in `f32` and without branches, for the tracer's lanes
/// (`trace::lanes`): [`Microfacet::d`] for [`MicrofacetType::Ggx`], zero
/// below the surface and where D(m)·cos θm is under the floor.
#[inline(always)]
pub fn ggx_d_f32(m: [f32; 3], alpha: f32) -> f32 {
    let a2 = alpha * alpha;
    let xy2 = m[0] * m[0] + m[1] * m[1];
    let t = xy2 / a2 + m[2] * m[2];
    let d = 1.0 / (std::f32::consts::PI * a2 * t * t);
    if m[2] > 0.0 && d * m[2] > D_FLOOR as f32 {
        d
    } else {
        0.0
    }
}

/// GGX's Smith G₁(v, m) (B9) in `f32`, for the lanes: [`Microfacet::smith_g1`]
/// for [`MicrofacetType::Ggx`] (1 at perpendicular incidence, 0 where v
/// sees the back of m or m lies across the surface from v).
#[inline(always)]
pub fn ggx_g1_f32(v: [f32; 3], m: [f32; 3], alpha: f32) -> f32 {
    let vm = v[0] * m[0] + v[1] * m[1] + v[2] * m[2];
    let t2 = alpha * alpha * (v[0] * v[0] + v[1] * v[1]) / (v[2] * v[2]);
    let g = 2.0 / (1.0 + (1.0 + t2).sqrt());
    if vm * v[2] > 0.0 {
        g
    } else {
        0.0
    }
}

/// GGX visible normals by Heitz 2018 (B13) in `f32`, for the lanes: the
/// construction of [`Microfacet::sample_normal`] (visible, GGX) for the
/// view `wi` (cos θi > 0) from two uniform numbers, with the lanes'
/// polynomial sine and cosine.
#[inline(always)]
pub fn ggx_sample_visible_f32(wi: [f32; 3], alpha: f32, u: [f32; 2]) -> [f32; 3] {
    let a = alpha;
    let v = normalize_f32([a * wi[0], a * wi[1], wi[2]]);
    // t1 horizontal (x where v is vertical), t2 = v × t1.
    let len2 = v[0] * v[0] + v[1] * v[1];
    let inv = 1.0 / len2.sqrt();
    let (t1x, t1y) = if len2 > 0.0 {
        (-v[1] * inv, v[0] * inv)
    } else {
        (1.0, 0.0)
    };
    let t2 = [-v[2] * t1y, v[2] * t1x, v[0] * t1y - v[1] * t1x];
    let r = u[0].sqrt();
    let (sin, cos) = crate::sampling::sincos_2pi_f32(u[1]);
    let p1 = r * cos;
    let s = 0.5 * (1.0 + v[2]);
    let p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * (r * sin);
    let pz = (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt();
    let h = [
        p1 * t1x + p2 * t2[0] + pz * v[0],
        p1 * t1y + p2 * t2[1] + pz * v[1],
        p2 * t2[2] + pz * v[2],
    ];
    normalize_f32([a * h[0], a * h[1], h[2].max(0.0)])
}

/// v/|v| in `f32`.
#[inline(always)]
pub fn normalize_f32(v: [f32; 3]) -> [f32; 3] {
    let inv = 1.0 / (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] * inv, v[1] * inv, v[2] * inv]
}

/// The slope x̃ (along the plane of incidence) of a visible Beckmann
/// microfacet at α = 1, view at cos θ = `cos`, with probability `u` of being
/// smaller (B13): solves C(x̃) = u·C(cot θ) with
/// C(x) = erfc(−x) + tan θ/√π · exp(−x²), which increases on (−∞, cot θ].
fn beckmann_visible_slope_x(cos: f64, u: f64) -> f64 {
    use statrs::function::erf::{erfc, erfc_inv};
    let sin = (1.0 - cos * cos).max(0.0).sqrt();
    let tan = sin / cos;
    if tan < 1e-12 {
        // Normal incidence: C(x) = erfc(−x) (tan θ/√π·e^{−x²} < 1e-12 is
        // below the solver's tolerance anyway).
        return -erfc_inv(2.0 * u);
    }
    let cot = cos / sin;
    let inv_sqrt_pi = 1.0 / PI.sqrt();
    let c = |x: f64| erfc(-x) + tan * inv_sqrt_pi * (-x * x).exp();
    let target = u * c(cot);
    // Bracket: C(−8) < 1e-27 (1 + tan θ) lies below any target
    // (u ≥ 1e-12 and C(cot θ) ≥ 1 + tan θ·e^{−cot²θ}/√π), and from x = 8 on
    // C is within 1e-28 of its maximum, far below the gap 1e-12·C(cot θ).
    let (mut lo, mut hi) = (-8.0f64, cot.min(8.0));
    let mut x = 0.0f64.clamp(lo, hi);
    for _ in 0..100 {
        let f = c(x) - target;
        if f > 0.0 {
            hi = x;
        } else {
            lo = x;
        }
        let dc = 2.0 * inv_sqrt_pi * (-x * x).exp() * (1.0 - x * tan);
        let newton = x - f / dc;
        let next = if dc > 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if (next - x).abs() <= 1e-14 * (1.0 + x.abs()) || hi - lo <= 1e-14 * (1.0 + x.abs()) {
            return next;
        }
        x = next;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ggx_f32_lane_forms_are_the_f64_ones_to_f32_rounding() {
        // D, G₁ and the visible-normal sample in f32 against the f64 methods
        // on random directions, α from 0.05 to 0.8: relative 2e-4 for D
        // (its 1/t² amplifies the rounding of t by 2, and D spans orders of
        // magnitude), absolute 2e-5 for G₁ and 2e-4 for the sampled normal
        // (the polynomial sine and cosine are ~1e-7 off, the √ of 1 − p₁²
        // amplifies rounding near the rim). Zero cases exactly zero.
        use crate::sampling::{Pcg32, RandomStream};
        let mut rng = Pcg32::for_item(5, 6, 7);
        let mut u = || rng.next_f64();
        for trial in 0..20_000 {
            let alpha = 0.05 + 0.75 * u();
            let mf = Microfacet::new(MicrofacetType::Ggx, alpha, true);
            let a = alpha as f32;
            let (th, ph) = (1.5 * u(), 2.0 * PI * u());
            let wi = dir(th, ph);
            let f = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32];
            let back = |v: [f32; 3]| DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64);
            let (u0, u1) = ((u() as f32), (u() as f32));
            let m32 = ggx_sample_visible_f32(f(wi), a, [u0, u1]);
            let m64 = mf.sample_normal(back(f(wi)), [u0 as f64, u1 as f64]);
            assert!(
                (back(m32) - m64).length() < 2e-4,
                "trial {trial}: {m32:?} vs {m64}"
            );
            // D and G₁ at the sampled normal and at an arbitrary one.
            let other = dir(1.6 * u(), 2.0 * PI * u());
            for m in [m64, other] {
                let m = back(f(m));
                let (d32, d64) = (ggx_d_f32(f(m), a) as f64, mf.d(m));
                if d64 == 0.0 {
                    assert_eq!(d32, 0.0, "trial {trial}");
                } else {
                    assert!((d32 - d64).abs() <= 2e-4 * d64, "D {d32} vs {d64}");
                }
                let wiv = back(f(wi));
                let (g32, g64) = (ggx_g1_f32(f(wiv), f(m), a) as f64, mf.smith_g1(wiv, m));
                assert!((g32 - g64).abs() < 2e-5, "G1 {g32} vs {g64}");
            }
        }
        // Perpendicular view: G₁ = 1 exactly; m below the surface: D = 0.
        assert_eq!(ggx_g1_f32([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], 0.3), 1.0);
        assert_eq!(ggx_d_f32([0.6, 0.0, -0.8], 0.3), 0.0);
    }

    /// ∫ over the upper hemisphere of g(θ) dω for an azimuth-independent g,
    /// by composite Gauss–Legendre in θ: n panels × 8 nodes (error well
    /// below 1e-10 for the smooth integrands here when n ≥ 200).
    fn integrate_theta(g: impl Fn(f64) -> f64, theta_max: f64, n: usize) -> f64 {
        let (x, w) = gauss_legendre_8();
        let h = theta_max / n as f64;
        let mut s = 0.0;
        for p in 0..n {
            for k in 0..8 {
                let t = (p as f64 + 0.5 + 0.5 * x[k]) * h;
                s += 0.5 * h * w[k] * g(t) * t.sin();
            }
        }
        2.0 * PI * s
    }

    /// Nodes and weights of 8-point Gauss–Legendre on [−1, 1].
    pub(crate) fn gauss_legendre_8() -> ([f64; 8], [f64; 8]) {
        let x = [
            -0.960_289_856_497_536_2,
            -0.796_666_477_413_626_7,
            -0.525_532_409_916_329,
            -0.183_434_642_495_649_8,
            0.183_434_642_495_649_8,
            0.525_532_409_916_329,
            0.796_666_477_413_626_7,
            0.960_289_856_497_536_2,
        ];
        let w = [
            0.101_228_536_290_376_26,
            0.222_381_034_453_374_47,
            0.313_706_645_877_887_3,
            0.362_683_783_378_362,
            0.362_683_783_378_362,
            0.313_706_645_877_887_3,
            0.222_381_034_453_374_47,
            0.101_228_536_290_376_26,
        ];
        (x, w)
    }

    fn dir(theta: f64, phi: f64) -> DVec3 {
        DVec3::new(
            theta.sin() * phi.cos(),
            theta.sin() * phi.sin(),
            theta.cos(),
        )
    }

    #[test]
    fn microfacet_projected_area_is_one() {
        // ∫ D(m) cos θm dωm = 1 (B7)/(B8). Quadrature error < 1e-9 with 2000
        // panels even for the narrow α = 0.05 lobe (GGX's tail beyond the
        // last panel is 0 here: θ_max = π/2 exactly).
        for kind in [MicrofacetType::Beckmann, MicrofacetType::Ggx] {
            for alpha in [0.05, 0.2, 0.6, 1.0] {
                let mf = Microfacet::new(kind, alpha, true);
                let i = integrate_theta(|t| mf.d(dir(t, 0.3)) * t.cos(), PI / 2.0, 2000);
                assert!((i - 1.0).abs() < 1e-9, "{kind:?} α={alpha}: ∫D cos = {i}");
            }
        }
    }

    /// Exact Smith G₁ of the Beckmann distribution, from the Smith Λ
    /// (Walter et al. 2007 eq. 25): G₁ = 2 / (1 + erf(a) + e^{−a²}/(a√π)),
    /// a = 1/(α tan θ).
    fn beckmann_g1_reference(alpha: f64, cos: f64) -> f64 {
        let tan = (1.0 - cos * cos).sqrt() / cos;
        let a = 1.0 / (alpha * tan);
        let erf = statrs::function::erf::erf(a);
        2.0 / (1.0 + erf + (-a * a).exp() / (a * PI.sqrt()))
    }

    #[test]
    fn visible_normals_integrate_to_one_and_beckmann_fit_is_within_its_bound() {
        // ∫ G₁(wi, m) max(0, wi·m) D(m) dωm = cos θi is the definition of the
        // Smith G₁ (Heitz 2014 eq. 2); it holds exactly for GGX's closed
        // form and Beckmann's erf form, and to the rational fit's < 0.35 %
        // for Mitsuba's Beckmann G₁ (Walter et al. 2007). Tolerance 1e-5:
        // the quadrature error of this 400 × 400-node grid, measured
        // ≤ 1.6e-6 (at θi = 1.5, where the kink of max(0, wi·m) is worst).
        let (x, w) = gauss_legendre_8();
        for kind in [MicrofacetType::Beckmann, MicrofacetType::Ggx] {
            for alpha in [0.2, 0.6, 1.0] {
                let mf = Microfacet::new(kind, alpha, true);
                for theta_i in [0.0f64, 0.7, 1.2, 1.5] {
                    let wi = dir(theta_i, 0.0);
                    let (nt, np) = (50, 50);
                    let mut s = 0.0;
                    for it in 0..nt {
                        for kt in 0..8 {
                            let t = (it as f64 + 0.5 + 0.5 * x[kt]) * (PI / 2.0) / nt as f64;
                            for ip in 0..np {
                                for kp in 0..8 {
                                    let p = (ip as f64 + 0.5 + 0.5 * x[kp]) * 2.0 * PI / np as f64;
                                    let m = dir(t, p);
                                    let g = mf.d(m) * wi.dot(m).max(0.0);
                                    s += w[kt] * w[kp] * g * t.sin();
                                }
                            }
                        }
                    }
                    let proj = s * 0.25 * (PI / 2.0 / nt as f64) * (2.0 * PI / np as f64);
                    // G₁ for a generic m on the visible side (it only depends on wi).
                    let g1 = mf.smith_g1(wi, DVec3::Z);
                    let ratio = g1 * proj / wi.z;
                    let tol = match kind {
                        MicrofacetType::Ggx => 1e-5,
                        MicrofacetType::Beckmann => 3.5e-3,
                    };
                    assert!(
                        (ratio - 1.0).abs() < tol,
                        "{kind:?} α={alpha} θi={theta_i}: G₁·∫… /cos = {ratio}, tol {tol}"
                    );
                    if kind == MicrofacetType::Beckmann && theta_i > 0.0 {
                        let ex = beckmann_g1_reference(mf.alpha, wi.z);
                        assert!((mf.smith_g1_exact(wi, DVec3::Z) - ex).abs() < 1e-15);
                        assert!((g1 / ex - 1.0).abs() < 3.5e-3, "fit {g1} vs exact {ex}");
                        // And the quadrature agrees with the exact G₁ (1e-6).
                        assert!((ex * proj / wi.z - 1.0).abs() < 1e-5);
                    }
                }
            }
        }
    }

    #[test]
    fn alpha_is_clamped_like_mitsuba() {
        assert_eq!(Microfacet::new(MicrofacetType::Ggx, 0.0, true).alpha, 1e-4);
        assert_eq!(Microfacet::new(MicrofacetType::Ggx, 0.3, true).alpha, 0.3);
    }

    #[test]
    fn beckmann_slope_inversion_hits_its_target() {
        // C(x̃)/C(cot θ) = u to 1e-12 (the solver's tolerance on x̃ is 1e-14,
        // and |C'| ≤ 2/√π·(1 + …) keeps the error in C of that order).
        use statrs::function::erf::erfc;
        for cos in [0.999, 0.7, 0.2, 0.02] {
            let sin = (1.0f64 - cos * cos).sqrt();
            let (tan, cot) = (sin / cos, cos / sin);
            let c = |x: f64| erfc(-x) + tan / PI.sqrt() * (-x * x).exp();
            for k in 1..100 {
                let u = k as f64 / 100.0;
                let x = beckmann_visible_slope_x(cos, u);
                assert!(x <= cot + 1e-12);
                let got = c(x) / c(cot);
                assert!((got - u).abs() < 1e-12, "cos {cos} u {u}: {got}");
            }
        }
    }
}
