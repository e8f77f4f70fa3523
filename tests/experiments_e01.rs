//! e01_bounce_decomposition on its --quick setting, and the main job's
//! report page: the science, not only the files.

#[path = "../experiments/e01_bounce_decomposition.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e01_shares_agree_and_the_series_converges() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let args = ExperimentArgs::quick(tmp.path().to_path_buf());
    let s = exp::run(&args).expect("e01 runs");
    // The shares of a convergent series fall geometrically: each term's share
    // is below the previous one's (ρ(K) ≈ 0.66 < 1).
    for k in 1..s.operator_share.len() {
        assert!(
            s.operator_share[k] < s.operator_share[k - 1],
            "share rises at k = {k}"
        );
    }
    // Operator (power over all patches) and tracer (camera image mean) weigh
    // the scene differently, but bounces 0–2 carry the same fraction within
    // 10% relative (measured 0.6%, 3.6% and 0.3%, 2026-12-12).
    for k in 0..3 {
        let (a, b) = (s.operator_share[k], s.path_tracer_share[k]);
        assert!((a - b).abs() < 0.1 * a, "k = {k}: {a} vs {b}");
    }
    // The partial sums approach L at the rate ρ(K): the error after n terms
    // falls by at least ρ(K) + 0.05 per term beyond the first few.
    let e = &s.partial_sum_error;
    for n in 3..e.len() {
        assert!(
            e[n] < (s.spectral_radius + 0.05) * e[n - 1],
            "n = {n}: {} after {}",
            e[n],
            e[n - 1]
        );
    }
    for f in [
        "config.json",
        "run.json",
        "results.csv",
        "summary.json",
        "contact_sheet.png",
        "energy_share.svg",
        "energy_share.png",
        "operator_bounce_3.exr",
        "path_tracer_bounce_3.exr",
    ] {
        assert!(tmp.path().join(f).is_file(), "{f} missing");
    }
    // The EXRs say what they are (CONTRACT.md "EXR metadata").
    let op = crate::common::read_exr_attributes(&tmp.path().join("operator_bounce_3.exr"));
    let pt = crate::common::read_exr_attributes(&tmp.path().join("path_tracer_bounce_3.exr"));
    for (a, mode, spp) in [(&op, "operator", "none"), (&pt, "continuous", "64")] {
        assert_eq!(a["neumann:bounce"], "3", "{a:?}");
        assert_eq!(a["neumann:mode"], mode, "{a:?}");
        assert_eq!(a["neumann:spp"], spp, "{a:?}");
        assert_eq!(a["neumann:seed"], args.seed.to_string(), "{a:?}");
    }
    let csv = crate::common::read_run_folder(tmp.path());
    assert!(
        csv.lines().filter(|l| l.contains(",energy_share,")).count() >= 2 * s.operator_share.len()
    );
}

#[test]
fn report_html_is_self_contained() {
    let html = neumann::report::base64(b"neumann");
    assert_eq!(html, "bmV1bWFubg==");
    let tmp = tempfile::tempdir().expect("tempdir");
    let png = tmp.path().join("a.png");
    neumann::output::write_png(&png, &neumann::camera::Image::new(2, 2), 1.0).expect("png");
    let page = tmp.path().join("r.html");
    use neumann::report::Section;
    neumann::report::write_report_html(
        &page,
        "t",
        &[
            Section::Image("img".into(), png),
            Section::Table("tab".into(), vec!["a".into()], vec![vec!["1".into()]]),
        ],
    )
    .expect("report");
    let text = std::fs::read_to_string(&page).expect("read");
    // No network, no scripts: images are data URIs.
    assert!(text.contains("data:image/png;base64,iVBORw0KGgo"));
    assert!(!text.contains("http") && !text.contains("<script"));
}
