//! e03_speed_vs_accuracy (quick setting): the Pareto front is well formed,
//! the operator improves with patches, the path tracer converges like
//! N^(-1/2), and the run folder holds what the experiment's docs promise.

#[path = "../experiments/e03_speed_vs_accuracy.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e03_speed_vs_accuracy_has_a_monotone_front_and_expected_rates() {
    let dir = tempfile::tempdir().expect("temporary folder");
    let args = ExperimentArgs {
        quick: true,
        out: dir.path().to_path_buf(),
        seed: 1,
    };
    let s = exp::run(&args).expect("e03 quick run");

    // The Pareto fronts (errors against the reference, and against the long
    // tracer run): non-empty, time increasing ⇒ error decreasing.
    for front in [&s.pareto, &s.pareto_vs_tracer] {
        assert!(!front.is_empty(), "empty Pareto front");
        for w in front.windows(2) {
            assert!(
                w[1].0 >= w[0].0 && w[1].1 < w[0].1,
                "front not monotone: {:?} then {:?}",
                w[0],
                w[1]
            );
        }
    }
    // No measured point beats a front point in both time and error.
    for &(t, e) in &s.pareto {
        for p in &s.points {
            assert!(
                !(p.seconds < t && p.error < e),
                "{} [{}] dominates front point ({t}, {e})",
                p.method,
                p.setting
            );
        }
    }

    // The operator's error falls from the coarsest to the finest mesh (b).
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

    // The path tracer: error ∝ N^(-1/2) for unbiased Monte Carlo. The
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

    // The reference check is reported: the long tracer run's difference and
    // its standard error are finite and positive.
    let r = &s.reference;
    assert!(r.rel_diff.is_finite() && r.rel_diff > 0.0);
    assert!(r.rel_stderr.is_finite() && r.rel_stderr > 0.0);

    // Every method (a)–(e) produced points.
    for m in [
        "path tracer",
        "operator (patches)",
        "operator (order_scale)",
        "operator (vis rays)",
        "MC form factors",
    ] {
        assert!(s.points.iter().any(|p| p.method == m), "no points of {m}");
    }
    assert!(s.solvers.iter().any(|p| p.method == "lu"));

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
