//! Smooth plastic, Mitsuba 3's `plastic`: a smooth dielectric coating over
//! a diffuse base. A delta specular lobe (Fresnel reflection at the coating)
//! plus a diffuse lobe for the light that enters, scatters inside any
//! number of times and leaves again, docs/bsdf.md (B18)–(B20).

use super::fresnel::{fresnel_dielectric, fresnel_diffuse_reflectance, reflect_z};
use super::params::{ColourRange, Params};
use super::BsdfSample;
use crate::radiance::Rgb;
use crate::sampling::{pdf_cosine_hemisphere, sample_cosine_hemisphere};
use glam::DVec3;

/// A coated diffuse surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plastic {
    /// Reflectance of the diffuse base, 0..=1 (default 0.5).
    pub diffuse_reflectance: Rgb,
    /// Factor on the specular reflection, 0..=1 (default 1).
    pub specular_reflectance: Rgb,
    /// Relative index of the coating, int_ior / ext_ior (default
    /// 1.49 / 1.000277: polypropylene in air).
    pub eta: f64,
    /// Account for the colour shift of internal scattering (B19); default false.
    pub nonlinear: bool,
}

impl Default for Plastic {
    fn default() -> Self {
        Plastic {
            diffuse_reflectance: Rgb::splat(0.5),
            specular_reflectance: Rgb::ONE,
            eta: 1.49 / 1.000277,
            nonlinear: false,
        }
    }
}

impl Plastic {
    /// Mitsuba's parameter names.
    pub const KEYS: [&'static str; 5] = [
        "diffuse_reflectance",
        "specular_reflectance",
        "int_ior",
        "ext_ior",
        "nonlinear",
    ];

    /// From a material table with `bsdf = "plastic"`.
    pub fn from_params(p: &Params) -> Result<Self, String> {
        p.check_keys("plastic", &Self::KEYS)?;
        let int_ior = p.ior("int_ior", "polypropylene")?;
        let ext_ior = p.ior("ext_ior", "air")?;
        Ok(Plastic {
            diffuse_reflectance: p.colour(
                "diffuse_reflectance",
                Rgb::splat(0.5),
                ColourRange::Unit,
            )?,
            specular_reflectance: p.colour("specular_reflectance", Rgb::ONE, ColourRange::Unit)?,
            eta: int_ior / ext_ior,
            nonlinear: p.boolean("nonlinear", false)?,
        })
    }

    /// F_dr of light inside the coating hitting it from below (B6), the
    /// `fdr_int` of Mitsuba: the fraction reflected back to the base.
    pub fn fdr_int(&self) -> f64 {
        fresnel_diffuse_reflectance(1.0 / self.eta)
    }

    /// The base reflectance after internal scattering (B19): ρ/(1 − F_dr,int)
    /// by default, ρ/(1 − ρ F_dr,int) with `nonlinear`.
    pub fn effective_diffuse(&self) -> Rgb {
        let fdr = self.fdr_int();
        if self.nonlinear {
            self.diffuse_reflectance.map(|rho| rho / (1.0 - rho * fdr))
        } else {
            self.diffuse_reflectance / (1.0 - fdr)
        }
    }

    /// Probability of sampling the specular lobe given the Fresnel
    /// reflectance Fi at wi (B20): Fi·w / (Fi·w + (1 − Fi)(1 − w)) with
    /// w = s̄/(d̄ + s̄), the channel means of the two reflectances.
    pub fn prob_specular(&self, fi: f64) -> f64 {
        let (d_mean, s_mean) = (
            self.diffuse_reflectance.mean(),
            self.specular_reflectance.mean(),
        );
        // Both zero: a black material; the choice no longer matters (Mitsuba
        // would divide 0 by 0 here).
        let w = if d_mean + s_mean > 0.0 {
            s_mean / (d_mean + s_mean)
        } else {
            0.5
        };
        let (ps, pd) = (fi * w, (1.0 - fi) * (1.0 - w));
        if ps + pd > 0.0 {
            ps / (ps + pd)
        } else {
            0.0 // Fi = 0 (index matched) and w = 1: nothing to sample
        }
    }

    fn fresnel(&self, cos: f64) -> f64 {
        fresnel_dielectric(cos, self.eta).r
    }

