//! e07_spp_convergence: how fast does the path tracer's image error fall
//! with the number of samples per pixel?
//!
//! Question: on the Cornell box, does the RMSE of the path-traced total
//! image (all bounces, MIS, Russian roulette) against a high-spp reference
//! fall like N^(-1/2), the Monte Carlo rate, and what is the constant?
//!
//! Method: render the camera view (reduced resolution) at N = 1, 4, 16, …
//! spp with seed `seed`, and a reference as the mean of two independent
//! renders A and B (seeds `seed + offset`, `seed + 2·offset`) of
//! `reference_spp / 2` each. The raw RMSE is √(σ²/N + σ²_ref) because the
//! reference is noisy too; the reference's noise variance is measured
//! exactly, without assuming independent samples per pixel (the renderer
//! stratifies pixel positions), as σ²_ref = RMSE(A, B)² / 4, and subtracted:
//! rmse = √max(0, raw² − σ²_ref).
//!
//! Which pixels: the renderer stratifies pixel positions (√N × √N), so the
//! footprint part of a pixel's variance — dominated by pixels that straddle
//! the bright light's edge (Le ≈ 17 next to a ceiling ≈ 0.5) — falls like
//! N^(-3/2), not N^(-1). The headline `rmse` therefore leaves out the pixels
//! that see the emitter (reference bounce-0 image non-zero), where the path
//! noise, the quantity this experiment is about, dominates; `rmse_all`
//! keeps every pixel and is reported with its own (steeper) slope.
//! The slope is a least-squares fit of ln rmse against ln N.
//!
//! Outputs in the run folder (`results/e07_spp_convergence/` by default):
//! `config.json`, `run.json`, `results.csv` (rows per spp: `rmse`,
//! `rmse_raw`, `rmse_all`, `rmse_all_raw`, `seconds`, `rays`; for the
//! reference `reference_noise_rmse`, `reference_noise_rmse_all`,
//! `masked_pixels`; `slope`, `slope_raw`, `slope_all`), `summary.json`,
//! `rmse_vs_spp.svg/.png` (with the dashed 1/√N line),
//! `total_<N>spp.exr/.png` for the image spps, `reference.exr/.png`,
//! `images.png` (contact sheet).
//!
//! Regenerate: `cargo run --release --example e07_spp_convergence -- --quick`
//! (or without `--quick` for the full run).

use neumann::camera::Image;
use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::output::{write_exr, write_json, write_png, ExrMeta};
use neumann::patches::{discretise, Discretisation};
use neumann::plot::{contact_sheet, line_chart, Axes, Series};
use neumann::scene::load_scene;
use neumann::stats::fit::log_log_slope;
use neumann::trace::render::render;
use neumann::trace::{TraceConfig, Tracer};

const NAME: &str = "e07_spp_convergence";
const SCENE: &str = "cornell";

/// Resolved configuration (written to `config.json`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Image size in pixels (square), e.g. 32 (quick) or 128 (full).
    pub resolution: u32,
    /// The spp sweep (all perfect squares, so every render is stratified
    /// the same way).
    pub spp: Vec<usize>,
    /// Samples per pixel of the reference, split over two independent
    /// renders of half as many each.
    pub reference_spp: usize,
    /// Offset added to the master seed for the reference renders' seeds
    /// (A: seed + offset, B: seed + 2·offset).
    pub reference_seed_offset: u64,
    /// spp of the images written (rendered separately when not in the sweep).
    pub image_spp: Vec<usize>,
    /// Approximate patch count (the tracer looks up emission and albedo
    /// per patch; in continuous mode the result does not depend on it).
    pub patches: usize,
    /// Tracer settings (seed filled in from the run's seed).
    pub trace: TraceConfig,
    /// PNG exposure.
    pub exposure: f32,
}

impl Config {
    /// CI setting: 32×32, up to 256 spp, reference 2 × 2048 spp (~4 s).
    pub fn quick() -> Self {
        Config {
            resolution: 32,
            spp: vec![1, 4, 16, 64, 256],
            reference_spp: 4096,
            reference_seed_offset: 1_000_003,
            image_spp: vec![1, 16, 64],
            patches: 200,
            trace: TraceConfig::default(),
            exposure: 1.0,
        }
    }

