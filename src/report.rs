//! The bounce decomposition and the main job's report.
//!
//! [`bounce_decomposition`] solves the system once and computes each term
//! Lₖ = Kᵏ Le and each partial sum Sₙ = Σ_{k≤n} Lₖ twice — from the operator (camera view of the patch
//! values) and from the path tracer (continuous mode, per-bounce bins) — and
//! each bounce's share of the energy. [`write_report_html`] writes the one
//! self-contained page of `cargo run --release`: images embedded as data
//! URIs, no scripts, no network.

use crate::camera::{view_patch_values, Image};
use crate::error::{Error, Result};
use crate::operator::OperatorConfig;
use crate::patches::Discretisation;
use crate::radiance::{Rgb, CHANNELS};
use crate::run::{prepare_directional, Prepared};
use crate::scene::Scene;
use crate::solve::{bounce_terms_with_direct, solve_with_direct, SolveConfig, SolveReport, Solver};
use crate::stats::norms::partial_sum_errors;
use crate::trace::render::render;
use crate::trace::{TraceConfig, Tracer};
use std::path::Path;

/// Settings of a bounce decomposition.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DecompositionConfig {
    /// Discretisation of the operator.
    pub patches: usize,
    /// Terms shown, k = 0..=max_bounce (the contact sheet has one row each).
    pub max_bounce: usize,
    /// Camera resolution (the smaller side; the scene camera's aspect kept).
    pub resolution: u32,
    /// Path-tracer samples per pixel.
    pub spp: usize,
    /// Master seed.
    pub seed: u64,
    /// Direction bins per hemisphere M of every binned material (glossy,
    /// plastic, glass; docs/directional.md (D2)); `None` keeps the
    /// per-material rule. No effect on an all-diffuse scene.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bins: Option<usize>,
}

impl DecompositionConfig {
    /// About 20 s on 2 cores.
    pub fn quick() -> Self {
        DecompositionConfig {
            patches: 400,
            max_bounce: 8,
            resolution: 96,
            spp: 64,
            seed: 1,
            bins: None,
        }
    }

    /// The main job's setting (about a minute on 2 cores).
    pub fn main_job() -> Self {
        DecompositionConfig {
            patches: 1000,
            max_bounce: 16,
            resolution: 192,
            spp: 1024,
            seed: 1,
            bins: None,
        }
    }

    /// The operator's settings: the defaults with this seed (and these bins).
    pub fn operator_config(&self) -> OperatorConfig {
        let mut cfg = OperatorConfig {
            seed: self.seed,
            ..Default::default()
        };
        cfg.directional.bins = self.bins;
        cfg
    }

    /// The solve: Neumann to the default tolerance, terms k = 0..=max_bounce kept.
    pub fn solve_config(&self) -> SolveConfig {
        SolveConfig {
            solver: Solver::Neumann,
            bounces: self.max_bounce,
            ..Default::default()
        }
    }

    /// The path tracer: continuous, bounces binned up to max_bounce, this seed.
    pub fn trace_config(&self) -> TraceConfig {
        TraceConfig {
            max_bounces: self.max_bounce,
            seed: self.seed,
            ..Default::default()
        }
    }

    /// Figures for the paper (a few minutes).
    pub fn full() -> Self {
        DecompositionConfig {
            patches: 4000,
            max_bounce: 16,
            resolution: 256,
            spp: 1024,
            seed: 1,
            bins: None,
        }
    }
}

/// The result.
pub struct Decomposition {
    /// The operator.
    pub prep: Prepared,
    /// The one solve of L = Le + K L ([`DecompositionConfig::solve_config`]);
    /// its `bounces` hold every term Lₖ, k = 0..=max_bounce.
    pub solve: SolveReport,
    /// Operator images of Lₖ.
    pub op_terms: Vec<Image>,
    /// Path-tracer images of Lₖ (continuous mode).
    pub pt_terms: Vec<Image>,
    /// Share of the total energy per bounce, operator (power Σ Aᵢ π Lₖ,ᵢ over
    /// channels, relative to the total solution's).
    pub op_share: Vec<f64>,
    /// Share per bounce, path tracer (image mean of Lₖ over the total image mean).
    pub pt_share: Vec<f64>,
    /// ‖Sₙ − L‖/‖L‖ (area-weighted L2) of the operator's partial sums.
    pub partial_sum_error: Vec<f64>,
    /// ρ(K) estimate.
    pub spectral_radius: f64,
    /// Seconds: operator assembly, solve, render.
    pub seconds: [f64; 3],
    /// Paths/s of the render.
    pub paths_per_s: f64,
}

