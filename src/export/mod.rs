//! Output stage beside the pipeline: a neumann scene as another renderer's
//! scene file, so that renderer can be checked against the operator's
//! per-pixel reference (`neumann crosscheck --images`, docs/contract.md).
//!
//! Input: a validated [`Scene`] and an [`ExportConfig`]; output: the text
//! of the scene file and any side files it refers to ([`Exported`]).
//! Two formats ([`ExportFormat`]):
//!
//! - [`mitsuba`]: Mitsuba 3 XML (`mitsuba.load_file`), the mapping of
//!   scripts/mitsuba_scene.py: a quad is a `rectangle` whose `to_world`
//!   maps Mitsuba's [-1, 1]² onto origin + s u + t v with the +z column
//!   normalize(u × v) (the front side), a triangle a one-triangle OBJ side
//!   file, a material its Mitsuba plugin with the same parameter names,
//!   emission an `area` emitter, a point light `point`, the environment
//!   `constant` or `envmap`, the camera `perspective` with `fov_axis`
//!   "smaller" and a `lookat` frame, an `hdrfilm` with a box filter, an
//!   `independent` sampler.
//! - [`pbrt`]: a pbrt-v4 scene file, the same geometry as triangle meshes,
//!   `diffuse`, `conductor` and `dielectric` materials; what pbrt-v4 has
//!   no equivalent for (Mitsuba's `plastic`, Beckmann roughness, a
//!   latitude-longitude map) is refused with the reason.
//!
//! Both limit paths to K scattering events (DESIGN "Bounce k"): Mitsuba's
//! `max_depth` counts path vertices, so it is K + 1; pbrt's `maxdepth`
//! counts scattering events, so it is K.

pub mod mitsuba;
pub mod pbrt;

use crate::error::{Error, Result};
use crate::output::write_atomic;
use crate::scene::Scene;
use glam::DVec3;
use std::path::{Path, PathBuf};

/// The renderer a scene is exported for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ExportFormat {
    /// Mitsuba 3 XML.
    Mitsuba,
    /// pbrt-v4 scene file.
    Pbrt,
}

impl std::str::FromStr for ExportFormat {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "mitsuba" => Ok(ExportFormat::Mitsuba),
            "pbrt" => Ok(ExportFormat::Pbrt),
            _ => Err(Error::config(
                "--format",
                format!("`{s}` is not a format; use mitsuba or pbrt"),
            )),
        }
    }
}

impl std::fmt::Display for ExportFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ExportFormat::Mitsuba => "mitsuba",
            ExportFormat::Pbrt => "pbrt",
        })
    }
}

/// What the exported scene renders.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ExportConfig {
    /// Scattering events per path K (bounces 0..=K): Mitsuba `max_depth`
    /// K + 1, pbrt `maxdepth` K. 0..=1000.
    pub max_bounces: usize,
    /// Samples per pixel of the sampler, ≥ 1.
    pub spp: usize,
    /// The sampler's seed (Mitsuba `seed`, pbrt `seed`).
    pub seed: u64,
    /// Russian roulette starts after this many vertices (Mitsuba `rr_depth`;
    /// pbrt-v4's path integrator has no such setting and starts at depth 1).
    /// Large (the default 100) switches roulette off for the K of interest,
    /// so a render's noise is the sampling's only.
    pub rr_depth: usize,
}

impl Default for ExportConfig {
    fn default() -> Self {
        ExportConfig {
            max_bounces: 5,
            spp: 64,
            seed: 0,
            rr_depth: 100,
        }
    }
}

/// An exported scene: the main file's text and the side files it names
/// (relative to the main file's folder).
#[derive(Clone, Debug, PartialEq)]
pub struct Exported {
    /// The scene file.
    pub text: String,
    /// (file name relative to the scene file's folder, contents).
    pub side_files: Vec<(String, String)>,
}

/// The scene in `format`; `stem` names the side files (`STEM.tri3.obj`).
/// `Err` (naming the field and the fix) for what the format cannot express
/// and for a scene without a camera.
pub fn export_scene(
    scene: &Scene,
    format: ExportFormat,
    cfg: &ExportConfig,
    stem: &str,
) -> Result<Exported> {
    if scene.camera.is_none() {
        return Err(Error::Scene {
            file: scene.source.clone(),
            field: "camera".into(),
            reason: "the scene has no [camera]; add one to export it for rendering".into(),
        });
    }
    if cfg.spp == 0 {
        return Err(Error::config("--spp", "must be at least 1"));
    }
    match format {
        ExportFormat::Mitsuba => mitsuba::export(scene, cfg, stem),
        ExportFormat::Pbrt => pbrt::export(scene, cfg).map(|text| Exported {
            text,
            side_files: Vec::new(),
        }),
    }
}

/// Exports to `out` (atomically, side files beside it); returns the paths
/// written, the scene file first.
pub fn write_export(
    scene: &Scene,
    format: ExportFormat,
    cfg: &ExportConfig,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let e = export_scene(scene, format, cfg, &stem)?;
    write_atomic(out, e.text.as_bytes())?;
    let dir = out.parent().unwrap_or(Path::new("."));
    let mut written = vec![out.to_path_buf()];
    for (name, text) in &e.side_files {
        let p = dir.join(name);
        write_atomic(&p, text.as_bytes())?;
        written.push(p);
    }
    Ok(written)
}

/// `neumann export`: writes the files and says what was written; exit 0.
pub fn export_command(
    scene: &Scene,
    format: ExportFormat,
    cfg: &ExportConfig,
    out: &Path,
) -> Result<i32> {
    let written = write_export(scene, format, cfg, out)?;
    println!(
        "{}: {format} scene, K = {} scattering events, {} spp, written to {}{}",
        scene.source,
        cfg.max_bounces,
        cfg.spp,
        out.display(),
        if written.len() > 1 {
            format!(" (+{} side files)", written.len() - 1)
        } else {
            String::new()
        }
    );
    Ok(0)
}

/// The header line naming the program and the scene (both formats put it
/// in a comment).
fn header(scene: &Scene, format: &str) -> String {
    format!(
        "{format} scene written by neumann {} from {}",
        env!("CARGO_PKG_VERSION"),
        scene.source
    )
}

/// A number as both parsers read it back exactly: Rust's shortest
/// round-trip form of the f64.
fn num(x: f64) -> String {
    let s = format!("{x:?}");
    if s == "-0.0" {
        "0.0".into()
    } else {
        s
    }
}

/// `x, y, z` / `x y z` with a separator.
fn vec3(v: DVec3, sep: &str) -> String {
    [v.x, v.y, v.z].map(num).join(sep)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::builtin;

    #[test]
    fn export_refuses_a_scene_without_a_camera() {
        let mut s = builtin::cornell();
        s.camera = None;
        let e = export_scene(&s, ExportFormat::Mitsuba, &ExportConfig::default(), "x")
            .expect_err("no camera");
        assert!(e.to_string().contains("camera"), "{e}");
    }

    #[test]
    fn numbers_round_trip() {
        for x in [0.1, -0.0, 1e-30, 17.0, 0.885809] {
            assert_eq!(num(x).parse::<f64>().unwrap(), x);
        }
    }
}
