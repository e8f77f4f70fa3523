//! The path tracer against exact answers and the operator, bounce by bounce
//! (issue "The path tracer with per-bounce output, and the bounce-by-bounce
//! cross-check"): furnace exactness in both modes, the Cornell discrete
//! cross-check, calibration of the error bars, power against planted
//! faults, and seed determinism across thread counts.

use neumann::operator::OperatorConfig;
use neumann::patches::{discretise, Discretisation, PatchSet};
use neumann::radiance::Rgb;
use neumann::run::prepare;
use neumann::scene::{load_scene, Scene};
use neumann::solve::{bounce_terms, bounce_terms_with_direct, Solver};
use neumann::trace::probe::probe_patches;
use neumann::trace::render::render;
use neumann::trace::{Mode, TraceConfig, Tracer};
use neumann::verify::{cross_check, sidak_z, CrossCheckReport, VerdictConfig};
use std::sync::OnceLock;

/// A scene, its prepared operator and its bounce terms L₀..L₅.
type Fixture = (Scene, neumann::run::Prepared, Vec<Vec<Rgb>>);

/// On failure, the per-patch means, stderrs and operator values go to
/// target/test-artifacts/<name>.json; returns the path.
fn save_artifact(name: &str, report: &CrossCheckReport) -> String {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/test-artifacts");
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join(format!("{name}.json"));
    let _ = std::fs::write(&path, serde_json::to_string(report).unwrap_or_default());
    path.display().to_string()
}

fn furnace(albedo: f64) -> (Scene, PatchSet) {
    let s =
        load_scene("furnace", &[("albedo".into(), albedo.to_string())], false).expect("furnace");
    let p = discretise(&s, Discretisation::Count(24)).expect("patches");
    (s, p)
}

/// Exact furnace terms Lₖ = ρᵏ Le (Le = 1) for k = 0..=k_max.
fn furnace_terms(albedo: f64, n: usize, k_max: usize) -> Vec<Vec<Rgb>> {
    (0..=k_max)
        .map(|k| vec![Rgb::splat(albedo.powi(k as i32)); n])
        .collect()
}

#[test]
fn furnace_probe_bounce_k_equals_albedo_power_in_both_modes() {
    for albedo in [0.5, 0.9] {
        for mode in [Mode::Discrete, Mode::Continuous] {
            let (s, p) = furnace(albedo);
            let cfg = TraceConfig {
                mode,
                max_bounces: 5,
                seed: 11,
                ..Default::default()
            };
            let mc = probe_patches(&Tracer::new(&s, &p, cfg), 4000, false);
            // Every bounce is exact in a furnace, in both modes: the verdict
            // (family-wise α = 0.01, Šidák/Bonferroni) must pass.
            let r = cross_check(
                &furnace_terms(albedo, p.len(), 5),
                None,
                &mc,
                mode,
                &VerdictConfig::default(),
                &[0, 1, 2, 3, 4, 5],
            );
            assert!(r.pass, "ρ = {albedo}, {mode:?}: {:#?}", r.bounces);
            // Bounce 0 is Le exactly (no variance).
            assert!(mc.mean.iter().all(|m| m[0] == Rgb::splat(1.0)));
        }
    }
}

