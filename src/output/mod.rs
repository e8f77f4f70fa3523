//! Last stage: files. EXR images, PNG previews, JSON, Matrix Market, CSV and
//! run manifests, each written to a temporary name and renamed, so an
//! interrupted run leaves no half file (DESIGN "Conventions"); output paths
//! checked before the work, temporaries removed on errors and signals, and
//! multi-file sets staged and put in place whole ([`safe`]).

use crate::camera::Image;
use crate::error::{Error, Result};
use crate::operator::Operator;
use crate::patches::PatchSet;
use crate::scene::Scene;
use std::path::Path;

pub mod safe;

pub use safe::{
    check_file, owned, remove_temporaries_on_signal, write_atomic, OutputDir, StagedDir, Temporary,
};

/// Creates `dir` and its parents.
pub fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Writes a value as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::Encode {
        path: path.into(),
        message: e.to_string(),
    })?;
    write_atomic(path, text.as_bytes())
}

/// What an EXR image says about itself (docs/contract.md "EXR metadata"):
/// string attributes `neumann:*` in its header, beside the standard
/// `software`. Built once per render from its configuration
/// ([`ExrMeta::traced`], [`ExrMeta::operator`]); each image then names its
/// bounce ([`ExrMeta::bounce`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ExrMeta {
    /// Which image: the bounce k (`0`, `1`, …), `rest`, `total`,
    /// `stderr_total`, or a name an experiment gives.
    pub bounce: String,
    /// Samples per pixel; `None` (written `none`) for images without Monte
    /// Carlo samples, the operator's camera views.
    pub spp: Option<usize>,
    /// The master seed of the run.
    pub seed: u64,
    /// The scene's source: a file path or `builtin:NAME`.
    pub scene: String,
    /// What a pixel value is ([`EXR_UNITS_TRACED`], …).
    pub units: String,
    /// How it was computed: `continuous` or `discrete` (the path tracer's
    /// modes) or `operator` (the camera view of the operator's solution).
    pub mode: String,
    /// Bounces binned separately (path tracer) or terms kept (operator).
    pub max_bounces: usize,
    /// Further attributes, full name (`neumann:…`) → value.
    pub extra: std::collections::BTreeMap<String, String>,
}

/// `neumann:units` of a path-traced image.
pub const EXR_UNITS_TRACED: &str =
    "W/(m^2 sr), linear sRGB primaries, per-pixel radiance (box-filtered mean of the samples)";
/// `neumann:units` of a path-traced image's standard error.
pub const EXR_UNITS_STDERR: &str =
    "W/(m^2 sr), linear sRGB primaries, standard error of the per-pixel radiance mean";
/// `neumann:units` of an operator camera view.
pub const EXR_UNITS_OPERATOR: &str =
    "W/(m^2 sr), linear sRGB primaries, patch-averaged outgoing radiance of the patch seen (2x2 rays per pixel)";

impl ExrMeta {
    /// A path-traced image of `scene` with the tracer's settings (its mode,
    /// seed and bounces; the whole configuration as `neumann:trace_config`).
    pub fn traced(scene: &Scene, cfg: &crate::trace::TraceConfig, spp: usize) -> Self {
        ExrMeta {
            bounce: "total".into(),
            spp: Some(spp),
            seed: cfg.seed,
            scene: scene.source.clone(),
            units: EXR_UNITS_TRACED.into(),
            mode: cfg.mode.to_string(),
            max_bounces: cfg.max_bounces,
            extra: Default::default(),
        }
        .with("trace_config", json_text(cfg))
    }

    /// A camera view of the operator's solution: its seed (visibility
    /// sampling), the solver, the terms kept, the whole operator
    /// configuration as `neumann:operator_config`.
    pub fn operator(
        scene: &Scene,
        cfg: &crate::operator::OperatorConfig,
        solver: crate::solve::Solver,
        bounces: usize,
    ) -> Self {
        ExrMeta {
            bounce: "total".into(),
            spp: None,
            seed: cfg.seed,
            scene: scene.source.clone(),
            units: EXR_UNITS_OPERATOR.into(),
            mode: "operator".into(),
            max_bounces: bounces,
            extra: Default::default(),
        }
        .with("solver", solver)
        .with("operator_config", json_text(cfg))
    }

