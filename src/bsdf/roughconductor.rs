//! The rough conductor, Mitsuba 3's `roughconductor`: the Cook–Torrance /
//! Walter et al. 2007 microfacet BRDF f = F D G / (4 cos θi cos θo) with a
//! Beckmann or GGX distribution, Smith G and the conductor Fresnel term,
//! sampled by visible normals (Heitz 2018) or by D cos θm, docs/bsdf.md
//! (B14)–(B16).

use super::conductor::read_complex_ior;
use super::fresnel::{fresnel_conductor_rgb, reflect};
use super::microfacet::{Microfacet, MicrofacetType};
use super::params::{ColourRange, Params};
use super::BsdfSample;
use crate::radiance::Rgb;
use glam::DVec3;

/// A rough metal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoughConductor {
    /// Distribution, roughness α (default Beckmann, 0.1) and sampling
    /// technique (default visible normals).
    pub distribution: Microfacet,
    /// Real part η of the complex index, per channel (default 0).
    pub eta: Rgb,
    /// Imaginary part k, per channel (default 1; with η = 0, F = 1).
    pub k: Rgb,
    /// Factor on the reflection, 0..=1 (default 1).
    pub specular_reflectance: Rgb,
}

impl Default for RoughConductor {
    /// Mitsuba's defaults: Beckmann, α = 0.1, visible-normal sampling,
    /// material "none" (F = 1).
    fn default() -> Self {
        RoughConductor {
            distribution: Microfacet::new(MicrofacetType::Beckmann, 0.1, true),
            eta: Rgb::ZERO,
            k: Rgb::ONE,
            specular_reflectance: Rgb::ONE,
        }
    }
}

impl RoughConductor {
    /// Mitsuba's parameter names (`alpha_u`/`alpha_v` only when equal).
    pub const KEYS: [&'static str; 9] = [
        "material",
        "eta",
        "k",
        "specular_reflectance",
        "distribution",
        "alpha",
        "alpha_u",
        "alpha_v",
        "sample_visible",
    ];

    /// From a material table with `bsdf = "roughconductor"`.
    pub fn from_params(p: &Params) -> Result<Self, String> {
        p.check_keys("roughconductor", &Self::KEYS)?;
        let (eta, k) = read_complex_ior(p)?;
        let kind = match p.string("distribution")? {
            None => MicrofacetType::Beckmann,
            Some(s) => match s.to_lowercase().as_str() {
                "beckmann" => MicrofacetType::Beckmann,
                "ggx" => MicrofacetType::Ggx,
                _ => {
                    return Err(p.err(
                        "distribution",
                        format!("unknown distribution \"{s}\"; choose \"beckmann\" or \"ggx\""),
                    ))
                }
            },
        };
        let alpha = read_isotropic_alpha(p)?;
        Ok(RoughConductor {
            distribution: Microfacet::new(kind, alpha, p.boolean("sample_visible", true)?),
            eta,
            k,
            specular_reflectance: p.colour("specular_reflectance", Rgb::ONE, ColourRange::Unit)?,
        })
    }