#[test]
fn furnace_render_every_pixel_matches_albedo_power() {
    let albedo = 0.5;
    let (s, p) = furnace(albedo);
    let mut cam = s.camera.clone().expect("furnace camera");
    cam.resolution = [12, 12];
    for mode in [Mode::Discrete, Mode::Continuous] {
        let cfg = TraceConfig {
            mode,
            max_bounces: 3,
            seed: 5,
            ..Default::default()
        };
        // 1024 samples per pixel: at 256 the per-pixel means are skewed
        // enough that z's tail is heavier than the normal one the threshold
        // assumes. Measured over seeds 1..=300, both modes (259,200 z's per
        // integrator; normal: 6 above 4.23): at 256 spp 25 z's above 4.23
        // for the scalar steps and 29 for the lane shading, failing 25 and
        // 27 seeds of 300 (8–9%, the nominal rate of the two modes is 2%);
        // at 1024 spp 6 and 8, failing 6 and 8 seeds (2.0%, 2.7%), mean z²
        // 1.002 and 1.004. 4× the samples halve the skew of a mean, and
        // double a bias's z.
        let r = render(&Tracer::new(&s, &p, cfg), &cam, 1024, false);
        // 144 pixels × 3 bounces (1..=3) compared; Šidák threshold at α = 0.01.
        let z_crit = sidak_z(0.01, 144 * 3);
        for k in 1..=3usize {
            let exact = albedo.powi(k as i32);
            for (px, (m, se)) in r.bounce[k].data.iter().zip(&r.stderr[k].data).enumerate() {
                let z = (m[0] as f64 - exact) / se[0] as f64;
                assert!(
                    z.abs() <= z_crit,
                    "{mode:?} bounce {k} pixel {px}: {} vs {exact} (z = {z:.2}, z* = {z_crit:.2})",
                    m[0]
                );
            }
        }
        // Bounce 0 sees the walls' emission, exactly 1.
        assert!(r.bounce[0].data.iter().all(|v| (v[0] - 1.0).abs() < 1e-6));
    }
}

/// The Cornell box at ~200 patches with its operator terms (shared by tests).
fn cornell() -> &'static Fixture {
    static C: OnceLock<Fixture> = OnceLock::new();
    C.get_or_init(|| {
        let s = load_scene("cornell", &[], false).expect("cornell");
        let mut cfg = OperatorConfig::default();
        // The crosscheck command's setting: visibility accurate beyond the tracer's error.
        cfg.visibility.rays = 4096;
        let prep =
            prepare(&s, Discretisation::Count(200), &cfg, Solver::Neumann, false).expect("prepare");
        let terms = bounce_terms(&prep.op, &prep.le, 5);
        (s, prep, terms)
    })
}

/// The discrete verdict over bounces 0..=5 at the default settings.
fn discrete_verdict(
    terms: &[Vec<Rgb>],
    mc: &neumann::trace::probe::ProbeResult,
) -> CrossCheckReport {
    cross_check(
        terms,
        None,
        mc,
        Mode::Discrete,
        &VerdictConfig::default(),
        &[0, 1, 2, 3, 4, 5],
    )
}

fn cornell_check(cfg: TraceConfig, terms: &[Vec<Rgb>]) -> CrossCheckReport {
    let (s, prep, _) = cornell();
    let mc = probe_patches(&Tracer::new(s, &prep.patches, cfg), 32000, false);
    discrete_verdict(terms, &mc)
}

#[test]
fn cornell_discrete_crosscheck_passes_for_bounces_0_to_5() {
    let (_, _, terms) = cornell();
    let cfg = TraceConfig {
        mode: Mode::Discrete,
        max_bounces: 5,
        seed: 1,
        ..Default::default()
    };
    let r = cornell_check(cfg, terms);
    assert!(
        r.pass,
        "{:#?} (see {})",
        r.bounces,
        save_artifact("cornell_discrete", &r)
    );
}

