//! e06_direct_lighting_strategies: which direct-lighting estimator wins, at
//! equal samples and at equal time?
//!
//! Question (the lecture's comparison): on the Cornell box, how wrong is
//! the direct-light image (bounce 1, L₁ = K Le, DESIGN (4)) after N samples
//! per pixel with uniform hemisphere sampling, cosine (BRDF) sampling,
//! light sampling and MIS (power heuristic), and how does the ranking
//! change when each strategy gets the same wall time instead of the same
//! samples? And with several lights: one light sample chosen ∝ power
//! against every light sampled M times (`all_lights`), at equal time.
//!
//! Method: the camera view at reduced resolution, continuous tracer, the
//! bounce-1 image `RenderResult::bounce[1]`. Each strategy's path stops as
//! soon as bounce 1 is complete (`max_depth` 1 for light sampling, which
//! needs no BRDF ray; 2 for the others, which find the emitter with one —
//! MIS then also pays one unused shadow ray at the second vertex, which
//! this experiment's timings include). The reference is MIS at
//! `reference_spp`, the mean of two independent renders A and B; its noise
//! variance σ²_ref = RMSE(A, B)²/4 is subtracted from every raw RMSE²
//! (`rmse`; `rmse_raw` keeps it). Time per sample is measured on the
//! largest render of the spp sweep; the equal-time budget is MIS's (resp.
//! all-lights × max M's) time at `equal_spp`, and each method gets
//! spp = budget / its time per sample·pixel.
//!
//! Several lights: the Cornell box plus `extra_lights` small emissive quads
//! under the ceiling; light sampling only (`DirectStrategy::Light`), one
//! light ∝ power × 1 sample against all lights × M samples.
//!
//! Outputs in the run folder (`results/e06_direct_lighting_strategies/`):
//! `config.json`, `run.json`, `results.csv` (per method and spp: `rmse`,
//! `rmse_raw`, `seconds`, `rays`; `seconds_per_sample`; `rmse_equal_spp`;
//! `rmse_equal_time`, `seconds_equal_time` with the spp used;
//! `reference_noise_rmse`), `summary.json`, `rmse_vs_spp.svg/.png` and
//! `lights_rmse_vs_spp.svg/.png`, `direct_<method>_equal_spp.exr/.png`,
//! `direct_<method>_equal_time.exr/.png`, `reference.exr/.png`,
//! `lights_*` likewise, and the contact sheets `direct.png`, `lights_sheet.png`.
//!
//! Regenerate: `cargo run --release --example e06_direct_lighting_strategies -- --quick`
//! (or without `--quick` for the full run).

use neumann::camera::Image;
use neumann::experiment::{ExperimentArgs, Row, RunDir};
use neumann::output::{write_exr, write_json, write_png, ExrMeta};
use neumann::patches::{discretise, Discretisation, PatchSet};
use neumann::plot::{contact_sheet, line_chart, Axes, Series};
use neumann::radiance::Rgb;
use neumann::scene::{load_scene, Camera, Material, MaterialId, Scene, Shape, Surface};
use neumann::trace::render::{render, RenderResult};
use neumann::trace::{DirectStrategy, TraceConfig, Tracer};

const NAME: &str = "e06_direct_lighting_strategies";

/// A small emissive quad added under the ceiling, facing down.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct ExtraLight {
    /// Corner (x, y, z); the quad spans +size in x and z.
    pub corner: [f64; 3],
    /// Edge length, scene units.
    pub size: f64,
    /// Emitted radiance, W/(m²·sr) per channel.
    pub emission: Rgb,
}

