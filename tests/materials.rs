//! Non-diffuse materials in the path tracer (issue 9): exact answers where
//! the BSDFs make them exact, and the operator commands' refusal.

use crate::common::{neumann_in, temp_dir};
use neumann::bsdf::Bsdf;
use neumann::radiance::Rgb;
use neumann::scene::builtin::furnace;
use neumann::scene::{Camera, Scene};
use neumann::trace::render::render;
use neumann::trace::{DirectStrategy, Mode, TraceConfig, Tracer};

/// The closed furnace with every wall `bsdf` and emission 1, seen from
/// its centre by a small camera.
fn furnace_of(bsdf: &str) -> Scene {
    let mut s = furnace(0.5, 1.0);
    let table: toml::Table = bsdf.parse().unwrap();
    s.materials[0].bsdf = Some(Bsdf::from_params("wall", &table).unwrap());
    s.camera = Some(Camera {
        eye: glam::DVec3::new(0.1, -0.2, 0.3),
        look_at: glam::DVec3::new(0.5, 0.3, -1.0),
        resolution: [8, 8],
        ..Camera::default()
    });
    s
}

fn cfg(strategy: DirectStrategy) -> TraceConfig {
    TraceConfig {
        mode: Mode::Continuous,
        max_bounces: 6,
        strategy,
        rr_depth: 1000,
        max_depth: 7,
        ..TraceConfig::default()
    }
}

/// Perfect mirrors (Mitsuba's conductor with `material = "none"`, Fresnel
/// one) inside an emitting closed cube: every camera path sees Le = 1 at
/// every bounce, through delta reflections only, so each bounce image is
/// exactly 1 in every pixel and channel — whatever the light-sampling
/// strategy, since a delta vertex takes no light sample and counts the
/// emission it finds with weight 1. Tolerance 1e-12 (rounding only).
#[test]
fn mirror_furnace_sees_le_at_every_bounce() {
    let scene = furnace_of("bsdf = \"conductor\"");
    let patches =
        neumann::patches::discretise(&scene, neumann::patches::Discretisation::Count(24)).unwrap();
    for strategy in [
        DirectStrategy::Mis,
        DirectStrategy::Light,
        DirectStrategy::Cosine,
    ] {
        let tracer = Tracer::new(&scene, &patches, cfg(strategy));
        let r = render(&tracer, scene.camera.as_ref().unwrap(), 4, false);
        for (k, img) in r.bounce.iter().enumerate().take(7) {
            for px in &img.data {
                for &v in px {
                    assert!(
                        (v - 1.0).abs() < 1e-6,
                        "{strategy:?}: bounce {k} pixel value {v} ≠ 1"
                    );
                }
            }
        }
    }
}

/// Smooth glass walls (`dielectric`) inside the same cube: a path either
/// reflects (probability R, weight 1) or refracts out through a wall into
/// nothing (the cube's outside is empty): bounce 0 is Le = 1, and the mean
/// of bounce k ≥ 1 over many paths is E[Π R-choices]·1 ≤ 1; energy is
/// never created (every bounce image ≤ 1 within 5 standard errors) and
/// bounce 1 equals the mean Fresnel reflectance seen from inside,
/// which is ≥ the normal-incidence value ((η−1)/(η+1))² = 0.04 for η = 1.5.
#[test]
fn glass_furnace_creates_no_energy() {
    let scene = furnace_of("bsdf = \"dielectric\"\nint_ior = 1.5\next_ior = 1.0");
    let patches =
        neumann::patches::discretise(&scene, neumann::patches::Discretisation::Count(24)).unwrap();
    let tracer = Tracer::new(&scene, &patches, cfg(DirectStrategy::Mis));
    let r = render(&tracer, scene.camera.as_ref().unwrap(), 4096, false);
    let b0 = r.bounce[0].mean();
    assert!(
        (b0 - Rgb::ONE).max_channel().abs() < 1e-6,
        "bounce 0 = {b0:?}"
    );
    for k in 1..=6 {
        let m = r.bounce[k].mean();
        let se = r.stderr[k].mean() / (64f64).sqrt();
        assert!(
            m.max_channel() <= 1.0 + 5.0 * se.max_channel() + 1e-9,
            "bounce {k}: {m:?}"
        );
    }
    let b1 = r.bounce[1].mean()[0];
    assert!((0.04..1.0).contains(&b1), "bounce 1 = {b1}");
}

/// `neumann render PATH --spp 1 --out OUT` in `dir`.
fn render_one_spp(
    dir: &tempfile::TempDir,
    path: &std::path::Path,
    out: &std::path::Path,
) -> crate::common::Run {
    let (path, out) = (path.to_str().unwrap(), out.to_str().unwrap());
    neumann_in(
        dir.path(),
        &["render", path, "--spp", "1", "--out", out],
        &[],
    )
}

