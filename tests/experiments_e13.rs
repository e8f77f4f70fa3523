//! e13_adaptive runs (`--quick`): at the patch count of the uniform mesh
//! once finer than the base, the adaptive mesh's error against the uniform
//! reference is below the uniform mesh's.

#[path = "../experiments/e13_adaptive.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e13_quick_adaptive_beats_uniform_at_equal_count() {
    let tmp = tempfile::tempdir().expect("temporary folder");
    let args = ExperimentArgs::quick(tmp.path().join("e13"));
    let s = exp::run(&args).expect("e13 --quick runs");
    // Base 33 patches, reference 2,112 (the base split 3 times).
    assert_eq!(s.reference_patches, 64 * s.base_patches);
    let &(nu, eu, na, ea) = s.equal_count.first().expect("an equal-count pair");
    // The adaptive budget is the uniform count: never more patches.
    assert!(na <= nu, "adaptive {na} > uniform {nu}");
    // Measured: uniform 132 patches 2.14e-2, adaptive 132 patches 1.80e-2
    // (ratio 0.84). Nothing in it is random at run time (T is seeded, the
    // estimate has no sampling), so the ratio is the same every run; the
    // margin to 0.95 is for changes of the quadrature or visibility that
    // move both errors by a few percent.
    assert!(ea < 0.95 * eu, "adaptive {ea:e} vs uniform {eu:e}");
    // Uniform refinement converges: each level's error below the last.
    let uni: Vec<f64> = s
        .points
        .iter()
        .filter(|p| p.mesh == "uniform")
        .map(|p| p.error)
        .collect();
    assert!(uni.windows(2).all(|w| w[1] < w[0]), "{uni:?}");
    for f in [
        "error_vs_patches.svg",
        "error_vs_patches.png",
        "results.csv",
        "summary.json",
    ] {
        assert!(args.out.join(f).is_file(), "{f} not written");
    }
}