/// Resolved configuration (written to `config.json`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Config {
    /// Image size in pixels (square): 64 quick, 128 full.
    pub resolution: u32,
    /// The spp sweep for the RMSE-vs-spp curves.
    pub spp: Vec<usize>,
    /// spp of the equal-samples comparison (must be in `spp`).
    pub equal_spp: usize,
    /// Samples per pixel of the MIS reference (two independent halves).
    pub reference_spp: usize,
    /// Offset added to the seed for the reference halves (× 1 and × 2).
    pub reference_seed_offset: u64,
    /// The M values of "all lights × M samples".
    pub all_lights_m: Vec<usize>,
    /// Lights added for the several-lights comparison.
    pub extra_lights: Vec<ExtraLight>,
    /// Approximate patch count (continuous mode: only emission and albedo
    /// lookups use the patches; the result does not depend on it).
    pub patches: usize,
    /// Base tracer settings (strategy, M and max_depth set per method).
    pub trace: TraceConfig,
    /// PNG exposure.
    pub exposure: f32,
}

impl Config {
    /// CI setting: 64×64, sweep to 64 spp, reference 2 × 1024 spp.
    pub fn quick() -> Self {
        let light = |corner: [f64; 3], emission: Rgb| ExtraLight {
            corner,
            size: 0.12,
            emission,
        };
        Config {
            resolution: 64,
            spp: vec![1, 4, 16, 64],
            equal_spp: 16,
            reference_spp: 2048,
            reference_seed_offset: 1_000_003,
            all_lights_m: vec![1, 4],
            extra_lights: vec![
                light([-0.85, 0.9, -0.85], Rgb::new(45.0, 30.0, 15.0)),
                light([0.73, 0.9, -0.85], Rgb::new(15.0, 30.0, 45.0)),
                light([-0.06, 0.9, 0.6], Rgb::splat(30.0)),
            ],
            patches: 200,
            trace: TraceConfig {
                max_bounces: 1,
                ..TraceConfig::default()
            },
            exposure: 1.0,
        }
    }

    /// Full setting: 128×128, sweep to 256 spp, reference 2 × 4096 spp.
    pub fn full() -> Self {
        Config {
            resolution: 128,
            spp: vec![1, 4, 16, 64, 256],
            equal_spp: 64,
            reference_spp: 8192,
            ..Config::quick()
        }
    }
}

/// One method's numbers.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MethodSummary {
    /// Label (`uniform_hemisphere`, `cosine`, `light`, `mis`,
    /// `one_light_by_power`, `all_lights_m<M>`).
    pub label: String,
    /// RMSE per sweep spp (reference noise subtracted).
    pub rmse: Vec<f64>,
    /// RMSE at the equal spp.
    pub rmse_equal_spp: f64,
    /// Measured seconds per sample (per pixel sample, whole image / count).
    pub seconds_per_sample: f64,
    /// spp given at equal time.
    pub equal_time_spp: usize,
    /// Wall seconds that render actually took.
    pub equal_time_seconds: f64,
    /// RMSE at equal time.
    pub rmse_equal_time: f64,
}

/// One comparison (four strategies, or the light-selection methods).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Study {
    /// Scene label in results.csv.
    pub scene: String,
    /// The sweep.
    pub spp: Vec<usize>,
    /// Equal-samples spp.
    pub equal_spp: usize,
    /// Equal-time budget, seconds.
    pub budget_s: f64,
    /// Reference noise √σ²_ref.
    pub reference_noise_rmse: f64,
    /// Per method.
    pub methods: Vec<MethodSummary>,
}

impl Study {
    /// The method with this label.
    pub fn method(&self, label: &str) -> Option<&MethodSummary> {
        self.methods.iter().find(|m| m.label == label)
    }
}

/// Key numbers of a run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Uniform hemisphere, cosine, light, MIS on the Cornell box.
    pub strategies: Study,
    /// One light ∝ power vs all lights × M, Cornell box with extra lights.
    pub lights: Study,
    /// Files written, relative to the run folder.
    pub files: Vec<String>,
}

/// A method: a label and its tracer settings.
struct Method {
    label: String,
    cfg: TraceConfig,
}

