//! The smooth dielectric (glass), Mitsuba 3's `dielectric`: delta
//! reflection with probability R (the Fresnel reflectance), else delta
//! refraction; two-sided; radiance scaled by 1/η_it² on refraction
//! (radiance transport), docs/bsdf.md (B3), (B5), (B21).

use super::fresnel::{fresnel_dielectric, reflect_z, refract_z};
use super::params::{ColourRange, Params};
use super::BsdfSample;
use crate::radiance::Rgb;
use glam::DVec3;

/// A smooth interface between two dielectrics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dielectric {
    /// Relative index int_ior / ext_ior (default 1.5046 / 1.000277: BK7 in air).
    pub eta: f64,
    /// Factor on the reflection, 0..=1 (default 1).
    pub specular_reflectance: Rgb,
    /// Factor on the transmission, 0..=1 (default 1).
    pub specular_transmittance: Rgb,
}

impl Default for Dielectric {
    fn default() -> Self {
        Dielectric {
            eta: 1.5046 / 1.000277,
            specular_reflectance: Rgb::ONE,
            specular_transmittance: Rgb::ONE,
        }
    }
}

impl Dielectric {
    /// Mitsuba's parameter names.
    pub const KEYS: [&'static str; 4] = [
        "int_ior",
        "ext_ior",
        "specular_reflectance",
        "specular_transmittance",
    ];

    /// From a material table with `bsdf = "dielectric"`.
    pub fn from_params(p: &Params) -> Result<Self, String> {
        p.check_keys("dielectric", &Self::KEYS)?;
        let int_ior = p.ior("int_ior", "bk7")?;
        let ext_ior = p.ior("ext_ior", "air")?;
        Ok(Dielectric {
            eta: int_ior / ext_ior,
            specular_reflectance: p.colour("specular_reflectance", Rgb::ONE, ColourRange::Unit)?,
            specular_transmittance: p.colour(
                "specular_transmittance",
                Rgb::ONE,
                ColourRange::Unit,
            )?,
        })
    }

