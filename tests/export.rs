//! `neumann export` (Mitsuba 3 XML, pbrt-v4) and `crosscheck --images`
//! (the image protocol against the per-pixel reference). Issue 12.
//!
//! pbrt is not installed here, so the pbrt-v4 file is checked by parsing
//! its structure (every directive known, brackets and attribute blocks
//! balanced, typed parameters well formed, one shape per surface, one area
//! light per emitter, maxdepth K). Loading the Mitsuba export into Mitsuba
//! is scripts/test_export_mitsuba.py (skipped there without the package).

use crate::common::{neumann_in, read_json, temp_dir};
use neumann::camera::Image;
use neumann::export::{export_scene, pbrt::DIRECTIVES, ExportConfig, ExportFormat};
use neumann::radiance::Rgb;
use neumann::sampling::{Pcg32, RandomStream};
use neumann::scene::{builtin, load_scene};
use neumann::verify::images::{check_images, ImageCheckConfig, ImageSet};
use neumann::verify::pixel_reference::{PixelReference, PixelReferenceConfig};
use neumann::verify::Outcome;

/// A pbrt token: a word, a number, a quoted string, `[` or `]`.
fn pbrt_tokens(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in text.lines() {
        let line = match line.find('#') {
            // No quoted string of ours holds '#'.
            Some(i) => &line[..i],
            None => line,
        };
        let mut chars = line.chars().peekable();
        while let Some(&c) = chars.peek() {
            if c.is_whitespace() {
                chars.next();
            } else if c == '[' || c == ']' {
                out.push(c.to_string());
                chars.next();
            } else if c == '"' {
                chars.next();
                let mut s = String::from("\"");
                for c in chars.by_ref() {
                    s.push(c);
                    if c == '"' {
                        break;
                    }
                }
                assert!(
                    s.len() >= 2 && s.ends_with('"'),
                    "unterminated string in {line}"
                );
                out.push(s);
            } else {
                let mut s = String::new();
                while let Some(&c) = chars.peek() {
                    if c.is_whitespace() || c == '[' || c == ']' || c == '"' {
                        break;
                    }
                    s.push(c);
                    chars.next();
                }
                out.push(s);
            }
        }
    }
    out
}

/// Counts of each directive, checking the grammar on the way: a directive,
/// then (for most) a quoted type, then `"type name"` parameters each
/// followed by a bracketed list or one value.
fn pbrt_structure(text: &str) -> std::collections::BTreeMap<String, usize> {
    let tokens = pbrt_tokens(text);
    let mut counts = std::collections::BTreeMap::new();
    let mut depth = 0i32;
    let mut world = false;
    let mut i = 0;
    let types = [
        "integer", "float", "point3", "rgb", "string", "bool", "spectrum",
    ];
    while i < tokens.len() {
        let d = &tokens[i];
        assert!(DIRECTIVES.contains(&d.as_str()), "unknown directive `{d}`");
        *counts.entry(d.clone()).or_insert(0) += 1;
        i += 1;
        match d.as_str() {
            "Scale" => i += 3,
            "LookAt" => i += 9,
            "WorldBegin" => {
                assert!(!world, "two WorldBegin");
                world = true;
            }
            "AttributeBegin" => depth += 1,
            "AttributeEnd" => {
                depth -= 1;
                assert!(depth >= 0, "AttributeEnd without AttributeBegin");
            }
            "ReverseOrientation" => {}
            _ => {
                // The type or name, then typed parameters.
                assert!(tokens[i].starts_with('"'), "{d} needs a quoted type");
                if matches!(
                    d.as_str(),
                    "Camera" | "Sampler" | "Integrator" | "PixelFilter" | "Film"
                ) {
                    assert!(!world, "{d} after WorldBegin");
                } else {
                    assert!(world, "{d} before WorldBegin");
                }
                i += 1;
                while i < tokens.len() && tokens[i].starts_with('"') {
                    let decl = tokens[i].trim_matches('"');
                    let (ty, name) = decl.split_once(' ').expect("\"type name\"");
                    assert!(types.contains(&ty), "parameter type `{ty}`");
                    assert!(!name.is_empty());
                    i += 1;
                    if tokens[i] == "[" {
                        let close = tokens[i..].iter().position(|t| t == "]").expect("]") + i;
                        let vals = &tokens[i + 1..close];
                        assert!(!vals.is_empty(), "{decl}: empty list");
                        if matches!(ty, "float" | "integer" | "rgb" | "point3") {
                            for v in vals {
                                v.parse::<f64>().unwrap_or_else(|_| panic!("{decl}: `{v}`"));
                            }
                        }
                        if ty == "rgb" {
                            assert_eq!(vals.len(), 3, "{decl}");
                        }
                        if ty == "point3" {
                            assert_eq!(vals.len() % 3, 0, "{decl}");
                        }
                        i = close + 1;
                    } else {
                        i += 1; // one bare value (bool false / a quoted string)
                    }
                }
            }
        }
    }
    assert_eq!(depth, 0, "unbalanced AttributeBegin/AttributeEnd");
    assert!(world, "no WorldBegin");
    counts
}