    /// The same for the image `label` (a bounce k, `rest`, `total`, …).
    pub fn bounce(&self, label: impl std::fmt::Display) -> Self {
        ExrMeta {
            bounce: label.to_string(),
            ..self.clone()
        }
    }

    /// With `neumann:KEY` = value added (or replaced).
    pub fn with(mut self, key: &str, value: impl std::fmt::Display) -> Self {
        self.extra
            .insert(format!("neumann:{key}"), value.to_string());
        self
    }

    /// Every `neumann:*` attribute, name → value, in name order.
    pub fn attributes(&self) -> std::collections::BTreeMap<String, String> {
        let mut a = self.extra.clone();
        let spp = self.spp.map_or("none".to_string(), |s| s.to_string());
        for (k, v) in [
            ("bounce", self.bounce.clone()),
            ("spp", spp),
            ("seed", self.seed.to_string()),
            ("scene", self.scene.clone()),
            ("units", self.units.clone()),
            ("mode", self.mode.clone()),
            ("max_bounces", self.max_bounces.to_string()),
            ("version", env!("CARGO_PKG_VERSION").to_string()),
        ] {
            a.insert(format!("neumann:{k}"), v);
        }
        a
    }
}

/// A configuration as one line of JSON (an attribute value).
fn json_text<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

/// An EXR text (Latin-1 bytes): characters beyond Latin-1 become `?`.
fn exr_text(s: &str) -> exr::meta::attribute::Text {
    let latin1: String = s
        .chars()
        .map(|c| if (c as u32) < 256 { c } else { '?' })
        .collect();
    exr::meta::attribute::Text::new_or_panic(latin1)
}

/// Writes an RGB f32 OpenEXR image with its metadata, atomically: the one
/// home of EXR writing. The bytes depend only on the pixels and `meta`:
/// blocks compressed on this thread and stored in increasing line order,
/// header attributes in name order ([`sort_exr_header`]).
pub fn write_exr(path: &Path, img: &Image, meta: &ExrMeta) -> Result<()> {
    use exr::prelude::*;
    let exr_err = |message: String| crate::error::Error::Exr {
        path: path.into(),
        message,
    };
    let (w, h) = (img.width as usize, img.height as usize);
    check_finite_image(path, img, &meta.bounce)?;
    let mut attributes = LayerAttributes {
        software_name: Some(exr_text(&format!("neumann {}", env!("CARGO_PKG_VERSION")))),
        ..LayerAttributes::default()
    };
    for (k, v) in meta.attributes() {
        attributes
            .other
            .insert(exr_text(&k), AttributeValue::Text(exr_text(&v)));
    }
    let encoding = Encoding {
        line_order: LineOrder::Increasing,
        ..Encoding::FAST_LOSSLESS
    };
    let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
        let p = img.data[y * w + x];
        (p[0], p[1], p[2])
    });
    let image = exr::image::Image::from_layer(Layer::new((w, h), attributes, encoding, channels));
    let mut buf = std::io::Cursor::new(Vec::new());
    image
        .write()
        .non_parallel()
        .to_buffered(&mut buf)
        .map_err(|e| exr_err(e.to_string()))?;
    let mut bytes = buf.into_inner();
    sort_exr_header(&mut bytes)
        .ok_or_else(|| exr_err("unexpected header layout of a single-part EXR".into()))?;
    write_atomic(path, &bytes)
}

/// `Err(NonFinite)` naming the first pixel of `img` that holds NaN or an
/// infinity: no image with such a pixel is written (scene values are
/// range-checked at load so that none arises; this is the last guard).
pub fn check_finite_image(path: &Path, img: &Image, label: &str) -> Result<()> {
    let w = img.width.max(1) as usize;
    match img
        .data
        .iter()
        .position(|p| !p.iter().all(|x| x.is_finite()))
    {
        None => Ok(()),
        Some(i) => Err(Error::NonFinite {
            path: path.into(),
            what: format!(
                "pixel ({}, {}) of image `{label}` ({:?})",
                i % w,
                i / w,
                img.data[i]
            ),
        }),
    }
}