#[test]
fn error_bars_are_calibrated_over_many_seeds() {
    // Furnace (exact answer), 24 patches × bounces 1..=4, 25 seeds: 2400
    // independent z-scores (grey: one per patch). Under correct error bars
    // P(|z| > 3) = 0.27%, so the count is ≈ Poisson(6.5); [1, 18] holds with
    // probability > 99.9%. The mean of z² must be 1 within 0.15: its
    // standard deviation is √(2/2400) ≈ 0.03 for normal z, but the per-path
    // contributions are skewed, and a standard error estimated from the same
    // samples inflates E[z²] at finite n (measured 1.107 at 2000 samples per
    // patch, empirical, 2026-12-12); too-narrow error bars would give ≥ 1.3.
    let albedo = 0.7;
    let (s, p) = furnace(albedo);
    let terms = furnace_terms(albedo, p.len(), 4);
    let (mut above, mut n, mut sum_z2) = (0usize, 0usize, 0.0);
    for seed in 0..25u64 {
        let cfg = TraceConfig {
            mode: Mode::Discrete,
            max_bounces: 4,
            seed,
            ..Default::default()
        };
        let mc = probe_patches(&Tracer::new(&s, &p, cfg), 4000, false);
        for i in 0..p.len() {
            for (k, term) in terms.iter().enumerate().skip(1) {
                let z = (mc.mean[i][k][0] - term[i][0]) / mc.stderr[i][k][0];
                n += 1;
                sum_z2 += z * z;
                if z.abs() > 3.0 {
                    above += 1;
                }
            }
        }
    }
    let frac = above as f64 / n as f64;
    assert!(
        (1..=18).contains(&above),
        "{above} of {n} |z| > 3 ({:.3}%, expected 0.27%)",
        100.0 * frac
    );
    let mean_z2 = sum_z2 / n as f64;
    assert!((mean_z2 - 1.0).abs() < 0.15, "mean z² = {mean_z2}");
}

#[test]
fn render_is_bit_identical_with_one_and_two_threads() {
    let (s, prep, _) = cornell();
    let mut cam = s.camera.clone().expect("camera");
    cam.resolution = [24, 24];
    let cfg = TraceConfig {
        seed: 3,
        ..Default::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| render(&Tracer::new(s, &prep.patches, cfg), &cam, 16, false))
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.total.data, b.total.data);
    for k in 0..a.bounce.len() {
        assert_eq!(a.bounce[k].data, b.bounce[k].data, "bounce {k}");
    }
    // And the bins sum to the total (to f32 rounding of the per-bin means).
    for (px, t) in a.total.data.iter().enumerate() {
        let sum: f32 = a.bounce.iter().map(|img| img.data[px][0]).sum();
        assert!(
            (sum - t[0]).abs() <= 1e-4 * t[0].max(1.0),
            "pixel {px}: {sum} vs {}",
            t[0]
        );
    }
}

/// The Cornell box with a second, dimmer light just in front of the red
/// wall, facing into the room. (Not behind the tall box: a small light in
/// that cavity makes the per-path contributions so skewed — rare paths
/// carry 10⁴ times the mean — that 32000 paths give negative z outliers;
/// measured 2026-12-12.)
#[cfg(feature = "faults")]
fn two_lights() -> &'static Fixture {
    static C: OnceLock<Fixture> = OnceLock::new();
    C.get_or_init(|| {
        let mut s = load_scene("cornell", &[], false).expect("cornell");
        s.materials.push(neumann::scene::Material {
            name: "lamp2".into(),
            albedo: Rgb([0.5; 3]),
            emission: Rgb([2.0, 3.0, 4.0]),
            bsdf: None,
        });
        s.surfaces.push(neumann::scene::Surface {
            name: "lamp2".into(),
            shape: neumann::scene::Shape::Quad {
                origin: glam::DVec3::new(-0.99, 0.1, -0.2),
                u: glam::DVec3::new(0.0, 0.3, 0.0),
                v: glam::DVec3::new(0.0, 0.0, 0.3),
            },
            material: neumann::scene::MaterialId(s.materials.len() as u32 - 1),
        });
        s.validate(false).expect("valid");
        let mut op_cfg = OperatorConfig::default();
        op_cfg.visibility.rays = 4096;
        let prep = prepare(
            &s,
            Discretisation::Count(200),
            &op_cfg,
            Solver::Neumann,
            false,
        )
        .expect("prepare");
        let terms = bounce_terms(&prep.op, &prep.le, 5);
        (s, prep, terms)
    })
}

/// Planted faults: each must fail the Cornell discrete cross-check at the
/// default sample count. Built only with `--features faults`.
#[cfg(feature = "faults")]
mod power {
    use super::*;
    use neumann::trace::Fault;

