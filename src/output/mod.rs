//! Last stage: files. EXR images, PNG previews, JSON, Matrix Market, CSV and
//! run manifests, each written to a temporary name and renamed, so an
//! interrupted run leaves no half file (DESIGN "Conventions").

use crate::camera::Image;
use crate::error::{Error, Result};
use crate::operator::Operator;
use crate::patches::PatchSet;
use crate::scene::Scene;
use std::path::{Path, PathBuf};

fn tmp_name(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// Creates `dir` and its parents.
pub fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Writes bytes atomically (temporary file + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = tmp_name(path);
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(path, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Writes a value as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::Encode {
        path: path.into(),
        message: e.to_string(),
    })?;
    write_atomic(path, text.as_bytes())
}

/// Writes an RGB f32 OpenEXR image, atomically.
pub fn write_exr(path: &Path, img: &Image) -> Result<()> {
    let tmp = tmp_name(path);
    let (w, h) = (img.width as usize, img.height as usize);
    exr::prelude::write_rgb_file(&tmp, w, h, |x, y| {
        let p = img.data[y * w + x];
        (p[0], p[1], p[2])
    })
    .map_err(|e| Error::Exr {
        path: path.into(),
        message: e.to_string(),
    })?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Linear → 8-bit sRGB with an exposure scale: x·exposure clamped to
/// [0, 1], the sRGB transfer curve (IEC 61966-2-1), rounded. The one colour
/// conversion of the crate (PNG previews and contact sheets).
pub fn to_srgb8(x: f32, exposure: f32) -> u8 {
    let x = (x * exposure).clamp(0.0, 1.0);
    let y = if x <= 0.0031308 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (y * 255.0 + 0.5) as u8
}

/// Writes a tone-mapped 8-bit sRGB PNG preview (exposure scale, then clamp).
pub fn write_png(path: &Path, img: &Image, exposure: f32) -> Result<()> {
    let rgb: Vec<u8> = img
        .data
        .iter()
        .flat_map(|p| p.map(|x| to_srgb8(x, exposure)))
        .collect();
    write_png_rgb8(path, img.width, img.height, &rgb)
}

/// Writes an 8-bit RGB PNG from raw bytes (row-major, 3 per pixel), atomically.
pub fn write_png_rgb8(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let enc_err = |e: png::EncodingError| Error::Encode {
            path: path.into(),
            message: e.to_string(),
        };
        let mut writer = enc.write_header().map_err(enc_err)?;
        writer.write_image_data(rgb).map_err(enc_err)?;
    }
    write_atomic(path, &bytes)
}

/// Writes the operator's T as Matrix Market ([`Operator::write_matrix_market`]),
/// atomically.
pub fn write_matrix_market(path: &Path, op: &Operator) -> Result<()> {
    let mut out = Vec::new();
    op.write_matrix_market(&mut out)
        .map_err(|e| Error::io(path, e))?;
    write_atomic(path, &out)
}

/// Writes patches.csv (docs/contract.md "Commands"): id, surface, area, centroid, normal,
/// albedo rgb, emission rgb.
pub fn write_patches_csv(path: &Path, scene: &Scene, patches: &PatchSet) -> Result<()> {
    let mut out = String::from("id,surface,area,cx,cy,cz,nx,ny,nz,albedo_r,albedo_g,albedo_b,emission_r,emission_g,emission_b\n");
    for (i, p) in patches.patches.iter().enumerate() {
        let name = &scene.surfaces[p.surface.0 as usize].name;
        let name = if name.contains(',') || name.contains('"') {
            format!("\"{}\"", name.replace('"', "\"\""))
        } else {
            name.clone()
        };
        out.push_str(&format!(
            "{i},{name},{:.17e},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            p.area,
            p.centroid.x,
            p.centroid.y,
            p.centroid.z,
            p.normal.x,
            p.normal.y,
            p.normal.z,
            p.albedo[0],
            p.albedo[1],
            p.albedo[2],
            p.emission[0],
            p.emission[1],
            p.emission[2]
        ));
    }
    write_atomic(path, out.as_bytes())
}

/// What every command records beside its results (docs/contract.md "Run
/// records"): the command line, the build (crate and compiler versions, the
/// git commit and whether it had uncommitted changes), the machine (CPU
/// model, target CPU, thread count) and timings.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunRecord {
    /// argv.
    pub command_line: Vec<String>,
    /// Crate version (the same as `crate_version`; kept for older readers).
    pub version: String,
    /// Crate version, Cargo.toml's `version`.
    pub crate_version: String,
    /// `rustc --version` of the compiler that built the binary (captured by
    /// build.rs; `unknown` if it could not be asked).
    pub rustc_version: String,
    /// `git rev-parse HEAD` of the checkout the binary was built from;
    /// `null` outside git (a tarball).
    pub git_commit: Option<String>,
    /// Whether that checkout had uncommitted changes (`git status
    /// --porcelain` not empty) when built; `null` outside git.
    pub git_dirty: Option<bool>,
    /// The CPU's model name ([`crate::platform::cpu_model`]; `unknown`
    /// where the OS does not say).
    pub cpu_model: String,
    /// rayon threads.
    pub threads: usize,
    /// Target CPU the binary was built for.
    pub target_cpu: String,
    /// Wall time per stage, seconds.
    pub timings_s: std::collections::BTreeMap<String, f64>,
}

/// A run record with the settings that produced the results beside it
/// (CONTRACT.md: every run record states its settings): the record's fields
/// first, then the settings' fields, in one JSON object.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunWithSettings<S: serde::Serialize> {
    /// The process.
    #[serde(flatten)]
    pub run: RunRecord,
    /// The settings, a struct or map serialised as named fields.
    #[serde(flatten)]
    pub settings: S,
}

/// The build's facts from build.rs: `rustc --version`, the git commit and
/// dirty flag (empty outside git).
const RUSTC_VERSION: &str = env!("NEUMANN_RUSTC_VERSION");
const GIT_COMMIT: &str = env!("NEUMANN_GIT_COMMIT");
const GIT_DIRTY: &str = env!("NEUMANN_GIT_DIRTY");

impl RunRecord {
    /// A record of the current process.
    pub fn current(timings_s: std::collections::BTreeMap<String, f64>) -> Self {
        RunRecord {
            command_line: std::env::args().collect(),
            version: env!("CARGO_PKG_VERSION").into(),
            crate_version: env!("CARGO_PKG_VERSION").into(),
            rustc_version: RUSTC_VERSION.into(),
            git_commit: (!GIT_COMMIT.is_empty()).then(|| GIT_COMMIT.to_string()),
            git_dirty: match GIT_DIRTY {
                "true" => Some(true),
                "false" => Some(false),
                _ => None,
            },
            cpu_model: crate::platform::cpu_model(),
            threads: rayon::current_num_threads(),
            target_cpu: if cfg!(target_feature = "avx2") {
                "x86-64-v3".into()
            } else {
                "baseline".into()
            },
            timings_s,
        }
    }
}
