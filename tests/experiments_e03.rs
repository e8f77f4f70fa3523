//! e03_speed_vs_accuracy (quick setting): the science of the experiment —
//! the reference resolves the discretisation error it is meant to measure,
//! the operator improves with patches, Monte Carlo form factors improve with
//! rays, every solver reaches the same answer, the path tracer converges
//! like N^(-1/2) — and the run folder holds what the experiment's docs
//! promise. (The Pareto-front helper has its own unit test in the
//! experiment's file.)

#[path = "../experiments/e03_speed_vs_accuracy.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e03_speed_vs_accuracy_measures_its_rates_against_a_checked_reference() {
    let dir = tempfile::tempdir().expect("temporary folder");
    let args = ExperimentArgs::quick(dir.path().to_path_buf());
    let s = exp::run(&args).expect("e03 quick run");

    // The reference (400 patches, tight quadrature, LU) against the long
    // continuous tracer run: they differ by the reference's discretisation
    // error, which the tracer's noise must resolve — measured 2.2e-3
    // against a noise level of 4e-4 (2026-12-12). Bounds: below 1e-2
    // (4.5× the measurement: a broken reference is off by tens of percent)
    // and above twice the noise (the measured ratio is 5.5; noise alone
    // would give a ratio near 1).
    let r = &s.reference;
    assert!(r.rel_stderr.is_finite() && r.rel_stderr > 0.0);
    assert!(
        r.rel_diff < 1e-2 && r.rel_diff > 2.0 * r.rel_stderr,
        "reference vs tracer: difference {:.3e}, noise {:.3e}",
        r.rel_diff,
        r.rel_stderr
    );

    // (b) The operator's error falls from the coarsest to the finest mesh.
    let (first, last) = (
        s.op_by_patches.first().expect("operator points"),
        s.op_by_patches.last().expect("operator points"),
    );
    assert!(
        last.1 < first.1,
        "operator error at {} patches {:.3e} not below {:.3e} at {}",
        last.0,
        last.1,
        first.0,
        first.1
    );

    // (d) Monte Carlo form factors: T's noise falls like M^(-1/2), so the
    // error at the most rays is below the error at the fewest (16 → 1024
    // rays: noise ÷ 8, above the 100-patch mesh's discretisation floor).
    let mc: Vec<&exp::Point> = s
        .points
        .iter()
        .filter(|p| p.method == "MC form factors")
        .collect();
    assert!(mc.len() >= 2, "MC form-factor points: {}", mc.len());
    let (few, many) = (mc[0], mc[mc.len() - 1]);
    assert!(
        many.error < few.error,
        "MC form factors: {} error {:.3e} not below {} error {:.3e}",
        many.setting,
        many.error,
        few.setting,
        few.error
    );

    // (e) Every solver solves the same system: at residual 1e-9 its error
    // against the reference equals LU's. Tolerance 1e-6 on a relative
    // error of ≈ 1e-2: a residual of 1e-9 moves the solution by at most
    // 1e-9/(1 − ρ) ≈ 3e-9 relative (ρ ≈ 0.66).
    let lu = s
        .solvers
        .iter()
        .find(|p| p.method == "lu")
        .expect("an LU point");
    for p in s.solvers.iter().filter(|p| p.setting == "tol=1e-9") {
        assert!(
            (p.error - lu.error).abs() < 1e-6,
            "{} at {}: error {:.9e} vs LU {:.9e}",
            p.method,
            p.setting,
            p.error,
            lu.error
        );
    }
    assert!(
        s.solvers.iter().filter(|p| p.setting == "tol=1e-9").count() >= 4,
        "solvers at tol=1e-9: {:?}",
        s.solvers.iter().map(|p| &p.method).collect::<Vec<_>>()
    );

    // (a) The path tracer: error ∝ N^(-1/2) for unbiased Monte Carlo. The
    // error here is against the long tracer run (16384 spp, noise ≈ 1/8 of
    // the 256-spp run's, so it barely bends the curve); against the operator
    // reference the curve flattens at that reference's discretisation error
    // (≈ 2e-3), which is not the tracer's. Tolerance ±0.2 around −0.5: the
    // slope of an L2 norm over ≈ 15 surface-channel values, RMS over 4
    // seeds, fitted over a ln-span of 2.8, varies with the seed; measured
    // 2026-12-12 over seeds 1–6: −0.43 … −0.57 (±0.07), so ±0.2 is ≈ 3σ.
    assert!(
        (-0.7..=-0.3).contains(&s.pt_slope),
        "path-tracer slope {:.3} outside [-0.7, -0.3]",
        s.pt_slope
    );

    // Every method (a)–(d) produced points, and the fronts exist.
    for m in [
        "path tracer",
        "operator (patches)",
        "operator (order_scale)",
        "operator (vis rays)",
        "MC form factors",
    ] {
        assert!(s.points.iter().any(|p| p.method == m), "no points of {m}");
    }
    assert!(!s.pareto.is_empty() && !s.pareto_vs_tracer.is_empty());

    // The files.
    let d = dir.path();
    for f in [
        "results.csv",
        "config.json",
        "run.json",
        "summary.json",
        "speed_vs_accuracy.svg",
        "speed_vs_accuracy.png",
        "solvers.svg",
        "solvers.png",
    ] {
        assert!(d.join(f).is_file(), "{f} missing in {}", d.display());
    }
    crate::common::read_run_folder(d);
}