/// `Err(NonFinite)` naming the first entry of `values` (per patch, per
/// channel) that is NaN or infinite; `what` names the list, e.g. `total`.
pub fn check_finite_values(path: &Path, what: &str, values: &[crate::radiance::Rgb]) -> Result<()> {
    match values.iter().position(|v| !v.iter().all(|x| x.is_finite())) {
        None => Ok(()),
        Some(i) => Err(Error::NonFinite {
            path: path.into(),
            what: format!("`{what}` of patch {i} ({:?})", values[i].0),
        }),
    }
}

/// Puts the header attributes of a single-part EXR file in name order, as
/// OpenEXR's own library writes them, so the bytes do not depend on the
/// order of the exr crate's hash map of custom attributes. The header keeps
/// its length, so the offset table after it stays valid. `None` when the
/// bytes are not a single-part EXR (nothing is changed then).
pub fn sort_exr_header(bytes: &mut [u8]) -> Option<()> {
    let (mut attrs, header_end) = exr_header_attributes(bytes)?;
    attrs.sort_by(|a, b| bytes[a.0..a.1].cmp(&bytes[b.0..b.1]));
    let sorted: Vec<u8> = attrs
        .iter()
        .flat_map(|&(start, _, end)| bytes[start..end].iter().copied())
        .collect();
    bytes[8..header_end].copy_from_slice(&sorted);
    Some(())
}

/// Where one header attribute lies in the file: (start, end of its name, end).
type AttributeSpan = (usize, usize, usize);

