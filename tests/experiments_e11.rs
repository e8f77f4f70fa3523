//! e11_scaling runs (`--quick`): the dense operator's bytes grow as N²,
//! the hierarchical operator's per-wall averages stay on the dense ones at
//! the same N, and shrinking ε makes more links per element.

#[path = "../experiments/e11_scaling.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e11_quick_dense_grows_as_n_squared_and_hierarchical_tracks_dense() {
    let tmp = tempfile::tempdir().expect("temporary folder");
    let args = ExperimentArgs::quick(tmp.path().join("e11"));
    let s = exp::run(&args).expect("e11 --quick runs");
    let fit = |b: &str, m: &str| {
        s.exponents
            .iter()
            .find(|e| e.0 == b && e.1 == m)
            .map(|e| e.2)
            .expect("fitted exponent")
    };
    // 8 N² bytes with the counts the plan makes (not exactly those asked
    // for): the fitted slope is 2 to rounding.
    assert!((fit("dense", "bytes") - 2.0).abs() < 1e-9);
    // The reference is the finest solution, at --quick the dense one at
    // the largest N (a tie goes to dense); the
    // hierarchical one on the same patches at the default ε differs by
    // the links' approximation only: per-wall averages within 1% (the
    // issue's bound for the per-patch L2, which bounds wall averages too).
    let largest = s.points.iter().map(|p| p.n).max().expect("points");
    let h = s
        .points
        .iter()
        .find(|p| p.backend == "hierarchical" && p.n == largest)
        .expect("hierarchical at the largest N");
    assert!(
        h.wall_error <= 0.01,
        "hierarchical wall error {:e}",
        h.wall_error
    );
    // A smaller ε never keeps fewer links per element at the same N.
    for p in s
        .points
        .iter()
        .filter(|p| p.backend == "hierarchical, shrinking ε")
    {
        let fixed = s
            .points
            .iter()
            .find(|q| q.backend == "hierarchical" && q.n == p.n)
            .expect("the fixed-ε point");
        assert!(
            p.links_per_element >= fixed.links_per_element,
            "N = {}",
            p.n
        );
    }
    for f in [
        "time_vs_n.svg",
        "memory_vs_n.png",
        "links_per_element.svg",
        "error_vs_time.png",
        "results.csv",
        "summary.json",
    ] {
        assert!(args.out.join(f).is_file(), "{f} not written");
    }
}
