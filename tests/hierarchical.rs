//! The hierarchical operator (src/operator/hierarchical.rs,
//! docs/hierarchical.md) against the dense one on the same patches: ε = 0
//! links every pair of leaves and reproduces the dense T (to the f32
//! storage of the factors), the per-bounce error falls as ε shrinks, the
//! implied leaf matrix is reciprocal, every solver works on it, and the
//! command line records the backend.

use crate::common::{neumann_in, read_json, temp_dir};
use neumann::operator::hierarchical::{HierarchicalConfig, DEFAULT_EPS};
use neumann::patches::Discretisation;
use neumann::radiance::Rgb;
use neumann::run::{prepare, prepare_hierarchical, Prepared};
use neumann::scene::builtin;
use neumann::solve::{bounce_terms, solve, SolveConfig, Solver};
use neumann::stats::norms::rel_area_diff;
use neumann::trace::hierarchical::HierarchicalChain;
use neumann::trace::probe::probe_patches;
use neumann::trace::{Mode, TraceConfig, Tracer};
use neumann::verify::calibrate::{crosscheck_prepared, CrossCheckConfig};
use neumann::verify::command::with_operator;
use neumann::verify::{cross_check, Outcome};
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

// The hierarchical discrete chain (docs/hierarchical.md (H4)–(H7),
// src/trace/hierarchical.rs): its cover, its expectation against the
// hierarchical K, and its refusals.

/// Cornell at 200 patches (the cross-check's default), hierarchical at ε.
fn hierarchical_200(eps: f64) -> Prepared {
    prepare_hierarchical(
        &builtin::cornell(),
        Discretisation::Count(200),
        &check_config(Some(eps)).operator,
        &HierarchicalConfig { eps },
        Solver::Neumann,
        false,
    )
    .expect("hierarchical cornell")
}

/// The cross-check's configuration (its operator settings: 4096 visibility
/// rays, exact occluders) at 200 patches, hierarchical at ε when given.
fn check_config(eps: Option<f64>) -> CrossCheckConfig {
    let cfg = CrossCheckConfig {
        samples: 8000,
        ..Default::default()
    };
    match eps {
        Some(e) => with_operator(cfg, "hierarchical", Some(e)).expect("hierarchical config"),
        None => cfg,
    }
}

#[test]
fn the_links_cover_every_transporting_pair_of_leaves_exactly_once() {
    // (H4): no pair of leaves is covered twice; at the default ε a pair is
    // uncovered only where the dense T (same patches, same quadrature) is 0
    // both ways. At ε = 5e-2 over a fifth of the links are between coarse
    // elements (so the cover is not trivially the leaf pairs) and a coarse pair dropped as
    // blocked or of zero factor can hold leaf pairs of tiny dense transport
    // (measured: one pair of 9.7e-7 at ε = 1e-2; at 5e-2 a share of
    // 9.2e-8): their share of the dense transport Σ Aᵢ Tᵢₗ must stay below
    // 1e-3. The dense T samples its pairs as the links do, one stratified
    // sample each (no noise target: with one, the cross-check's T samples
    // two independent halves, docs/verdict.md V6, and a pair of 1.6e-6 that
    // the links' sample found blocked came out visible).
    let mut dense_cfg = check_config(None).operator;
    dense_cfg.visibility.row_noise = 0.0;
    let d = prepare(
        &builtin::cornell(),
        Discretisation::Count(200),
        &dense_cfg,
        Solver::Neumann,
        false,
    )
    .expect("dense");
    for eps in [DEFAULT_EPS, 5e-2] {
        let p = hierarchical_200(eps);
        let h = p.op.hierarchical().expect("hierarchical");
        let index = h.link_index();
        let n = h.len();
        let (mut covered, mut transporting) = (0, 0);
        let (mut missed, mut total) = (0.0, 0.0);
        assert_eq!(d.op.areas().len(), n);
        for (i, &ai) in d.op.areas().iter().enumerate() {
            for l in 0..n {
                let c = h.covering_count(&index, i, l);
                assert!(c <= 1, "ε {eps}: leaves ({i}, {l}) covered {c} times");
                covered += c;
                let t = d.op.form_factor(i, l).max(d.op.form_factor(l, i));
                if t > 0.0 {
                    transporting += 1;
                    total += ai * d.op.form_factor(i, l);
                    if c == 0 {
                        missed += ai * d.op.form_factor(i, l);
                    }
                    if eps == DEFAULT_EPS {
                        assert_eq!(c, 1, "({i}, {l}) transports {t} but no link covers it");
                    }
                }
                assert_eq!(
                    c == 1,
                    h.covering_link(&index, i, l).is_some(),
                    "ε {eps}: ({i}, {l})"
                );
            }
        }
        println!(
            "ε {eps}: {transporting} of {} leaf pairs transport, {covered} covered, missed share {:.2e}, {:?}",
            n * n,
            missed / total,
            h.stats
        );
        assert!(
            missed <= 1e-3 * total,
            "ε {eps}: missed share {}",
            missed / total
        );
        assert!(transporting > n * n / 4, "{transporting} of {}", n * n);
        if eps == DEFAULT_EPS {
            assert!(covered >= transporting);
        } else {
            // Measured: 1,109 of 3,949 links between coarse elements.
            let coarse = h.stats.links - h.stats.leaf_links;
            assert!(coarse > h.stats.links / 5, "{:?}", h.stats);
        }
    }
}