/// Runs the decomposition of `scene` (which needs a camera).
pub fn bounce_decomposition(
    scene: &Scene,
    cfg: &DecompositionConfig,
    progress: bool,
) -> Result<Decomposition> {
    let mut cam = scene.camera.clone().ok_or_else(|| {
        Error::config(
            "camera",
            format!(
                "{} has no [camera]; the decomposition needs one",
                scene.source
            ),
        )
    })?;
    let s = cfg.resolution as f64 / cam.resolution[0].min(cam.resolution[1]) as f64;
    cam.resolution = cam
        .resolution
        .map(|r| ((r as f64 * s).round() as u32).max(1));
    let op_cfg = cfg.operator_config();
    // A scene with glossy, glass or mirror surfaces gets the directional
    // operator over cells (docs/directional.md); an all-diffuse one builds
    // exactly the patch operator.
    let prep = prepare_directional(
        scene,
        Discretisation::Count(cfg.patches),
        &op_cfg,
        Solver::Neumann,
        progress,
    )?;
    let t_solve = std::time::Instant::now();
    let mut report = solve_with_direct(
        &prep.op,
        &prep.le,
        &prep.direct,
        &prep.spectral_radius,
        &cfg.solve_config(),
    )?;
    // Neumann keeps the terms it summed; one that converged within fewer
    // than max_bounce terms leaves the rest to be computed (they are tiny).
    if report.bounces.len() != cfg.max_bounce + 1 {
        report.bounces = bounce_terms_with_direct(&prep.op, &prep.le, &prep.direct, cfg.max_bounce);
    }
    let terms = &report.bounces;
    let t_solve = t_solve.elapsed().as_secs_f64();
    let area = prep.op.areas();
    let power = |x: &[Rgb]| {
        x.iter()
            .zip(area)
            .map(|(v, a)| std::f64::consts::PI * a * (v[0] + v[1] + v[2]))
            .sum::<f64>()
    };
    let p_total = power(&report.total);
    let op_share = terms.iter().map(|t| power(t) / p_total).collect();
    let partial_sum_error = partial_sum_errors(area, terms, &report.total);
    let op_terms: Vec<Image> = terms
        .iter()
        .map(|t| operator_view(scene, &cam, &prep, t))
        .collect();
    let tracer = Tracer::new(scene, &prep.patches, cfg.trace_config());
    let r = render(&tracer, &cam, cfg.spp, progress);
    let total_mean: f64 = r.total.mean().iter().sum();
    let pt_terms: Vec<Image> = r.bounce[..=cfg.max_bounce].to_vec();
    let pt_share = pt_terms
        .iter()
        .map(|i| i.mean().iter().sum::<f64>() / total_mean)
        .collect();
    Ok(Decomposition {
        spectral_radius: prep.spectral_radius.max(),
        seconds: [prep.t_form_factors, t_solve, r.seconds],
        paths_per_s: r.paths as f64 / r.seconds,
        prep,
        solve: report,
        op_terms,
        pt_terms,
        op_share,
        pt_share,
        partial_sum_error,
    })
}

/// The camera view of one operator vector: the patch values, or for the
/// directional operator each pixel's cell looked up by the direction to the
/// eye (a mirror shows a blurred reflection at low M).
pub fn operator_view(
    scene: &Scene,
    cam: &crate::scene::Camera,
    prep: &Prepared,
    x: &[Rgb],
) -> Image {
    match prep.op.cells() {
        None => view_patch_values(scene, cam, &prep.patches, x, 2),
        Some(c) => crate::camera::view_cell_values(scene, cam, &prep.patches, &c.layout, x, 2),
    }
}

/// The camera view of operator vectors (per patch, or per cell for the
/// directional operator, where each pixel looks its cell up by the
/// direction to the eye): `bounce_k.exr` for every given term,
/// `total.exr` and `preview.png` (exposure 1) in `dir`, the EXRs with `meta`
/// ([`crate::output::ExrMeta::operator`]) and their bounce. Returns false,
/// and writes nothing, when the scene has no camera.
pub fn write_camera_views(
    scene: &Scene,
    prep: &Prepared,
    bounces: &[Vec<Rgb>],
    total: &[Rgb],
    dir: &Path,
    meta: &crate::output::ExrMeta,
) -> Result<bool> {
    let Some(cam) = &scene.camera else {
        return Ok(false);
    };
    let view = |x: &[Rgb]| operator_view(scene, cam, prep, x);
    for (k, b) in bounces.iter().enumerate() {
        crate::output::write_exr(
            &dir.join(format!("bounce_{k}.exr")),
            &view(b),
            &meta.bounce(k),
        )?;
    }
    let img = view(total);
    crate::output::write_exr(&dir.join("total.exr"), &img, &meta.bounce("total"))?;
    crate::output::write_png(&dir.join("preview.png"), &img, 1.0)?;
    Ok(true)
}

