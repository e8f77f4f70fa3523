//! e09_materials — at which bounce does the light of a mirror, of glass, of
//! gold arrive?
//!
//! The bounce decomposition L = Σₖ Lₖ of two Cornell boxes seen by the same
//! camera: the diffuse one (`scenes/cornell.toml`) and the glossy one
//! (`scenes/cornell_materials.toml`: rough gold box, glass box, smooth
//! plastic floor, silver mirror panel), rendered by the path tracer with
//! every scattering event counted as a bounce (specular ones too). Pixels
//! are grouped by the material they see first (edge pixels left out); per group, the
//! share of its radiance that arrives at each bounce k, its mean bounce
//! ⟨k⟩ = Σ k·share_k, and the share beyond bounce 3. The lecture's point,
//! measured: a mirror or glass passes a diffuse surface's light on one
//! event later, so its light arrives at higher bounces than the walls'.
//!
//! Writes results/e09_materials/: config.json, run.json, results.csv
//! (metric `energy_share` per scene, region and bounce; `mean_bounce` and
//! `share_beyond_3` per region), summary.json, shares.{svg,png}, and the
//! bounce images of both scenes (bounce_K_<scene>.exr). Regenerate:
//! `cargo run --release --example e09_materials -- [--quick]`.

use neumann::camera::RayGen;
use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::output::ExrMeta;
use neumann::patches::{discretise, Discretisation};
use neumann::plot::{line_chart, Axes, Series};
use neumann::scene::{load_scene, Scene};
use neumann::trace::render::{render, RenderResult};
use neumann::trace::{Mode, TraceConfig, Tracer};
use std::collections::BTreeMap;

/// Resolved configuration (written to `config.json`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Image size (square), pixels.
    pub resolution: u32,
    /// Samples per pixel.
    pub spp: usize,
    /// Bounces binned separately; longer paths go to `rest` (k = K+1).
    pub max_bounces: usize,
    /// Russian roulette from this event on.
    pub rr_depth: usize,
    /// The two scenes, relative to the repository root.
    pub scenes: [String; 2],
}

impl Config {
    /// CI setting: 64×64 at 64 spp.
    pub fn quick() -> Self {
        Config {
            resolution: 64,
            spp: 64,
            max_bounces: 10,
            rr_depth: 8,
            scenes: [
                "scenes/cornell.toml".into(),
                "scenes/cornell_materials.toml".into(),
            ],
        }
    }

    /// Full setting: 128×128 at 1024 spp.
    pub fn full() -> Self {
        Config {
            resolution: 128,
            spp: 1024,
            ..Config::quick()
        }
    }
}

/// One group of pixels: those whose centre ray sees this material first.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Region {
    /// Scene label (`diffuse` or `materials`).
    pub scene: String,
    /// Material name (or `whole image`).
    pub region: String,
    /// Pixels in the group.
    pub pixels: usize,
    /// Share of the group's luminance per bounce k = 0..=K, then `rest`.
    pub share: Vec<f64>,
    /// Σ k·share_k (rest counted as K+1).
    pub mean_bounce: f64,
    /// Σ_{k≥4} share_k.
    pub share_beyond_3: f64,
}

/// The key numbers.
#[derive(Debug, serde::Serialize)]
pub struct Summary {
    /// Per scene and region.
    pub regions: Vec<Region>,
}

impl Summary {
    /// The region of `scene` named `region`.
    pub fn region(&self, scene: &str, region: &str) -> Option<&Region> {
        self.regions
            .iter()
            .find(|r| r.scene == scene && r.region == region)
    }
}

/// Material seen first by the whole of each pixel: its centre and its four
/// corners' rays all meet the same material (`None`: a pixel on an edge
/// between materials, or one that sees nothing). Edge pixels are left out
/// so that a wall pixel whose filter footprint grazes the light does not
/// count the light's bounce-0 radiance as the wall's.
fn first_hit_materials(scene: &Scene, tracer: &Tracer) -> Vec<Option<String>> {
    let cam = scene.camera.as_ref().expect("the scenes have cameras");
    let gen = RayGen::new(cam);
    let [w, h] = cam.resolution;
    let material_at = |x: f64, y: f64| {
        let (o, d) = gen.ray(x, y);
        tracer
            .accel
            .closest_hit(o.as_vec3a(), d.as_vec3a(), f32::INFINITY, u32::MAX)
            .map(|hit| scene.surfaces[hit.id as usize].material)
    };
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f64, y as f64);
            let centre = material_at(fx + 0.5, fy + 0.5);
            let corners = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)];
            let whole = corners
                .iter()
                .all(|&(dx, dy)| material_at(fx + dx, fy + dy) == centre);
            out.push(
                centre
                    .filter(|_| whole)
                    .map(|m| scene.materials[m.0 as usize].name.clone()),
            );
        }
    }
    out
}