/// Root mean square of the pixel/channel differences.
fn rmse(a: &Image, b: &Image) -> f64 {
    let s: f64 = a
        .data
        .iter()
        .zip(&b.data)
        .flat_map(|(p, q)| (0..3).map(move |c| (p[c] as f64 - q[c] as f64).powi(2)))
        .sum();
    (s / (3 * a.data.len()).max(1) as f64).sqrt()
}

/// √max(0, raw² − noise²).
fn subtract_noise(raw: f64, noise: f64) -> f64 {
    (raw * raw - noise * noise).max(0.0).sqrt()
}

/// The Cornell box with the extra lights.
fn with_extra_lights(base: &Scene, lights: &[ExtraLight]) -> Result<Scene, neumann::Error> {
    let mut s = base.clone();
    for (k, l) in lights.iter().enumerate() {
        let m = MaterialId(s.materials.len() as u32);
        s.materials.push(Material {
            name: format!("extra_light_{k}"),
            albedo: Rgb::ZERO,
            emission: l.emission,
            bsdf: None,
        });
        s.surfaces.push(Surface {
            name: format!("extra_light_{k}"),
            // u × v = −ŷ: facing down into the box.
            shape: Shape::Quad {
                origin: l.corner.into(),
                u: glam::DVec3::new(l.size, 0.0, 0.0),
                v: glam::DVec3::new(0.0, 0.0, l.size),
            },
            material: m,
        });
    }
    s.source = "builtin:cornell+extra_lights".into();
    s.validate(false)?;
    Ok(s)
}

/// Everything a study needs.
struct Setup<'a> {
    scene_label: &'a str,
    scene: &'a Scene,
    patches: &'a PatchSet,
    cam: &'a Camera,
    cfg: &'a Config,
    seed: u64,
}

/// Images of one study with their EXR metadata, for the files.
struct StudyImages {
    reference: (Image, ExrMeta),
    equal_spp: Vec<(Image, ExrMeta)>,
    equal_time: Vec<(Image, ExrMeta)>,
}

