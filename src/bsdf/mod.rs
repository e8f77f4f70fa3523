//! Surface scattering beyond diffuse: the BSDFs of Mitsuba 3's plugins
//! `diffuse`, `conductor`, `roughconductor`, `plastic` and `dielectric`,
//! with the same parameter names, defaults and meaning (CONTRACT.md
//! "Materials and lights (beyond diffuse)"); the formulas are numbered in
//! docs/bsdf.md, cited as (Bn).
//!
//! Input: a direction pair in the local shading frame ([`Frame`], normal
//! +z) and, to sample, three uniform numbers; output: BSDF values, densities
//! and samples. Conventions are Mitsuba's (B1): `wi` points from the
//! surface back along the path (towards the camera), `wo` towards the next
//! vertex (the light); [`Bsdf::eval`] returns f(wi, wo)·|cos θo| and is zero
//! for delta lobes; [`Bsdf::pdf`] is the solid-angle density of the
//! non-delta part of [`Bsdf::sample`]; a sample's `weight` is eval/pdf (or,
//! for a delta lobe, its value over its probability). Reflection is
//! one-sided (zero unless cos θi > 0 and cos θo > 0) except for
//! `dielectric`, which handles both sides itself; callers flip nothing.
//!
//! Everything is f64, like the tracer's accumulation.
//! `roughplastic` is not provided: Mitsuba tabulates its transmittance with
//! its own quadrature at load time, which we do not reproduce exactly.

pub mod conductor;
pub mod dielectric;
pub mod diffuse;
pub mod fresnel;
pub mod microfacet;
pub mod params;
pub mod plastic;
pub mod roughconductor;

#[cfg(test)]
mod chi2;

pub use conductor::Conductor;
pub use dielectric::Dielectric;
pub use diffuse::Diffuse;
pub use microfacet::{Microfacet, MicrofacetType};
pub use plastic::Plastic;
pub use roughconductor::RoughConductor;

use crate::radiance::Rgb;
use crate::sampling::basis;
use glam::DVec3;
use params::{ColourRange, Params};

/// A BSDF: one of Mitsuba 3's plugins.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bsdf {
    /// `diffuse`: Lambertian.
    Diffuse(Diffuse),
    /// `conductor`: smooth metal (delta).
    Conductor(Conductor),
    /// `roughconductor`: microfacet metal.
    RoughConductor(RoughConductor),
    /// `plastic`: smooth coating over diffuse (delta + diffuse).
    Plastic(Plastic),
    /// `dielectric`: smooth glass (delta reflection and refraction).
    Dielectric(Dielectric),
}

/// A sampled direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BsdfSample {
    /// The sampled direction towards the next vertex, local frame, unit.
    pub wo: DVec3,
    /// Solid-angle density of `wo` for a non-delta lobe (including the
    /// probability of having chosen that lobe); for a delta lobe, the
    /// probability of having chosen it (Mitsuba's convention).
    pub pdf: f64,
    /// f·|cos θo|/pdf per channel (delta: the lobe's value over its
    /// probability), radiance scaling of a refraction included.
    pub weight: Rgb,
    /// True when a delta lobe was taken (no eval/pdf exists for it).
    pub delta: bool,
    /// Relative index η_it of a refraction (η entering, 1/η leaving), 1 otherwise.
    pub eta: f64,
}

/// Names of the plugins [`Bsdf::from_params`] reads.
pub const PLUGINS: [&str; 5] = [
    "diffuse",
    "conductor",
    "roughconductor",
    "plastic",
    "dielectric",
];

impl Bsdf {
    /// f(wi, wo)·|cos θo| per channel; zero for delta lobes (B1).
    pub fn eval(&self, wi: DVec3, wo: DVec3) -> Rgb {
        match self {
            Bsdf::Diffuse(b) => b.eval(wi, wo),
            Bsdf::RoughConductor(b) => b.eval(wi, wo),
            Bsdf::Plastic(b) => b.eval(wi, wo),
            Bsdf::Conductor(_) | Bsdf::Dielectric(_) => Rgb::ZERO,
        }
    }

