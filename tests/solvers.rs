//! Rung 2 (cross-implementation, deterministic): the five solvers of
//! `neumann::solve` give the same L on the Cornell box (310 patches, default
//! settings) and on a furnace with a different albedo per channel; Jacobi's
//! iterates are Neumann's partial sums (DESIGN "The mathematics").
//!
//! Agreement is measured two ways: the area-weighted L2 norm of
//! `run::area_norm`, ‖x − x_LU‖_A/‖x_LU‖_A, and the max norm,
//! max|x − x_LU|/max|x_LU| over patches and channels.

use crate::common::{
    cornell_300, furnace_operator, furnace_tight, max_abs, max_abs_diff, residual_from_entries, U,
};
use neumann::operator::Operator;
use neumann::radiance::Rgb;
use neumann::run::area_norm;
use neumann::solve::{bounce_terms, solve, SolveConfig, SolveReport, Solver};

/// The agreement with LU (relative).
const AGREE_TOL: f64 = 1e-6;

fn run(op: &Operator, le: &[Rgb], solver: Solver, max_iterations: usize) -> SolveReport {
    let sr = op.spectral_radius(1e-6, 2000);
    let cfg = SolveConfig {
        solver,
        max_iterations,
        ..Default::default()
    };
    solve(op, le, &sr, &cfg).unwrap_or_else(|e| panic!("{} refused: {e}", solver.label()))
}

fn check_agreement(op: &Operator, le: &[Rgb], what: &str) -> Vec<SolveReport> {
    let tol = SolveConfig::default().tol;
    let lu = run(op, le, Solver::Lu, 100_000);
    let lu_norm = area_norm(op.areas(), &lu.total);
    let mut reports = Vec::new();
    for (solver, label) in Solver::ALL {
        let r = run(op, le, solver, 100_000);
        assert!(r.converged, "{what}: {label} did not converge");
        // The reported residual reached tol, and so does the residual of
        // the returned x recomputed from the entries of T (for LU: rounding
        // only, far below tol).
        let last = *r.residual_history.last().expect("a residual history");
        assert!(
            last <= tol,
            "{what}: {label} last residual {last:e} > {tol:e}"
        );
        let check = residual_from_entries(op, le, &r.total);
        assert!(
            check <= tol,
            "{what}: {label} residual of the returned L is {check:e} > {tol:e}"
        );
        // Agreement with the LU reference (the 1e-6 relative, in
        // both norms).
        let diff: Vec<Rgb> = r
            .total
            .iter()
            .zip(&lu.total)
            .map(|(&a, &b)| a - b)
            .collect();
        let rel_area = area_norm(op.areas(), &diff) / lu_norm;
        assert!(
            rel_area <= AGREE_TOL,
            "{what}: {label} vs LU, area-weighted L2: {rel_area:e} > {AGREE_TOL:e}"
        );
        let rel_max = max_abs_diff(&r.total, &lu.total) / max_abs(&lu.total);
        assert!(
            rel_max <= AGREE_TOL,
            "{what}: {label} vs LU, max norm: {rel_max:e} > {AGREE_TOL:e}"
        );
        // Every solver reports the same bounce terms Lₖ = Kᵏ Le: the same
        // mat-vecs in the same order, so bit for bit.
        assert!(
            r.bounces == lu.bounces,
            "{what}: {label} bounce terms differ from the others"
        );
        reports.push(r);
    }
    reports
}

fn iterations(reports: &[SolveReport], solver: Solver) -> usize {
    reports
        .iter()
        .find(|r| r.solver == solver)
        .map(|r| r.iterations)
        .expect("every solver ran")
}

#[test]
fn solvers_agree_with_lu_on_the_cornell_box() {
    let a = cornell_300();
    assert!(
        (250..=350).contains(&a.n()),
        "about 300 patches, got {}",
        a.n()
    );
    let op = a.operator();
    let reports = check_agreement(&op, &a.le(), "cornell");
    let (jacobi, gs) = (
        iterations(&reports, Solver::Jacobi),
        iterations(&reports, Solver::GaussSeidel),
    );
    assert!(
        gs < jacobi,
        "cornell: Gauss–Seidel took {gs} sweeps, Jacobi {jacobi} iterations"
    );
}