    fn faulty(fault: Fault) -> CrossCheckReport {
        let (_, _, terms) = cornell();
        let cfg = TraceConfig {
            mode: Mode::Discrete,
            max_bounces: 5,
            seed: 1,
            fault: Some(fault),
            ..Default::default()
        };
        cornell_check(cfg, terms)
    }

    #[test]
    fn crosscheck_catches_a_wrong_direction_pdf() {
        assert!(!faulty(Fault::WrongPdf).pass);
    }

    #[test]
    fn crosscheck_catches_roulette_without_reweighting() {
        assert!(!faulty(Fault::RouletteNoReweight).pass);
    }

    #[test]
    fn crosscheck_catches_a_light_choice_without_its_pdf() {
        // The choice of a light only matters with several lights: the
        // Cornell box plus a second, dimmer light on the back wall.
        let (s, prep, terms) = two_lights();
        let check = |fault| {
            let cfg = TraceConfig {
                mode: Mode::Discrete,
                max_bounces: 5,
                seed: 1,
                fault,
                ..Default::default()
            };
            let mc = probe_patches(&Tracer::new(s, &prep.patches, cfg), 32000, false);
            discrete_verdict(terms, &mc)
        };
        let good = check(None);
        assert!(
            good.pass,
            "the two-light scene itself must pass: {:#?} (see {})",
            good.bounces,
            save_artifact("two_lights", &good)
        );
        assert!(!check(Some(Fault::LightChoiceNoPdf)).pass);
    }

    #[test]
    fn crosscheck_catches_form_factors_scaled_by_1_02() {
        let (s, prep, _) = cornell();
        let mut op = prep.op.clone();
        op.scale_transport(1.02);
        let terms = bounce_terms(&op, &prep.le, 5);
        let cfg = TraceConfig {
            mode: Mode::Discrete,
            max_bounces: 5,
            seed: 1,
            ..Default::default()
        };
        let mc = probe_patches(&Tracer::new(s, &prep.patches, cfg), 32000, false);
        assert!(
            !cross_check(
                &terms,
                None,
                &mc,
                Mode::Discrete,
                &VerdictConfig::default(),
                &[0, 1, 2, 3, 4, 5]
            )
            .pass
        );
    }
}

/// A closed cube of albedo 0.5 lit only by a point light at its centre.
const POINT_CUBE: &str = r#"
[materials.wall]
albedo = [0.5, 0.5, 0.5]
[[box]]
material = "wall"
size = [2.0, 2.0, 2.0]
[[point_light]]
position = [0.0, 0.0, 0.0]
intensity = [1.0, 2.0, 3.0]
"#;

/// The cube's walls face inward: flip the box's outward quads.
fn point_cube() -> Scene {
    let mut s = neumann::scene::file::parse_scene(POINT_CUBE, "point_cube.toml").expect("parse");
    for surf in &mut s.surfaces {
        if let neumann::scene::Shape::Quad { origin, u, v } = surf.shape {
            surf.shape = neumann::scene::Shape::Quad { origin, u: v, v: u };
        }
    }
    s.validate(false).expect("valid");
    s
}

/// The point-light cube and its operator at 54 patches.
fn point_cube_prepared() -> (Scene, neumann::run::Prepared) {
    let s = point_cube();
    let prep = prepare(
        &s,
        Discretisation::Count(54),
        &OperatorConfig::default(),
        Solver::Neumann,
        false,
    )
    .expect("prepare");
    (s, prep)
}

#[test]
fn point_light_direct_term_is_exact_in_a_closed_cube() {
    // Each wall subtends 4π/6 from the centre: E₁ = (ρ/π)·I·(2π/3)/A with
    // A = 4 per wall, i.e. I/12 for ρ = 0.5, averaged over the wall's patches
    // (area-weighted). The solid angle is closed-form, so 1e-12 relative.
    let (s, prep) = point_cube_prepared();
    for (k, surf) in s.surfaces.iter().enumerate() {
        let range = prep.patches.of_surface(neumann::scene::SurfaceId(k as u32));
        let area: f64 = range.clone().map(|i| prep.patches.patches[i].area).sum();
        for c in 0..3 {
            let e: f64 = range
                .clone()
                .map(|i| prep.direct[i][c] * prep.patches.patches[i].area)
                .sum::<f64>()
                / area;
            let exact = (c + 1) as f64 / 12.0;
            assert!(
                (e - exact).abs() < 1e-12 * exact,
                "{}: {e} vs {exact}",
                surf.name
            );
        }
    }
}

