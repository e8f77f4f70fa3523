//! Fresnel reflectance and the mirror and refraction directions, in the
//! local shading frame (normal +z): docs/bsdf.md (B3)–(B6).
//!
//! Input: cosines and relative indices of refraction; output: unpolarised
//! reflectances and directions. Shared by every BSDF of this module.

use crate::radiance::Rgb;
use glam::DVec3;

/// Result of the dielectric Fresnel equations at one interface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FresnelDielectric {
    /// Unpolarised reflectance R in [0, 1] (1 under total internal reflection).
    pub r: f64,
    /// Signed cosine of the refracted direction: opposite in sign to the
    /// incident cosine; 0 under total internal reflection.
    pub cos_t: f64,
    /// Relative index in the direction of travel (η entering, 1/η leaving).
    pub eta_it: f64,
    /// Its reciprocal: the scale of the tangential part of the refracted direction.
    pub eta_ti: f64,
}

/// Unpolarised Fresnel reflectance of a smooth dielectric interface whose
/// relative index (inside over outside) is `eta`, for light arriving at
/// cosine `cos_i` (positive from outside, negative from inside),
/// docs/bsdf.md (B3). Index-matched (η = 1): R = 0; grazing (cos_i = 0) or
/// beyond the critical angle: R = 1.
///
/// Written without branches (every quantity computed, the cases chosen by
/// selects), so that the tracer's loops over lanes (`trace::lanes`)
/// vectorise it; each case's value is computed by the same operations as
/// with branches, so the results are the same bits.
#[inline]
pub fn fresnel_dielectric(cos_i: f64, eta: f64) -> FresnelDielectric {
    let outside = cos_i >= 0.0;
    let inv = 1.0 / eta;
    let eta_it = if outside { eta } else { inv };
    let eta_ti = if outside { inv } else { eta };
    // Snell: sin²θt = sin²θi / η_it².
    let cos_t2 = 1.0 - (1.0 - cos_i * cos_i) * eta_ti * eta_ti;
    let ci = cos_i.abs();
    let ct = cos_t2.max(0.0).sqrt();
    // Amplitude ratios for the two polarisations (B3).
    let rs = (ci - eta_it * ct) / (ci + eta_it * ct);
    let rp = (ct - eta_it * ci) / (ct + eta_it * ci);
    let r = 0.5 * (rs * rs + rp * rp);
    // `|`, not `||`: no branch.
    let r = if (ci == 0.0) | (cos_t2 <= 0.0) {
        1.0
    } else {
        r
    };
    let r = if eta == 1.0 { 0.0 } else { r };
    FresnelDielectric {
        r,
        cos_t: if outside { -ct } else { ct },
        eta_it,
        eta_ti,
    }
}

/// [`fresnel_dielectric`]'s R for light from outside (cos θi ≥ 0) in
/// `f32` and without branches (selects), for the tracer's lanes
/// (`trace::lanes`): (B3) with η_it = η, R = 1 at grazing incidence or
/// beyond the critical angle (η < 1), R = 0 exactly where η = 1 (so a
/// lane's factor 1 − R is exactly 1 for an index-matched or diffuse
/// vertex). A negative cosine is taken as grazing (R = 1).
#[inline(always)]
pub fn fresnel_dielectric_f32(cos_i: f32, eta: f32) -> f32 {
    let ci = cos_i.max(0.0);
    let eta_ti = 1.0 / eta;
    let cos_t2 = 1.0 - (1.0 - ci * ci) * (eta_ti * eta_ti);
    let ct = cos_t2.max(0.0).sqrt();
    let rs = (ci - eta * ct) / (ci + eta * ct);
    let rp = (ct - eta * ci) / (ct + eta * ci);
    let r = 0.5 * (rs * rs + rp * rp);
    let r = if ci == 0.0 || cos_t2 <= 0.0 { 1.0 } else { r };
    if eta == 1.0 {
        0.0
    } else {
        r
    }
}