    /// f·cos θo = s F(wi·h) D(h) G(wi, wo, h) / (4 cos θi) (B14), h the half vector.
    pub fn eval(&self, wi: DVec3, wo: DVec3) -> Rgb {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return Rgb::ZERO;
        }
        let h = (wi + wo).normalize();
        let mf = &self.distribution;
        let d = mf.d(h);
        if d == 0.0 {
            return Rgb::ZERO;
        }
        let value = d * mf.g(wi, wo, h) / (4.0 * wi.z);
        self.specular_reflectance * fresnel_conductor_rgb(wi.dot(h), self.eta, self.k) * value
    }

    /// Density of `sample` per solid angle of wo (B15)/(B16).
    pub fn pdf(&self, wi: DVec3, wo: DVec3) -> f64 {
        if wi.z <= 0.0 || wo.z <= 0.0 {
            return 0.0;
        }
        let h = (wi + wo).normalize();
        if wi.dot(h) <= 0.0 || wo.dot(h) <= 0.0 {
            return 0.0;
        }
        let mf = &self.distribution;
        if mf.sample_visible {
            // (B15) with the exact G₁ normaliser (see Microfacet::smith_g1_exact).
            mf.d(h) * mf.smith_g1_exact(wi, h) / (4.0 * wi.z)
        } else {
            mf.pdf_normal(wi, h) / (4.0 * wo.dot(h))
        }
    }

    /// A microfacet normal m from the distribution, wo its mirror image of
    /// wi; `None` when wo falls below the surface (that probability is
    /// the mass the pdf misses). Weight G₁(wi, m)G₁(wo, m)/G₁*(wi)·s·F with
    /// visible normals (G₁* the exact normaliser: = G₁(wo, m)·s·F for GGX,
    /// Mitsuba's weight), G (wi·m)/(cos θi cos θm)·s·F otherwise — both
    /// eval/pdf (B16).
    pub fn sample(&self, wi: DVec3, u: [f64; 2]) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        let mf = &self.distribution;
        let m = mf.sample_normal(wi, u);
        let pdf_m = mf.pdf_normal(wi, m);
        let wo = reflect(wi, m);
        let cos_om = wo.dot(m);
        if pdf_m <= 0.0 || wo.z <= 0.0 || cos_om <= 0.0 {
            return None;
        }
        let g = if mf.sample_visible {
            mf.smith_g1(wo, m) * mf.smith_g1(wi, m) / mf.smith_g1_exact(wi, m)
        } else {
            mf.g(wi, wo, m) * wi.dot(m) / (wi.z * m.z)
        };
        let f = self.specular_reflectance * fresnel_conductor_rgb(wi.dot(m), self.eta, self.k);
        Some(BsdfSample {
            wo,
            // Jacobian of the reflection map, dωo = 4 (wo·m) dωm.
            pdf: pdf_m / (4.0 * cos_om),
            weight: f * g,
            delta: false,
            eta: 1.0,
        })
    }
}

/// Mitsuba's `alpha` (default 0.1), or `alpha_u` and `alpha_v` together;
/// anisotropic roughness (alpha_u ≠ alpha_v) is refused.
fn read_isotropic_alpha(p: &Params) -> Result<f64, String> {
    let (au, av) = (p.number("alpha_u")?, p.number("alpha_v")?);
    let alpha = match (p.number("alpha")?, au, av) {
        (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
            return Err(p.err(
                "alpha",
                "give either alpha or alpha_u/alpha_v, not both (Mitsuba refuses this too)",
            ))
        }
        (Some(a), None, None) => a,
        (None, Some(u), Some(v)) if u == v => u,
        (None, Some(_), Some(_)) => {
            return Err(p.err(
                "alpha_u",
                "anisotropic roughness (alpha_u ≠ alpha_v) is not supported; give one alpha",
            ))
        }
        (None, Some(_), None) | (None, None, Some(_)) => {
            let missing = if au.is_some() { "alpha_v" } else { "alpha_u" };
            return Err(p.err(
                missing,
                "alpha_u and alpha_v must be given together (or give one alpha)",
            ));
        }
        (None, None, None) => 0.1,
    };
    if alpha < 0.0 {
        return Err(p.err(
            "alpha",
            format!("{alpha} is negative; the roughness must be ≥ 0 (typical 0.001–0.7)"),
        ));
    }
    Ok(alpha)
}

#[cfg(test)]
mod tests {
    use super::super::chi2::{
        check_sample_matches_eval, mean_weight, sphere_chi2, Binning, CHI2_ALPHA,
    };
    use super::super::Bsdf;
    use super::*;
    use std::f64::consts::PI;

    fn rough(kind: MicrofacetType, alpha: f64, visible: bool) -> Bsdf {
        Bsdf::RoughConductor(RoughConductor {
            distribution: Microfacet::new(kind, alpha, visible),
            // Copper-like, so F varies with angle and per channel.
            eta: Rgb::new(0.200438, 0.924033, 1.10221),
            k: Rgb::new(3.91295, 2.45285, 2.14219),
            specular_reflectance: Rgb::ONE,
        })
    }

    fn wi_at(theta: f64) -> DVec3 {
        DVec3::new(theta.sin() * 0.8, theta.sin() * 0.6, theta.cos())
    }