/// The bounce shares of the pixels `mask` selects (luminance of the mean).
fn region(scene: &str, name: &str, r: &RenderResult, mask: impl Fn(usize) -> bool) -> Region {
    let n = r.total.data.len();
    let pixels = (0..n).filter(|&i| mask(i)).count();
    let energy: Vec<f64> = r
        .bounce
        .iter()
        .map(|img| {
            (0..n)
                .filter(|&i| mask(i))
                .map(|i| {
                    let p = img.data[i];
                    neumann::radiance::Rgb::new(p[0] as f64, p[1] as f64, p[2] as f64).luminance()
                })
                .sum::<f64>()
        })
        .collect();
    let total: f64 = energy.iter().sum::<f64>().max(1e-300);
    let share: Vec<f64> = energy.iter().map(|e| e / total).collect();
    Region {
        scene: scene.into(),
        region: name.into(),
        pixels,
        mean_bounce: share.iter().enumerate().map(|(k, s)| k as f64 * s).sum(),
        share_beyond_3: share.iter().skip(4).sum(),
        share,
    }
}

/// Runs the experiment.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let cfg = args.setting(Config::quick, Config::full);
    let mut dir = RunDir::create("e09_materials", args, &cfg)?;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut regions = Vec::new();
    for (label, file) in ["diffuse", "materials"].iter().zip(&cfg.scenes) {
        let path = root.join(file);
        let mut scene = load_scene(path.to_str().expect("a UTF-8 path"), &[], false)?;
        if let Some(cam) = scene.camera.as_mut() {
            cam.resolution = [cfg.resolution; 2];
        }
        let patches = discretise(&scene, Discretisation::Count(200))?;
        let trace = TraceConfig {
            mode: Mode::Continuous,
            max_bounces: cfg.max_bounces,
            rr_depth: cfg.rr_depth,
            seed: args.seed,
            ..TraceConfig::default()
        };
        let tracer = Tracer::new(&scene, &patches, trace);
        let cam = scene.camera.clone().expect("the scenes have cameras");
        let r = dir.time(&format!("render_{label}"), || {
            render(&tracer, &cam, cfg.spp, false)
        });
        let meta = ExrMeta::traced(&scene, &trace, cfg.spp);
        for (k, img) in r.bounce.iter().enumerate() {
            let name = if k == cfg.max_bounces + 1 {
                "rest".to_string()
            } else {
                k.to_string()
            };
            neumann::output::write_exr(
                &dir.dir.join(format!("bounce_{name}_{label}.exr")),
                img,
                &meta.bounce(name),
            )?;
        }
        let seen = first_hit_materials(&scene, &tracer);
        regions.push(region(label, "whole image", &r, |_| true));
        let mut names: BTreeMap<String, ()> = BTreeMap::new();
        for m in seen.iter().flatten() {
            names.insert(m.clone(), ());
        }
        for m in names.keys().filter(|m| m.as_str() != "light") {
            regions.push(region(label, m, &r, |i| seen[i].as_deref() == Some(m)));
        }
    }
    for g in &regions {
        for (k, &s) in g.share.iter().enumerate() {
            dir.push(Row {
                scene: g.scene.clone(),
                solver: g.region.clone(),
                bounce: Some(k),
                spp: Some(cfg.spp),
                metric: "energy_share".into(),
                value: s,
                ..Default::default()
            });
        }
        for (metric, value) in [
            ("mean_bounce", g.mean_bounce),
            ("share_beyond_3", g.share_beyond_3),
        ] {
            dir.push(Row {
                scene: g.scene.clone(),
                solver: g.region.clone(),
                spp: Some(cfg.spp),
                metric: metric.into(),
                value,
                ..Default::default()
            });
        }
    }
    let series: Vec<Series> = regions
        .iter()
        // Both whole images and the glossy box's regions (its red and green
        // walls behave as the diffuse box's: left out to keep 7 lines).
        .filter(|g| {
            g.region == "whole image"
                || (g.scene == "materials" && !["red", "green"].contains(&g.region.as_str()))
        })
        .map(|g| {
            let pts = g
                .share
                .iter()
                .enumerate()
                .map(|(k, &s)| (k as f64, s))
                .collect();
            Series::new(
                format!("{}: {} (⟨k⟩ = {:.2})", g.scene, g.region, g.mean_bounce),
                pts,
            )
        })
        .collect();
    line_chart(
        &dir.dir.join("shares"),
        &Axes {
            title: "share of each region's light per bounce (last point: rest)".into(),
            x_label: "bounce k".into(),
            y_label: "share".into(),
            log_x: false,
            log_y: true,
        },
        &series,
    )?;
    let summary = Summary { regions };
    neumann::output::write_json(&dir.dir.join("summary.json"), &summary)?;
    dir.finish()?;
    Ok(summary)
}

fn main() {
    neumann::experiment::main_with("e09_materials", run, |s| {
        println!(
            "{:>10} {:>16} {:>7} {:>9} {:>9} {:>9} {:>9} {:>8}",
            "scene", "region", "pixels", "k=0", "k=1", "k=2", "k≥4", "⟨k⟩"
        );
        for g in &s.regions {
            println!(
                "{:>10} {:>16} {:>7} {:>8.2}% {:>8.2}% {:>8.2}% {:>8.2}% {:>8.2}",
                g.scene,
                g.region,
                g.pixels,
                100.0 * g.share[0],
                100.0 * g.share[1],
                100.0 * g.share[2],
                100.0 * g.share_beyond_3,
                g.mean_bounce
            );
        }
    });
}
