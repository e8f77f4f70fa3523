//! The smooth conductor, Mitsuba 3's `conductor`: a delta reflection in the
//! mirror direction weighted by the conductor Fresnel term with a complex
//! index η + ik per channel, docs/bsdf.md (B4)/(B5).

use super::fresnel::{fresnel_conductor_rgb, reflect_z};
use super::params::{ColourRange, Params};
use super::BsdfSample;
use crate::radiance::Rgb;
use glam::DVec3;

/// A perfectly smooth metal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conductor {
    /// Real part η of the relative complex index, per channel, ≥ 0.
    pub eta: Rgb,
    /// Imaginary part k (extinction), per channel, ≥ 0.
    pub k: Rgb,
    /// Factor on the reflection, 0..=1 (default 1; "for physical realism,
    /// never touch", Mitsuba's docs).
    pub specular_reflectance: Rgb,
}

impl Default for Conductor {
    /// Mitsuba's default, `material = "none"`: η = 0, k = 1, which makes the
    /// Fresnel reflectance exactly 1 at every angle (a perfect mirror).
    fn default() -> Self {
        Conductor {
            eta: Rgb::ZERO,
            k: Rgb::ONE,
            specular_reflectance: Rgb::ONE,
        }
    }
}

/// Reads `material`, `eta` and `k` the way Mitsuba 3's conductor plugins
/// do (src/bsdfs/conductor.cpp, roughconductor.cpp): with `material =
/// "none"` (the default) or any `eta` given, η defaults to 0 and k to 1;
/// `material` other than "none" together with `eta` is an error. Named
/// presets are refused: Mitsuba converts measured spectra (data/ior/*.spd)
/// to RGB with its own colour-matching integration, which we cannot
/// reproduce exactly.
pub(super) fn read_complex_ior(p: &Params) -> Result<(Rgb, Rgb), String> {
    let material = p.string("material")?.unwrap_or("none");
    if material != "none" {
        if p.has("eta") {
            return Err(p.err(
                "material",
                format!(
                    "give either (eta, k) or material, not both (Mitsuba refuses this too); \
                     remove material = \"{material}\" or eta"
                ),
            ));
        }
        return Err(p.err(
            "material",
            format!(
                "named conductor presets (\"{material}\") are not supported: Mitsuba derives \
                 their RGB values from measured spectra we do not reproduce exactly; give \
                 eta = [r, g, b] and k = [r, g, b] instead, or material = \"none\" for a \
                 perfect mirror"
            ),
        ));
    }
    let eta = p.colour("eta", Rgb::ZERO, ColourRange::NonNegative)?;
    let k = p.colour("k", Rgb::ONE, ColourRange::NonNegative)?;
    Ok((eta, k))
}

impl Conductor {
    /// Mitsuba's parameter names.
    pub const KEYS: [&'static str; 4] = ["material", "eta", "k", "specular_reflectance"];

    /// From a material table with `bsdf = "conductor"`.
    pub fn from_params(p: &Params) -> Result<Self, String> {
        p.check_keys("conductor", &Self::KEYS)?;
        let (eta, k) = read_complex_ior(p)?;
        Ok(Conductor {
            eta,
            k,
            specular_reflectance: p.colour("specular_reflectance", Rgb::ONE, ColourRange::Unit)?,
        })
    }

    /// Reflectance s·F(cos θ) for light at cosine `cos` (B4).
    pub fn reflectance(&self, cos: f64) -> Rgb {
        self.specular_reflectance * fresnel_conductor_rgb(cos, self.eta, self.k)
    }

    /// The mirror direction with weight s·F(cos θi) (B5); front side only.
    /// `pdf` is 1, the probability of the only lobe.
    pub fn sample(&self, wi: DVec3) -> Option<BsdfSample> {
        if wi.z <= 0.0 {
            return None;
        }
        Some(BsdfSample {
            wo: reflect_z(wi),
            pdf: 1.0,
            weight: self.reflectance(wi.z),
            delta: true,
            eta: 1.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::Bsdf;
    use super::*;

    #[test]
    fn conductor_mirror_none_loses_nothing() {
        // material = "none" (the default): weight exactly 1 to rounding
        // (1e-14, see fresnel's η = 0, k = 1 test), at any angle.
        let b = Bsdf::Conductor(Conductor::default());
        for i in 1..=100 {
            let c = i as f64 / 100.0;
            let wi = DVec3::new((1.0 - c * c).sqrt(), 0.0, c);
            let s = b.sample(wi, 0.3, [0.1, 0.2]).expect("front side");
            assert!(s.delta && s.pdf == 1.0 && s.eta == 1.0);
            assert!((s.wo - DVec3::new(-wi.x, -wi.y, wi.z)).length() < 1e-15);
            for ch in 0..3 {
                assert!((s.weight[ch] - 1.0).abs() < 1e-14, "{:?}", s.weight);
            }
            // A delta lobe: eval and pdf are zero everywhere.
            assert!(b.eval(wi, s.wo).is_black());
            assert_eq!(b.pdf(wi, s.wo), 0.0);
        }
        assert!(b
            .sample(DVec3::new(0.0, 0.6, -0.8), 0.3, [0.1, 0.2])
            .is_none());
    }

    #[test]
    fn conductor_weight_at_normal_incidence_is_the_closed_form() {
        // Gold-like RGB η, k: weight = s·((n−1)²+k²)/((n+1)²+k²), rounding (1e-14).
        let c = Conductor {
            eta: Rgb::new(0.143119, 0.374957, 1.44248),
            k: Rgb::new(3.98316, 2.38572, 1.60322),
            specular_reflectance: Rgb::new(1.0, 0.5, 0.25),
        };
        let s = c.sample(DVec3::Z).unwrap();
        for ch in 0..3 {
            let (n, k) = (c.eta[ch], c.k[ch]);
            let want = c.specular_reflectance[ch] * ((n - 1.0).powi(2) + k * k)
                / ((n + 1.0).powi(2) + k * k);
            assert!(
                (s.weight[ch] - want).abs() < 1e-14,
                "{} vs {want}",
                s.weight[ch]
            );
        }
    }
}
