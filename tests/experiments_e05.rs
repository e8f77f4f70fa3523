//! e05_mesh_refinement (experiments/e05_mesh_refinement.rs) in its
//! `--quick` setting: the continuous tracer agrees with the operator
//! exactly where it must (bounces 0 and 1), and the discretisation error of
//! bounce 2 falls as the mesh is refined (the continuous
//! gap is a measured figure, asserted only in direction).

#[path = "../experiments/e05_mesh_refinement.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e05_mesh_refinement_quick_passes_bounces_0_1_and_bounce_2_converges() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("e05");
    let s = exp::run(&ExperimentArgs::quick(out.clone())).expect("e05 --quick runs");

    // Bounces 0 and 1 are exact in continuous mode (constant emission and
    // albedo per patch): the χ² and Šidák tests at family-wise α = 0.01
    // (verify/mod.rs) pass at every level. Seeded, so deterministic.
    for l in &s.levels {
        assert!(
            l.bounces01_pass,
            "{} patches: p = {:?}, max |z| = {:?}",
            l.n_patches,
            &l.p_value[..2],
            &l.max_abs_z[..2]
        );
    }
    assert!(s.bounces01_pass_everywhere);

    // Bounce 2's discretisation error falls with refinement: finest below
    // coarsest (measured 2.7e-2 vs 1.07e-1 on 2026-12-12, far outside the
    // Monte Carlo scatter of the debiased estimate).
    let (first, last) = (
        s.levels.first().expect("levels"),
        s.levels.last().expect("levels"),
    );
    assert!(s.levels.len() >= 3, "{} levels", s.levels.len());
    assert!(
        last.rel_diff[2] < first.rel_diff[2],
        "bounce 2: {} at {} patches vs {} at {}",
        last.rel_diff[2],
        last.n_patches,
        first.rel_diff[2],
        first.n_patches
    );
    // A fitted order exists for every k ≥ 2 and is positive.
    assert!(
        s.fitted_order
            .iter()
            .all(|(_, p)| p.is_finite() && *p > 0.0),
        "{:?}",
        s.fitted_order
    );

    // Files.
    for f in [
        "config.json",
        "run.json",
        "results.csv",
        "summary.json",
        "refinement.svg",
        "refinement.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    crate::common::read_run_folder(&out);
}
