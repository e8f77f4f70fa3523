//! Mitsuba 3 XML of a scene (the mapping in [`super`]'s docs, the same as
//! scripts/mitsuba_scene.py's dictionaries).
//!
//! `spp`, `seed` and `max_depth` are XML parameters with the exported
//! values as defaults, so one file renders every K of the image protocol:
//! `mitsuba.load_file(path, max_depth=K + 1, seed=S)`.

use super::{header, num, vec3, ExportConfig, Exported};
use crate::bsdf::Bsdf;
use crate::environment::Environment;
use crate::error::{Error, Result};
use crate::radiance::Rgb;
use crate::scene::{Scene, Shape};
use glam::DVec3;
use std::fmt::Write;

/// The scene as Mitsuba 3 XML; triangles become side files `STEM.triK.obj`.
/// `Err` only for an environment map held in memory (it has no file).
pub fn export(scene: &Scene, cfg: &ExportConfig, stem: &str) -> Result<Exported> {
    let cam = scene.camera.as_ref().expect("checked by export_scene");
    let mut x = String::new();
    let mut side_files = Vec::new();
    let w = &mut x;
    // Header, parameters, integrator
    let _ = writeln!(w, "<?xml version=\"1.0\" encoding=\"utf-8\"?>");
    let _ = writeln!(w, "<!-- {} -->", xml(&header(scene, "Mitsuba 3")));
    let _ = writeln!(
        w,
        "<!-- paths of at most K = {} scattering events: max_depth = K + 1 (Mitsuba counts vertices); \
         render another K with mitsuba.load_file(path, max_depth=K + 1, seed=S, spp=N) -->",
        cfg.max_bounces
    );
    let _ = writeln!(w, "<scene version=\"3.0.0\">");
    let _ = writeln!(
        w,
        "  <default name=\"max_depth\" value=\"{}\"/>",
        cfg.max_bounces + 1
    );
    let _ = writeln!(w, "  <default name=\"spp\" value=\"{}\"/>", cfg.spp);
    let _ = writeln!(w, "  <default name=\"seed\" value=\"{}\"/>", cfg.seed);
    let _ = writeln!(w, "  <integrator type=\"path\">");
    let _ = writeln!(w, "    <integer name=\"max_depth\" value=\"$max_depth\"/>");
    let _ = writeln!(
        w,
        "    <integer name=\"rr_depth\" value=\"{}\"/>",
        cfg.rr_depth
    );
    let _ = writeln!(w, "    <boolean name=\"hide_emitters\" value=\"false\"/>");
    let _ = writeln!(w, "  </integrator>");

    // Camera: Mitsuba's look_at frame; its perspective camera flips x from
    // film to camera space, so film x grows along dir × up, neumann's
    // `right` (src/camera.rs).
    let _ = writeln!(w, "  <sensor type=\"perspective\">");
    let _ = writeln!(w, "    <string name=\"fov_axis\" value=\"smaller\"/>");
    let _ = writeln!(
        w,
        "    <float name=\"fov\" value=\"{}\"/>",
        num(cam.fov_deg)
    );
    let _ = writeln!(w, "    <float name=\"near_clip\" value=\"0.0001\"/>");
    let _ = writeln!(w, "    <float name=\"far_clip\" value=\"100000\"/>");
    let _ = writeln!(w, "    <transform name=\"to_world\">");
    let _ = writeln!(
        w,
        "      <lookat origin=\"{}\" target=\"{}\" up=\"{}\"/>",
        vec3(cam.eye, ", "),
        vec3(cam.look_at, ", "),
        vec3(cam.up, ", ")
    );
    let _ = writeln!(w, "    </transform>");
    let _ = writeln!(w, "    <sampler type=\"independent\">");
    let _ = writeln!(w, "      <integer name=\"sample_count\" value=\"$spp\"/>");
    let _ = writeln!(w, "      <integer name=\"seed\" value=\"$seed\"/>");
    let _ = writeln!(w, "    </sampler>");
    let _ = writeln!(w, "    <film type=\"hdrfilm\">");
    let _ = writeln!(
        w,
        "      <integer name=\"width\" value=\"{}\"/>",
        cam.resolution[0]
    );
    let _ = writeln!(
        w,
        "      <integer name=\"height\" value=\"{}\"/>",
        cam.resolution[1]
    );
    let _ = writeln!(w, "      <string name=\"pixel_format\" value=\"rgb\"/>");
    let _ = writeln!(
        w,
        "      <string name=\"component_format\" value=\"float32\"/>"
    );
    let _ = writeln!(w, "      <rfilter type=\"box\"/>");
    let _ = writeln!(w, "    </film>");
    let _ = writeln!(w, "  </sensor>");

    // Materials
    for m in &scene.materials {
        let id = xml(&format!("mat_{}", m.name));
        let default = Bsdf::Diffuse(crate::bsdf::diffuse::Diffuse {
            reflectance: m.albedo,
        });
        write_bsdf(w, &id, m.bsdf.as_ref().unwrap_or(&default));
    }

    // Shapes, each with its material and, if it emits, an area emitter
    for (k, s) in scene.surfaces.iter().enumerate() {
        let m = &scene.materials[s.material.0 as usize];
        let _ = writeln!(w, "  <!-- surface {k}: {} -->", xml(&s.name));
        match s.shape {
            Shape::Quad { origin, u, v } => {
                let _ = writeln!(w, "  <shape type=\"rectangle\">");
                let _ = writeln!(w, "    <transform name=\"to_world\">");
                let rows = rectangle_matrix(origin, u, v);
                let vals: Vec<String> = rows.iter().flatten().map(|&x| num(x)).collect();
                let _ = writeln!(w, "      <matrix value=\"{}\"/>", vals.join(" "));
                let _ = writeln!(w, "    </transform>");
            }
            Shape::Triangle { vertices } => {
                let name = format!("{stem}.tri{k}.obj");
                let mut obj = String::new();
                for p in vertices {
                    let _ = writeln!(obj, "v {}", vec3(p, " "));
                }
                obj.push_str("f 1 2 3\n");
                side_files.push((name.clone(), obj));
                // Mitsuba's face normal is (b − a) × (c − a): our right-hand rule.
                let _ = writeln!(w, "  <shape type=\"obj\">");
                let _ = writeln!(
                    w,
                    "    <string name=\"filename\" value=\"{}\"/>",
                    xml(&name)
                );
                let _ = writeln!(w, "    <boolean name=\"face_normals\" value=\"true\"/>");
            }
        }
        let _ = writeln!(w, "    <ref id=\"{}\"/>", xml(&format!("mat_{}", m.name)));
        if !m.emission.is_black() {
            let _ = writeln!(w, "    <emitter type=\"area\">");
            let _ = writeln!(w, "      {}", rgb("radiance", m.emission));
            let _ = writeln!(w, "    </emitter>");
        }
        let _ = writeln!(w, "  </shape>");
    }

    // Point lights and the environment
    for l in &scene.point_lights {
        let _ = writeln!(w, "  <emitter type=\"point\">");
        let _ = writeln!(
            w,
            "    <point name=\"position\" value=\"{}\"/>",
            vec3(l.position, ", ")
        );
        let _ = writeln!(w, "    {}", rgb("intensity", l.intensity));
        let _ = writeln!(w, "  </emitter>");
    }
    match &scene.environment {
        None => {}
        Some(Environment::Constant { radiance }) => {
            let _ = writeln!(w, "  <emitter type=\"constant\">");
            let _ = writeln!(w, "    {}", rgb("radiance", *radiance));
            let _ = writeln!(w, "  </emitter>");
        }
        Some(Environment::Map(map)) => {
            let Some(path) = map.source() else {
                return Err(Error::Scene {
                    file: scene.source.clone(),
                    field: "environment.map".into(),
                    reason: "the environment map was made in memory and has no file for Mitsuba's `envmap` to read; load it from an EXR file (`map = \"sky.exr\"`) to export it".into(),
                });
            };
            let path = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
            // Identity to_world: docs/environment.md is Mitsuba's orientation.
            let _ = writeln!(w, "  <emitter type=\"envmap\">");
            let _ = writeln!(
                w,
                "    <string name=\"filename\" value=\"{}\"/>",
                xml(&path.to_string_lossy())
            );
            let _ = writeln!(
                w,
                "    <float name=\"scale\" value=\"{}\"/>",
                num(map.scale())
            );
            let _ = writeln!(w, "  </emitter>");
        }
    }
    let _ = writeln!(w, "</scene>");
    Ok(Exported {
        text: x,
        side_files,
    })
}