#[test]
fn pbrt_export_of_the_cornell_box_is_structurally_valid() {
    let scene = builtin::cornell();
    let cfg = ExportConfig {
        max_bounces: 3,
        ..Default::default()
    };
    let e = export_scene(&scene, ExportFormat::Pbrt, &cfg, "cornell").unwrap();
    let counts = pbrt_structure(&e.text);
    assert_eq!(counts["Shape"], scene.surfaces.len());
    assert_eq!(counts["AttributeBegin"], scene.surfaces.len());
    let emitters = scene
        .surfaces
        .iter()
        .filter(|s| !scene.materials[s.material.0 as usize].emission.is_black())
        .count();
    assert_eq!(counts["AreaLightSource"], emitters);
    assert_eq!(counts["MakeNamedMaterial"], scene.materials.len());
    for d in [
        "Camera",
        "Sampler",
        "Integrator",
        "PixelFilter",
        "Film",
        "LookAt",
    ] {
        assert_eq!(counts[d], 1, "{d}");
    }
    assert!(e.text.contains("\"integer maxdepth\" [ 3 ]"));
    assert!(e.text.contains("PixelFilter \"box\""));
    assert!(e.text.starts_with("# pbrt-v4 scene written by neumann"));
    // Every quad as two triangles whose winding gives normalize(u × v).
    assert_eq!(
        e.text
            .matches("\"integer indices\" [ 0 1 2 0 2 3 ]")
            .count(),
        scene.surfaces.len()
    );
}

#[test]
fn pbrt_export_refuses_what_pbrt_cannot_express() {
    // scenes/cornell_materials.toml holds Mitsuba's plastic.
    let scene = load_scene(
        concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell_materials.toml"),
        &[],
        false,
    )
    .unwrap();
    let err = export_scene(&scene, ExportFormat::Pbrt, &ExportConfig::default(), "x")
        .expect_err("plastic has no pbrt-v4 equivalent");
    let msg = err.to_string();
    assert!(msg.contains("materials.") && msg.contains("pbrt"), "{msg}");
    // Mitsuba takes it.
    let e = export_scene(&scene, ExportFormat::Mitsuba, &ExportConfig::default(), "x").unwrap();
    assert!(e.text.contains("<bsdf type=\"plastic\""));
}

#[test]
fn mitsuba_export_is_balanced_and_names_k_plus_one() {
    let scene = builtin::cornell();
    let cfg = ExportConfig {
        max_bounces: 4,
        spp: 16,
        ..Default::default()
    };
    let e = export_scene(&scene, ExportFormat::Mitsuba, &cfg, "cornell").unwrap();
    for tag in [
        "scene",
        "shape",
        "bsdf",
        "sensor",
        "film",
        "integrator",
        "emitter",
        "transform",
    ] {
        let open = e.text.matches(&format!("<{tag} ")).count()
            + e.text.matches(&format!("<{tag}>")).count();
        assert_eq!(
            open,
            e.text.matches(&format!("</{tag}>")).count(),
            "<{tag}>"
        );
    }
    assert!(e.text.contains("<default name=\"max_depth\" value=\"5\"/>"));
    assert!(e.text.contains("<default name=\"spp\" value=\"16\"/>"));
    assert!(e.side_files.is_empty(), "the Cornell box has no triangles");
}

/// A reference of constant tiles and its protocol images: per seed the
/// reference times (1 + bias at bounce `biased`) plus Gaussian-like noise
/// (a sum of uniforms) of relative size 5% per pixel.
fn synthetic(bias: f64, biased: usize, seed: u64) -> (ImageSet, PixelReference) {
    let (w, h, kmax, seeds) = (32u32, 32u32, 2usize, 8usize);
    let n = (w * h) as usize;
    let value = |k: usize, p: usize| {
        Rgb::new(1.0, 0.5, 0.25) * (0.5f64.powi(k as i32) * (1.0 + (p % 7) as f64 / 7.0))
    };
    let bounces: Vec<Vec<Rgb>> = (0..=kmax)
        .map(|k| (0..n).map(|p| value(k, p)).collect())
        .collect();
    let reference = PixelReference {
        width: w,
        height: h,
        coarse: bounces.clone(),
        interp_range: vec![vec![Rgb::ZERO; n]; kmax + 1],
        bounces,
        levels: Vec::new(),
        config: PixelReferenceConfig::default(),
    };
    let mut images = Vec::new();
    for s in 0..seeds {
        let mut acc = vec![[0.0f64; 3]; n];
        let mut per = Vec::new();
        for k in 0..=kmax {
            let mut rng = Pcg32::for_item(seed, s as u64, k as u64);
            let mut img = Image::new(w, h);
            for (p, (a, px)) in acc.iter_mut().zip(img.data.iter_mut()).enumerate() {
                let noise: f64 = (0..12).map(|_| rng.next_f64()).sum::<f64>() - 6.0;
                let f = if k == biased { 1.0 + bias } else { 1.0 };
                let v = value(k, p) * (f * (1.0 + 0.05 * noise));
                for (a, v) in a.iter_mut().zip(v.iter()) {
                    *a += v;
                }
                *px = [a[0] as f32, a[1] as f32, a[2] as f32];
            }
            per.push(img);
        }
        images.push(per);
    }
    let set = ImageSet {
        dir: "synthetic".into(),
        seeds: (1..=seeds as u64).collect(),
        k_max: kmax,
        images,
    };
    (set, reference)
}

