//! pbrt-v4 scene file of a scene (the mapping in [`super`]'s docs).
//!
//! Every surface is a `trianglemesh` (a quad as two triangles of its
//! corners origin, origin+u, origin+u+v, origin+v, wound so that pbrt's
//! geometric normal is normalize(u × v), the side an area light emits
//! from). The camera is `Scale -1 1 1` then `LookAt`: pbrt's LookAt puts
//! camera x along up × dir, the mirror image of neumann's (and Mitsuba's)
//! dir × up. Only materials with a pbrt-v4 equivalent are written:
//! `diffuse` → diffuse, `conductor` → conductor (roughness 0),
//! `roughconductor` with GGX → conductor with roughness α (no remapping),
//! `dielectric` → dielectric (η); the rest is refused.

use super::{header, num, vec3, ExportConfig};
use crate::bsdf::microfacet::MicrofacetType;
use crate::bsdf::Bsdf;
use crate::environment::Environment;
use crate::error::{Error, Result};
use crate::radiance::Rgb;
use crate::scene::{Material, Scene, Shape};
use std::fmt::Write;

/// Directives a pbrt-v4 scene file may hold (the ones this writer uses and
/// the structure test accepts).
pub const DIRECTIVES: [&str; 16] = [
    "Scale",
    "LookAt",
    "Camera",
    "Sampler",
    "Integrator",
    "PixelFilter",
    "Film",
    "WorldBegin",
    "AttributeBegin",
    "AttributeEnd",
    "MakeNamedMaterial",
    "NamedMaterial",
    "AreaLightSource",
    "LightSource",
    "Shape",
    "ReverseOrientation",
];

/// The scene as a pbrt-v4 file; `Err` naming the material or field that
/// pbrt-v4 cannot express, and why.
pub fn export(scene: &Scene, cfg: &ExportConfig) -> Result<String> {
    let cam = scene.camera.as_ref().expect("checked by export_scene");
    let mut x = String::new();
    let w = &mut x;
    // Header
    let _ = writeln!(w, "# {}", header(scene, "pbrt-v4"));
    let _ = writeln!(
        w,
        "# paths of at most K = {} scattering events (pbrt's maxdepth counts them; Mitsuba's max_depth would be K + 1)",
        cfg.max_bounces
    );
    let _ = writeln!(w, "# neumann's surfaces reflect on their front side only; pbrt's diffuse and conductor reflect on both, so a scene whose back faces light reaches renders brighter in pbrt.");
    let _ = writeln!(w, "# pbrt-v4 is spectral: RGB values are upsampled to spectra (sRGB), so colours match neumann's to that approximation only.");
    let _ = writeln!(w, "# pbrt-v4's path integrator starts Russian roulette at depth 1 (neumann's exports to Mitsuba use rr_depth {}).", cfg.rr_depth);

    // Camera, sampler, integrator, film
    let _ = writeln!(w, "Scale -1 1 1");
    let _ = writeln!(
        w,
        "LookAt {}  {}  {}",
        vec3(cam.eye, " "),
        vec3(cam.look_at, " "),
        vec3(cam.up, " ")
    );
    let _ = writeln!(
        w,
        "Camera \"perspective\" \"float fov\" [ {} ]",
        num(cam.fov_deg)
    );
    let _ = writeln!(
        w,
        "Sampler \"independent\" \"integer pixelsamples\" [ {} ] \"integer seed\" [ {} ]",
        cfg.spp, cfg.seed
    );
    let _ = writeln!(
        w,
        "Integrator \"path\" \"integer maxdepth\" [ {} ] \"bool regularize\" false",
        cfg.max_bounces
    );
    let _ = writeln!(
        w,
        "PixelFilter \"box\" \"float xradius\" [ 0.5 ] \"float yradius\" [ 0.5 ]"
    );
    let _ = writeln!(
        w,
        "Film \"rgb\" \"integer xresolution\" [ {} ] \"integer yresolution\" [ {} ] \"string filename\" [ \"maxbounces_{}.exr\" ]",
        cam.resolution[0], cam.resolution[1], cfg.max_bounces
    );
    let _ = writeln!(w, "WorldBegin");

    // Materials
    for m in &scene.materials {
        let _ = writeln!(
            w,
            "MakeNamedMaterial \"{}\" {}",
            quote_free(&m.name),
            material(scene, m)?
        );
    }

    // Lights
    for l in &scene.point_lights {
        let _ = writeln!(
            w,
            "LightSource \"point\" \"point3 from\" [ {} ] {}",
            vec3(l.position, " "),
            rgb("I", l.intensity)
        );
    }
    match &scene.environment {
        None => {}
        Some(Environment::Constant { radiance }) => {
            let _ = writeln!(w, "LightSource \"infinite\" {}", rgb("L", *radiance));
        }
        Some(Environment::Map(_)) => {
            return Err(Error::Scene {
                file: scene.source.clone(),
                field: "environment.map".into(),
                reason: "pbrt-v4's infinite light reads square equal-area (octahedral) maps, not Mitsuba's latitude-longitude maps; convert the map with pbrt's `imgtool makeequiarea` and add the light by hand, or export a constant [environment]".into(),
            });
        }
    }

    // Shapes
    for s in &scene.surfaces {
        let m = &scene.materials[s.material.0 as usize];
        let _ = writeln!(w, "AttributeBegin");
        let _ = writeln!(w, "  # {}", s.name.replace('\n', " "));
        let _ = writeln!(w, "  NamedMaterial \"{}\"", quote_free(&m.name));
        if !m.emission.is_black() {
            let _ = writeln!(w, "  AreaLightSource \"diffuse\" {}", rgb("L", m.emission));
        }
        let (points, indices): (Vec<_>, &[u32]) = match s.shape {
            Shape::Quad { origin, u, v } => (
                vec![origin, origin + u, origin + u + v, origin + v],
                &[0, 1, 2, 0, 2, 3],
            ),
            Shape::Triangle { vertices } => (vertices.to_vec(), &[0, 1, 2]),
        };
        let p: Vec<String> = points.iter().map(|&p| vec3(p, " ")).collect();
        let i: Vec<String> = indices.iter().map(|i| i.to_string()).collect();
        let _ = writeln!(
            w,
            "  Shape \"trianglemesh\" \"point3 P\" [ {} ] \"integer indices\" [ {} ]",
            p.join("  "),
            i.join(" ")
        );
        let _ = writeln!(w, "AttributeEnd");
    }
    Ok(x)
}