    /// Full setting: 128×128, up to 1024 spp, reference 2 × 4096 spp.
    pub fn full() -> Self {
        Config {
            resolution: 128,
            spp: vec![1, 4, 16, 64, 256, 1024],
            reference_spp: 8192,
            image_spp: vec![1, 32, 1024],
            ..Config::quick()
        }
    }
}

/// Key numbers of a run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// The spp sweep.
    pub spp: Vec<usize>,
    /// RMSE per spp over the pixels that do not see the emitter, the
    /// reference's noise variance subtracted.
    pub rmse: Vec<f64>,
    /// The same, nothing subtracted.
    pub rmse_raw: Vec<f64>,
    /// RMSE per spp over every pixel, the reference's noise subtracted.
    pub rmse_all: Vec<f64>,
    /// The reference's own noise over the masked pixels, √σ²_ref.
    pub reference_noise_rmse: f64,
    /// The reference's own noise over every pixel.
    pub reference_noise_rmse_all: f64,
    /// Pixels in the headline RMSE (those not seeing the emitter).
    pub masked_pixels: usize,
    /// Least-squares slope of ln rmse vs ln spp (−0.5 expected).
    pub slope: f64,
    /// The same for `rmse_raw`.
    pub slope_raw: f64,
    /// The same for `rmse_all` (steeper: stratified light edges).
    pub slope_all: f64,
    /// Render seconds per spp.
    pub seconds: Vec<f64>,
    /// Files written, relative to the run folder.
    pub files: Vec<String>,
}

/// Root mean square of the pixel/channel differences over the pixels with
/// `keep[i]`.
fn rmse(a: &Image, b: &Image, keep: &[bool]) -> f64 {
    let (mut s, mut n) = (0.0f64, 0usize);
    for ((p, q), &k) in a.data.iter().zip(&b.data).zip(keep) {
        if k {
            for c in 0..3 {
                s += (p[c] as f64 - q[c] as f64).powi(2);
            }
            n += 3;
        }
    }
    (s / n.max(1) as f64).sqrt()
}

/// (spp, y) pairs for a log-log fit.
fn spp_points(spp: &[usize], y: &[f64]) -> Vec<(f64, f64)> {
    spp.iter().zip(y).map(|(&n, &v)| (n as f64, v)).collect()
}

/// √max(0, raw² − noise²): the error with the reference's variance removed.
fn subtract_noise(raw: f64, noise: f64) -> f64 {
    (raw * raw - noise * noise).max(0.0).sqrt()
}