/// The attributes of a single-part EXR header as byte ranges, and where the
/// header's attributes end; `None` for anything else (deep or multi-part
/// files, other or truncated bytes).
fn exr_header_attributes(bytes: &[u8]) -> Option<(Vec<AttributeSpan>, usize)> {
    const MAGIC: [u8; 4] = [0x76, 0x2f, 0x31, 0x01];
    const DEEP_OR_MULTIPART: u32 = 0x800 | 0x1000;
    if bytes.get(..4)? != MAGIC {
        return None;
    }
    let flags = u32::from_le_bytes(bytes.get(4..8)?.try_into().ok()?);
    if flags & DEEP_OR_MULTIPART != 0 {
        return None;
    }
    // Each attribute: name NUL, type NUL, size (i32 LE), value; an empty
    // name (a lone NUL) ends the header.
    let nul_after = |from: usize| bytes.get(from..)?.iter().position(|&b| b == 0);
    let mut attrs = Vec::new();
    let mut pos = 8;
    loop {
        let name_end = pos + nul_after(pos)?;
        if name_end == pos {
            return Some((attrs, pos));
        }
        let type_end = name_end + 1 + nul_after(name_end + 1)?;
        let size = i32::from_le_bytes(bytes.get(type_end + 1..type_end + 5)?.try_into().ok()?);
        let end = type_end + 5 + usize::try_from(size).ok()?;
        if end > bytes.len() {
            return None;
        }
        attrs.push((pos, name_end, end));
        pos = end;
    }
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

/// `render`'s output set in `dir` (CONTRACT.md "Commands", "EXR metadata"):
/// bounce_0.exr … bounce_K.exr, rest.exr, total.exr, stderr_total.exr with
/// their metadata, preview.png and render.json; returns render.json's body.
pub fn write_render(
    dir: &Path,
    scene: &Scene,
    cfg: &crate::trace::TraceConfig,
    r: &crate::trace::render::RenderResult,
    patches: usize,
    set: &[String],
) -> Result<serde_json::Value> {
    let mut meta = ExrMeta::traced(scene, cfg, r.spp).with("patches", patches);
    if !set.is_empty() {
        meta = meta.with("set", set.join(" "));
    }
    for (k, img) in r.bounce.iter().enumerate() {
        let (name, label) = if k == cfg.max_bounces + 1 {
            ("rest.exr".to_string(), "rest".to_string())
        } else {
            (format!("bounce_{k}.exr"), k.to_string())
        };
        write_exr(&dir.join(name), img, &meta.bounce(label))?;
    }
    write_exr(&dir.join("total.exr"), &r.total, &meta.bounce("total"))?;
    let stderr_meta = ExrMeta {
        units: EXR_UNITS_STDERR.into(),
        ..meta.bounce("stderr_total")
    };
    write_exr(&dir.join("stderr_total.exr"), &r.stderr_total, &stderr_meta)?;
    write_png(&dir.join("preview.png"), &r.total, 1.0)?;
    let resolution = [r.total.width, r.total.height];
    let info = serde_json::json!({
        "spp": r.spp, "resolution": resolution, "mode": cfg.mode, "max_bounces": cfg.max_bounces,
        "paths": r.paths, "rays": r.rays, "seconds": r.seconds,
        "paths_per_s": r.paths as f64 / r.seconds, "rays_per_s": r.rays as f64 / r.seconds,
        "threads": rayon::current_num_threads(), "config": cfg, "mean_total": r.total.mean(),
        "run": RunRecord::current(std::collections::BTreeMap::from([("render".to_string(), r.seconds)])),
    });
    write_json(&dir.join("render.json"), &info)?;
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta() -> ExrMeta {
        ExrMeta {
            bounce: "total".into(),
            spp: Some(16),
            seed: 3,
            scene: "scènes/ünïcode→box.toml".into(),
            units: EXR_UNITS_TRACED.into(),
            mode: "continuous".into(),
            max_bounces: 4,
            extra: Default::default(),
        }
        .with("zeta", "last")
        .with("alpha", "first")
    }

    #[test]
    fn exr_header_is_in_name_order_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let mut img = Image::new(70, 5);
        for (i, p) in img.data.iter_mut().enumerate() {
            *p = [i as f32, 0.5, -(i as f32)];
        }
        let path = dir.path().join("a.exr");
        write_exr(&path, &img, &meta().bounce(2)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let (attrs, _) = exr_header_attributes(&bytes).unwrap();
        let names: Vec<&[u8]> = attrs.iter().map(|a| &bytes[a.0..a.1]).collect();
        assert!(names.windows(2).all(|w| w[0] < w[1]), "not in name order");
        // Sorting again changes nothing.
        let mut again = bytes.clone();
        sort_exr_header(&mut again).unwrap();
        assert_eq!(again, bytes);
        // The exr crate reads it pedantically: attributes and pixels.
        let m = exr::meta::MetaData::read_from_file(&path, true).unwrap();
        let other = &m.headers[0].own_attributes.other;
        let text = |k: &str| match other.get(&exr::meta::attribute::Text::from(k)) {
            Some(exr::meta::attribute::AttributeValue::Text(t)) => t.to_string(),
            v => panic!("{k}: {v:?}"),
        };
        assert_eq!(text("neumann:bounce"), "2");
        assert_eq!(text("neumann:spp"), "16");
        assert_eq!(text("neumann:alpha"), "first");
        // Latin-1 survives, beyond it becomes '?'.
        assert_eq!(text("neumann:scene"), "scènes/ünïcode?box.toml");
        let px = exr::prelude::read_first_rgba_layer_from_file(
            &path,
            |res, _| vec![[0.0f32; 3]; res.width() * res.height()],
            |px: &mut Vec<[f32; 3]>, pos, (r, g, b, _a): (f32, f32, f32, f32)| {
                px[pos.y() * 70 + pos.x()] = [r, g, b];
            },
        )
        .unwrap()
        .layer_data
        .channel_data
        .pixels;
        assert_eq!(px, img.data);
        // Written twice (each write's hash map in its own order): same bytes.
        write_exr(&path, &img, &meta().bounce(2)).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), bytes);
    }

    #[test]
    fn sort_exr_header_leaves_other_bytes_alone() {
        let mut png = *b"\x89PNG\r\n\x1a\n rest";
        assert!(sort_exr_header(&mut png).is_none());
        let mut truncated = [0x76, 0x2f, 0x31, 0x01, 2, 0, 0, 0, b'a', 0, b't'];
        let before = truncated;
        assert!(sort_exr_header(&mut truncated).is_none());
        assert_eq!(truncated, before);
    }

    #[test]
    fn exr_meta_has_the_contract_attributes() {
        let a = meta().attributes();
        for k in [
            "bounce",
            "spp",
            "seed",
            "scene",
            "units",
            "mode",
            "max_bounces",
            "version",
        ] {
            assert!(a.contains_key(&format!("neumann:{k}")), "{k}");
        }
        let op = ExrMeta {
            spp: None,
            ..meta()
        }
        .attributes();
        assert_eq!(op["neumann:spp"], "none");
    }
}