#[test]
fn a_uniform_point_of_an_element_falls_in_a_leaf_by_area() {
    // leaf_by_area is monotone in u: leaf j's set of u is one interval of
    // length A_j/A_e (to rounding), so K evenly spaced u hit it
    // K·A_j/A_e ± 1 times.
    let p = hierarchical_200(5e-2);
    let h = p.op.hierarchical().expect("hierarchical");
    let root = h.ancestors(0).last().expect("root");
    let k = 200_000;
    let mut count = vec![0usize; h.len()];
    for s in 0..k {
        count[h.leaf_by_area(root, (s as f64 + 0.5) / k as f64)] += 1;
    }
    let area = p.op.areas();
    let total: f64 = (0..h.len())
        .filter(|&j| h.ancestors(j).last() == Some(root))
        .map(|j| area[j])
        .sum();
    assert!((total - h.element_area(root)).abs() <= 1e-9 * total);
    for j in 0..h.len() {
        let want = if h.ancestors(j).last() == Some(root) {
            area[j] / total
        } else {
            0.0
        };
        let got = count[j] as f64 / k as f64;
        assert!(
            (got - want).abs() <= 1.0 / k as f64 + 1e-12,
            "leaf {j}: {got} vs {want}"
        );
    }
}

/// Bounce terms k = 0..=bounces of a prepared operator.
fn terms(p: &Prepared, bounces: usize) -> Vec<Vec<Rgb>> {
    bounce_terms(&p.op, &p.le, bounces)
}

#[test]
fn the_hierarchical_chain_checks_the_hierarchical_k_not_the_dense_one() {
    // At ε = 5e-2 the hierarchical K differs from the dense one by about
    // 5% per bounce from bounce 2 on (area-weighted relative L2, measured
    // with `solve`: 4.8e-2, 5.3e-2, 5.1e-2, 5.2e-2 for k = 2..5; bounce 1
    // is the same to 3e-8, the emitter's links being refined B̂/B̄ ≈ 53
    // times further). Each chain must pass against
    // its own K and fail against the other: the check sees which matrix
    // it checks.
    //
    // Tolerances: a pass is the verdict's own, α = 0.01 family-wise,
    // calibrated (README "calibration": 40 seeds of this check); the seeds
    // are fixed, so this is one draw, not a flaky one. The fails: at 8000
    // paths per patch and 182 patches a 5% difference at bounce 2 is
    // about 2 standard errors per patch (bounce-2 stderr ≈ 2–3% at 8000
    // paths), a χ² shift of several hundred over ~350 dof: far beyond α.
    let eps = 5e-2;
    let cfg = check_config(Some(eps));
    let scene = builtin::cornell();
    let hp = hierarchical_200(eps);
    let dp = prepare(
        &scene,
        cfg.discretisation,
        &cfg.operator,
        Solver::Neumann,
        false,
    )
    .expect("dense");
    assert_eq!(hp.patches.len(), dp.patches.len());
    let (th, td) = (terms(&hp, cfg.bounces), terms(&dp, cfg.bounces));
    let area = dp.op.areas();
    let differ = rel_area_diff(area, &th[2], &td[2]);
    assert!(differ > 0.02, "bounce 2 differs by only {differ}");
    let run = crosscheck_prepared(&scene, &cfg, hp.clone(), false).expect("hierarchical check");
    assert_eq!(
        run.report.outcome,
        Outcome::Pass,
        "{:#?}",
        run.report.bounces
    );
    assert!(run.report.bounces_tested() >= 4);
    // The hierarchical chain's paths against the dense K.
    let against_dense = cross_check(
        &td,
        None,
        &run.mc,
        Mode::Discrete,
        &cfg.verdict,
        &cfg.checked(),
    );
    assert_eq!(against_dense.outcome, Outcome::Fail);
    assert!(against_dense.bounces[2].outcome == Outcome::Fail);
    // The dense chain (the tracer's discrete mode, same strategy and seed)
    // against the hierarchical K.
    let tracer = Tracer::new(&scene, &dp.patches, cfg.trace_config());
    let dense_mc = probe_patches(&tracer, cfg.samples, false);
    let own = cross_check(
        &td,
        None,
        &dense_mc,
        Mode::Discrete,
        &cfg.verdict,
        &cfg.checked(),
    );
    assert_eq!(own.outcome, Outcome::Pass, "{:#?}", own.bounces);
    let wrong = cross_check(
        &th,
        None,
        &dense_mc,
        Mode::Discrete,
        &cfg.verdict,
        &cfg.checked(),
    );
    assert_eq!(wrong.outcome, Outcome::Fail);
    assert!(wrong.bounces[2].outcome == Outcome::Fail);
}

