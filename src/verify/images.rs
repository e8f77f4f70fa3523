//! `crosscheck --images`: another renderer's images, bounce by bounce,
//! against the operator's per-pixel reference ([`super::pixel_reference`]).
//!
//! Input: a folder in the image protocol of docs/contract.md —
//! `maxbounces_K_seed_S.exr`, RGB float images of the scene's camera with a
//! box pixel filter and paths of at most K scattering events, K = 0..=Kmax,
//! seeds S = 1..=N independent (N ≥ 4) — and the reference; output:
//! [`ImagesReport`] with a verdict per bounce, written as JSON, a z-map PNG
//! per bounce and lines on stdout.
//!
//! The test, per bounce k (the verdict's rule of docs/verdict.md with the
//! seeds as the samples):
//!
//! 1. **Bounce images.** Within each seed, image(K = k) − image(K = k − 1)
//!    (k = 0: image(0)) holds exactly the paths of k events; tiles of
//!    `tile × tile` pixels are averaged, per channel and as the channel
//!    sum yₛ (one number per seed: the channels of one path are strongly
//!    correlated, docs/verdict.md V1, so the sum test uses one comparison
//!    per tile).
//! 2. **Student t.** Over the N seeds, ȳ and the sample standard error
//!    se = sd/√N; t = e/se with N − 1 degrees of freedom, exact for normal
//!    tile means (a tile mean averages tile² × spp paths: the central limit
//!    theorem makes it normal long before the seeds are many), where
//!    e = sign(d)·max(0, |d| − b) is the part of d = ȳ − r beyond the
//!    reference's error bound b on that tile (|fine − coarse|, Richardson).
//!    With the true reference error within b, |e| ≤ |d − (true error)|, so
//!    the statistic is stochastically smaller than the t of an exact
//!    reference: the false-alarm rate stays ≤ α (conservative), measured
//!    over seed sets in README.
//! 3. **Two statistics** (docs/verdict.md "Per bounce"): the sum
//!    Σ z² over tiles, z = Φ⁻¹ of the t's two-sided p-value, against
//!    χ²(tiles) — a broad bias (a wrong albedo); the max: per tile the
//!    smallest p of its three channel t's times 3 (Bonferroni, channels
//!    dependent), the smallest over tiles with Šidák's correction (tiles
//!    are independent pixels) — one wrong region (a missed occluder).
//!    A tile whose seeds all agree exactly on a non-zero value (se = 0:
//!    the inside of a light at bounce 0) is compared exactly: |d| ≤ b plus
//!    the f32 rounding of the images, else it fails (`exact`); a tile that
//!    no path reached in any seed (all zero) is `unreached`, not failed
//!    (docs/verdict.md V4: missing a small value is not improbable).
//! 4. **Across bounces**: Bonferroni, each of the 2B tests at α/(2B).

use super::pixel_reference::PixelReference;
use super::Outcome;
use crate::camera::Image;
use crate::error::{Error, Result};
use crate::radiance::{Rgb, CHANNELS};
use crate::stats::dist::{chi2_upper, f_upper, normal_quantile_upper};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Fewest seeds the protocol accepts (docs/contract.md): with fewer the
/// t distribution's tails are too heavy for a useful test.
pub const MIN_SEEDS: usize = 4;

/// Settings of the image check (recorded in its JSON).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ImageCheckConfig {
    /// Tile side in pixels (typical 8: 64 pixels × spp paths per tile and seed).
    pub tile: u32,
    /// Family-wise false-alarm rate α of the whole check.
    pub alpha: f64,
    /// Relative f32 rounding allowed in an exact comparison (se = 0).
    pub exact_rel_tol: f64,
}

impl Default for ImageCheckConfig {
    fn default() -> Self {
        ImageCheckConfig {
            tile: 8,
            alpha: 0.01,
            exact_rel_tol: 1e-5,
        }
    }
}

/// The images of a protocol folder: images[seed][K].
#[derive(Clone, Debug)]
pub struct ImageSet {
    /// The folder.
    pub dir: PathBuf,
    /// Seeds found, increasing.
    pub seeds: Vec<u64>,
    /// Largest K (every seed has K = 0..=k_max).
    pub k_max: usize,
    /// images[seed index][K].
    pub images: Vec<Vec<Image>>,
}