/// The conductor's closed form (docs/bsdf.md (B4)) once, for both
/// precisions: `fresnel_conductor` (f64) and `fresnel_conductor_f32` (the
/// tracer's lanes).
macro_rules! fresnel_conductor_fn {
    ($(#[$doc:meta])* $name:ident, $t:ty) => {
        $(#[$doc])*
        #[inline(always)]
        pub fn $name(cos_i: $t, eta: $t, k: $t) -> $t {
            let c2 = cos_i * cos_i;
            let s2 = 1.0 - c2;
            let s4 = s2 * s2;
            // a² + b² = |η̃² − sin²θ| and a = Re √(η̃² − sin²θ).
            let t = eta * eta - k * k - s2;
            let a2b2 = (t * t + 4.0 * eta * eta * k * k).max(0.0).sqrt();
            let a = (0.5 * (a2b2 + t)).max(0.0).sqrt();
            let two_a_cos = 2.0 * a * cos_i;
            let rs = (a2b2 + c2 - two_a_cos) / (a2b2 + c2 + two_a_cos);
            let num = a2b2 * c2 + s4 - two_a_cos * s2;
            let den = a2b2 * c2 + s4 + two_a_cos * s2;
            let rp = rs * num / den;
            0.5 * (rs + rp)
        }
    };
}

fresnel_conductor_fn!(
    /// Unpolarised Fresnel reflectance of a conductor with complex relative
    /// index η + ik, light arriving from outside at cosine `cos_i` ≥ 0
    /// (docs/bsdf.md (B4)); the closed form in real arithmetic.
    fresnel_conductor,
    f64
);

fresnel_conductor_fn!(
    /// [`fresnel_conductor`] in `f32` (the same closed form, (B4)), for the
    /// tracer's lanes (`trace::lanes`): cos_i ≥ 0 from outside.
    fresnel_conductor_f32,
    f32
);

/// [`fresnel_conductor`] channel by channel.
pub fn fresnel_conductor_rgb(cos_i: f64, eta: Rgb, k: Rgb) -> Rgb {
    eta.zip_map(k, |e, kk| fresnel_conductor(cos_i, e, kk))
}

/// Diffuse Fresnel reflectance F_dr(η): the fraction of uniformly diffuse
/// (cosine-weighted) light reflected at a dielectric interface of relative
/// index η, by the two polynomial fits Mitsuba 3 uses, docs/bsdf.md (B6):
/// Egan and Hilgeman (1973) for η < 1, d'Eon and Irving (2011) otherwise.
pub fn fresnel_diffuse_reflectance(eta: f64) -> f64 {
    if eta < 1.0 {
        -1.4399 * eta * eta + 0.7099 * eta + 0.6681 + 0.0636 / eta
    } else {
        let x = 1.0 / eta;
        // Horner form of 0.919317 − 3.4793x + 6.75335x² − 7.80989x³ + 4.98554x⁴ − 1.36881x⁵.
        0.919317 + x * (-3.4793 + x * (6.75335 + x * (-7.80989 + x * (4.98554 + x * -1.36881))))
    }
}

/// Mirror direction of `wi` about the normal +z (B5).
pub fn reflect_z(wi: DVec3) -> DVec3 {
    DVec3::new(-wi.x, -wi.y, wi.z)
}

/// Mirror direction of `wi` about the unit vector `m` (B5).
pub fn reflect(wi: DVec3, m: DVec3) -> DVec3 {
    2.0 * wi.dot(m) * m - wi
}

/// Refracted direction of `wi` through the interface z = 0, given the
/// `cos_t` and `eta_ti` of [`fresnel_dielectric`] (Snell's law, (B5)).
pub fn refract_z(wi: DVec3, f: &FresnelDielectric) -> DVec3 {
    DVec3::new(-f.eta_ti * wi.x, -f.eta_ti * wi.y, f.cos_t)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Complex numbers, only for an independent check of (B3)/(B4).
    #[derive(Clone, Copy, Debug)]
    struct C(f64, f64);
    impl C {
        fn add(self, o: C) -> C {
            C(self.0 + o.0, self.1 + o.1)
        }
        fn sub(self, o: C) -> C {
            C(self.0 - o.0, self.1 - o.1)
        }
        fn mul(self, o: C) -> C {
            C(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
        }
        fn div(self, o: C) -> C {
            let d = o.0 * o.0 + o.1 * o.1;
            C(
                (self.0 * o.0 + self.1 * o.1) / d,
                (self.1 * o.0 - self.0 * o.1) / d,
            )
        }
        fn norm2(self) -> f64 {
            self.0 * self.0 + self.1 * self.1
        }
        /// Principal square root.
        fn sqrt(self) -> C {
            let r = self.norm2().sqrt();
            let re = (0.5 * (r + self.0)).max(0.0).sqrt();
            let im = (0.5 * (r - self.0)).max(0.0).sqrt().copysign(self.1);
            C(re, im)
        }
    }

    /// The textbook Fresnel amplitudes with a complex index ñ (Born & Wolf):
    /// r_s = (cos θ − √(ñ² − sin²θ)) / (cos θ + √(…)),
    /// r_p = (ñ² cos θ − √(…)) / (ñ² cos θ + √(…)); R = (|r_s|² + |r_p|²)/2.
    fn fresnel_complex_reference(cos_i: f64, n: C) -> f64 {
        let c = C(cos_i, 0.0);
        let s2 = C(1.0 - cos_i * cos_i, 0.0);
        let n2 = n.mul(n);
        let root = n2.sub(s2).sqrt();
        let rs = c.sub(root).div(c.add(root));
        let rp = n2.mul(c).sub(root).div(n2.mul(c).add(root));
        0.5 * (rs.norm2() + rp.norm2())
    }

    #[test]
    fn fresnel_conductor_matches_complex_arithmetic() {
        // Gold and aluminium-like RGB indices and a few others; every angle.
        // Tolerance 1e-12: both are the same quantity in f64, ≤ ~10 ulps apart.
        for &(n, k) in &[
            (0.143119, 3.98316),
            (0.155265, 4.82835),
            (1.5, 0.0),
            (2.3, 0.7),
            (0.0, 1.0),
        ] {
            for i in 0..=100 {
                let c = i as f64 / 100.0;
                let got = fresnel_conductor(c, n, k);
                let want = fresnel_complex_reference(c, C(n, k));
                assert!(
                    (got - want).abs() < 1e-12,
                    "η={n} k={k} cos={c}: {got} vs {want}, diff {}, tol 1e-12",
                    (got - want).abs()
                );
            }
        }
    }

    #[test]
    fn fresnel_conductor_at_normal_incidence_is_the_closed_form() {
        // R(0°) = ((n−1)² + k²) / ((n+1)² + k²); float rounding only (1e-14).
        for &(n, k) in &[(0.143119, 3.98316), (0.2, 2.0), (1.5, 0.0), (3.0, 0.3)] {
            let want = ((n - 1.0f64).powi(2) + k * k) / ((n + 1.0f64).powi(2) + k * k);
            let got = fresnel_conductor(1.0, n, k);
            assert!((got - want).abs() < 1e-14, "{got} vs {want}");
        }
    }

    #[test]
    fn fresnel_conductor_with_eta_0_k_1_is_a_perfect_mirror() {
        // η̃ = i: ñ² − sin²θ = −(1 + sin²θ) is negative real, so |r_s| = |r_p|
        // = 1 at every angle (Mitsuba's material = "none"); rounding only.
        for i in 0..=1000 {
            let c = i as f64 / 1000.0;
            let r = fresnel_conductor(c, 0.0, 1.0);
            assert!((r - 1.0).abs() < 1e-14, "cos {c}: R = {r}");
        }
    }

    #[test]
    fn fresnel_dielectric_matches_complex_arithmetic_with_k_0() {
        // From outside the dielectric formula is the conductor one with k = 0.
        for &eta in &[1.000277, 1.33, 1.5046, 2.4] {
            for i in 0..=100 {
                let c = i as f64 / 100.0;
                let got = fresnel_dielectric(c, eta).r;
                let want = fresnel_complex_reference(c, C(eta, 0.0));
                assert!(
                    (got - want).abs() < 1e-12,
                    "η={eta} cos={c}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn fresnel_dielectric_f32_is_the_f64_reflectance_to_f32_rounding() {
        // From outside, every angle, indices above and below 1 (the critical
        // angle), index-matched (exactly 0) and grazing (exactly 1). f32
        // evaluates (B3) with about 10 roundings of 6e-8 each, amplified
        // near the critical angle by the √ of cos²θt; 2e-5 absolute holds
        // away from it (|cos θt|² > 1e-3), the comparison there is R = 1.
        for &eta in &[1.000277, 1.33, 1.49 / 1.000277, 1.5, 2.4, 1.0 / 1.5, 1.0] {
            for i in 0..=2000 {
                let c = i as f64 / 2000.0;
                let c32 = c as f32;
                let want = fresnel_dielectric(c32 as f64, eta);
                let got = fresnel_dielectric_f32(c32, eta as f32);
                if eta as f32 == 1.0 {
                    assert_eq!(got, 0.0, "eta 1, cos {c}");
                } else if c32 == 0.0 || want.cos_t.abs() == 0.0 {
                    assert_eq!(got, 1.0, "eta {eta}, cos {c}");
                } else if want.cos_t * want.cos_t > 1e-3 {
                    assert!(
                        (got as f64 - want.r).abs() < 2e-5,
                        "eta {eta}, cos {c}: {got} vs {}",
                        want.r
                    );
                }
            }
        }
        assert_eq!(fresnel_dielectric_f32(-0.3, 1.5), 1.0);
    }

    #[test]
    fn fresnel_conductor_f32_is_the_f64_reflectance_to_f32_rounding() {
        // Gold, silver, copper-like and the perfect mirror (η 0, k 1), every
        // angle: f32 rounding of about 20 operations on values of order 1–30
        // (|η̃|² for silver's k 4.8); 1e-5 absolute is ~100 ulps of R ≤ 1.
        for &(eta, k) in &[
            (0.143119, 3.98316),
            (1.44248, 1.60322),
            (0.155276, 4.82835),
            (0.200438, 3.91295),
            (0.0, 1.0),
            (1.5, 0.0),
        ] {
            for i in 0..=1000 {
                let c = (i as f64 / 1000.0) as f32;
                let want = fresnel_conductor(c as f64, eta, k);
                let got = fresnel_conductor_f32(c, eta as f32, k as f32);
                assert!(
                    (got as f64 - want).abs() < 1e-5,
                    "eta {eta} k {k} cos {c}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn fresnel_dielectric_total_internal_reflection_beyond_the_critical_angle() {
        let eta: f64 = 1.5;
        let cos_crit = (1.0 - 1.0 / (eta * eta)).sqrt();
        // From inside (cos < 0): R = 1 beyond the critical angle, < 1 before it.
        let beyond = fresnel_dielectric(-(cos_crit - 1e-3), eta);
        assert_eq!(beyond.r, 1.0);
        assert_eq!(beyond.cos_t, 0.0);
        let before = fresnel_dielectric(-(cos_crit + 1e-3), eta);
        assert!(before.r < 1.0 && before.cos_t > 0.0);
        // Stokes relation: inside and outside reflectances agree for
        // directions related by Snell's law (float rounding, 1e-12).
        for i in 1..100 {
            let ci = i as f64 / 100.0;
            let out = fresnel_dielectric(ci, eta);
            let back = fresnel_dielectric(out.cos_t, eta);
            assert!(
                (out.r - back.r).abs() < 1e-12,
                "cos {ci}: {} vs {}",
                out.r,
                back.r
            );
            assert!((back.cos_t - ci).abs() < 1e-12);
        }
        // Special cases: index matched and grazing.
        assert_eq!(fresnel_dielectric(0.3, 1.0).r, 0.0);
        assert_eq!(fresnel_dielectric(0.0, 1.5).r, 1.0);
    }

    #[test]
    fn refraction_obeys_snell_and_reverses() {
        let eta = 1.5046;
        let wi = DVec3::new(0.3, -0.4, 0.5).normalize();
        let f = fresnel_dielectric(wi.z, eta);
        let wt = refract_z(wi, &f);
        // Unit length, sin θt = sin θi / η, other side of the interface.
        assert!((wt.length() - 1.0).abs() < 1e-14);
        let sin_i = (1.0 - wi.z * wi.z).sqrt();
        let sin_t = (1.0 - wt.z * wt.z).sqrt();
        assert!((sin_i - eta * sin_t).abs() < 1e-14);
        assert!(wt.z < 0.0);
        // Reversibility: refracting wt (inside, pointing away from the
        // interface) leads back to wi (rounding only).
        let g = fresnel_dielectric(wt.z, eta);
        let wb = refract_z(wt, &g);
        assert!((wb - wi).length() < 1e-14, "{wb} vs {wi}");
    }

    #[test]
    fn diffuse_fresnel_fits_match_quadrature_of_the_exact_reflectance() {
        // F_dr(η) = 2 ∫₀¹ R(μ, η) μ dμ (B6) by a 2000-interval midpoint rule
        // (error ≪ 1e-5; R is continuous with a kink at the critical angle).
        // Tolerances from the fits' published maximum relative errors:
        // d'Eon–Irving 0.1% on η ∈ [1, 2]; Egan–Hilgeman 0.6% for 1/η ∈
        // [1.5, 2] (0.1% up to 1.5). We allow 0.2% and 1% (measured below).
        let exact = |eta: f64| {
            let n = 2000;
            (0..n)
                .map(|i| {
                    let mu = (i as f64 + 0.5) / n as f64;
                    // Light arriving from the side whose relative index is eta.
                    2.0 * fresnel_dielectric(mu, eta).r * mu / n as f64
                })
                .sum::<f64>()
        };
        for &eta in &[1.1, 1.33, 1.49 / 1.000277, 1.5046, 1.8] {
            let (fit, ex) = (fresnel_diffuse_reflectance(eta), exact(eta));
            assert!(
                (fit - ex).abs() / ex < 2e-3,
                "η={eta}: fit {fit}, exact {ex}"
            );
            let (fit, ex) = (fresnel_diffuse_reflectance(1.0 / eta), exact(1.0 / eta));
            assert!(
                (fit - ex).abs() / ex < 1e-2,
                "1/η={}: fit {fit}, exact {ex}",
                1.0 / eta
            );
        }
    }
}