/// One `<bsdf>` with Mitsuba's parameter names (ratios of indices written
/// as int_ior = η, ext_ior = 1: Mitsuba uses only their ratio).
fn write_bsdf(w: &mut String, id: &str, b: &Bsdf) {
    // Factors at their default 1 are left out, as a scene file leaves them
    // out: Mitsuba then holds no parameter for them (the same scene as
    // scripts/mitsuba_scene.py's dictionary, parameter for parameter).
    let factor = |name: &str, c: Rgb| (c != Rgb::ONE).then(|| rgb(name, c));
    let (plugin, body): (&str, Vec<Option<String>>) = match b {
        Bsdf::Diffuse(d) => ("diffuse", vec![Some(rgb("reflectance", d.reflectance))]),
        Bsdf::Conductor(c) => (
            "conductor",
            vec![
                Some(rgb("eta", c.eta)),
                Some(rgb("k", c.k)),
                factor("specular_reflectance", c.specular_reflectance),
            ],
        ),
        Bsdf::RoughConductor(c) => (
            "roughconductor",
            vec![
                Some(format!(
                    "<string name=\"distribution\" value=\"{}\"/>",
                    c.distribution.kind.label()
                )),
                Some(float("alpha", c.distribution.alpha)),
                Some(format!(
                    "<boolean name=\"sample_visible\" value=\"{}\"/>",
                    c.distribution.sample_visible
                )),
                Some(rgb("eta", c.eta)),
                Some(rgb("k", c.k)),
                factor("specular_reflectance", c.specular_reflectance),
            ],
        ),
        Bsdf::Plastic(p) => (
            "plastic",
            vec![
                Some(rgb("diffuse_reflectance", p.diffuse_reflectance)),
                factor("specular_reflectance", p.specular_reflectance),
                Some(float("int_ior", p.eta)),
                Some(float("ext_ior", 1.0)),
                Some(format!(
                    "<boolean name=\"nonlinear\" value=\"{}\"/>",
                    p.nonlinear
                )),
            ],
        ),
        Bsdf::Dielectric(d) => (
            "dielectric",
            vec![
                Some(float("int_ior", d.eta)),
                Some(float("ext_ior", 1.0)),
                factor("specular_reflectance", d.specular_reflectance),
                factor("specular_transmittance", d.specular_transmittance),
            ],
        ),
    };
    let _ = writeln!(w, "  <bsdf type=\"{plugin}\" id=\"{id}\">");
    for s in body.into_iter().flatten() {
        let _ = writeln!(w, "    {s}");
    }
    let _ = writeln!(w, "  </bsdf>");
}