/// The verdict of one bounce.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ImageBounceCheck {
    /// Bounce k.
    pub k: usize,
    /// pass, fail or untestable.
    pub outcome: Outcome,
    /// Which statistics rejected: "sum", "max", "exact".
    pub failed_by: Vec<String>,
    /// Σ z² over the tested tiles (the sum test).
    pub chi2: f64,
    /// Tested tiles (its degrees of freedom).
    pub dof: usize,
    /// P(χ²_dof ≥ chi2); null when nothing was tested.
    pub p_value: Option<f64>,
    /// The same without the reference's tolerance (reference taken as exact).
    pub p_value_exact_reference: Option<f64>,
    /// Family p-value of the worst tile (max test).
    pub p_max: Option<f64>,
    /// Largest |t| of the channel-sum tests.
    pub max_abs_t: f64,
    /// Mean signed t (bias shows here first).
    pub mean_t: f64,
    /// Tiles compared exactly (no spread over seeds) and how many of those differed.
    pub exact_tiles: usize,
    /// Exactly compared tiles that differ beyond the bound.
    pub exact_mismatches: usize,
    /// Tiles that no path reached in any seed (all zero): not tested.
    pub unreached: usize,
    /// (Σ image − Σ reference)/Σ reference over the image, channel sum.
    pub rel_bias: f64,
    /// The reference's error bound: Σ_tiles b / Σ_tiles |r|.
    pub reference_rel_bound: f64,
    /// Largest tile bound, radiance units (channel sum).
    pub reference_max_bound: f64,
    /// Image mean (channel sum) of the renderer and of the reference.
    pub mean_image: f64,
    /// Reference image mean (channel sum).
    pub mean_reference: f64,
}

/// The whole image check (docs/contract.md, `crosscheck --images` JSON).
#[derive(Clone, Debug, serde::Serialize)]
pub struct ImagesReport {
    /// The folder checked.
    pub images: String,
    /// Seeds used.
    pub seeds: Vec<u64>,
    /// pass, fail or untestable.
    pub outcome: Outcome,
    /// `outcome` is pass.
    pub pass: bool,
    /// Per bounce.
    pub bounces: Vec<ImageBounceCheck>,
    /// The settings.
    pub config: ImageCheckConfig,
    /// How the reference was made.
    pub reference: super::pixel_reference::PixelReferenceConfig,
    /// Its two levels.
    pub reference_levels: Vec<super::pixel_reference::ReferenceLevel>,
}

impl ImagesReport {
    /// Exit status: 0 pass, 1 fail, 3 untestable.
    pub fn exit_code(&self) -> i32 {
        self.outcome.exit_code()
    }
}

/// The protocol's file name of (K, seed).
pub fn protocol_name(k: usize, seed: u64) -> String {
    format!("maxbounces_{k}_seed_{seed}.exr")
}

/// Reads one RGB(A) EXR as an f32 image.
pub fn read_exr(path: &Path) -> Result<Image> {
    let err = |message: String| Error::Exr {
        path: path.into(),
        message,
    };
    let img = exr::prelude::read_first_rgba_layer_from_file(
        path,
        |res, _| Image::new(res.width() as u32, res.height() as u32),
        |img: &mut Image, pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            let w = img.width as usize;
            img.data[pos.y() * w + pos.x()] = [r, g, b];
        },
    )
    .map_err(|e| {
        err(format!(
            "reading as an RGB image failed ({e}); write RGB float EXR (Mitsuba: pixel_format rgb)"
        ))
    })?;
    Ok(img.layer_data.channel_data.pixels)
}