#[test]
fn point_light_probe_matches_the_operator_in_both_modes() {
    // Bounce 1 from a delta light is exact in both modes (constant albedo);
    // the discrete mode matches every bounce.
    let (s, prep) = point_cube_prepared();
    let terms = bounce_terms_with_direct(&prep.op, &prep.le, &prep.direct, 4);
    for (mode, checked) in [
        (Mode::Discrete, vec![0, 1, 2, 3, 4]),
        (Mode::Continuous, vec![0, 1]),
    ] {
        let cfg = TraceConfig {
            mode,
            max_bounces: 4,
            seed: 2,
            ..Default::default()
        };
        let mc = probe_patches(&Tracer::new(&s, &prep.patches, cfg), 8000, false);
        let r = cross_check(&terms, None, &mc, mode, &VerdictConfig::default(), &checked);
        assert!(r.pass, "{mode:?}: {:#?}", r.bounces);
    }
}

#[test]
fn brdf_sampling_alone_never_finds_a_point_light() {
    // A delta light has zero solid angle: cosine sampling without light
    // sampling must give exactly 0 at every bounce (the failure the
    // stability experiment shows), while MIS finds it.
    let s = point_cube();
    let p = discretise(&s, Discretisation::Count(6)).expect("patches");
    let cfg = TraceConfig {
        strategy: neumann::trace::DirectStrategy::Cosine,
        max_bounces: 3,
        ..Default::default()
    };
    let mc = probe_patches(&Tracer::new(&s, &p, cfg), 2000, false);
    assert!(mc
        .mean
        .iter()
        .all(|m| m.iter().all(|b| *b == Rgb::splat(0.0))));
    let cfg = TraceConfig {
        max_bounces: 3,
        ..Default::default()
    };
    let mc = probe_patches(&Tracer::new(&s, &p, cfg), 2000, false);
    assert!(mc.mean.iter().all(|m| m[1][0] > 0.0));
}

#[test]
fn point_light_with_occluders_passes_the_cornell_discrete_crosscheck() {
    // A point light whose shadows of the two boxes cross many patches: the
    // partly lit patches' E₁ comes from the sampled shaft, which must be
    // accurate beyond the tracer's error.
    let mut s = load_scene("cornell", &[], false).expect("cornell");
    s.point_lights.push(neumann::scene::PointLight {
        position: glam::DVec3::new(0.3, 0.5, 0.2),
        intensity: Rgb([1.0, 2.0, 3.0]),
    });
    let mut op_cfg = OperatorConfig::default();
    op_cfg.visibility.rays = 4096;
    let prep = prepare(
        &s,
        Discretisation::Count(200),
        &op_cfg,
        Solver::Neumann,
        false,
    )
    .expect("prepare");
    let terms = bounce_terms_with_direct(&prep.op, &prep.le, &prep.direct, 5);
    let cfg = TraceConfig {
        mode: Mode::Discrete,
        max_bounces: 5,
        seed: 1,
        ..Default::default()
    };
    let mc = probe_patches(&Tracer::new(&s, &prep.patches, cfg), 32000, false);
    let r = cross_check(
        &terms,
        None,
        &mc,
        Mode::Discrete,
        &VerdictConfig::default(),
        &[0, 1, 2, 3, 4, 5],
    );
    assert!(
        r.pass,
        "{:#?} (see {})",
        r.bounces,
        save_artifact("cornell_point_light", &r)
    );
}