#[test]
fn image_check_passes_unbiased_images_and_fails_a_two_percent_bias() {
    let cfg = ImageCheckConfig::default();
    // Unbiased: 20 independent seed sets, each check at family-wise
    // α = 0.01: 3 or more false alarms have probability ≤ 1.1e-3
    // (binomial), so the bound below fails a calibrated check rarely;
    // fixed seeds make it deterministic (measured: 1 of 20 on these seeds).
    let mut failures = 0;
    for seed in 0..20 {
        let (set, reference) = synthetic(0.0, 1, seed);
        let (bounces, maps) = check_images(&set, &reference, &cfg);
        assert_eq!(maps.len(), 3);
        if bounces.iter().any(|b| b.outcome == Outcome::Fail) {
            failures += 1;
        }
    }
    assert!(
        failures <= 2,
        "{failures} false alarms in 20 unbiased seed sets"
    );
    // A 2% bias at bounce 1: per tile of 64 pixels the noise of the mean
    // is 0.05/√(64·8) ≈ 0.2%, so the sum test sees ~10σ per tile.
    let (set, reference) = synthetic(0.02, 1, 99);
    let (bounces, _) = check_images(&set, &reference, &cfg);
    assert_eq!(bounces[0].outcome, Outcome::Pass);
    assert_eq!(bounces[1].outcome, Outcome::Fail, "{:?}", bounces[1]);
    assert!(bounces[1].failed_by.contains(&"sum".to_string()));
    assert_eq!(bounces[2].outcome, Outcome::Pass);
    assert!(
        (bounces[1].rel_bias - 0.02).abs() < 0.002,
        "bias {}",
        bounces[1].rel_bias
    );
}

#[test]
fn render_images_protocol_then_crosscheck_images_passes_through_the_binary() {
    let dir = temp_dir();
    // A 24×24 Cornell box (scenes/cornell.toml at a smaller camera).
    let toml = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell.toml"))
        .unwrap()
        .replace("resolution = [128, 128]", "resolution = [24, 24]");
    std::fs::write(dir.path().join("c.toml"), toml).unwrap();
    neumann_in(
        dir.path(),
        &[
            "render",
            "c.toml",
            "--spp",
            "16",
            "--max-bounces",
            "2",
            "--images-protocol",
            "imgs",
            "--seeds",
            "4",
            "--quiet",
        ],
        &[],
    )
    .expect_code(0);
    for s in 1..=4 {
        for k in 0..=2 {
            assert!(dir
                .path()
                .join(format!("imgs/maxbounces_{k}_seed_{s}.exr"))
                .exists());
        }
    }
    let run = neumann_in(
        dir.path(),
        &[
            "crosscheck",
            "c.toml",
            "--images",
            "imgs",
            "--patches",
            "40",
            "--footprint",
            "5",
            "--json",
            "check.json",
            "--quiet",
        ],
        &[],
    );
    assert_eq!(run.code, Some(0), "{}\n{}", run.stdout, run.stderr);
    let j = read_json(&dir.path().join("check.json"));
    assert_eq!(j["outcome"], "pass");
    assert_eq!(j["bounces"].as_array().unwrap().len(), 3);
    assert!(j["bounces"][1]["p_value"].is_number());
    assert!(j["run"].is_object());
    for k in 0..=2 {
        assert!(dir
            .path()
            .join(format!("imgs/crosscheck/zmap_k{k}.png"))
            .exists());
        assert!(dir
            .path()
            .join(format!("imgs/crosscheck/reference_k{k}.exr"))
            .exists());
    }
    // Too few seeds: refused with the count and the fix.
    std::fs::remove_file(dir.path().join("imgs/maxbounces_0_seed_4.exr")).unwrap();
    for k in 1..=2 {
        std::fs::remove_file(dir.path().join(format!("imgs/maxbounces_{k}_seed_4.exr"))).unwrap();
    }
    let run = neumann_in(
        dir.path(),
        &["crosscheck", "c.toml", "--images", "imgs", "--quiet"],
        &[],
    );
    assert_eq!(run.code, Some(2), "{}", run.stderr);
    assert!(run.stderr.contains("at least 4"), "{}", run.stderr);
}