/// Reads a protocol folder: every `maxbounces_K_seed_S.exr`, checked to
/// hold K = 0..=Kmax for every seed, at least [`MIN_SEEDS`] seeds, all of
/// `resolution`.
pub fn read_image_protocol(dir: &Path, resolution: [u32; 2]) -> Result<ImageSet> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut found: BTreeMap<u64, BTreeMap<usize, PathBuf>> = BTreeMap::new();
    for e in entries {
        let e = e.map_err(|e| Error::io(dir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name
            .strip_prefix("maxbounces_")
            .and_then(|r| r.strip_suffix(".exr"))
        else {
            continue;
        };
        let Some((k, s)) = rest.split_once("_seed_") else {
            continue;
        };
        let (Ok(k), Ok(s)) = (k.parse::<usize>(), s.parse::<u64>()) else {
            continue;
        };
        found.entry(s).or_default().insert(k, e.path());
    }
    let field = || dir.display().to_string();
    if found.len() < MIN_SEEDS {
        return Err(Error::config(
            field(),
            format!(
                "{} seed(s) of maxbounces_K_seed_S.exr found; the check needs at least {MIN_SEEDS} independent seeds (docs/contract.md, image protocol): render more seeds",
                found.len()
            ),
        ));
    }
    let k_max = found.values().map(|m| m.len()).min().unwrap_or(0);
    if k_max == 0 {
        return Err(Error::config(field(), "no K = 0 image found"));
    }
    let k_max = k_max - 1;
    let mut images = Vec::new();
    for (s, ks) in &found {
        let mut per = Vec::new();
        for k in 0..=k_max {
            let Some(p) = ks.get(&k) else {
                return Err(Error::config(
                    field(),
                    format!(
                        "{} is missing: every seed needs K = 0..={k_max}",
                        protocol_name(k, *s)
                    ),
                ));
            };
            let img = read_exr(p)?;
            if [img.width, img.height] != resolution {
                return Err(Error::config(
                    p.display().to_string(),
                    format!(
                        "{}×{} pixels, but the scene's camera has {}×{}: render at the scene's resolution",
                        img.width, img.height, resolution[0], resolution[1]
                    ),
                ));
            }
            per.push(img);
        }
        images.push(per);
    }
    Ok(ImageSet {
        dir: dir.to_path_buf(),
        seeds: found.keys().copied().collect(),
        k_max,
        images,
    })
}

/// Tile means per channel of a per-pixel function, row-major over tiles.
fn tile_means(w: usize, h: usize, tile: usize, value: impl Fn(usize) -> Rgb) -> Vec<Rgb> {
    let (tw, th) = (w.div_ceil(tile), h.div_ceil(tile));
    let mut sums = vec![Rgb::ZERO; tw * th];
    let mut counts = vec![0usize; tw * th];
    for y in 0..h {
        for x in 0..w {
            let t = (y / tile) * tw + x / tile;
            sums[t] += value(y * w + x);
            counts[t] += 1;
        }
    }
    sums.iter()
        .zip(&counts)
        .map(|(s, &c)| *s / c.max(1) as f64)
        .collect()
}

/// A t statistic with its tolerance: (t, two-sided p), or None when the
/// seeds show no spread (compare exactly).
fn t_test(ys: &[f64], r: f64, bound: f64) -> Option<(f64, f64, f64)> {
    let n = ys.len() as f64;
    let mean = ys.iter().sum::<f64>() / n;
    let var = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let se = (var / n).sqrt();
    if se <= 1e-12 * mean.abs().max(1e-30) || se == 0.0 {
        return None;
    }
    let d = mean - r;
    let e = d.signum() * (d.abs() - bound).max(0.0);
    let t = e / se;
    let p = f_upper(1.0, n - 1.0, t * t);
    Some((t, p, d / se))
}

/// The per-bounce tile statistics, and per bounce the signed t per tile
/// (NaN where compared exactly) for the z-maps.
pub fn check_images(
    set: &ImageSet,
    reference: &PixelReference,
    cfg: &ImageCheckConfig,
) -> (Vec<ImageBounceCheck>, Vec<Vec<f64>>) {
    let (w, h) = (reference.width as usize, reference.height as usize);
    let tile = cfg.tile.max(1) as usize;
    let n_bounces = (set.k_max + 1).min(reference.bounces.len());
    let level = cfg.alpha / (2 * n_bounces) as f64;
    let n_seeds = set.images.len();
    let mut out = Vec::new();
    let mut maps = Vec::new();
    for k in 0..n_bounces {
        // Per seed: tile means of bounce k
        let per_seed: Vec<Vec<Rgb>> = set
            .images
            .iter()
            .map(|imgs| {
                tile_means(w, h, tile, |p| {
                    let hi = imgs[k].data[p];
                    let lo = if k > 0 { imgs[k - 1].data[p] } else { [0.0; 3] };
                    Rgb::new(
                        hi[0] as f64 - lo[0] as f64,
                        hi[1] as f64 - lo[1] as f64,
                        hi[2] as f64 - lo[2] as f64,
                    )
                })
            })
            .collect();
        let magnitude: Vec<Rgb> = tile_means(w, h, tile, |p| {
            let px = set.images[0][k].data[p];
            Rgb::new(px[0] as f64, px[1] as f64, px[2] as f64)
        });
        let fine = tile_means(w, h, tile, |p| reference.bounces[k][p]);
        let coarse = tile_means(w, h, tile, |p| reference.coarse[k][p]);
        let interp = tile_means(w, h, tile, |p| reference.interp_range[k][p]);
        let n_tiles = fine.len();
        let (mut chi2, mut chi2_exact, mut dof) = (0.0, 0.0, 0usize);
        let (mut min_p_tile, mut sum_t, mut max_t) = (1.0f64, 0.0, 0.0f64);
        let (mut exact_tiles, mut exact_mismatches, mut unreached) = (0usize, 0usize, 0usize);
        let (mut sum_img, mut sum_ref, mut sum_bound, mut sum_abs_ref, mut max_bound) =
            (0.0, 0.0, 0.0, 0.0, 0.0f64);
        let mut map = vec![f64::NAN; n_tiles];
        for t in 0..n_tiles {
            let r = fine[t];
            let b = (fine[t] - coarse[t]).map(f64::abs) + interp[t];
            let ys: Vec<f64> = per_seed.iter().map(|m| m[t].iter().sum()).collect();
            let (rs, bs) = (r.iter().sum::<f64>(), b.iter().sum::<f64>());
            sum_img += ys.iter().sum::<f64>() / n_seeds as f64;
            sum_ref += rs;
            sum_bound += bs;
            sum_abs_ref += rs.abs();
            max_bound = max_bound.max(bs);
            match t_test(&ys, rs, bs) {
                Some((tv, p, t_raw)) => {
                    let z = normal_quantile_upper(p / 2.0);
                    chi2 += if tv == 0.0 { 0.0 } else { z * z };
                    let p_raw = f_upper(1.0, n_seeds as f64 - 1.0, t_raw * t_raw);
                    let z_raw = normal_quantile_upper(p_raw / 2.0);
                    chi2_exact += z_raw * z_raw;
                    dof += 1;
                    sum_t += tv;
                    max_t = max_t.max(tv.abs());
                    map[t] = tv;
                    // Max test: channels, Bonferroni within the tile
                    let mut p_min = p;
                    for c in 0..CHANNELS {
                        let yc: Vec<f64> = per_seed.iter().map(|m| m[t][c]).collect();
                        if let Some((_, pc, _)) = t_test(&yc, r[c], b[c]) {
                            p_min = p_min.min((CHANNELS as f64 * pc).min(1.0));
                        }
                    }
                    min_p_tile = min_p_tile.min(p_min);
                }
                None if ys.iter().all(|&y| y == 0.0) && rs.abs() > bs + 1e-7 => {
                    // No path reached the tile in any seed (docs/verdict.md
                    // V4): missing a small value is not improbable, so it
                    // is reported, not failed.
                    unreached += 1;
                }
                None => {
                    exact_tiles += 1;
                    let tol = bs
                        + cfg.exact_rel_tol * magnitude[t].iter().map(|x| x.abs()).sum::<f64>()
                        + 1e-7;
                    if (ys[0] - rs).abs() > tol {
                        exact_mismatches += 1;
                    }
                }
            }
        }
        let p_value = (dof > 0).then(|| chi2_upper(dof as f64, chi2));
        let p_exact_ref = (dof > 0).then(|| chi2_upper(dof as f64, chi2_exact));
        // Šidák over the tested tiles: P(min of dof uniforms ≤ p).
        let p_max = (dof > 0).then(|| -(dof as f64 * (-min_p_tile).ln_1p()).exp_m1());
        let mut failed_by = Vec::new();
        if p_value.is_some_and(|p| p < level) {
            failed_by.push("sum".to_string());
        }
        if p_max.is_some_and(|p| p < level) {
            failed_by.push("max".to_string());
        }
        if exact_mismatches > 0 {
            failed_by.push("exact".to_string());
        }
        let outcome = if !failed_by.is_empty() {
            Outcome::Fail
        } else if dof > 0 || k == 0 {
            Outcome::Pass
        } else {
            Outcome::Untestable
        };
        out.push(ImageBounceCheck {
            k,
            outcome,
            failed_by,
            chi2,
            dof,
            p_value,
            p_value_exact_reference: p_exact_ref,
            p_max,
            max_abs_t: max_t,
            mean_t: sum_t / dof.max(1) as f64,
            exact_tiles,
            exact_mismatches,
            unreached,
            rel_bias: if sum_ref != 0.0 {
                (sum_img - sum_ref) / sum_ref
            } else {
                0.0
            },
            reference_rel_bound: if sum_abs_ref > 0.0 {
                sum_bound / sum_abs_ref
            } else {
                0.0
            },
            reference_max_bound: max_bound,
            mean_image: sum_img / n_tiles as f64,
            mean_reference: sum_ref / n_tiles as f64,
        });
        maps.push(map);
    }
    (out, maps)
}

/// The verdict over bounces (the rule of [`super::overall`]).
pub fn overall(bounces: &[ImageBounceCheck]) -> Outcome {
    super::overall_of(bounces.iter().map(|b| (b.k, b.outcome)))
}

/// A z-map as an RGB image of the camera's size: per tile the signed t of
/// the channel-sum test, white 0, red positive (renderer brighter), blue
/// negative, saturated at |t| = 6; grey where compared exactly.
pub fn zmap_rgb(map: &[f64], w: u32, h: u32, tile: u32) -> Vec<u8> {
    let tw = w.div_ceil(tile) as usize;
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h as usize {
        for x in 0..w as usize {
            let t = map[(y / tile as usize) * tw + x / tile as usize];
            let px = if t.is_nan() {
                [160, 160, 160]
            } else {
                let a = (t.abs() / 6.0).min(1.0);
                let fade = (255.0 * (1.0 - a)) as u8;
                if t >= 0.0 {
                    [255, fade, fade]
                } else {
                    [fade, fade, 255]
                }
            };
            rgb.extend_from_slice(&px);
        }
    }
    rgb
}

/// What `crosscheck --images` runs.
#[derive(Clone, Debug)]
pub struct ImagesRequest {
    /// The protocol folder.
    pub dir: PathBuf,
    /// The check's settings.
    pub check: ImageCheckConfig,
    /// How to compute the reference (its `max_bounces` is set from the images).
    pub reference: super::pixel_reference::PixelReferenceConfig,
    /// Read the reference from this folder (written by an earlier check)
    /// instead of computing it.
    pub reference_dir: Option<PathBuf>,
    /// Where the report goes: `crosscheck.json`, `zmap_k{k}.png`,
    /// `reference_k{k}.exr`, `reference_coarse_k{k}.exr`, `reference.json`.
    pub report_dir: PathBuf,
}

/// `neumann crosscheck SCENE --images DIR`: reads the images, computes (or
/// reads) the reference, checks, writes the report, prints the table.
pub fn crosscheck_images_command(
    scene: &crate::scene::Scene,
    req: &ImagesRequest,
    progress: bool,
) -> Result<ImagesReport> {
    use super::pixel_reference::{check_reference_scene, pixel_reference};
    check_reference_scene(scene)?;
    let cam = scene.camera.as_ref().expect("checked");
    let set = read_image_protocol(&req.dir, cam.resolution)?;
    crate::output::create_dir(&req.report_dir)?;
    let reference = match &req.reference_dir {
        Some(d) => read_reference(d, cam.resolution, set.k_max)?,
        None => {
            let cfg = super::pixel_reference::PixelReferenceConfig {
                max_bounces: set.k_max,
                ..req.reference
            };
            let r = pixel_reference(scene, &cfg, progress)?;
            write_reference(&req.report_dir, scene, &r)?;
            r
        }
    };
    let (bounces, maps) = check_images(&set, &reference, &req.check);
    for (b, map) in bounces.iter().zip(&maps) {
        let rgb = zmap_rgb(map, reference.width, reference.height, req.check.tile);
        crate::output::write_png_rgb8(
            &req.report_dir.join(format!("zmap_k{}.png", b.k)),
            reference.width,
            reference.height,
            &rgb,
        )?;
    }
    let outcome = overall(&bounces);
    let report = ImagesReport {
        images: req.dir.display().to_string(),
        seeds: set.seeds.clone(),
        outcome,
        pass: outcome == Outcome::Pass,
        bounces,
        config: req.check,
        reference: reference.config,
        reference_levels: reference.levels.clone(),
    };
    crate::output::write_json(&req.report_dir.join("crosscheck.json"), &report)?;
    print_images_report(scene, &report);
    Ok(report)
}

/// The report's table on stdout.
pub fn print_images_report(scene: &crate::scene::Scene, r: &ImagesReport) {
    let fmt = |p: Option<f64>| p.map_or("-".to_string(), |p| format!("{p:.4}"));
    println!(
        "image crosscheck, {}: {} seeds from {}, {}×{} px tiles, α = {}",
        scene.source,
        r.seeds.len(),
        r.images,
        r.config.tile,
        r.config.tile,
        r.config.alpha
    );
    println!(
        "{:>3} {:>10} {:>5} {:>8} {:>9} {:>8} {:>7} {:>9} {:>9} {:>6} {:>7}  verdict",
        "k",
        "chi2",
        "tiles",
        "p(sum)",
        "p(exact)",
        "p(max)",
        "max|t|",
        "bias",
        "ref.bound",
        "exact",
        "unreach"
    );
    for b in &r.bounces {
        let why = if b.failed_by.is_empty() {
            String::new()
        } else {
            format!(" ({})", b.failed_by.join(", "))
        };
        println!(
            "{:>3} {:>10.2} {:>5} {:>8} {:>9} {:>8} {:>7.2} {:>8.3}% {:>8.3}% {:>6} {:>7}  {}{why}",
            b.k,
            b.chi2,
            b.dof,
            fmt(b.p_value),
            fmt(b.p_value_exact_reference),
            fmt(b.p_max),
            b.max_abs_t,
            100.0 * b.rel_bias,
            100.0 * b.reference_rel_bound,
            b.exact_tiles,
            b.unreached,
            b.outcome.label()
        );
    }
    println!("p(sum): tile χ² with the reference's error bound as tolerance; p(exact): the same with the reference taken as exact; bias: (image − reference)/reference over the image; ref.bound: the reference's Richardson error bound relative to it; exact: tiles without spread over seeds, compared exactly; unreach: tiles no path reached (not tested)");
    println!("verdict: {}", r.outcome.label().to_uppercase());
}

/// Writes the reference's images (both levels) and its description.
pub fn write_reference(dir: &Path, scene: &crate::scene::Scene, r: &PixelReference) -> Result<()> {
    use crate::output::{write_exr, ExrMeta};
    let to_image = |v: &[Rgb]| Image {
        width: r.width,
        height: r.height,
        data: v
            .iter()
            .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
            .collect(),
    };
    let meta = ExrMeta {
        bounce: String::new(),
        spp: None,
        seed: r.config.seed,
        scene: scene.source.clone(),
        units: "radiance W/(m2 sr), box-filtered per pixel".into(),
        mode: "pixel-reference".into(),
        max_bounces: r.config.max_bounces,
        extra: Default::default(),
    };
    for k in 0..r.bounces.len() {
        write_exr(
            &dir.join(format!("reference_k{k}.exr")),
            &to_image(&r.bounces[k]),
            &meta.bounce(k).with("level", "fine"),
        )?;
        write_exr(
            &dir.join(format!("reference_coarse_k{k}.exr")),
            &to_image(&r.coarse[k]),
            &meta.bounce(k).with("level", "coarse"),
        )?;
        write_exr(
            &dir.join(format!("reference_interp_k{k}.exr")),
            &to_image(&r.interp_range[k]),
            &meta.bounce(k).with("level", "fine interpolation range"),
        )?;
    }
    crate::output::write_json(
        &dir.join("reference.json"),
        &serde_json::json!({ "config": r.config, "levels": r.levels }),
    )
}

/// Reads a reference written by [`write_reference`], checked against the
/// camera's resolution and the bounces needed.
pub fn read_reference(dir: &Path, resolution: [u32; 2], k_max: usize) -> Result<PixelReference> {
    let path = dir.join("reference.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    #[derive(serde::Deserialize)]
    struct Desc {
        config: super::pixel_reference::PixelReferenceConfig,
        levels: Vec<super::pixel_reference::ReferenceLevel>,
    }
    let desc: Desc = serde_json::from_str(&text).map_err(|e| Error::config(
        path.display().to_string(),
        format!("not a reference description ({e}); compute the reference again (leave out --reference)"),
    ))?;
    if desc.config.max_bounces < k_max {
        return Err(Error::config(
            path.display().to_string(),
            format!("the reference holds bounces 0..={}, the images 0..={k_max}: compute it again (leave out --reference)", desc.config.max_bounces),
        ));
    }
    let load = |name: String| -> Result<Vec<Rgb>> {
        let img = read_exr(&dir.join(&name))?;
        if [img.width, img.height] != resolution {
            return Err(Error::config(
                name,
                "reference of another resolution; compute it again",
            ));
        }
        Ok(img
            .data
            .iter()
            .map(|p| Rgb::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect())
    };
    let mut bounces = Vec::new();
    let mut coarse = Vec::new();
    let mut interp_range = Vec::new();
    for k in 0..=k_max {
        bounces.push(load(format!("reference_k{k}.exr"))?);
        coarse.push(load(format!("reference_coarse_k{k}.exr"))?);
        interp_range.push(load(format!("reference_interp_k{k}.exr"))?);
    }
    Ok(PixelReference {
        width: resolution[0],
        height: resolution[1],
        bounces,
        coarse,
        interp_range,
        levels: desc.levels,
        config: desc.config,
    })
}

/// `neumann render --images-protocol DIR`: renders `seeds` independent
/// images (tracer seeds `first_seed`, `first_seed` + 1, …) and writes each
/// as the protocol's `maxbounces_K_seed_S.exr`, S = 1..=seeds, K =
/// 0..=`cfg.max_bounces`: image(K) = Σ_{k ≤ K} bounce k of that render.
pub fn write_image_protocol(
    tracer_scene: &crate::scene::Scene,
    patches: &crate::patches::PatchSet,
    cfg: &crate::trace::TraceConfig,
    spp: usize,
    seeds: usize,
    dir: &Path,
    progress: bool,
) -> Result<f64> {
    use crate::output::{write_exr, ExrMeta};
    let cam = tracer_scene.camera.as_ref().ok_or_else(|| {
        Error::config(
            "camera",
            format!("{} has no [camera]; add one to render", tracer_scene.source),
        )
    })?;
    if seeds < MIN_SEEDS {
        return Err(Error::config(
            "--seeds",
            format!("{seeds} is fewer than the {MIN_SEEDS} seeds the image check needs"),
        ));
    }
    crate::output::create_dir(dir)?;
    let mut seconds = 0.0;
    for s in 1..=seeds as u64 {
        let c = crate::trace::TraceConfig {
            seed: cfg.seed + s - 1,
            max_depth: cfg.max_bounces.max(1),
            ..*cfg
        };
        let tracer = crate::trace::Tracer::new(tracer_scene, patches, c);
        let r = crate::trace::render::render(&tracer, cam, spp, progress);
        seconds += r.seconds;
        let meta = ExrMeta::traced(tracer_scene, &c, spp);
        let mut acc = Image::new(cam.resolution[0], cam.resolution[1]);
        let mut sum = vec![[0.0f64; 3]; acc.data.len()];
        for k in 0..=cfg.max_bounces {
            for (a, px) in sum.iter_mut().zip(&r.bounce[k].data) {
                for (a, &x) in a.iter_mut().zip(px) {
                    *a += x as f64;
                }
            }
            for (px, a) in acc.data.iter_mut().zip(&sum) {
                *px = [a[0] as f32, a[1] as f32, a[2] as f32];
            }
            write_exr(
                &dir.join(protocol_name(k, s)),
                &acc,
                &meta.bounce(format!("0..={k}")).with("protocol_seed", s),
            )?;
        }
    }
    Ok(seconds)
}