    /// Solid-angle density with which [`Bsdf::sample`] produces `wo` through
    /// its non-delta part; 0 for a pure delta BSDF.
    pub fn pdf(&self, wi: DVec3, wo: DVec3) -> f64 {
        match self {
            Bsdf::Diffuse(b) => b.pdf(wi, wo),
            Bsdf::RoughConductor(b) => b.pdf(wi, wo),
            Bsdf::Plastic(b) => b.pdf(wi, wo),
            Bsdf::Conductor(_) | Bsdf::Dielectric(_) => 0.0,
        }
    }

    /// Samples wo given wi: `u_lobe` chooses the lobe (plastic, dielectric),
    /// `u` the direction within it, all uniform in [0, 1). `None` when no
    /// light can scatter this way: wi on the back of a one-sided BSDF, or a
    /// sampled direction outside the lobe's support (the probability the
    /// pdf does not cover).
    pub fn sample(&self, wi: DVec3, u_lobe: f64, u: [f64; 2]) -> Option<BsdfSample> {
        match self {
            Bsdf::Diffuse(b) => b.sample(wi, u),
            Bsdf::Conductor(b) => b.sample(wi),
            Bsdf::RoughConductor(b) => b.sample(wi, u),
            Bsdf::Plastic(b) => b.sample(wi, u_lobe, u),
            Bsdf::Dielectric(b) => b.sample(wi, u_lobe),
        }
    }

    /// Whether some lobe is a Dirac delta (no eval/pdf, only sampling).
    pub fn has_delta(&self) -> bool {
        matches!(
            self,
            Bsdf::Conductor(_) | Bsdf::Plastic(_) | Bsdf::Dielectric(_)
        )
    }

    /// Whether this is the ideal diffuse reflector, the one BSDF the
    /// patch operator K = R∘T represents exactly.
    pub fn is_diffuse(&self) -> bool {
        matches!(self, Bsdf::Diffuse(_))
    }

    /// A representative colour for previews and messages: the reflectance
    /// for diffuse; s·F at normal incidence for the conductors; the
    /// normal-incidence albedo s·F + diffuse part for plastic (B20, with
    /// fitted F_dr); R·s_r + T·s_t at normal incidence for glass.
    pub fn albedo_hint(&self) -> Rgb {
        match self {
            Bsdf::Diffuse(b) => b.reflectance,
            Bsdf::Conductor(b) => b.reflectance(1.0),
            Bsdf::RoughConductor(b) => {
                b.specular_reflectance * fresnel::fresnel_conductor_rgb(1.0, b.eta, b.k)
            }
            Bsdf::Plastic(b) => b.albedo_estimate(1.0),
            Bsdf::Dielectric(b) => {
                let r = fresnel::fresnel_dielectric(1.0, b.eta).r;
                b.specular_reflectance * r + b.specular_transmittance * (1.0 - r)
            }
        }
    }