#[test]
fn solvers_agree_with_lu_and_closed_form_on_a_furnace() {
    // Albedo 0.9 / 0.5 / 0.2 per channel: each channel converges at its own
    // rate; exact answer 1/(1 − ρ_c) per channel.
    let a = furnace_tight(1);
    let (op, le) = furnace_operator(a, "[0.9,0.5,0.2]");
    let reports = check_agreement(&op, &le, "furnace");
    for r in &reports {
        for (i, v) in r.total.iter().enumerate() {
            for (c, rho) in [0.9, 0.5, 0.2].iter().enumerate() {
                // Tolerance: the 1e-6 (tight quadrature, rows within
                // 1e-8 of 1, so the discretised answer is within 1e-7).
                assert_close!(
                    v[c],
                    1.0 / (1.0 - rho),
                    rel <= AGREE_TOL,
                    "{}: patch {i}, channel {c}",
                    r.solver.label()
                );
            }
        }
    }
    let (jacobi, gs) = (
        iterations(&reports, Solver::Jacobi),
        iterations(&reports, Solver::GaussSeidel),
    );
    assert!(
        gs < jacobi,
        "furnace: Gauss–Seidel took {gs} sweeps, Jacobi {jacobi} iterations"
    );
}

#[test]
fn solvers_jacobi_iterates_equal_neumann_partial_sums() {
    let a = cornell_300();
    let op = a.operator();
    let le = a.le();
    let terms = bounce_terms(&op, &le, 20);
    for m in [1usize, 2, 3, 5, 10, 20] {
        // Jacobi from x⁰ = Le stopped after m iterations returns xᵐ; the
        // Neumann solve stopped after m terms returns Sₘ = Σ_{k≤m} Lₖ.
        let jacobi = run(&op, &le, Solver::Jacobi, m);
        let neumann = run(&op, &le, Solver::Neumann, m);
        assert_eq!(jacobi.iterations, m);
        assert_eq!(neumann.iterations, m);
        let mut s_m = le.clone();
        for t in &terms[1..=m] {
            for (s, x) in s_m.iter_mut().zip(t) {
                for c in 0..3 {
                    s[c] += x[c];
                }
            }
        }
        // Tolerance: the iterates differ only in rounding — m mat-vecs of
        // N = 310 terms, bound m·N·u ≤ 20·310·1.1e-16 ≈ 7e-13 relative
        // (Higham's γ_N per dot product, accumulated), ×10 margin.
        let tol = 10.0 * m as f64 * a.n() as f64 * U;
        let scale = max_abs(&s_m);
        let dj = max_abs_diff(&jacobi.total, &s_m) / scale;
        let dn = max_abs_diff(&neumann.total, &s_m) / scale;
        assert!(dj <= tol, "Jacobi x^{m} vs S_{m}: {dj:e} > {tol:e}");
        assert!(
            dn <= tol,
            "Neumann S_{m} vs Σ bounce terms: {dn:e} > {tol:e}"
        );
    }
}

fn lu_in_pool(op: &Operator, le: &[Rgb], threads: usize) -> SolveReport {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool")
        .install(|| run(op, le, Solver::Lu, 1))
}

#[test]
fn solvers_lu_is_bit_identical_at_one_and_two_threads_where_faer_runs_in_parallel() {
    // solve::lu factors channel 2 with faer's parallel LU at a fixed degree
    // of 2 (channels 0 and 1 side by side, sequential each). 310 patches
    // may sit below faer's parallel thresholds, so this is a dense K of
    // 1,200 unknowns: seeded random rows of T summing to 0.95, a
    // different albedo per channel. The same bits at 1 and 2 threads, and
    // the refinement still reaches the residual of an f64 solve.
    use neumann::operator::transport::TransportMatrix;
    use neumann::sampling::{Pcg32, RandomStream};
    let n = 1200;
    let mut data = vec![0.0; n * n];
    for (i, row) in data.chunks_mut(n).enumerate() {
        let mut rng = Pcg32::for_item(11, i as u64, 0);
        for (j, f) in row.iter_mut().enumerate() {
            *f = if i == j { 0.0 } else { rng.next_f64() };
        }
        let s: f64 = row.iter().sum();
        row.iter_mut().for_each(|f| *f *= 0.95 / s);
    }
    let rho = vec![Rgb::new(0.9, 0.6, 0.3); n];
    let op = Operator::from_parts(TransportMatrix::from_row_major(n, data), rho, vec![1.0; n]);
    let le: Vec<Rgb> = (0..n)
        .map(|i| {
            if i % 97 == 0 {
                Rgb::new(1.0, 2.0, 3.0)
            } else {
                Rgb::ZERO
            }
        })
        .collect();
    let two = lu_in_pool(&op, &le, 2);
    let one = lu_in_pool(&op, &le, 1);
    assert!(two.total == one.total, "LU differs between 1 and 2 threads");
    assert!(two.converged);
    let res = residual_from_entries(&op, &le, &two.total);
    assert!(res <= 1e-12, "LU residual {res:e}");
}