/// The wavefront integrator (the default of `render`) against the scalar
/// one where no vertex is shaded over lanes (an environment, several light
/// samples, every light in turn: `trace::lanes` does not apply): every
/// sample has its own random stream and every batched ray query returns the
/// scalar query's hit, so the images must be equal bit for bit — in both
/// modes, every strategy, with a planted fault, at a square spp
/// (stratified) and at one that leaves a partial batch.
#[test]
fn wavefront_render_equals_the_scalar_render_bit_for_bit_outside_the_lanes() {
    use neumann::trace::render::{render_with, Integrator};
    use neumann::trace::DirectStrategy;
    let env = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/env_sun.toml");
    let mut cases: Vec<(&str, TraceConfig, usize)> = Vec::new();
    for (strategy, _) in DirectStrategy::ALL {
        for mode in [Mode::Continuous, Mode::Discrete] {
            let cfg = TraceConfig {
                strategy,
                mode,
                seed: 5,
                light_samples: 2,
                ..Default::default()
            };
            cases.push(("cornell", cfg, 16));
        }
    }
    let plain = TraceConfig {
        seed: 7,
        ..Default::default()
    };
    let all = TraceConfig {
        all_lights: true,
        ..plain
    };
    cases.push(("cornell", all, 5));
    cases.push(("cornell-glossy", all, 9));
    cases.push((env, plain, 4));
    #[cfg(feature = "faults")]
    cases.push((
        "cornell",
        TraceConfig {
            fault: Some(neumann::trace::Fault::WrongPdf),
            ..all
        },
        4,
    ));
    for (name, cfg, spp) in cases {
        let s = load_scene(name, &[], false).expect("scene");
        let p = discretise(&s, Discretisation::Count(200)).expect("patches");
        let mut cam = s.camera.clone().expect("camera");
        cam.resolution = [20, 12];
        let tracer = Tracer::new(&s, &p, cfg);
        let a = render_with(&tracer, &cam, spp, Integrator::Scalar, false);
        let b = render_with(&tracer, &cam, spp, Integrator::Wavefront, false);
        let what = format!("{name} {} {} spp {spp}", cfg.strategy, cfg.mode);
        assert!(a.total.data.iter().any(|t| t[0] > 0.0), "{what}: black");
        assert_eq!(a.rays, b.rays, "{what}: rays");
        assert_eq!(a.total.data, b.total.data, "{what}: total");
        assert_eq!(a.stderr_total.data, b.stderr_total.data, "{what}");
        for k in 0..a.bounce.len() {
            assert_eq!(a.bounce[k].data, b.bounce[k].data, "{what}: bounce {k}");
            assert_eq!(a.stderr[k].data, b.stderr[k].data, "{what}: bounce {k}");
        }
    }
}