/// Sum of images (partial sums).
pub fn partial_sums(terms: &[Image]) -> Vec<Image> {
    let mut out: Vec<Image> = Vec::new();
    for t in terms {
        let mut next = out
            .last()
            .cloned()
            .unwrap_or_else(|| Image::new(t.width, t.height));
        for (a, b) in next.data.iter_mut().zip(&t.data) {
            for c in 0..CHANNELS {
                a[c] += b[c];
            }
        }
        out.push(next);
    }
    out
}

/// Row labels of the lecture notes: emitted, direct, one-bounce, …
pub fn bounce_label(k: usize) -> String {
    match k {
        0 => "emitted (k=0)".into(),
        1 => "direct (k=1)".into(),
        2 => "1 bounce (k=2)".into(),
        k => format!("{} bounces (k={k})", k - 1),
    }
}

/// The contact sheet: per row k the operator's and the tracer's Lₖ (each
/// row exposed so the operator's mean is mid-grey) and their partial sums Sₖ
/// (one exposure for all rows).
pub fn write_contact_sheet(path: &Path, d: &Decomposition, rows: &[usize]) -> Result<()> {
    let op_s = partial_sums(&d.op_terms);
    let pt_s = partial_sums(&d.pt_terms);
    let lum = |i: &Image| i.mean().iter().sum::<f64>() / 3.0;
    let sum_exposure = (0.18 / lum(op_s.last().unwrap_or(&d.op_terms[0])).max(1e-12)) as f32;
    let scale = |img: &Image, e: f32| Image {
        data: img.data.iter().map(|p| p.map(|x| x * e)).collect(),
        ..img.clone()
    };
    let sheet_rows: Vec<(String, Vec<Image>)> = rows
        .iter()
        .filter(|&&k| k < d.op_terms.len())
        .map(|&k| {
            let e = (0.18 / lum(&d.op_terms[k]).max(1e-12)) as f32;
            (
                format!("{} ×{:.3}", bounce_label(k), e),
                vec![
                    scale(&d.op_terms[k], e),
                    scale(&d.pt_terms[k], e),
                    scale(&op_s[k], sum_exposure),
                    scale(&pt_s[k], sum_exposure),
                ],
            )
        })
        .collect();
    let cols = [
        "operator Lₖ",
        "path tracer Lₖ",
        "operator Σ Lⱼ, j ≤ k",
        "tracer Σ Lⱼ, j ≤ k",
    ]
    .map(String::from);
    crate::plot::contact_sheet(path, &cols, &sheet_rows, 1.0)
}

/// Standard base64 (RFC 4648) of bytes, for data URIs.
pub fn base64(bytes: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(T[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// One section of the report.
pub enum Section {
    /// A heading and a paragraph.
    Text(String, String),
    /// A heading and a PNG file, embedded.
    Image(String, std::path::PathBuf),
    /// A heading and a table (header, rows).
    Table(String, Vec<String>, Vec<Vec<String>>),
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Writes a self-contained HTML page.
pub fn write_report_html(path: &Path, title: &str, sections: &[Section]) -> Result<()> {
    let mut html = format!(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{t}</title><style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}}table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}img{{max-width:100%}}.pass{{color:#070;font-weight:bold}}.fail{{color:#b00;font-weight:bold}}</style></head><body><h1>{t}</h1>\n",
        t = escape(title)
    );
    for s in sections {
        match s {
            Section::Text(h, p) => html.push_str(&format!("<h2>{}</h2><p>{}</p>\n", escape(h), p)),
            Section::Image(h, file) => {
                let bytes = std::fs::read(file).map_err(|e| Error::io(file, e))?;
                html.push_str(&format!(
                    "<h2>{}</h2><img alt=\"{}\" src=\"data:image/png;base64,{}\">\n",
                    escape(h),
                    escape(h),
                    base64(&bytes)
                ));
            }
            Section::Table(h, head, rows) => {
                html.push_str(&format!("<h2>{}</h2><table><tr>", escape(h)));
                for c in head {
                    html.push_str(&format!("<th>{}</th>", escape(c)));
                }
                html.push_str("</tr>");
                for r in rows {
                    html.push_str("<tr>");
                    for c in r {
                        html.push_str(&format!("<td>{c}</td>"));
                    }
                    html.push_str("</tr>");
                }
                html.push_str("</table>\n");
            }
        }
    }
    html.push_str("</body></html>\n");
    crate::output::write_atomic(path, html.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o);
        }
    }
}
