//! The hierarchical operator (src/operator/hierarchical.rs,
//! docs/hierarchical.md) against the dense one on the same patches: ε = 0
//! links every pair of leaves and reproduces the dense T (to the f32
//! storage of the factors), the per-bounce error falls as ε shrinks, the
//! implied leaf matrix is reciprocal, every solver works on it, and the
//! command line records the backend.

use crate::common::{neumann_in, read_json, temp_dir};
use neumann::operator::hierarchical::HierarchicalConfig;
use neumann::patches::Discretisation;
use neumann::radiance::Rgb;
use neumann::run::{prepare, prepare_hierarchical, Prepared};
use neumann::scene::builtin;
use neumann::solve::{bounce_terms, solve, SolveConfig, Solver};
use neumann::stats::norms::rel_area_diff;
use std::sync::OnceLock;

/// Cornell at about 500 patches, dense: assembled once for the module.
fn dense_500() -> &'static Prepared {
    static P: OnceLock<Prepared> = OnceLock::new();
    P.get_or_init(|| {
        prepare(
            &builtin::cornell(),
            Discretisation::Count(500),
            &Default::default(),
            Solver::Neumann,
            false,
        )
        .expect("dense cornell")
    })
}

fn hierarchical_500(eps: f64, solver: Solver) -> Prepared {
    prepare_hierarchical(
        &builtin::cornell(),
        Discretisation::Count(500),
        &Default::default(),
        &HierarchicalConfig { eps },
        solver,
        false,
    )
    .expect("hierarchical cornell")
}

/// Area-weighted relative L2 difference of bounces 1..=5.
fn bounce_errors(h: &Prepared, d: &Prepared) -> Vec<f64> {
    let (bh, bd) = (bounce_terms(&h.op, &h.le, 5), bounce_terms(&d.op, &d.le, 5));
    let area = d.op.areas();
    (1..=5)
        .map(|k| rel_area_diff(area, &bh[k], &bd[k]))
        .collect()
}

#[test]
fn eps_zero_is_the_dense_operator_and_errors_shrink_with_eps() {
    let d = dense_500();
    let mut last = f64::INFINITY;
    let mut links_last = 0;
    for eps in [1e-3, 1e-4, 0.0] {
        let h = hierarchical_500(eps, Solver::Neumann);
        assert_eq!(h.patches.len(), d.patches.len());
        let s = h.op.hierarchical().expect("hierarchical backend").stats;
        let worst = bounce_errors(&h, d).into_iter().fold(0.0, f64::max);
        // ε = 0: every link a leaf pair with the dense path's quadrature and
        // visibility stream; only the f32 storage differs (6e-8 relative per
        // factor, 1e-8 measured), so 1e-6 has a margin of 100.
        // ε = 1e-4 and 1e-3: measured 4e-5 and 4e-3; the bounds are the
        // issue's 1% and a tenth of it.
        let bound = if eps == 0.0 {
            1e-6
        } else if eps <= 1e-4 {
            1e-3
        } else {
            1e-2
        };
        assert!(
            worst <= bound,
            "ε = {eps}: worst bounce error {worst:e} > {bound:e}"
        );
        assert!(
            worst <= last,
            "ε = {eps}: error {worst:e} grew from {last:e}"
        );
        assert!(
            s.links >= links_last,
            "ε = {eps}: fewer links than a larger ε"
        );
        if eps == 0.0 {
            assert_eq!(s.links, s.leaf_links, "ε = 0 links only leaves");
        } else {
            assert!(s.leaf_links < s.links, "ε = {eps} kept no coarse link");
        }
        last = worst;
        links_last = s.links;
    }
}

#[test]
fn the_leaf_matrix_is_reciprocal_and_lu_agrees_with_neumann() {
    let h = hierarchical_500(1e-3, Solver::Lu);
    let hop = h.op.hierarchical().expect("hierarchical backend");
    let area = h.op.areas();
    let n = h.op.len();
    let rows: Vec<Vec<f64>> = (0..n).map(|i| hop.leaf_row(i)).collect();
    let mut worst: f64 = 0.0;
    for i in 0..n {
        for j in 0..n {
            let (a, b) = (area[i] * rows[i][j], area[j] * rows[j][i]);
            if a.max(b) > 0.0 {
                worst = worst.max((a - b).abs() / a.max(b));
            }
        }
    }
    // G/A_p and G/A_q each rounded to f32 (2⁻²⁴ relative each), times
    // areas in f64: 1e-6 covers twice the two roundings with room.
    assert!(worst <= 1e-6, "reciprocity off by {worst:e}");
    // The leaf matrix is what push–pull applies: K eⱼ against row entries.
    let mut e = vec![Rgb::ZERO; n];
    let j = n / 3;
    e[j] = Rgb::ONE;
    let mut col = vec![Rgb::ZERO; n];
    h.op.apply_k(&e, &mut col);
    for i in 0..n {
        let want = hop.albedo(i)[1] * rows[i][j];
        assert!(
            (col[i][1] - want).abs() <= 1e-12 + 1e-9 * want,
            "K e_{j} at {i}"
        );
    }
    let total = |solver: Solver| {
        let cfg = SolveConfig {
            solver,
            tol: 1e-12,
            ..Default::default()
        };
        solve(&h.op, &h.le, &h.spectral_radius, &cfg)
            .expect("solve")
            .total
    };
    let (lu, neumann, gs) = (
        total(Solver::Lu),
        total(Solver::Neumann),
        total(Solver::GaussSeidel),
    );
    // Both iterations stop at residual 1e-12 relative; LU is exact to rounding.
    assert!(rel_area_diff(area, &neumann, &lu) <= 1e-9);
    assert!(rel_area_diff(area, &gs, &lu) <= 1e-9);
}

#[test]
fn solve_records_the_operator_and_refuses_eps_without_it() {
    let dir = temp_dir();
    let json = dir.path().join("h.json");
    let j = json.to_str().expect("utf-8 path");
    neumann_in(
        dir.path(),
        &[
            "solve",
            "cornell",
            "--patches",
            "200",
            "--operator",
            "hierarchical",
            "--eps",
            "1e-3",
            "--json",
            j,
            "--quiet",
        ],
        &[],
    )
    .expect_code(0);
    let v = read_json(&json);
    assert_eq!(v["operator"], "hierarchical");
    assert_eq!(v["hierarchical"]["eps"], 1e-3);
    assert!(v["hierarchical"]["links"].as_u64().expect("links") > 0);
    assert_eq!(
        v["total"].as_array().expect("total").len(),
        v["patches"].as_array().expect("patches").len()
    );
    neumann_in(
        dir.path(),
        &[
            "solve",
            "cornell",
            "--patches",
            "200",
            "--eps",
            "1e-3",
            "--quiet",
        ],
        &[],
    )
    .expect_code(2)
    .expect_stderr(&["--eps", "--operator hierarchical"]);
    neumann_in(
        dir.path(),
        &[
            "solve",
            "cornell",
            "--patches",
            "200",
            "--operator",
            "hierarchical",
            "--eps=-1",
            "--quiet",
        ],
        &[],
    )
    .expect_code(2)
    .expect_stderr(&["--eps"]);
}
