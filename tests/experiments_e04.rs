//! e04_stability (experiments/e04_stability/) in its `--quick` setting:
//! the failures it measures are the ones DESIGN promises to show, and the
//! results folder is complete.

#[path = "../experiments/e04_stability/main.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e04_stability_quick_measures_the_failures_and_writes_its_folder() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("e04");
    let s = exp::run(&ExperimentArgs::quick(out.clone())).expect("e04 --quick runs");

    // (c) The robust offset (32 f32 ulps of the coordinates' magnitude)
    // bounds the rounding of the origin and of the plane test by
    // construction (src/accel/offset.rs module docs), so not one ray may be wrongly
    // occluded, at any scale: exactly 0.
    for &(scale, f) in &s.robust_acne_by_scale {
        assert_eq!(f, 0.0, "robust offset shows acne at scale {scale}");
    }
    // A fixed ε = 1e-7 is at or below the f32 ulp of the coordinates at
    // every scale (1.2e-7 at 1, 2^-7 ≈ 0.0078 at 1e5), so the offset rounds
    // away and origins fall behind their own plane: acne appears, and its
    // fraction is a property of f32 rounding at that scale. Measured on the
    // quick setting's 20 000 pairs (2026-12-16): 0.0011, 0.0445, 0.0469 at
    // scales 1, 1e3, 1e5 (README). Tolerance: 4 binomial standard
    // deviations √(p(1−p)/n) of the measurement — what another stream of
    // pairs could move it by — while a changed offset rule moves it to 0 or
    // by a multiple.
    let pairs = exp::Config::quick().acne.pairs as f64;
    let eps = 1e-7f32 as f64;
    for (scale, measured) in [(1.0, 0.0011), (1e3, 0.0445), (1e5, 0.0469)] {
        let p = s
            .acne
            .iter()
            .find(|p| p.method == exp::AcneMethod::Fixed && p.scale == scale && p.epsilon == eps)
            .unwrap_or_else(|| panic!("no ε = 1e-7 point at scale {scale}"));
        let tol = 4.0 * (measured * (1.0 - measured) / pairs).sqrt();
        assert!(
            (p.fraction - measured).abs() <= tol,
            "acne with ε = 1e-7 at scale {scale}: {} (measured {measured} ± {tol:.2e})",
            p.fraction
        );
    }
    assert_eq!(
        s.tiny_eps_acne_at_largest_scale,
        s.acne
            .iter()
            .find(|p| p.method == exp::AcneMethod::Fixed && p.scale == 1e5 && p.epsilon == eps)
            .map_or(f64::NAN, |p| p.fraction)
    );

    // (d) A delta light has zero solid angle: BRDF sampling alone never
    // reaches it, so every estimate is exactly 0 (no tolerance).
    assert_eq!(s.brdf_only_point_light, 0.0);
    for p in s
        .point_light
        .iter()
        .filter(|p| p.strategy == "uniform-hemisphere")
    {
        assert_eq!(p.max_abs, 0.0, "{p:?}");
    }
    // Light sampling and MIS match E₁ (the cross-check's χ² and Šidák
    // tests at α = 0.01, verify/mod.rs).
    for p in s
        .point_light
        .iter()
        .filter(|p| p.strategy == "light" || p.strategy == "mis")
    {
        assert!(p.bounce1_pass, "{p:?}");
    }

    // (a) Refusals, with the tool's own words.
    assert!(
        s.singular_refused && s.singular_message.contains("singular"),
        "albedo 1: {}",
        s.singular_message
    );
    assert!(
        s.divergent_refused && s.divergent_message.contains("diverges"),
        "albedo 1.2: {}",
        s.divergent_message
    );
    // Neumann terms grow with the albedo and equal ⌈ln 1e-6 / ln ρ⌉
    // (DESIGN (5), exact for the furnace): the tight quadrature keeps the
    // row sums within 1.1e-10 of 1 (README), which moves the count by
    // < 0.2 terms even at ρ = 0.9999, so within one term.
    for w in s.albedo.windows(2) {
        assert!(
            w[1].neumann_terms > w[0].neumann_terms,
            "terms do not grow: {} at {} vs {} at {}",
            w[0].neumann_terms,
            w[0].albedo,
            w[1].neumann_terms,
            w[1].albedo
        );
    }
    for p in &s.albedo {
        assert!(p.converged, "{p:?}");
        assert!(
            p.neumann_terms.abs_diff(p.neumann_terms_predicted) <= 1,
            "{p:?}"
        );
    }

    // (b) One Gauss point per cell without refinement over-counts the
    // adjacent pairs of the stretched box: some row sum exceeds 1
    // (measured 2.5e-2 at order 1 on 2026-12-12).
    assert!(
        s.coarse_row_sum_excess > 0.0,
        "coarse quadrature does not over-count: {}",
        s.coarse_row_sum_excess
    );

    // Files.
    for f in ["config.json", "run.json", "results.csv", "summary.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for stem in [
        "a_albedo",
        "b_quadrature",
        "c_acne",
        "d_point_light",
        "e_rr_depth",
        "e_rr_min_q",
    ] {
        for ext in ["svg", "png"] {
            let p = out.join(format!("{stem}.{ext}"));
            assert!(p.is_file(), "{} missing", p.display());
        }
    }
    let csv = crate::common::read_run_folder(&out);
    assert!(csv.lines().count() > 100, "too few rows");
}