    /// Mitsuba's plugin name.
    pub fn plugin_name(&self) -> &'static str {
        match self {
            Bsdf::Diffuse(_) => "diffuse",
            Bsdf::Conductor(_) => "conductor",
            Bsdf::RoughConductor(_) => "roughconductor",
            Bsdf::Plastic(_) => "plastic",
            Bsdf::Dielectric(_) => "dielectric",
        }
    }

    /// Reads a scene-file material table `[materials.NAME]`: `bsdf` names
    /// the plugin and the other keys are its parameters with Mitsuba 3's
    /// names and defaults. Without `bsdf` the material is diffuse with
    /// reflectance `albedo` (default 0.5), the scene format's own key.
    /// `emission` is allowed everywhere and left to the scene reader.
    ///
    /// Errors (`Err` text `materials.NAME.FIELD: reason; fix`): an unknown
    /// plugin or key (with the nearest valid name), a value of the wrong
    /// type or out of range, or a combination Mitsuba refuses.
    pub fn from_params(name_of_material: &str, table: &toml::Table) -> Result<Bsdf, String> {
        let p = Params {
            material: name_of_material,
            table,
        };
        let Some(plugin) = p.string("bsdf")? else {
            p.check_keys("(none, so diffuse)", &["albedo"])?;
            return Ok(Bsdf::Diffuse(Diffuse {
                reflectance: p.colour("albedo", Rgb::splat(0.5), ColourRange::Unit)?,
            }));
        };
        Ok(match plugin {
            "diffuse" => Bsdf::Diffuse(Diffuse::from_params(&p)?),
            "conductor" => Bsdf::Conductor(Conductor::from_params(&p)?),
            "roughconductor" => Bsdf::RoughConductor(RoughConductor::from_params(&p)?),
            "plastic" => Bsdf::Plastic(Plastic::from_params(&p)?),
            "dielectric" => Bsdf::Dielectric(Dielectric::from_params(&p)?),
            "roughplastic" => {
                return Err(p.err(
                    "bsdf",
                    "\"roughplastic\" is not supported: Mitsuba tabulates its transmittance \
                     with its own quadrature, which we do not reproduce exactly; use \
                     \"plastic\" (smooth) or \"roughconductor\"",
                ))
            }
            other => {
                let hint = match crate::error::nearest(other, &PLUGINS) {
                    Some(s) => format!("did you mean \"{s}\"? "),
                    None => String::new(),
                };
                return Err(p.err(
                    "bsdf",
                    format!(
                        "unknown bsdf \"{other}\"; {hint}supported plugins are {}",
                        PLUGINS.join(", ")
                    ),
                ));
            }
        })
    }
}

/// An orthonormal shading frame (t, b, n) around a unit normal n, built by
/// [`crate::sampling::basis`]: world ↔ local with the normal as +z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// First tangent (local +x).
    pub t: DVec3,
    /// Second tangent (local +y).
    pub b: DVec3,
    /// Unit normal (local +z).
    pub n: DVec3,
}

impl Frame {
    /// The frame around the unit normal `n`.
    pub fn from_normal(n: DVec3) -> Self {
        let (t, b) = basis(n);
        Frame { t, b, n }
    }

    /// World direction → local coordinates.
    pub fn to_local(&self, v: DVec3) -> DVec3 {
        DVec3::new(v.dot(self.t), v.dot(self.b), v.dot(self.n))
    }