    #[test]
    fn roughconductor_chi2_sample_against_pdf() {
        // 2 distributions × 3 roughnesses × 3 directions (normal, 60°,
        // grazing 85°) with visible normals, plus 2 × 2 × 2 without: 26 runs
        // at α = 1e-4 each, a family-wise level ≤ 2.6e-3 (Bonferroni); every
        // run is deterministic (fixed seed), so the test never flakes.
        let mut runs = Vec::new();
        for kind in [MicrofacetType::Ggx, MicrofacetType::Beckmann] {
            for alpha in [0.05, 0.2, 0.6] {
                for theta in [0.0, 60f64.to_radians(), 85f64.to_radians()] {
                    runs.push((kind, alpha, theta, true));
                }
            }
            for alpha in [0.2, 0.6] {
                for theta in [30f64.to_radians(), 80f64.to_radians()] {
                    runs.push((kind, alpha, theta, false));
                }
            }
        }
        for (n, &(kind, alpha, theta, visible)) in runs.iter().enumerate() {
            let b = rough(kind, alpha, visible);
            let wi = wi_at(theta);
            let binning = Binning::around(DVec3::new(-wi.x, -wi.y, wi.z), alpha);
            let r = sphere_chi2(&b, wi, binning, 200_000, 1000 + n as u64);
            eprintln!("{kind:?} α={alpha} θi={theta:.3} visible={visible}: {r}");
            assert!(r.passes(CHI2_ALPHA), "{kind:?} α={alpha} θi={theta}: {r}");
            // ∫ pdf ≤ 1: the rest is lost below the horizon (quadrature
            // error ≤ 1e-6 with the refined cells).
            assert!(r.pdf_integral <= 1.0 + 1e-6, "{r}");
        }
    }

    #[test]
    fn roughconductor_pdf_integral_at_normal_incidence_is_the_closed_form() {
        // At normal incidence wo = reflect(z, m) lies above the horizon iff
        // θm < 45°, i.e. tan²θm < 1, and the visible-normal density is
        // D cos θm, so ∫ pdf dωo = P(tan²θm < 1): 1/(1 + α²) for GGX and
        // 1 − exp(−1/α²) for Beckmann (B17). Tolerance 2e-5 for the cell
        // quadrature (empirical, measured 2026-12-16: |error| ≤ 8.3e-6, worst for GGX
        // α = 0.2 where the horizon cuts a coarse cap band; ≤ 1e-12 for Beckmann).
        for kind in [MicrofacetType::Ggx, MicrofacetType::Beckmann] {
            for alpha in [0.05, 0.2, 0.6, 1.0] {
                let b = rough(kind, alpha, true);
                let want = match kind {
                    MicrofacetType::Ggx => 1.0 / (1.0 + alpha * alpha),
                    MicrofacetType::Beckmann => 1.0 - (-1.0 / (alpha * alpha)).exp(),
                };
                let r = sphere_chi2(&b, DVec3::Z, Binning::around(DVec3::Z, alpha), 20_000, 5);
                assert!(
                    (r.pdf_integral - want).abs() < 2e-5,
                    "{kind:?} α={alpha}: ∫pdf = {}, closed form {want}",
                    r.pdf_integral
                );
                // And the sampler loses the same fraction (binomial, 5σ).
                let lost = r.lost_fraction();
                let sd = (want * (1.0 - want) / 20_000.0).sqrt();
                assert!(
                    (lost - (1.0 - want)).abs() <= 5.0 * sd + 1e-12,
                    "lost {lost}"
                );
            }
        }
    }

    #[test]
    fn roughconductor_weight_is_eval_over_pdf_and_reciprocal() {
        for kind in [MicrofacetType::Ggx, MicrofacetType::Beckmann] {
            for visible in [true, false] {
                for alpha in [0.05, 0.3, 0.9] {
                    let b = rough(kind, alpha, visible);
                    for theta in [0.1, 1.0, 1.45] {
                        check_sample_matches_eval(&b, wi_at(theta), 11, true);
                    }
                }
            }
        }
    }