/// Runs the sweep, equal-spp and equal-time renders of `methods` against a
/// reference rendered with `reference`; `budget_from` names the method whose
/// cost at `equal_spp` sets the time budget.
fn run_study(
    dir: &mut RunDir,
    setup: &Setup,
    methods: &[Method],
    reference: TraceConfig,
    budget_from: &str,
) -> Result<(Study, StudyImages), Box<dyn std::error::Error>> {
    let (scene, patches, cam, cfg) = (setup.scene, setup.patches, setup.cam, setup.cfg);
    let pixels = (cam.resolution[0] * cam.resolution[1]) as f64;
    let n_patches = patches.len();
    let scene_label = setup.scene_label;
    let row = |solver: &str, spp: Option<usize>, metric: &str, value: f64| Row {
        scene: scene_label.into(),
        n_patches: Some(n_patches),
        solver: solver.into(),
        bounce: Some(1),
        spp,
        metric: metric.into(),
        value,
        ..Row::default()
    };
    let direct = |r: RenderResult| r.bounce[1].clone();

    // Reference: two independent halves; Var(A − B) = 2σ²_half = 4σ²_ref.
    let half = (cfg.reference_spp / 2).max(1);
    let mut halves = Vec::new();
    for k in 1..=2u64 {
        let tc = TraceConfig {
            seed: setup
                .seed
                .wrapping_add(k.wrapping_mul(cfg.reference_seed_offset)),
            ..reference
        };
        let tracer = Tracer::new(scene, patches, tc);
        halves.push(dir.time("reference", || direct(render(&tracer, cam, half, false))));
    }
    let noise = rmse(&halves[0], &halves[1]) / 2.0;
    let mut ref_img = halves[0].clone();
    for (p, q) in ref_img.data.iter_mut().zip(&halves[1].data) {
        for c in 0..3 {
            p[c] = 0.5 * (p[c] + q[c]);
        }
    }
    dir.push(row(
        "reference_mis",
        Some(2 * half),
        "reference_noise_rmse",
        noise,
    ));
    // The EXRs' metadata: the bounce-1 image of a method's render.
    let meta = |tc: TraceConfig, spp: usize, label: &str| {
        ExrMeta::traced(scene, &tc, spp)
            .bounce(1)
            .with("method", label)
            .with("patches", n_patches)
    };
    let ref_meta = meta(
        TraceConfig {
            seed: setup.seed,
            ..reference
        },
        2 * half,
        "reference_mis",
    )
    .with(
        "reference",
        format!(
            "mean of two renders of {half} spp, seeds seed + {} and seed + {}",
            cfg.reference_seed_offset,
            2 * cfg.reference_seed_offset
        ),
    );

    // Sweep: RMSE vs spp, and seconds per sample from the largest render.
    let mut sums = Vec::new();
    let mut eq_spp_imgs = Vec::new();
    for m in methods {
        let tc = TraceConfig {
            seed: setup.seed,
            ..m.cfg
        };
        let tracer = Tracer::new(scene, patches, tc);
        let mut s = MethodSummary {
            label: m.label.clone(),
            rmse: Vec::new(),
            rmse_equal_spp: f64::NAN,
            seconds_per_sample: f64::NAN,
            equal_time_spp: 0,
            equal_time_seconds: f64::NAN,
            rmse_equal_time: f64::NAN,
        };
        for &spp in &cfg.spp {
            let r = dir.time("sweep", || render(&tracer, cam, spp, false));
            let raw = rmse(&r.bounce[1], &ref_img);
            let e = subtract_noise(raw, noise);
            dir.push(row(&m.label, Some(spp), "rmse", e));
            dir.push(row(&m.label, Some(spp), "rmse_raw", raw));
            dir.push(row(&m.label, Some(spp), "seconds", r.seconds));
            dir.push(row(&m.label, Some(spp), "rays", r.rays as f64));
            s.rmse.push(e);
            s.seconds_per_sample = r.seconds / (pixels * spp as f64);
            if spp == cfg.equal_spp {
                s.rmse_equal_spp = e;
                dir.push(row(&m.label, Some(spp), "rmse_equal_spp", e));
                eq_spp_imgs.push((r.bounce[1].clone(), meta(tc, spp, &m.label)));
            }
        }
        dir.push(row(
            &m.label,
            cfg.spp.last().copied(),
            "seconds_per_sample",
            s.seconds_per_sample,
        ));
        sums.push(s);
    }

    // Equal time: every method gets the budget method's time at equal_spp.
    let budget = sums
        .iter()
        .find(|s| s.label == budget_from)
        .map_or(f64::NAN, |s| {
            s.seconds_per_sample * pixels * cfg.equal_spp as f64
        });
    let mut eq_time_imgs = Vec::new();
    for (m, s) in methods.iter().zip(sums.iter_mut()) {
        let spp = ((budget / (s.seconds_per_sample * pixels)).round() as usize).max(1);
        let tc = TraceConfig {
            seed: setup.seed,
            ..m.cfg
        };
        let tracer = Tracer::new(scene, patches, tc);
        let r = dir.time("equal_time", || render(&tracer, cam, spp, false));
        let e = subtract_noise(rmse(&r.bounce[1], &ref_img), noise);
        s.equal_time_spp = spp;
        s.equal_time_seconds = r.seconds;
        s.rmse_equal_time = e;
        dir.push(row(&m.label, Some(spp), "rmse_equal_time", e));
        dir.push(row(&m.label, Some(spp), "seconds_equal_time", r.seconds));
        eq_time_imgs.push((r.bounce[1].clone(), meta(tc, spp, &m.label)));
    }
    dir.push(row(budget_from, Some(cfg.equal_spp), "budget_s", budget));
    Ok((
        Study {
            scene: scene_label.into(),
            spp: cfg.spp.clone(),
            equal_spp: cfg.equal_spp,
            budget_s: budget,
            reference_noise_rmse: noise,
            methods: sums,
        },
        StudyImages {
            reference: (ref_img, ref_meta),
            equal_spp: eq_spp_imgs,
            equal_time: eq_time_imgs,
        },
    ))
}

