//! The environment light in the path tracer (issue 9's environment tests):
//! an unoccluded upward plate under a constant sky reflects exactly ρL at
//! bounce 1, a closed scene ignores the sky, and the importance-sampled
//! map (MIS) converges to the same answer as BRDF sampling alone.

use neumann::environment::{write_sun_sky_map, SunSky};
use neumann::patches::{discretise, Discretisation};
use neumann::radiance::Rgb;
use neumann::scene::file::parse_scene;
use neumann::trace::probe::probe_patches;
use neumann::trace::{DirectStrategy, Mode, TraceConfig, Tracer};

/// One upward unit plate (front +y), albedo 0.5, under `environment`.
fn plate_under(environment: &str, extra: &str) -> String {
    format!(
        r#"
[materials.grey]
albedo = [0.5, 0.5, 0.5]
[[quad]]
material = "grey"
origin = [-0.5, 0.0, 0.5]
u = [1.0, 0.0, 0.0]
v = [0.0, 0.0, -1.0]
{extra}
[environment]
{environment}
"#
    )
}

fn trace_cfg(strategy: DirectStrategy, seed: u64) -> TraceConfig {
    TraceConfig {
        mode: Mode::Continuous,
        max_bounces: 3,
        strategy,
        seed,
        ..TraceConfig::default()
    }
}

/// Nothing above the plate: every cosine-sampled ray escapes and returns
/// ρ·L (the cosine pdf cancels the BRDF's cos/π), so with BRDF sampling
/// alone L₁ = ρL with zero variance; with MIS (a uniform-sphere light
/// sample, half of it below the horizon) the mean is ρL within 4 standard
/// errors (a 6e-5 two-sided false-alarm rate per channel under normality;
/// 4000 paths per patch make the mean of these bounded contributions
/// normal to far better than that).
#[test]
fn upward_plate_under_a_constant_sky_reflects_rho_l_exactly() {
    let scene = parse_scene(&plate_under("radiance = [1.0, 2.0, 3.0]", ""), "plate.toml").unwrap();
    let patches = discretise(&scene, Discretisation::Count(4)).unwrap();
    let expect = Rgb::new(0.5, 1.0, 1.5);
    let cos = probe_patches(
        &Tracer::new(&scene, &patches, trace_cfg(DirectStrategy::Cosine, 1)),
        500,
        false,
    );
    for (i, bins) in cos.mean.iter().enumerate() {
        for c in 0..3 {
            assert!(
                (bins[1][c] - expect[c]).abs() < 1e-12,
                "patch {i} channel {c}: L₁ = {} ≠ ρL = {}",
                bins[1][c],
                expect[c]
            );
            assert_eq!(bins[2][c], 0.0, "nothing to bounce off: L₂ = 0");
        }
    }
    let mis = probe_patches(
        &Tracer::new(&scene, &patches, trace_cfg(DirectStrategy::Mis, 2)),
        4000,
        false,
    );
    for (i, (m, se)) in mis.mean.iter().zip(&mis.stderr).enumerate() {
        for c in 0..3 {
            let z = (m[1][c] - expect[c]) / se[1][c];
            assert!(
                z.abs() < 4.0,
                "patch {i} channel {c}: MIS L₁ = {} ± {} (z = {z:.2})",
                m[1][c],
                se[1][c]
            );
        }
    }
}