/// The parameter list of `MakeNamedMaterial` for one material.
fn material(scene: &Scene, m: &Material) -> Result<String> {
    let refuse = |reason: String| Error::Scene {
        file: scene.source.clone(),
        field: format!("materials.{}.bsdf", m.name),
        reason,
    };
    let unit = |c: Rgb| c.iter().all(|&x| x == 1.0);
    let Some(b) = &m.bsdf else {
        return Ok(format!(
            "\"string type\" \"diffuse\" {}",
            rgb("reflectance", m.albedo)
        ));
    };
    Ok(match b {
        Bsdf::Diffuse(d) => format!(
            "\"string type\" \"diffuse\" {}",
            rgb("reflectance", d.reflectance)
        ),
        Bsdf::Conductor(c) => {
            if !unit(c.specular_reflectance) {
                return Err(refuse("pbrt-v4's conductor has no specular_reflectance factor; set it to [1, 1, 1] (Mitsuba's default) to export for pbrt".into()));
            }
            format!(
                "\"string type\" \"conductor\" {} {} \"float roughness\" [ 0 ]",
                rgb("eta", c.eta),
                rgb("k", c.k)
            )
        }
        Bsdf::RoughConductor(c) => {
            if c.distribution.kind != MicrofacetType::Ggx {
                return Err(refuse("pbrt-v4's conductor has only the Trowbridge–Reitz (GGX) distribution, not Beckmann; use distribution = \"ggx\" to export for pbrt".into()));
            }
            if !unit(c.specular_reflectance) {
                return Err(refuse("pbrt-v4's conductor has no specular_reflectance factor; set it to [1, 1, 1] (Mitsuba's default) to export for pbrt".into()));
            }
            format!(
                "\"string type\" \"conductor\" {} {} \"float roughness\" [ {} ] \"bool remaproughness\" false",
                rgb("eta", c.eta),
                rgb("k", c.k),
                num(c.distribution.alpha)
            )
        }
        Bsdf::Dielectric(d) => {
            if !unit(d.specular_reflectance) || !unit(d.specular_transmittance) {
                return Err(refuse("pbrt-v4's dielectric has no specular_reflectance or specular_transmittance factors; set them to [1, 1, 1] to export for pbrt".into()));
            }
            format!(
                "\"string type\" \"dielectric\" \"float eta\" [ {} ] \"float roughness\" [ 0 ]",
                num(d.eta)
            )
        }
        Bsdf::Plastic(_) => {
            return Err(refuse("Mitsuba's `plastic` (a smooth coating over a diffuse base with the internal-scattering closed form) has no pbrt-v4 equivalent: pbrt's coateddiffuse is a stochastically evaluated layered BSDF with other results; export for Mitsuba instead, or use a diffuse or conductor material".into()));
        }
    })
}

/// `"rgb NAME" [ r g b ]`.
fn rgb(name: &str, c: Rgb) -> String {
    format!(
        "\"rgb {name}\" [ {} {} {} ]",
        num(c[0]),
        num(c[1]),
        num(c[2])
    )
}

/// A name inside pbrt's double quotes (a `"` or newline would end it).
fn quote_free(s: &str) -> String {
    s.replace(['"', '\n'], "_")
}