/// Writes a study's images, contact sheet and RMSE-vs-spp chart; returns
/// the file names.
fn write_study(
    out: &std::path::Path,
    prefix: &str,
    title: &str,
    study: &Study,
    imgs: &StudyImages,
    exposure: f32,
) -> Result<Vec<String>, Box<dyn std::error::Error>> {
    let mut files = Vec::new();
    let mut save =
        |stem: String, (img, meta): &(Image, ExrMeta)| -> Result<(), Box<dyn std::error::Error>> {
            write_exr(&out.join(format!("{stem}.exr")), img, meta)?;
            write_png(&out.join(format!("{stem}.png")), img, exposure)?;
            files.push(format!("{stem}.exr"));
            files.push(format!("{stem}.png"));
            Ok(())
        };
    save(format!("{prefix}reference"), &imgs.reference)?;
    let mut rows = Vec::new();
    for (k, m) in study.methods.iter().enumerate() {
        save(
            format!("{prefix}direct_{}_equal_spp", m.label),
            &imgs.equal_spp[k],
        )?;
        save(
            format!("{prefix}direct_{}_equal_time", m.label),
            &imgs.equal_time[k],
        )?;
        rows.push((
            m.label.clone(),
            vec![
                imgs.equal_spp[k].0.clone(),
                imgs.equal_time[k].0.clone(),
                imgs.reference.0.clone(),
            ],
        ));
    }
    let sheet = if prefix.is_empty() {
        "direct.png".to_string()
    } else {
        format!("{prefix}sheet.png")
    };
    contact_sheet(
        &out.join(&sheet),
        &[
            format!("{} spp", study.equal_spp),
            "eq. time".into(),
            "ref.".into(),
        ],
        &rows,
        exposure,
    )?;
    files.push(sheet);
    let series: Vec<Series> = study
        .methods
        .iter()
        .map(|m| {
            Series::new(
                m.label.clone(),
                study
                    .spp
                    .iter()
                    .zip(&m.rmse)
                    .map(|(&n, &e)| (n as f64, e))
                    .collect(),
            )
        })
        .chain(study.methods.last().map(|m| {
            // 1/√N through the last method's first point.
            let c = m.rmse[0] * (study.spp[0] as f64).sqrt();
            Series::reference(
                "1/√N",
                study
                    .spp
                    .iter()
                    .map(|&n| (n as f64, c / (n as f64).sqrt()))
                    .collect(),
            )
        }))
        .collect();
    line_chart(
        &out.join(format!("{prefix}rmse_vs_spp")),
        &Axes {
            title: title.into(),
            x_label: "samples per pixel N".into(),
            y_label: "RMSE of the direct-light image".into(),
            log_x: true,
            log_y: true,
        },
        &series,
    )?;
    files.push(format!("{prefix}rmse_vs_spp.svg"));
    files.push(format!("{prefix}rmse_vs_spp.png"));
    Ok(files)
}