/// The closed furnace with a sky: no ray escapes, so with BRDF sampling
/// the paths (same streams) are bit-identical to the sky-less furnace; with
/// MIS every environment light sample is occluded, but the samples draw
/// from the stream, so the paths differ: L_k is checked against ρᵏ within 4
/// standard errors (plus rounding where the variance is zero).
#[test]
fn a_closed_scene_ignores_the_sky() {
    use neumann::scene::builtin::furnace;
    let mut with_sky = furnace(0.5, 1.0);
    with_sky.environment = Some(neumann::environment::Environment::Constant {
        radiance: Rgb::new(5.0, 7.0, 9.0),
    });
    let without = furnace(0.5, 1.0);
    let p1 = discretise(&with_sky, Discretisation::Count(24)).unwrap();
    let p0 = discretise(&without, Discretisation::Count(24)).unwrap();
    let cfg = trace_cfg(DirectStrategy::Cosine, 3);
    let a = probe_patches(&Tracer::new(&with_sky, &p1, cfg), 300, false);
    let b = probe_patches(&Tracer::new(&without, &p0, cfg), 300, false);
    assert_eq!(a.mean, b.mean, "BRDF sampling: the sky changes nothing");
    let m = probe_patches(
        &Tracer::new(&with_sky, &p1, trace_cfg(DirectStrategy::Mis, 4)),
        2000,
        false,
    );
    for (i, (mean, se)) in m.mean.iter().zip(&m.stderr).enumerate() {
        for k in 0..=3 {
            let expect = 0.5f64.powi(k as i32);
            for c in 0..3 {
                let d = mean[k][c] - expect;
                assert!(
                    d.abs() <= 4.0 * se[k][c] + 1e-12,
                    "patch {i} k = {k}: {} vs ρᵏ = {expect} (± {})",
                    mean[k][c],
                    se[k][c]
                );
            }
        }
    }
}

/// A sun-and-sky map over a plate with a box on it: MIS (the map's
/// importance sampling against cosine sampling) and cosine sampling alone
/// estimate the same area-weighted mean of L₁ and of L₂ over the patches:
/// |z| of each of the 6 differences ≤ 4 (under normality a 4e-4 rate for
/// the test; the patch average of 40 × 10000 paths tames the heavy tail of
/// cosine-sampled rays that hit the sun, which makes single patches' means
/// skewed), and MIS has the lower variance at bounce 1.
#[test]
fn importance_sampled_map_agrees_with_brdf_sampling() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("sky.exr");
    let sun = SunSky {
        sun_dir: glam::DVec3::new(0.4, 0.8, 0.3).normalize(),
        sun_half_angle: 4f64.to_radians(),
        sun_radiance: Rgb::new(300.0, 280.0, 250.0),
        zenith: Rgb::new(0.2, 0.35, 0.8),
        horizon: Rgb::new(0.7, 0.75, 0.8),
        ground: Rgb::ZERO,
    };
    write_sun_sky_map(&map, 128, 64, &sun).unwrap();
    let text = plate_under(
        "map = \"sky.exr\"",
        r#"
[materials.white]
albedo = [0.8, 0.8, 0.8]
[[box]]
material = "white"
center = [0.1, 0.15, 0.0]
size = [0.3, 0.3, 0.3]
"#,
    );
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, text).unwrap();
    let scene = neumann::scene::file::read_scene_file(&path).unwrap();
    let patches = discretise(&scene, Discretisation::Count(40)).unwrap();
    let n = 10000;
    let mis = probe_patches(
        &Tracer::new(&scene, &patches, trace_cfg(DirectStrategy::Mis, 5)),
        n,
        false,
    );
    let cos = probe_patches(
        &Tracer::new(&scene, &patches, trace_cfg(DirectStrategy::Cosine, 6)),
        n,
        false,
    );
    let area: Vec<f64> = patches.patches.iter().map(|p| p.area).collect();
    let total: f64 = area.iter().sum();
    // Area-weighted mean over patches and its standard error (patches independent).
    let mean_se = |r: &neumann::trace::probe::ProbeResult, k: usize, c: usize| {
        let m: f64 = (0..area.len())
            .map(|i| area[i] * r.mean[i][k][c])
            .sum::<f64>()
            / total;
        let v: f64 = (0..area.len())
            .map(|i| (area[i] * r.stderr[i][k][c]).powi(2))
            .sum::<f64>();
        (m, v.sqrt() / total)
    };
    for k in 1..=2 {
        for c in 0..3 {
            let ((a, sa), (b, sb)) = (mean_se(&mis, k, c), mean_se(&cos, k, c));
            let z = (a - b) / (sa * sa + sb * sb).sqrt();
            assert!(
                z.abs() <= 4.0,
                "k = {k} c = {c}: MIS {a} ± {sa}, cosine {b} ± {sb} (z = {z:.2})"
            );
            if k == 1 {
                assert!(
                    sa < sb,
                    "k = 1 c = {c}: importance sampling should lower the error: {sa:e} vs {sb:e}"
                );
            }
        }
    }
}