    /// The diffuse lobe's f·cos θo (B18):
    /// ρ' (1/η²) (1 − F(θi)) (1 − F(θo)) cos θo / π; the delta lobe adds nothing.
    pub fn eval(&self, wi: DVec3, wo: DVec3) -> Rgb {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return Rgb::ZERO;
        }
        let t = (1.0 - self.fresnel(wi.z)) * (1.0 - self.fresnel(wo.z));
        self.effective_diffuse() * (pdf_cosine_hemisphere(wo.z) * t / (self.eta * self.eta))
    }

    /// Density of the diffuse part of `sample`: (1 − P_spec) cos θo / π.
    pub fn pdf(&self, wi: DVec3, wo: DVec3) -> f64 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        let ps = self.prob_specular(self.fresnel(wi.z));
        pdf_cosine_hemisphere(wo.z) * (1.0 - ps)
    }

    /// The specular lobe with probability P_spec (`pdf` = P_spec, weight
    /// s·Fi/P_spec, `delta`), else a cosine-weighted wo (`pdf` =
    /// (1 − P_spec) cos θo/π, weight eval/pdf).
    pub fn sample(&self, wi: DVec3, u_lobe: f64, u: [f64; 2]) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        let fi = self.fresnel(wi.z);
        let ps = self.prob_specular(fi);
        if u_lobe < ps {
            return Some(BsdfSample {
                wo: reflect_z(wi),
                pdf: ps,
                weight: self.specular_reflectance * (fi / ps),
                delta: true,
                eta: 1.0,
            });
        }
        let wo = sample_cosine_hemisphere(DVec3::Z, u[0], u[1]);
        if wo.z <= 0.0 {
            return None;
        }
        let pd = 1.0 - ps;
        let t = (1.0 - fi) * (1.0 - self.fresnel(wo.z));
        Some(BsdfSample {
            wo,
            pdf: pd * pdf_cosine_hemisphere(wo.z),
            weight: self.effective_diffuse() * (t / (self.eta * self.eta) / pd),
            delta: false,
            eta: 1.0,
        })
    }

    /// Hemispherical reflectance at wi with the fitted F_dr,ext (B20):
    /// s·F(θi) + ρ'(1 − F(θi))(1 − F_dr(η))/η², a hint for previews.
    pub fn albedo_estimate(&self, cos_i: f64) -> Rgb {
        let fi = self.fresnel(cos_i);
        let fdr_ext = fresnel_diffuse_reflectance(self.eta);
        self.specular_reflectance * fi
            + self.effective_diffuse() * ((1.0 - fi) * (1.0 - fdr_ext) / (self.eta * self.eta))
    }
}

#[cfg(test)]
mod tests {
    use super::super::chi2::{
        check_sample_matches_eval, mean_weight, sphere_chi2, Binning, CHI2_ALPHA,
    };
    use super::super::Bsdf;
    use super::*;

    fn plastic(nonlinear: bool) -> Plastic {
        Plastic {
            diffuse_reflectance: Rgb::new(0.8, 0.3, 0.1),
            nonlinear,
            ..Plastic::default()
        }
    }

    #[test]
    fn plastic_chi2_of_the_diffuse_part_against_pdf() {
        // The delta samples fall in the "lost" cell, whose expected count is
        // N(1 − ∫pdf) = N·P_spec. 3 runs at α = 1e-4 (family-wise ≤ 3e-4).
        let b = Bsdf::Plastic(plastic(false));
        for (k, theta) in [0.0f64, 1.0, 1.5].into_iter().enumerate() {
            let wi = DVec3::new(theta.sin(), 0.0, theta.cos());
            let r = sphere_chi2(&b, wi, Binning::hemisphere(), 200_000, 300 + k as u64);
            eprintln!("plastic θi={theta}: {r}");
            assert!(r.passes(CHI2_ALPHA), "{r}");
            // ∫ pdf = 1 − P_spec (quadrature error < 1e-6).
            let Bsdf::Plastic(p) = &b else { unreachable!() };
            let want = 1.0 - p.prob_specular(fresnel_dielectric(wi.z, p.eta).r);
            assert!(
                (r.pdf_integral - want).abs() < 1e-6,
                "{} vs {want}",
                r.pdf_integral
            );
        }
    }

