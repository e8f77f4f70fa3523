//! e07_spp_convergence runs (`--quick`) and its RMSE falls like N^(-1/2).
//!
//! The experiment is compiled into this test crate as a module, so the test
//! calls its `run` directly (no process, no argument parsing).

#[path = "../experiments/e07_spp_convergence.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e07_rmse_falls_like_inverse_sqrt_spp() {
    let tmp = tempfile::tempdir().expect("temporary folder");
    let args = ExperimentArgs::quick(tmp.path().join("e07"));
    let s = exp::run(&args).expect("e07 --quick runs");
    let min_rmse = s.rmse.iter().copied().fold(f64::INFINITY, f64::min);

    // The reference's own noise must be small next to every error it
    // measures: σ_ref < ½·min RMSE means its variance is under a quarter of
    // the smallest MSE, and that quarter is subtracted exactly (σ²_ref from
    // two independent halves, see the experiment's docs), so the slope does
    // not hinge on it. Measured 2026-12-12: σ_ref = 1.6e-3, min RMSE 6.3e-3.
    assert!(
        s.reference_noise_rmse < 0.5 * min_rmse,
        "reference noise {:.3e} not ≪ smallest RMSE {:.3e}",
        s.reference_noise_rmse,
        min_rmse
    );

    // Every 4× in spp must lower the error: the expected factor is ½, and
    // the RMSE over ~1000 pixels × 3 channels fluctuates by a few per cent
    // (measured over seeds 1–4 on 2026-12-12), far from a factor of 2.
    for w in s.rmse.windows(2) {
        assert!(w[1] < w[0], "RMSE did not fall: {:?}", s.rmse);
    }

    // Slope −0.5 within 20% (the tolerance): [−0.6, −0.4]. Measured
    // 2026-12-12: −0.503 (seed 1), −0.512, −0.505, −0.513 (seeds 2–4).
    assert!(
        (-0.6..=-0.4).contains(&s.slope),
        "log-log slope {:.3} outside [-0.6, -0.4]; rmse {:?}",
        s.slope,
        s.rmse
    );

    // The run folder holds what the experiment says it wrote.
    let out = &args.out;
    crate::common::assert_files_written(
        out,
        &s.files,
        &[
            "rmse_vs_spp.svg",
            "rmse_vs_spp.png",
            "total_1spp.exr",
            "total_64spp.png",
            "reference.exr",
        ],
    );
    // The images say their spp; the reference how it was made.
    let a = crate::common::read_exr_attributes(&out.join("total_1spp.exr"));
    assert_eq!(a["neumann:spp"], "1", "{a:?}");
    assert_eq!(a["neumann:bounce"], "total", "{a:?}");
    let r = crate::common::read_exr_attributes(&out.join("reference.exr"));
    assert!(
        r["neumann:reference"].starts_with("mean of two renders"),
        "{r:?}"
    );
    let csv = crate::common::read_run_folder(out);
    assert!(csv.lines().any(|l| l.contains(",rmse,")));
    assert!(csv.lines().any(|l| l.contains(",slope,")));
}