/// Runs the experiment into `args.out`.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let mut cfg = args.setting(Config::quick, Config::full);
    cfg.trace.seed = args.seed;
    let mut dir = RunDir::create(NAME, args, &cfg)?;
    let out = dir.dir.clone();

    // Scene, patches and the reduced-resolution camera.
    let scene = load_scene(SCENE, &[], false)?;
    let patches = discretise(&scene, Discretisation::Count(cfg.patches))?;
    let mut cam = scene
        .camera
        .clone()
        .ok_or("the Cornell box has no camera")?;
    cam.resolution = [cfg.resolution, cfg.resolution];
    let n_patches = patches.len();
    let row = |solver: &str, spp: Option<usize>, metric: &str, value: f64| Row {
        scene: SCENE.into(),
        n_patches: Some(n_patches),
        solver: solver.into(),
        spp,
        metric: metric.into(),
        value,
        ..Row::default()
    };

    // Reference: two independent half renders; their difference measures
    // the reference's noise: Var(A − B) = 2σ²_half, σ²_ref = σ²_half / 2.
    let half = (cfg.reference_spp / 2).max(1);
    let mut refs = Vec::new();
    for k in 1..=2u64 {
        let tracer = Tracer::new(
            &scene,
            &patches,
            TraceConfig {
                seed: args
                    .seed
                    .wrapping_add(k.wrapping_mul(cfg.reference_seed_offset)),
                ..cfg.trace
            },
        );
        refs.push(dir.time("reference", || render(&tracer, &cam, half, false)));
    }
    let mut reference = refs[0].total.clone();
    for (p, q) in reference.data.iter_mut().zip(&refs[1].total.data) {
        for c in 0..3 {
            p[c] = 0.5 * (p[c] + q[c]);
        }
    }
    // Pixels that never saw the emitter in either reference render.
    let keep: Vec<bool> = refs[0].bounce[0]
        .data
        .iter()
        .zip(&refs[1].bounce[0].data)
        .map(|(a, b)| *a == [0.0; 3] && *b == [0.0; 3])
        .collect();
    let all = vec![true; keep.len()];
    let masked_pixels = keep.iter().filter(|&&k| k).count();
    let ref_noise = rmse(&refs[0].total, &refs[1].total, &keep) / 2.0;
    let ref_noise_all = rmse(&refs[0].total, &refs[1].total, &all) / 2.0;
    let ref_spp = Some(2 * half);
    dir.push(row("reference", ref_spp, "reference_noise_rmse", ref_noise));
    dir.push(row(
        "reference",
        ref_spp,
        "reference_noise_rmse_all",
        ref_noise_all,
    ));
    dir.push(row(
        "reference",
        ref_spp,
        "masked_pixels",
        masked_pixels as f64,
    ));
    dir.push(row(
        "reference",
        ref_spp,
        "seconds",
        refs[0].seconds + refs[1].seconds,
    ));

    // The sweep.
    let tracer = Tracer::new(&scene, &patches, cfg.trace);
    let mut summary = Summary {
        spp: cfg.spp.clone(),
        rmse: Vec::new(),
        rmse_raw: Vec::new(),
        rmse_all: Vec::new(),
        reference_noise_rmse: ref_noise,
        reference_noise_rmse_all: ref_noise_all,
        masked_pixels,
        slope: f64::NAN,
        slope_raw: f64::NAN,
        slope_all: f64::NAN,
        seconds: Vec::new(),
        files: Vec::new(),
    };
    let mut images: Vec<(usize, Image)> = Vec::new();
    for &spp in &cfg.spp {
        let r = dir.time("sweep", || render(&tracer, &cam, spp, false));
        let raw = rmse(&r.total, &reference, &keep);
        let raw_all = rmse(&r.total, &reference, &all);
        let (e, e_all) = (
            subtract_noise(raw, ref_noise),
            subtract_noise(raw_all, ref_noise_all),
        );
        let pt = "path_tracer";
        dir.push(row(pt, Some(spp), "rmse", e));
        dir.push(row(pt, Some(spp), "rmse_raw", raw));
        dir.push(row(pt, Some(spp), "rmse_all", e_all));
        dir.push(row(pt, Some(spp), "rmse_all_raw", raw_all));
        dir.push(row(pt, Some(spp), "seconds", r.seconds));
        dir.push(row(pt, Some(spp), "rays", r.rays as f64));
        summary.rmse.push(e);
        summary.rmse_raw.push(raw);
        summary.rmse_all.push(e_all);
        summary.seconds.push(r.seconds);
        if cfg.image_spp.contains(&spp) {
            images.push((spp, r.total));
        }
    }
    summary.slope = log_log_slope(&spp_points(&cfg.spp, &summary.rmse));
    summary.slope_raw = log_log_slope(&spp_points(&cfg.spp, &summary.rmse_raw));
    summary.slope_all = log_log_slope(&spp_points(&cfg.spp, &summary.rmse_all));
    dir.push(row("path_tracer", None, "slope", summary.slope));
    dir.push(row("path_tracer", None, "slope_raw", summary.slope_raw));
    dir.push(row("path_tracer", None, "slope_all", summary.slope_all));

    // Images at the spps not in the sweep.
    for &spp in &cfg.image_spp {
        if images.iter().any(|(s, _)| *s == spp) {
            continue;
        }
        let r = dir.time("images", || render(&tracer, &cam, spp, false));
        let raw = rmse(&r.total, &reference, &keep);
        dir.push(row(
            "image",
            Some(spp),
            "rmse",
            subtract_noise(raw, ref_noise),
        ));
        images.push((spp, r.total));
    }
    images.sort_by_key(|(s, _)| *s);

    // Files: images, contact sheet, plot, summary.
    let mut files = Vec::new();
    let meta = |spp: usize| ExrMeta::traced(&scene, &cfg.trace, spp).with("patches", n_patches);
    let ref_meta = meta(2 * half).with(
        "reference",
        format!(
            "mean of two renders of {half} spp, seeds seed + {} and seed + {}",
            cfg.reference_seed_offset,
            2 * cfg.reference_seed_offset
        ),
    );
    dir.time("write", || -> Result<(), Box<dyn std::error::Error>> {
        for (spp, img) in &images {
            let stem = format!("total_{spp}spp");
            write_exr(&out.join(format!("{stem}.exr")), img, &meta(*spp))?;
            write_png(&out.join(format!("{stem}.png")), img, cfg.exposure)?;
            files.push(format!("{stem}.exr"));
            files.push(format!("{stem}.png"));
        }
        write_exr(&out.join("reference.exr"), &reference, &ref_meta)?;
        write_png(&out.join("reference.png"), &reference, cfg.exposure)?;
        files.extend(["reference.exr".into(), "reference.png".into()]);
        let mut labels: Vec<String> = images.iter().map(|(s, _)| format!("{s} spp")).collect();
        labels.push(format!("ref {} spp", 2 * half));
        let mut imgs: Vec<Image> = images.iter().map(|(_, i)| i.clone()).collect();
        imgs.push(reference.clone());
        contact_sheet(
            &out.join("images.png"),
            &labels,
            &[("total".into(), imgs)],
            cfg.exposure,
        )?;
        files.push("images.png".into());

        // RMSE vs spp with the 1/√N line through the first point.
        let pts = |v: &[f64]| -> Vec<(f64, f64)> {
            cfg.spp
                .iter()
                .zip(v)
                .map(|(&n, &e)| (n as f64, e))
                .collect()
        };
        let c = summary.rmse[0] * (cfg.spp[0] as f64).sqrt();
        let ideal: Vec<(f64, f64)> = cfg
            .spp
            .iter()
            .map(|&n| (n as f64, c / (n as f64).sqrt()))
            .collect();
        line_chart(
            &out.join("rmse_vs_spp"),
            &Axes {
                title: format!(
                    "Cornell box {0}×{0}: RMSE vs spp (slope {1:.3})",
                    cfg.resolution, summary.slope
                ),
                x_label: "samples per pixel N".into(),
                y_label: "RMSE of the total image".into(),
                log_x: true,
                log_y: true,
            },
            &[
                Series::new("RMSE, emitter pixels left out", pts(&summary.rmse)),
                Series::new("RMSE, every pixel", pts(&summary.rmse_all)),
                Series::reference("1/√N", ideal),
            ],
        )?;
        files.extend(["rmse_vs_spp.svg".into(), "rmse_vs_spp.png".into()]);
        Ok(())
    })?;
    files.push("summary.json".into());
    summary.files = files;
    write_json(&out.join("summary.json"), &summary)?;
    dir.finish()?;
    Ok(summary)
}

fn main() {
    neumann::experiment::main_with(NAME, run, |s| {
        println!("{NAME}: RMSE of the total image against the reference");
        println!(
            "{:>6} {:>12} {:>12} {:>12} {:>9}",
            "spp", "rmse", "rmse_raw", "rmse_all", "seconds"
        );
        for k in 0..s.spp.len() {
            println!(
                "{:>6} {:>12.4e} {:>12.4e} {:>12.4e} {:>9.3}",
                s.spp[k], s.rmse[k], s.rmse_raw[k], s.rmse_all[k], s.seconds[k]
            );
        }
        println!(
            "reference noise: {:.4e} ({:.4e} every pixel); {} pixels without the emitter",
            s.reference_noise_rmse, s.reference_noise_rmse_all, s.masked_pixels
        );
        println!(
            "log-log slope: {:.3} (raw {:.3}, every pixel {:.3}; −0.5 expected)",
            s.slope, s.slope_raw, s.slope_all
        );
    });
}