#[test]
fn solvers_mixed_precision_lu_matches_neumann_at_any_thread_count() {
    // The blocked f32 LU refined in f64 (solve::lu) against Neumann summed
    // to a residual of 1e-13 on the Cornell box (310 patches).
    let a = cornell_300();
    let op = a.operator();
    let le = a.le();
    let lu = lu_in_pool(&op, &le, 2);
    // The same bits with one thread and with two: each channel's factor is
    // sequential, the refinement's mat-vecs are row by row.
    let lu1 = lu_in_pool(&op, &le, 1);
    assert!(lu.total == lu1.total, "LU differs between 1 and 2 threads");
    // Refined to 1e-3·min(tol, floor) = 1e-13 per channel: an unrefined
    // f32 solution would leave ~1e-7.
    let res = residual_from_entries(&op, &le, &lu.total);
    assert!(lu.converged);
    assert!(res <= 1e-12, "LU residual {res:e}");
    let sr = op.spectral_radius(1e-6, 2000);
    let neumann = solve(
        &op,
        &le,
        &sr,
        &SolveConfig {
            tol: 1e-13,
            ..Default::default()
        },
    )
    .expect("Neumann solves");
    // Both residuals ≤ 1e-12 relative; the error of each is at most its
    // residual over 1 − ‖K‖ (rows of K sum to ≤ 0.89 here: ×10), so they
    // agree to ~2e-11 relative; 1e-10 leaves a margin of 5.
    let rel = max_abs_diff(&lu.total, &neumann.total) / max_abs(&lu.total);
    assert!(rel <= 1e-10, "LU vs Neumann: {rel:e}");
}

#[test]
fn solvers_lu_falls_back_to_f64_when_the_f32_factor_is_too_coarse() {
    // Albedo 1 − 1e-7 in the closed furnace (6 walls, T scaled so that its
    // rows sum to 1): cond(I − K) ≈ 2e7, so one f32 refinement step
    // contracts the error by cond·ε₃₂ ≈ 1.2 — it stalls, and the channel is
    // factored again in f64. The returned L must still meet LU's converged
    // rule (residual ≤ max(tol, floor) = 1e-8) and be 1/(1 − ρ).
    let a = furnace_tight(0);
    let (mut op, le) = furnace_operator(a, "0.9999999");
    let rows = op.row_sums();
    op.scale_transport(rows.len() as f64 / rows.iter().sum::<f64>());
    let dev = op
        .row_sums()
        .iter()
        .map(|r| (r - 1.0).abs())
        .fold(0.0, f64::max);
    let sr = op.spectral_radius(1e-9, 100_000);
    let cfg = SolveConfig {
        solver: Solver::Lu,
        closed_tol: 1e-12,
        ..Default::default()
    };
    let r = solve(&op, &le, &sr, &cfg).expect("not singular: albedo below 1");
    let res = residual_from_entries(&op, &le, &r.total);
    assert!(r.converged && res <= 1e-8, "residual {res:e}");
    // L = Le/(1 − ρ r): a row off 1 by dev moves it by dev·ρ/(1 − ρ) ≈
    // 1e7·dev relative; rounding in f64 adds cond·ε ≈ 2e-9.
    let tol = 2.0 * 1e7 * dev + 1e-6;
    for v in &r.total {
        assert_close!(v[0], le[0][0] / 1e-7, rel <= tol, "furnace near ρ = 1");
    }
}