    /// GGX single-scattering directional albedo with F = 1 at normal
    /// incidence by an independent 1-D quadrature over the microfacet
    /// normal (B17): E = 2π ∫₀^{π/4} D(θ) G₁(2θ) cos θ sin θ dθ, with the
    /// textbook forms D = α² / (π cos⁴θ (α² + tan²θ)²) and the Smith
    /// G₁(θo) = 1 / (1 + Λ(θo)), Λ = (√(1 + α² tan²θo) − 1)/2, written here
    /// without the module's code.
    fn ggx_albedo_normal_incidence(alpha: f64) -> f64 {
        let a2 = alpha * alpha;
        let n = 20_000;
        let h = (PI / 4.0) / n as f64;
        let mut s = 0.0;
        for i in 0..n {
            let t = (i as f64 + 0.5) * h;
            let (c, tan2) = (t.cos(), t.tan().powi(2));
            let d = a2 / (PI * c.powi(4) * (a2 + tan2).powi(2));
            let to = 2.0 * t; // wo's polar angle: twice the normal's
            let lambda = ((1.0 + a2 * to.tan().powi(2)).sqrt() - 1.0) / 2.0;
            s += d / (1.0 + lambda) * c * t.sin() * h;
        }
        2.0 * PI * s
    }

    #[test]
    fn ggx_single_scattering_albedo_matches_independent_quadrature() {
        // F = 1 (material none). Three estimates of E(wi = z):
        // (a) the independent 1-D quadrature above (midpoint, 20 000 cells:
        //     error < 1e-7 — the integrand is smooth on [0, π/4]);
        // (b) ∫ eval dωo over the sphere by the χ² helper's cell quadrature
        //     (tolerance 2e-5, its quadrature error, as in the closed-form test);
        // (c) the mean sample weight over 200 000 samples (tolerance 5σ of
        //     the sample mean).
        for alpha in [0.05, 0.2, 0.6, 1.0] {
            let b = Bsdf::RoughConductor(RoughConductor {
                distribution: Microfacet::new(MicrofacetType::Ggx, alpha, true),
                ..RoughConductor::default()
            });
            let want = ggx_albedo_normal_incidence(alpha);
            let r = sphere_chi2(&b, DVec3::Z, Binning::around(DVec3::Z, alpha), 1, 3);
            let (mean, sd) = mean_weight(&b, DVec3::Z, 200_000, 17);
            eprintln!(
                "GGX α={alpha}: E quadrature {want:.6}, ∫eval {:.6}, MC {mean:.6} ± {sd:.1e}",
                r.eval_integral
            );
            assert!(
                (r.eval_integral - want).abs() < 2e-5,
                "∫eval {} vs {want}",
                r.eval_integral
            );
            assert!(
                (mean - want).abs() < 5.0 * sd + 1e-12,
                "MC {mean} ± {sd} vs {want}"
            );
            assert!(want <= 1.0);
        }
        // At α = 1, D = 1/π is uniform, so normals are cosine-distributed:
        // with x = sin²θm uniform, wo above the horizon for x < 1/2 and
        // G₁(wo) = 2 cos θo/(1 + cos θo) with cos θo = 1 − 2x, the albedo is
        // ∫₀^½ (1 − 2x)/(1 − x) dx = 1 − ln 2 = 0.3069 (B17): single
        // scattering loses 69 % at α = 1. Quadrature error < 1e-7.
        let e1 = ggx_albedo_normal_incidence(1.0);
        assert!((e1 - (1.0 - 2f64.ln())).abs() < 1e-7, "{e1}");
    }

    #[test]
    fn roughconductor_smooth_limit_loses_nothing() {
        // F = 1 and α = 1e-3: the lobe is ~1 mrad wide, so neither masking
        // (1 − G₁ ~ α² tan²θ ~ 1e-5 at 60°) nor the horizon removes energy:
        // the mean weight is within 1e-3 of 1, for both distributions.
        for kind in [MicrofacetType::Ggx, MicrofacetType::Beckmann] {
            let b = Bsdf::RoughConductor(RoughConductor {
                distribution: Microfacet::new(kind, 1e-3, true),
                ..RoughConductor::default()
            });
            for theta in [0.0f64, 1.0, 1.3] {
                let (mean, _) = mean_weight(&b, wi_at(theta), 20_000, 23);
                assert!(
                    mean > 1.0 - 1e-3 && mean <= 1.0 + 1e-12,
                    "{kind:?} θ={theta}: {mean}"
                );
            }
        }
    }
}