/// `<rgb name=… value="r, g, b"/>`.
fn rgb(name: &str, c: Rgb) -> String {
    format!(
        "<rgb name=\"{name}\" value=\"{}, {}, {}\"/>",
        num(c[0]),
        num(c[1]),
        num(c[2])
    )
}

/// `<float name=… value=…/>`.
fn float(name: &str, x: f64) -> String {
    format!("<float name=\"{name}\" value=\"{}\"/>", num(x))
}

/// Escapes the XML attribute and comment specials (`--` cannot appear in a
/// comment either).
fn xml(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace("--", "-&#45;")
}

/// 3×4 rows of the to_world of Mitsuba's rectangle for the quad (origin,
/// u, v), the last row (0 0 0 1) appended. Mitsuba's rectangle is
/// [-1, 1]² in the local xy-plane with normal +z, mapped by the inverse
/// transpose; with columns (u/2, v/2, n), n = normalize(u × v), that is
/// cof(A) e_z / det A = (u/2 × v/2)/det A, and det A = (u/2 × v/2)·n > 0:
/// the world normal is +n, our front side. Local (s, t) lands on
/// origin + (s+1)/2 u + (t+1)/2 v, so parallelograms are exact too.
pub fn rectangle_matrix(origin: DVec3, u: DVec3, v: DVec3) -> [[f64; 4]; 4] {
    let n = u.cross(v).normalize();
    let c = origin + 0.5 * (u + v);
    let cols = [0.5 * u, 0.5 * v, n, c];
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().take(3).enumerate() {
        for (j, col) in cols.iter().enumerate() {
            row[j] = col[i];
        }
    }
    m[3][3] = 1.0;
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::builtin;

    #[test]
    fn rectangle_matrix_maps_the_corners() {
        let (o, u, v) = (
            DVec3::new(0.3, -1.0, 2.0),
            DVec3::new(2.0, 0.5, 0.0),
            DVec3::new(0.2, 0.0, -1.5),
        );
        let m = rectangle_matrix(o, u, v);
        let apply = |s: f64, t: f64| {
            DVec3::new(
                m[0][0] * s + m[0][1] * t + m[0][3],
                m[1][0] * s + m[1][1] * t + m[1][3],
                m[2][0] * s + m[2][1] * t + m[2][3],
            )
        };
        for (s, t, want) in [(-1.0, -1.0, o), (1.0, -1.0, o + u), (1.0, 1.0, o + u + v)] {
            assert!((apply(s, t) - want).length() < 1e-12, "{s} {t}");
        }
    }

    #[test]
    fn cornell_xml_has_every_surface_and_the_light() {
        let s = builtin::cornell();
        let cfg = ExportConfig::default();
        let e = export(&s, &cfg, "cornell").unwrap();
        assert_eq!(
            e.text.matches("<shape type=\"rectangle\">").count(),
            s.surfaces.len()
        );
        assert_eq!(e.text.matches("<emitter type=\"area\">").count(), 1);
        assert!(e.text.contains("<default name=\"max_depth\" value=\"6\"/>"));
        assert!(e.text.contains("<rfilter type=\"box\"/>"));
        assert!(e.text.contains("neumann"));
        // Opening and closing tags balance.
        assert_eq!(
            e.text.matches("<shape ").count(),
            e.text.matches("</shape>").count()
        );
    }
}