    #[test]
    fn plastic_weight_is_eval_over_pdf_and_reciprocal() {
        for nl in [false, true] {
            let b = Bsdf::Plastic(plastic(nl));
            for theta in [0.2f64, 1.0, 1.5] {
                let wi = DVec3::new(theta.sin() * 0.6, theta.sin() * 0.8, theta.cos());
                check_sample_matches_eval(&b, wi, 13, true);
            }
        }
    }

    #[test]
    fn plastic_lobe_choice_and_specular_weight_are_mitsubas() {
        // With ρ̄ = 0.4 and s̄ = 1: w = 1/1.4; the specular sample's weight is
        // Fi/P_spec and its pdf P_spec; P_spec by (B20). Rounding only.
        let p = plastic(false);
        let wi = DVec3::new(0.6, 0.0, 0.8);
        let fi = fresnel_dielectric(0.8, p.eta).r;
        let w = 1.0 / 1.4;
        let want = fi * w / (fi * w + (1.0 - fi) * (1.0 - w));
        assert!((p.prob_specular(fi) - want).abs() < 1e-15);
        let s = p.sample(wi, 0.0, [0.5, 0.5]).unwrap();
        assert!(s.delta && (s.pdf - want).abs() < 1e-15);
        assert!((s.weight[0] - fi / want).abs() < 1e-13);
        assert_eq!(s.wo, DVec3::new(-0.6, 0.0, 0.8));
        let d = p.sample(wi, 0.999, [0.5, 0.5]).unwrap();
        assert!(!d.delta);
    }

    #[test]
    fn plastic_nonlinear_formula_and_fdr_int_are_mitsubas() {
        // fdr_int = F_dr(1/η) by Egan–Hilgeman; ρ' = ρ/(1 − fdr) or
        // ρ/(1 − ρ·fdr) (B19). Values recomputed by hand from the fit.
        let p = plastic(false);
        let e = 1.000277 / 1.49;
        let fdr = -1.4399 * e * e + 0.7099 * e + 0.6681 + 0.0636 / e;
        assert!((p.fdr_int() - fdr).abs() < 1e-15);
        assert!((p.effective_diffuse()[0] - 0.8 / (1.0 - fdr)).abs() < 1e-14);
        let q = plastic(true);
        assert!((q.effective_diffuse()[0] - 0.8 / (1.0 - 0.8 * fdr)).abs() < 1e-14);
    }

    #[test]
    fn plastic_linear_albedo_is_fresnel_plus_transmitted_base() {
        // With nonlinear = false, energy balance of the coating (B20) gives
        // E(wi) = s·Fi + (1 − Fi)·ρ·(1 − F_dr(η))/(η²(1 − F_dr(1/η))) and the
        // exact identity (1 − F_dr(η))/η² = 1 − F_dr(1/η) makes the factor 1
        // for exact F_dr. With Mitsuba's fitted fdr_int the factor is 1 to
        // the fit's accuracy: measured factor 1.0012 for η = 1.49/1.000277
        // at every angle; we allow 0.6 % (the Egan–Hilgeman fit's stated
        // bound for these indices). The diffuse part is
        // integrated by the cell quadrature (∫eval, error < 1e-6) and the
        // delta part is s·Fi exactly.
        let p = Plastic {
            diffuse_reflectance: Rgb::splat(0.7),
            ..Plastic::default()
        };
        let b = Bsdf::Plastic(p);
        for theta in [0.0f64, 0.8, 1.4] {
            let wi = DVec3::new(theta.sin(), 0.0, theta.cos());
            let fi = fresnel_dielectric(wi.z, p.eta).r;
            let r = sphere_chi2(&b, wi, Binning::hemisphere(), 1, 1);
            let factor = r.eval_integral / ((1.0 - fi) * 0.7);
            eprintln!("plastic θi={theta}: Fi {fi:.5}, diffuse albedo factor {factor:.5}");
            assert!((factor - 1.0).abs() < 6e-3, "factor {factor}");
            // The sampled weights (delta lobe included) have the same mean:
            // s·Fi + ∫eval within 5σ.
            let (mean, sd) = mean_weight(&b, wi, 100_000, 29);
            let want = fi + r.eval_integral;
            assert!(
                (mean - want).abs() < 5.0 * sd + 1e-12,
                "{mean} ± {sd} vs {want}"
            );
            assert!(want <= 1.0 + 1e-9);
        }
    }
}