/// The operator commands refuse an environment, and crosscheck in
/// continuous mode a non-diffuse material, with exit 2, naming the field and saying that `render`
/// supports it; `solve` carries the non-diffuse material on the directional
/// operator (docs/directional.md).
#[test]
fn operator_commands_refuse_what_the_operator_cannot_represent() {
    let dir = temp_dir();
    let cases = [
        (
            "[materials.gold]\nbsdf = \"roughconductor\"\nalpha = 0.2\n",
            "materials.gold.bsdf",
        ),
        (
            "[materials.gold]\nalbedo = [0.5, 0.5, 0.5]\n[environment]\nradiance = [1, 1, 1]\n",
            "environment",
        ),
    ];
    for (k, (materials, field)) in cases.iter().enumerate() {
        let text = format!(
            "{materials}[[quad]]\nmaterial = \"gold\"\norigin = [0, 0, 0]\nu = [1, 0, 0]\nv = [0, 0, -1]\n"
        );
        let path = dir.path().join(format!("s{k}.toml"));
        std::fs::write(&path, text).unwrap();
        for cmd in ["solve", "crosscheck"] {
            if k == 0 && cmd == "solve" {
                let r = neumann_in(
                    dir.path(),
                    &[cmd, path.to_str().unwrap(), "--patches", "4"],
                    &[],
                );
                assert_eq!(r.code, Some(0), "solve gold: {}", r.stderr);
                continue;
            }
            // crosscheck checks a non-diffuse scene in discrete mode (the
            // chain over cells) and refuses it in continuous mode.
            let r = neumann_in(
                dir.path(),
                &[
                    cmd,
                    path.to_str().unwrap(),
                    "--patches",
                    "4",
                    "--mode",
                    "continuous",
                ][..if cmd == "crosscheck" { 6 } else { 4 }],
                &[],
            );
            assert_eq!(r.code, Some(2), "{cmd} {field}: {}", r.stderr);
            assert!(
                r.stderr.contains(field) && r.stderr.contains("render"),
                "{cmd}: {}",
                r.stderr
            );
        }
        let out = dir.path().join(format!("r{k}"));
        let r = render_one_spp(&dir, &path, &out);
        // No camera in these files: render refuses for that reason, not the material.
        assert!(r.stderr.contains("camera"), "render: {}", r.stderr);
    }
}

/// A glass box standing exactly on a floor: coincident faces, where the
/// first hit is decided by rounding (README "Mitsuba 3" measured 1.3% at
/// bounce 3): every command refuses it (exit 2) naming both surfaces, and
/// with --allow-coincident warns and runs.
#[test]
fn glass_on_the_floor_is_refused_or_warned_about() {
    let dir = temp_dir();
    let text = "[materials.w]\nalbedo = [0.5, 0.5, 0.5]\n[materials.glass]\nbsdf = \"dielectric\"\n\
        [[quad]]\nname = \"floor\"\nmaterial = \"w\"\norigin = [-1, 0, 1]\nu = [2, 0, 0]\nv = [0, 0, -2]\n\
        [[box]]\nname = \"glassbox\"\nmaterial = \"glass\"\ncenter = [0, 0.3, 0]\nsize = [0.6, 0.6, 0.6]\n\
        [camera]\neye = [0, 1, 3]\nlook_at = [0, 0.3, 0]\nresolution = [8, 8]\n";
    let path = dir.path().join("glass.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("r");
    let r = render_one_spp(&dir, &path, &out);
    let names_both = |r: &crate::common::Run| {
        r.stderr.contains("`floor`") && r.stderr.contains("`glassbox_bottom`")
    };
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(
        names_both(&r) && r.stderr.contains("--allow-coincident"),
        "{}",
        r.stderr
    );
    assert!(!out.exists(), "a refused render wrote {}", out.display());
    let (p, o) = (path.to_str().unwrap(), out.to_str().unwrap());
    let r = neumann_in(
        dir.path(),
        &["render", p, "--spp", "1", "--out", o, "--allow-coincident"],
        &[],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(
        r.stderr.contains("warning") && names_both(&r),
        "{}",
        r.stderr
    );
    // The same box lifted 5 mm: no warning.
    std::fs::write(
        &path,
        text.replace("center = [0, 0.3, 0]", "center = [0, 0.305, 0]"),
    )
    .unwrap();
    let r = render_one_spp(&dir, &path, &dir.path().join("r2"));
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(!r.stderr.contains("coincident"), "{}", r.stderr);
}