/// The lane shading (f32, `trace::lanes`) against the scalar f64 steps, in
/// distribution: per bounce k = 0..=5 and per quadrant of the image, the
/// mean over the quadrant's pixels of each integrator's image with its
/// standard error sqrt(Σ se²)/n (the pixels are independent: every sample
/// has its own stream), z = (lanes − scalar)/sqrt(se_l² + se_s²), the two
/// renders from different seeds so that they are independent. Every
/// strategy in continuous mode, the discrete chain, the glossy box (its
/// diffuse walls, plastic floor and rough gold in lanes, its mirror and
/// glass vertices in the delta pass's f64 lanes), the glossy box with every diffuse wall made
/// plastic (the lanes' coating: Fresnel factors, lobe choice, the specular
/// lobe's mirror ray; a uniform-hemisphere case keeps plastic scalar
/// beside the lanes' uniform walls), the Cornell box with every wall a GGX
/// rough conductor (the rough pass: its MIS, visible-normal sample and
/// Fresnel; under Mis and under Cosine, where it has no light sample) and
/// a planted fault (the lanes must carry it: WrongPdf's bias is the same
/// on both sides). Per case 6 bounces × 4 quadrants × 3 channels = 72
/// z's, 11 cases: |z| ≤ 4.5 (two-sided p 6.8e-6 each, a family-wise false
/// alarm below 0.6% for 792 z's by Bonferroni) and the mean z² per case
/// within 1 ± 0.6 (72 correlated χ²₁'s: the three channels share their
/// paths, so about 24 independent, sd √(2/24) = 0.29; ±0.6 is 2 sd).
/// The f32 rounding moves each sample by about 1e-6 relative, far below
/// one standard error here (256 spp: about 0.5% of a quadrant's bounce-k
/// mean), so a lane bug of a few percent (a pdf, a MIS weight, a cosine)
/// fails it. Measured power: the plastic lanes without the coating's
/// transmission 1 − F(θo) on their sampled direction (a 4–10% bias from
/// bounce 2 on) fail it (plastic walls: mean z² 2.17, 1.78 at 64 spp);
/// rough lanes whose sampled weight drops G₁(wo, m) fail the rough-walls
/// case in 20 of 20 seed pairs (mean z² 9.7); a MIS weight that forgets
/// plastic's lobe probability 1 − P_spec or GGX's G₁(wi, h) in its pdf (a
/// bias below 1%, in the direct light only) passes unseen (0 of 20 pairs
/// for the latter) — the lane-by-lane comparison with the f64 BSDF in
/// `trace::lanes`' unit tests catches that one, as it catches a glass
/// lane without the radiance factor η_ti² (which cancels on the way in and
/// out of the glossy box's closed glass block, so an image test sees
/// little of it). The mean z² is measured over 150 other seed pairs for
/// the glossy box with its mirror and glass in lanes (seeds 1000–1299:
/// mean 0.81, max 1.48, none outside 1 ± 0.6, max |z| 3.14; 300 pairs
/// with them scalar gave mean 0.82, max 1.48) and 30 for the rough walls
/// (mean 0.81, max 1.12); the glossy box's fixed pair here gives 1.14.
/// Over the whole 64×64 image at 512 spp × 3 seeds the plastic-walls case
/// gives mean z 0.14, mean z² 0.52 over 54 bounce-channel means; the
/// rough walls (α 0.3, 9 bounces × 3 channels, 12 seed pairs at 512 spp,
/// two independent runs) mean z −0.20 and +0.10, mean z² 1.03 and 1.00
/// over 324 each.
#[test]
fn lane_shading_agrees_with_the_scalar_steps_in_distribution() {
    use neumann::bsdf::microfacet::{Microfacet, MicrofacetType};
    use neumann::bsdf::{Bsdf, Plastic, RoughConductor};
    use neumann::radiance::Rgb;
    use neumann::trace::render::{render_with, Integrator, RenderResult};
    use neumann::trace::DirectStrategy;
    /// What the diffuse walls become: kept, smooth plastic, or a rough
    /// conductor (GGX α = 0.3, gold's η + ik, the wall's colour as its
    /// specular reflectance).
    #[derive(Clone, Copy, PartialEq, Debug)]
    enum Walls {
        Diffuse,
        Plastic,
        Rough,
    }
    // (scene, the diffuse walls, the tracer's settings)
    let mut cases: Vec<(&str, Walls, TraceConfig)> = Vec::new();
    for (strategy, _) in DirectStrategy::ALL {
        cases.push((
            "cornell",
            Walls::Diffuse,
            TraceConfig {
                strategy,
                ..Default::default()
            },
        ));
    }
    cases.push((
        "cornell",
        Walls::Diffuse,
        TraceConfig {
            mode: Mode::Discrete,
            ..Default::default()
        },
    ));
    cases.push(("cornell-glossy", Walls::Diffuse, TraceConfig::default()));
    cases.push(("cornell-glossy", Walls::Plastic, TraceConfig::default()));
    cases.push((
        "cornell-glossy",
        Walls::Plastic,
        TraceConfig {
            strategy: DirectStrategy::UniformHemisphere,
            ..Default::default()
        },
    ));
    #[cfg(feature = "faults")]
    cases.push((
        "cornell",
        Walls::Diffuse,
        TraceConfig {
            fault: Some(neumann::trace::Fault::WrongPdf),
            ..Default::default()
        },
    ));
    let quadrant_means = |r: &RenderResult, k: usize| {
        let (w, h) = (r.bounce[k].width as usize, r.bounce[k].height as usize);
        let mut out = vec![([0.0f64; 3], [0.0f64; 3], 0usize); 4];
        for y in 0..h {
            for x in 0..w {
                let q = (2 * y / h) * 2 + 2 * x / w;
                let (m, v, n) = &mut out[q];
                for c in 0..3 {
                    m[c] += r.bounce[k].data[y * w + x][c] as f64;
                    v[c] += (r.stderr[k].data[y * w + x][c] as f64).powi(2);
                }
                *n += 1;
            }
        }
        out.into_iter()
            .map(|(m, v, n)| (m.map(|a| a / n as f64), v.map(|a| a.sqrt() / n as f64)))
            .collect::<Vec<_>>()
    };
    cases.push(("cornell", Walls::Rough, TraceConfig::default()));
    cases.push((
        "cornell",
        Walls::Rough,
        TraceConfig {
            strategy: DirectStrategy::Cosine,
            ..Default::default()
        },
    ));
    let mut worst = 0.0f64;
    for (name, walls, cfg) in cases {
        let mut s = load_scene(name, &[], false).expect("scene");
        for m in s.materials.iter_mut() {
            if m.bsdf.is_some() || !m.emission.is_black() {
                continue;
            }
            m.bsdf = match walls {
                Walls::Diffuse => None,
                Walls::Plastic => Some(Bsdf::Plastic(Plastic {
                    diffuse_reflectance: m.albedo,
                    ..Plastic::default()
                })),
                Walls::Rough => Some(Bsdf::RoughConductor(RoughConductor {
                    distribution: Microfacet::new(MicrofacetType::Ggx, 0.3, true),
                    eta: Rgb::new(0.143119, 0.374957, 1.44248),
                    k: Rgb::new(3.98316, 2.38572, 1.60322),
                    specular_reflectance: m.albedo,
                })),
            };
        }
        let p = discretise(&s, Discretisation::Count(200)).expect("patches");
        let mut cam = s.camera.clone().expect("camera");
        cam.resolution = [32, 24];
        let scalar = Tracer::new(&s, &p, TraceConfig { seed: 21, ..cfg });
        let lanes = Tracer::new(&s, &p, TraceConfig { seed: 22, ..cfg });
        let a = render_with(&scalar, &cam, 256, Integrator::Scalar, false);
        let b = render_with(&lanes, &cam, 256, Integrator::Wavefront, false);
        let what = format!("{name} ({walls:?} walls) {} {}", cfg.strategy, cfg.mode);
        let (mut sum_z2, mut count) = (0.0, 0);
        for k in 0..=5 {
            for (qa, qb) in quadrant_means(&a, k).iter().zip(quadrant_means(&b, k)) {
                for c in 0..3 {
                    let se = (qa.1[c].powi(2) + qb.1[c].powi(2)).sqrt();
                    if se == 0.0 {
                        assert_eq!(qa.0[c], qb.0[c], "{what}: bounce {k} without noise");
                        continue;
                    }
                    let z = (qb.0[c] - qa.0[c]) / se;
                    assert!(
                        z.abs() <= 4.5,
                        "{what}: bounce {k} channel {c}: lanes {} scalar {} (z = {z:.2})",
                        qb.0[c],
                        qa.0[c]
                    );
                    worst = worst.max(z.abs());
                    sum_z2 += z * z;
                    count += 1;
                }
            }
        }
        let mean_z2 = sum_z2 / count as f64;
        eprintln!("{what}: mean z² {mean_z2:.3} over {count}, max |z| so far {worst:.2}");
        assert!((mean_z2 - 1.0).abs() < 0.6, "{what}: mean z² = {mean_z2}");
    }
}