    /// Reflection if `u_lobe` < R (`pdf` = R, weight s_r), else refraction
    /// (`pdf` = 1 − R, weight s_t/η_it², `eta` = η_it) (B21). Works from
    /// either side: wi below the surface (cos θi < 0) sees the relative
    /// index 1/η, and total internal reflection (R = 1) always reflects.
    pub fn sample(&self, wi: DVec3, u_lobe: f64) -> Option<BsdfSample> {
        let f = fresnel_dielectric(wi.z, self.eta);
        // `<` rather than Mitsuba's `≤`: the two differ only at u = R, and
        // `<` never picks a lobe of probability 0 (R = 0 and u = 0).
        if u_lobe < f.r {
            Some(BsdfSample {
                wo: reflect_z(wi),
                pdf: f.r,
                weight: self.specular_reflectance,
                delta: true,
                eta: 1.0,
            })
        } else {
            Some(BsdfSample {
                wo: refract_z(wi, &f),
                pdf: 1.0 - f.r,
                // Radiance is compressed into a smaller solid angle on the
                // way in (and spread on the way out): factor (η_t/η_i)⁻².
                weight: self.specular_transmittance * (f.eta_ti * f.eta_ti),
                delta: true,
                eta: f.eta_it,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::Bsdf;
    use super::*;
    use crate::sampling::{Pcg32, RandomStream};

    fn wi_at(cos: f64) -> DVec3 {
        let s = (1.0 - cos * cos).max(0.0).sqrt();
        DVec3::new(0.6 * s, 0.8 * s, cos)
    }

    #[test]
    fn dielectric_reflection_plus_transmission_is_one_at_every_angle() {
        // For each angle, 20 000 samples: the mean of the weights with the
        // 1/η_it² radiance factor taken out is exactly 1 (each lobe's weight
        // is 1 after dividing its probability out, so R + T = 1 holds to
        // rounding, 1e-12), and the share of reflections is R within 5σ of
        // a binomial proportion.
        let b = Bsdf::Dielectric(Dielectric::default());
        let Bsdf::Dielectric(d) = b else {
            unreachable!()
        };
        let n = 20_000;
        for i in -20..=20 {
            let cos = i as f64 / 20.0;
            let wi = wi_at(cos);
            let mut rng = Pcg32::for_item(41, i as u64, 0);
            let (mut sum, mut n_refl) = (0.0, 0usize);
            for _ in 0..n {
                let s = b
                    .sample(wi, rng.next_f64(), [0.5, 0.5])
                    .expect("always a sample");
                assert!(s.delta);
                assert!((s.wo.length() - 1.0).abs() < 1e-12);
                if s.eta == 1.0 {
                    n_refl += 1;
                    assert_eq!(s.wo.z, wi.z, "reflection keeps the side");
                    sum += s.weight[0];
                } else {
                    assert!(s.wo.z * wi.z < 0.0, "refraction changes the side");
                    // Undo the radiance scaling 1/η_it².
                    sum += s.weight[0] * s.eta * s.eta;
                }
            }
            let mean = sum / n as f64;
            assert!((mean - 1.0).abs() < 1e-12, "cos {cos}: R + T = {mean}");
            let r = fresnel_dielectric(cos, d.eta).r;
            let share = n_refl as f64 / n as f64;
            let sd = (r * (1.0 - r) / n as f64).sqrt();
            assert!(
                (share - r).abs() <= 5.0 * sd + 1e-12,
                "cos {cos}: {share} vs R {r}"
            );
        }
    }

    #[test]
    fn dielectric_total_internal_reflection_inside_beyond_the_critical_angle() {
        let d = Dielectric::default();
        let cos_crit = (1.0 - 1.0 / (d.eta * d.eta)).sqrt();
        for k in 1..20 {
            // Inside (cos < 0), beyond the critical angle: every u reflects.
            let cos = -cos_crit * k as f64 / 20.0;
            let wi = wi_at(cos);
            for j in 0..50 {
                let s = d.sample(wi, j as f64 / 50.0).unwrap();
                assert_eq!(s.pdf, 1.0);
                assert_eq!(s.eta, 1.0);
                assert_eq!(s.wo, DVec3::new(-wi.x, -wi.y, wi.z));
            }
        }
    }

    #[test]
    fn dielectric_refraction_scales_radiance_by_inverse_eta_squared() {
        let d = Dielectric {
            specular_transmittance: Rgb::new(1.0, 0.5, 0.25),
            ..Dielectric::default()
        };
        // Entering (from outside): η_it = η, weight s_t/η².
        let s = d.sample(wi_at(0.7), 0.999).unwrap();
        assert_eq!(s.eta, d.eta);
        assert!((s.weight[1] - 0.5 / (d.eta * d.eta)).abs() < 1e-15);
        // Leaving (from inside, before the critical angle): η_it = 1/η, weight s_t·η².
        let s = d.sample(wi_at(-0.95), 0.999).unwrap();
        assert!((s.eta - 1.0 / d.eta).abs() < 1e-15);
        assert!((s.weight[2] - 0.25 * d.eta * d.eta).abs() < 1e-14);
        // Snell's law on the refracted direction.
        let wi = wi_at(-0.95);
        let sin_i = (1.0 - wi.z * wi.z).sqrt();
        let sin_t = (1.0 - s.wo.z * s.wo.z).sqrt();
        assert!((sin_t - d.eta * sin_i).abs() < 1e-14);
    }

    #[test]
    fn dielectric_is_pure_delta() {
        let b = Bsdf::Dielectric(Dielectric::default());
        let (a, c) = (wi_at(0.5), wi_at(-0.5));
        assert!(b.eval(a, c).is_black() && b.eval(a, a).is_black());
        assert_eq!(b.pdf(a, c), 0.0);
        assert!(b.has_delta() && !b.is_diffuse());
    }
}