    /// Local coordinates → world direction.
    pub fn to_world(&self, v: DVec3) -> DVec3 {
        self.t * v.x + self.b * v.y + self.n * v.z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(s: &str) -> toml::Table {
        s.parse::<toml::Table>().expect("valid toml")
    }

    fn parse(s: &str) -> Result<Bsdf, String> {
        Bsdf::from_params("m", &table(s))
    }

    #[test]
    fn frame_round_trips_and_puts_the_normal_on_z() {
        for n in [
            DVec3::Z,
            -DVec3::Z,
            DVec3::new(0.3, -0.5, 0.8).normalize(),
            DVec3::new(1.0, 0.0, 0.0),
        ] {
            let f = Frame::from_normal(n);
            assert!((f.to_local(n) - DVec3::Z).length() < 1e-14);
            let v = DVec3::new(0.2, 0.7, -0.4);
            assert!((f.to_world(f.to_local(v)) - v).length() < 1e-14);
            assert!((f.t.cross(f.b) - f.n).length() < 1e-14, "right-handed");
        }
    }

    #[test]
    fn from_params_defaults_are_mitsubas() {
        // Defaults as read in Mitsuba 3's plugin sources (src/bsdfs/*.cpp,
        // include/mitsuba/render/ior.h).
        assert_eq!(
            parse(r#"bsdf = "diffuse""#).unwrap(),
            Bsdf::Diffuse(Diffuse::default())
        );
        assert_eq!(Diffuse::default().reflectance, Rgb::splat(0.5));
        assert_eq!(parse("").unwrap(), Bsdf::Diffuse(Diffuse::default()));
        let c = Conductor::default();
        assert_eq!(parse(r#"bsdf = "conductor""#).unwrap(), Bsdf::Conductor(c));
        assert_eq!(
            (c.eta, c.k, c.specular_reflectance),
            (Rgb::ZERO, Rgb::ONE, Rgb::ONE)
        );
        let rc = RoughConductor::default();
        assert_eq!(
            parse(r#"bsdf = "roughconductor""#).unwrap(),
            Bsdf::RoughConductor(rc)
        );
        assert_eq!(rc.distribution.kind, MicrofacetType::Beckmann);
        assert_eq!(rc.distribution.alpha, 0.1);
        assert!(rc.distribution.sample_visible);
        let pl = Plastic::default();
        assert_eq!(parse(r#"bsdf = "plastic""#).unwrap(), Bsdf::Plastic(pl));
        assert_eq!(pl.eta, 1.49 / 1.000277);
        assert_eq!(pl.diffuse_reflectance, Rgb::splat(0.5));
        assert!(!pl.nonlinear);
        let d = Dielectric::default();
        assert_eq!(
            parse(r#"bsdf = "dielectric""#).unwrap(),
            Bsdf::Dielectric(d)
        );
        assert_eq!(d.eta, 1.5046 / 1.000277);
        assert_eq!(d.specular_transmittance, Rgb::ONE);
        // Named IORs and explicit values.
        let Bsdf::Dielectric(g) =
            parse("bsdf = \"dielectric\"\nint_ior = \"Water\"\next_ior = 1").unwrap()
        else {
            panic!()
        };
        assert_eq!(g.eta, 1.333);
    }

    #[test]
    fn from_params_reads_the_contract_examples() {
        let m = parse(
            r#"bsdf = "roughconductor"
               distribution = "ggx"
               alpha = 0.15
               eta = [0.143119, 0.374957, 1.44248]
               k = [3.98316, 2.38572, 1.60322]
               emission = [1.0, 1.0, 1.0]"#,
        )
        .unwrap();
        let Bsdf::RoughConductor(g) = m else { panic!() };
        assert_eq!(g.distribution.kind, MicrofacetType::Ggx);
        assert_eq!(g.distribution.alpha, 0.15);
        assert_eq!(g.k, Rgb::new(3.98316, 2.38572, 1.60322));
        let m = parse(
            "bsdf = \"plastic\"\ndiffuse_reflectance = [0.5, 0.1, 0.1]\nint_ior = 1.49\n\
             ext_ior = 1.000277\nnonlinear = true",
        )
        .unwrap();
        let Bsdf::Plastic(p) = m else { panic!() };
        assert!(p.nonlinear && p.diffuse_reflectance == Rgb::new(0.5, 0.1, 0.1));
        // A single number sets every channel.
        let Bsdf::Diffuse(d) = parse("bsdf = \"diffuse\"\nreflectance = 0.25").unwrap() else {
            panic!()
        };
        assert_eq!(d.reflectance, Rgb::splat(0.25));
        // With material "none", k alone keeps η = 0 (as in Mitsuba).
        let Bsdf::Conductor(c) = parse("bsdf = \"conductor\"\nk = 2.0").unwrap() else {
            panic!()
        };
        assert_eq!((c.eta, c.k), (Rgb::ZERO, Rgb::splat(2.0)));
    }

    #[test]
    fn from_params_errors_name_the_material_and_field() {
        let cases: [(&str, &str, &str); 12] = [
            (
                r#"bsdf = "plastik""#,
                "materials.m.bsdf",
                "did you mean \"plastic\"",
            ),
            (
                r#"bsdf = "roughplastic""#,
                "materials.m.bsdf",
                "not supported",
            ),
            ("bsdf = 3", "materials.m.bsdf", "expected a string"),
            (
                "bsdf = \"diffuse\"\nreflectanse = 0.3",
                "materials.m.reflectanse",
                "did you mean `reflectance`",
            ),
            (
                "bsdf = \"diffuse\"\nalbedo = 0.3",
                "materials.m.albedo",
                "unknown parameter",
            ),
            (
                "bsdf = \"diffuse\"\nreflectance = \"red\"",
                "materials.m.reflectance",
                "expected a colour",
            ),
            (
                "bsdf = \"diffuse\"\nreflectance = [1, 2]",
                "materials.m.reflectance",
                "array of 2",
            ),
            (
                "bsdf = \"diffuse\"\nreflectance = 1.5",
                "materials.m.reflectance",
                "[0, 1]",
            ),
            (
                "bsdf = \"roughconductor\"\ndistribution = \"phong\"",
                "materials.m.distribution",
                "beckmann",
            ),
            (
                "bsdf = \"roughconductor\"\nsample_visible = 1",
                "materials.m.sample_visible",
                "true or false",
            ),
            (
                "bsdf = \"conductor\"\nmaterial = \"Au\"",
                "materials.m.material",
                "eta = [r, g, b]",
            ),
            (
                "bsdf = \"dielectric\"\nint_ior = \"glas\"",
                "materials.m.int_ior",
                "unknown material name",
            ),
        ];
        for (src, field, needle) in cases {
            let e = parse(src).expect_err(src);
            assert!(e.starts_with(field), "{src}: {e}");
            assert!(e.contains(needle), "{src}: `{e}` lacks `{needle}`");
        }
        let e = parse("bsdf = \"conductor\"\nmaterial = \"Au\"\neta = 1.0").unwrap_err();
        assert!(e.contains("not both"), "{e}");
        let e = parse("bsdf = \"roughconductor\"\nalpha_u = 0.1\nalpha_v = 0.3").unwrap_err();
        assert!(e.contains("anisotropic"), "{e}");
        let e = parse("bsdf = \"roughconductor\"\nalpha = -0.1").unwrap_err();
        assert!(e.starts_with("materials.m.alpha"), "{e}");
        let e = parse("bsdf = \"dielectric\"\next_ior = 0").unwrap_err();
        assert!(e.starts_with("materials.m.ext_ior"), "{e}");
        let e = parse("bsdf = \"conductor\"\neta = [1, -1, 1]").unwrap_err();
        assert!(e.contains("≥ 0"), "{e}");
        // Equal alpha_u and alpha_v are the isotropic alpha.
        let Bsdf::RoughConductor(r) =
            parse("bsdf = \"roughconductor\"\nalpha_u = 0.3\nalpha_v = 0.3").unwrap()
        else {
            panic!()
        };
        assert_eq!(r.distribution.alpha, 0.3);
    }

    #[test]
    fn flags_and_hints() {
        assert!(Bsdf::Diffuse(Diffuse::default()).is_diffuse());
        for b in [
            Bsdf::Conductor(Conductor::default()),
            Bsdf::Plastic(Plastic::default()),
            Bsdf::Dielectric(Dielectric::default()),
        ] {
            assert!(b.has_delta() && !b.is_diffuse(), "{}", b.plugin_name());
        }
        assert!(!Bsdf::RoughConductor(RoughConductor::default()).has_delta());
        // A perfect mirror's hint is white; glass's is R + T = 1.
        let h = Bsdf::Conductor(Conductor::default()).albedo_hint();
        assert!((h.min_channel() - 1.0).abs() < 1e-14);
        let h = Bsdf::Dielectric(Dielectric::default()).albedo_hint();
        assert!((h.mean() - 1.0).abs() < 1e-14);
        let h = Bsdf::Plastic(Plastic::default()).albedo_hint();
        assert!(h.max_channel() < 1.0 && h.min_channel() > 0.5 * 0.9);
    }
}