#[test]
fn a_planted_error_of_the_link_factors_fails_the_check() {
    // Every link factor 2% high: bounce k is (1.02)ᵏ high, at default ε,
    // where the stored factors agree with the geometry (README). At 8000
    // paths the bounce-1 bias of 2% is ≈ 2/0.6 ≈ 3 standard errors per
    // patch over 200 patches (χ² ≈ dof + 200·9): far beyond α.
    let cfg = check_config(Some(DEFAULT_EPS));
    let scene = builtin::cornell();
    let mut p = hierarchical_200(DEFAULT_EPS);
    p.op.scale_transport(1.02);
    let run = crosscheck_prepared(&scene, &cfg, p, false).expect("check");
    assert_eq!(
        run.report.outcome,
        Outcome::Fail,
        "{:#?}",
        run.report.bounces
    );
}

#[test]
fn the_chain_refuses_what_it_cannot_check() {
    let cfg = check_config(Some(DEFAULT_EPS));
    let scene = builtin::cornell();
    let p = hierarchical_200(DEFAULT_EPS);
    let h = p.op.hierarchical().expect("hierarchical");
    let tc = TraceConfig {
        all_lights: true,
        ..cfg.trace_config()
    };
    let tracer = Tracer::new(&scene, &p.patches, tc);
    let e = HierarchicalChain::new(&tracer, h).err().expect("refused");
    assert!(e.to_string().contains("--all-lights"), "{e}");
    let cont = CrossCheckConfig {
        mode: Mode::Continuous,
        ..Default::default()
    };
    let e = with_operator(cont, "hierarchical", None).unwrap_err();
    assert!(e.to_string().contains("--mode discrete"), "{e}");
    let e = with_operator(CrossCheckConfig::default(), "dense", Some(1e-3)).unwrap_err();
    assert!(e.to_string().contains("--operator hierarchical"), "{e}");
    // The command line: refusals name the flag; a short run records the
    // backend as solve does.
    let dir = temp_dir();
    let run = |args: &[&str]| neumann_in(dir.path(), args, &[]);
    run(&[
        "crosscheck",
        "cornell",
        "--operator",
        "hierarchical",
        "--mode",
        "continuous",
        "--quiet",
    ])
    .expect_code(2)
    .expect_stderr(&["--mode"]);
    run(&[
        "calibrate",
        "cornell",
        "--eps",
        "1e-3",
        "--seeds",
        "1",
        "--quiet",
    ])
    .expect_code(2)
    .expect_stderr(&["--eps", "--operator hierarchical"]);
    run(&[
        "crosscheck",
        "cornell",
        "--operator",
        "hierarchical",
        "--camera",
        "--quiet",
    ])
    .expect_code(2)
    .expect_stderr(&["--camera"]);
    let json = dir.path().join("c.json");
    let j = json.to_str().expect("utf-8 path");
    let r = run(&[
        "crosscheck",
        "cornell",
        "--operator",
        "hierarchical",
        "--eps",
        "1e-3",
        "--patches",
        "60",
        "--samples",
        "400",
        "--bounces",
        "2",
        "--json",
        j,
        "--quiet",
    ]);
    r.expect_no_panic();
    assert!(matches!(r.code, Some(0 | 3)), "{}", r.stderr);
    let v = read_json(&json);
    assert_eq!(v["operator"], "hierarchical");
    assert_eq!(v["hierarchical"]["eps"], 1e-3);
    assert_eq!(v["config"]["hierarchical"]["eps"], 1e-3);
}

