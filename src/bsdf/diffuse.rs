//! The ideal diffuse (Lambertian) reflector, Mitsuba 3's `diffuse`:
//! f = ρ/π on the front side, cosine-weighted sampling, docs/bsdf.md (B2).

use super::params::{ColourRange, Params};
use super::BsdfSample;
use crate::radiance::Rgb;
use crate::sampling::{pdf_cosine_hemisphere, sample_cosine_hemisphere};
use glam::DVec3;
use std::f64::consts::FRAC_1_PI;

/// A Lambertian reflector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Diffuse {
    /// Reflectance ρ per channel, 0..=1 (Mitsuba default 0.5).
    pub reflectance: Rgb,
}

impl Default for Diffuse {
    fn default() -> Self {
        Diffuse {
            reflectance: Rgb::splat(0.5),
        }
    }
}

impl Diffuse {
    /// Mitsuba's parameter names.
    pub const KEYS: [&'static str; 1] = ["reflectance"];

    /// From a material table with `bsdf = "diffuse"`.
    pub fn from_params(p: &Params) -> Result<Self, String> {
        p.check_keys("diffuse", &Self::KEYS)?;
        Ok(Diffuse {
            reflectance: p.colour("reflectance", Rgb::splat(0.5), ColourRange::Unit)?,
        })
    }

    /// f·cos θo = ρ cos θo / π on the front side (B2).
    pub fn eval(&self, wi: DVec3, wo: DVec3) -> Rgb {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return Rgb::ZERO;
        }
        self.reflectance * (wo.z * FRAC_1_PI)
    }

    /// cos θo / π on the front side.
    pub fn pdf(&self, wi: DVec3, wo: DVec3) -> f64 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        pdf_cosine_hemisphere(wo.z)
    }

    /// Cosine-weighted wo; weight ρ.
    pub fn sample(&self, wi: DVec3, u: [f64; 2]) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        // In the local frame the warp's basis around +z is the identity.
        let wo = sample_cosine_hemisphere(DVec3::Z, u[0], u[1]);
        if wo.z <= 0.0 {
            return None;
        }
        Some(BsdfSample {
            wo,
            pdf: pdf_cosine_hemisphere(wo.z),
            weight: self.reflectance,
            delta: false,
            eta: 1.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::chi2::{check_sample_matches_eval, sphere_chi2, Binning, CHI2_ALPHA};
    use super::super::Bsdf;
    use super::*;

    fn bsdf() -> Bsdf {
        Bsdf::Diffuse(Diffuse {
            reflectance: Rgb::new(0.2, 0.5, 0.9),
        })
    }

    #[test]
    fn diffuse_chi2_sample_against_pdf() {
        // 3 runs at α = 1e-4 each (Bonferroni: family-wise ≤ 3e-4).
        let b = bsdf();
        for (k, theta) in [0.0f64, 1.0, 1.55].into_iter().enumerate() {
            let wi = DVec3::new(theta.sin(), 0.0, theta.cos());
            let r = sphere_chi2(&b, wi, Binning::hemisphere(), 200_000, 100 + k as u64);
            eprintln!("diffuse θi={theta}: {r}");
            assert!(r.passes(CHI2_ALPHA), "{r}");
            // ∫ pdf = 1 (midpoint/GL error ≪ 1e-6; nothing is lost).
            assert!((r.pdf_integral - 1.0).abs() < 1e-6, "{r}");
        }
    }

    #[test]
    fn diffuse_weight_is_eval_over_pdf_and_reciprocal() {
        check_sample_matches_eval(&bsdf(), DVec3::new(0.3, 0.2, 0.9).normalize(), 7, true);
    }

    #[test]
    fn diffuse_back_side_is_black() {
        let b = bsdf();
        let up = DVec3::new(0.0, 0.6, 0.8);
        let down = DVec3::new(0.0, 0.6, -0.8);
        assert!(b.eval(down, up).is_black() && b.eval(up, down).is_black());
        assert_eq!(b.pdf(down, up), 0.0);
        assert!(b.sample(down, 0.5, [0.3, 0.3]).is_none());
    }
}