/// Runs the experiment into `args.out`.
pub fn run(args: &ExperimentArgs) -> Result<Summary, Box<dyn std::error::Error>> {
    let cfg = args.setting(Config::quick, Config::full);
    let mut dir = RunDir::create(NAME, args, &cfg)?;
    let out = dir.dir.clone();

    // Scenes, patches, the reduced-resolution camera.
    let cornell = load_scene("cornell", &[], false)?;
    let lit = with_extra_lights(&cornell, &cfg.extra_lights)?;
    let mut cam = cornell
        .camera
        .clone()
        .ok_or("the Cornell box has no camera")?;
    cam.resolution = [cfg.resolution, cfg.resolution];
    let p_cornell = discretise(&cornell, Discretisation::Count(cfg.patches))?;
    let p_lit = discretise(&lit, Discretisation::Count(cfg.patches))?;

    // Methods: the fewest vertices that complete bounce 1 (see the docs).
    let with = |strategy: DirectStrategy, all_lights: bool, m: usize| TraceConfig {
        strategy,
        all_lights,
        light_samples: m,
        max_depth: if strategy == DirectStrategy::Light {
            1
        } else {
            2
        },
        ..cfg.trace
    };
    let strategies = [
        ("uniform_hemisphere", DirectStrategy::UniformHemisphere),
        ("cosine", DirectStrategy::Cosine),
        ("light", DirectStrategy::Light),
        ("mis", DirectStrategy::Mis),
    ]
    .map(|(label, s)| Method {
        label: label.into(),
        cfg: with(s, false, 1),
    });
    let mut light_methods = vec![Method {
        label: "one_light_by_power".into(),
        cfg: with(DirectStrategy::Light, false, 1),
    }];
    for &m in &cfg.all_lights_m {
        light_methods.push(Method {
            label: format!("all_lights_m{m}"),
            cfg: with(DirectStrategy::Light, true, m),
        });
    }
    let m_max = cfg.all_lights_m.iter().copied().max().unwrap_or(1);

    // The two studies.
    let setup = |scene_label, scene, patches| Setup {
        scene_label,
        scene,
        patches,
        cam: &cam,
        cfg: &cfg,
        seed: args.seed,
    };
    let (direct, direct_imgs) = run_study(
        &mut dir,
        &setup("cornell", &cornell, &p_cornell),
        &strategies,
        with(DirectStrategy::Mis, false, 1),
        "mis",
    )?;
    let (lights, lights_imgs) = run_study(
        &mut dir,
        &setup("cornell_extra_lights", &lit, &p_lit),
        &light_methods,
        with(DirectStrategy::Mis, true, 1),
        &format!("all_lights_m{m_max}"),
    )?;

    // Files.
    let mut files = dir.time("write", || -> Result<_, Box<dyn std::error::Error>> {
        let mut f = write_study(
            &out,
            "",
            &format!(
                "Cornell box {0}×{0}: direct light (bounce 1), RMSE vs spp",
                cfg.resolution
            ),
            &direct,
            &direct_imgs,
            cfg.exposure,
        )?;
        f.extend(write_study(
            &out,
            "lights_",
            &format!(
                "{} extra lights: one ∝ power vs all lights × M",
                cfg.extra_lights.len()
            ),
            &lights,
            &lights_imgs,
            cfg.exposure,
        )?);
        Ok(f)
    })?;
    files.push("summary.json".into());
    let summary = Summary {
        strategies: direct,
        lights,
        files,
    };
    write_json(&out.join("summary.json"), &summary)?;
    dir.finish()?;
    Ok(summary)
}

fn print_study(s: &Study) {
    println!(
        "scene {}: equal spp = {}, equal-time budget {:.3} s, reference noise {:.3e}",
        s.scene, s.equal_spp, s.budget_s, s.reference_noise_rmse
    );
    println!(
        "{:>20} {:>14} {:>12} {:>10} {:>14}",
        "method", "rmse@equal_spp", "ns/sample", "spp@time", "rmse@equal_time"
    );
    for m in &s.methods {
        println!(
            "{:>20} {:>14.4e} {:>12.1} {:>10} {:>14.4e}",
            m.label,
            m.rmse_equal_spp,
            m.seconds_per_sample * 1e9,
            m.equal_time_spp,
            m.rmse_equal_time
        );
    }
}

fn main() {
    neumann::experiment::main_with(NAME, run, |s| {
        println!("{NAME}: RMSE of the direct-light image against an MIS reference");
        print_study(&s.strategies);
        print_study(&s.lights);
    });
}