#[test]
fn the_stored_link_factors_are_far_more_accurate_than_the_check_can_see() {
    // What the verdict of (H7) should say: at the default ε the stored
    // link factors (4096 visibility rays, the default quadrature) against a
    // high-accuracy build of the same links (exact visibility to 1e-6 of
    // each factor, quadrature orders 4–12): their bounce terms differ by the figures
    // printed (README), which must stay below 2e-3 per bounce — a tenth of
    // the check's detection threshold (T × 1.002 is caught with
    // probability ≥ 0.9 only at ε ≈ 2e-3 for the dense chain, e08), so a
    // pass is the expected verdict.
    let stored = hierarchical_200(DEFAULT_EPS);
    let mut accurate_cfg = check_config(Some(DEFAULT_EPS)).operator;
    accurate_cfg.visibility.exact_max_occluders = 16;
    accurate_cfg.visibility.exact_max_patches = usize::MAX;
    accurate_cfg.visibility.exact_tolerance = 1e-6;
    accurate_cfg.form_factors.min_order = 4;
    accurate_cfg.form_factors.max_order = 12;
    accurate_cfg.form_factors.order_scale = 6.0;
    let accurate = prepare_hierarchical(
        &builtin::cornell(),
        Discretisation::Count(200),
        &accurate_cfg,
        &HierarchicalConfig { eps: DEFAULT_EPS },
        Solver::Neumann,
        false,
    )
    .expect("accurate");
    let (hs, ha) = (
        stored.op.hierarchical().expect("h"),
        accurate.op.hierarchical().expect("h"),
    );
    println!("stored {:?}\naccurate {:?}", hs.stats, ha.stats);
    let errors = bounce_errors(&stored, &accurate);
    println!("bounce 1..5 stored vs accurate: {errors:?}");
    assert!(errors.iter().all(|&e| e < 2e-3), "{errors:?}");
}

/// Power of the hierarchical check against planted faults, over seeds (a
/// measurement for README, not a pass/fail test: `cargo test --release
/// --features faults --test tests power_of_the_hierarchical -- --ignored
/// --nocapture`). Cornell, 182 patches × 32000 paths, default ε, the
/// operator built once.
#[cfg(feature = "faults")]
#[test]
#[ignore]
fn power_of_the_hierarchical_check() {
    use neumann::trace::Fault;
    use neumann::verify::calibrate::calibration_seed;
    let seeds: usize = std::env::var("POWER_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let scene = builtin::cornell();
    let base = CrossCheckConfig::default();
    let base = with_operator(base, "hierarchical", None).expect("config");
    let prep = prepare_hierarchical(
        &scene,
        base.discretisation,
        &base.operator,
        &HierarchicalConfig { eps: DEFAULT_EPS },
        Solver::Neumann,
        false,
    )
    .expect("prep");
    for (label, scale, fault) in [
        ("T x 1.005", 1.005, None),
        ("uniform pdf mixed in, 0.02", 1.0, Some(Fault::PdfMix(0.02))),
    ] {
        let mut p = prep.clone();
        if scale != 1.0 {
            p.op.scale_transport(scale);
        }
        let (mut fails, mut per_bounce) = (0, vec![0usize; base.bounces + 1]);
        for j in 0..seeds {
            let mut cfg = CrossCheckConfig {
                seed: calibration_seed(base.seed, j as u64),
                ..base.clone()
            };
            cfg.tracer.fault = fault;
            let r = crosscheck_prepared(&scene, &cfg, p.clone(), false)
                .expect("check")
                .report;
            fails += usize::from(r.outcome == Outcome::Fail);
            for b in &r.bounces {
                per_bounce[b.k] += usize::from(b.outcome == Outcome::Fail);
            }
        }
        println!("{label}: detected {fails} of {seeds}; per bounce k = 0..: {per_bounce:?}");
    }
}
