//! Rung 1 (closed form): the furnace — a closed cube, uniform albedo ρ and
//! emission Le — has Lₖ = ρᵏ Le, L = Le/(1 − ρ) and Sₙ = Le(1 − ρⁿ⁺¹)/(1 − ρ)
//! (CONTRACT.md "Scene files"). That is exact only to the accuracy
//! of the row sums of T, so the row sums are asserted first.
//!
//! The 1e-6 checks use the tightened quadrature [`TIGHT`]: at default
//! settings the rows are only within ~2e-5 of 1 (measured on 2026-12-12),
//! which gives Lₖ errors up to k·2e-5 (8e-5 at k = 8) and, for ρ = 0.99, a
//! total off by 8e-4 — the tolerance stays 1e-6 and the quadrature is
//! tightened instead. At default settings the furnace is checked against the
//! rigorous bounds that the row sums imply.

use crate::common::{
    furnace_default, furnace_operator, furnace_tight, Assembled, FURNACE_COUNTS, TIGHT,
};
use neumann::solve::{solve, SolveConfig};

/// The accuracy for the furnace (relative).
const EXACT_TOL: f64 = 1e-6;

/// Row-sum accuracy the 1e-6 checks need: the ρ = 0.99 total's error is
/// about max|rᵢ − 1|·ρ/(1 − ρ) ≈ 99·e, so e ≤ 1e-8 keeps it ≤ 1e-6
/// (derivation). Measured on 2026-12-12 with `TIGHT`: 1.1e-10.
const TIGHT_ROW_TOL: f64 = 1e-8;

/// Bounces kept (default of `neumann solve` is 8; 16 checks the geometric
/// decay further).
const BOUNCES: usize = 16;

fn tight(index: usize) -> &'static Assembled {
    let a = furnace_tight(index);
    assert_eq!(a.n(), FURNACE_COUNTS[index], "furnace patch count");
    a
}

#[test]
fn furnace_rows_sum_to_one_with_tight_quadrature() {
    for index in 0..FURNACE_COUNTS.len() {
        let a = tight(index);
        let e = a.row_sum_error();
        assert!(
            e <= TIGHT_ROW_TOL,
            "furnace {} patches, {TIGHT:?}: max |row sum − 1| = {e:e} > {TIGHT_ROW_TOL:e}",
            a.n()
        );
        // Tightening must help where the default is off by more than
        // rounding: the tight rows at least 100× closer (empirical margin).
        // Near pairs are exact to ~1e-13 by the double contour (F4), so a
        // furnace whose pairs are all near (6 patches: 1.1e-14 at the
        // defaults, measured) is at rounding either way.
        let d = furnace_default(index).row_sum_error();
        assert!(
            e * 100.0 <= d || d <= 1e-12,
            "tight quadrature not closer: {e:e} vs default {d:e}"
        );
    }
}

#[test]
fn furnace_bounce_k_equals_albedo_power() {
    for rho_s in ["0.5", "0.99"] {
        let rho: f64 = rho_s.parse().unwrap();
        for index in 0..FURNACE_COUNTS.len() {
            let a = tight(index);
            let (op, le) = furnace_operator(a, rho_s);
            let sr = op.spectral_radius(1e-9, 10_000);
            let cfg = SolveConfig {
                bounces: BOUNCES,
                ..Default::default()
            };
            let r = solve(&op, &le, &sr, &cfg).expect("furnace solves");
            assert!(r.converged, "ρ = {rho}, {} patches: not converged", a.n());
            assert_eq!(r.bounces.len(), BOUNCES + 1);
            for (k, term) in r.bounces.iter().enumerate() {
                let expected = rho.powi(k as i32);
                for (i, v) in term.iter().enumerate() {
                    for c in 0..3 {
                        // Tolerance: the 1e-6 relative (row sums
                        // within 1e-8 make the error ≤ k·1e-8).
                        assert_close!(
                            v[c],
                            expected * le[i][c],
                            rel <= EXACT_TOL,
                            "ρ = {rho}, {} patches, bounce {k}, patch {i}, channel {c}",
                            a.n()
                        );
                    }
                }
            }
            for (i, v) in r.total.iter().enumerate() {
                for c in 0..3 {
                    // Tolerance: the 1e-6 relative; the error is
                    // ≈ e·ρ/(1−ρ) ≤ 1e-6 for e ≤ 1e-8, plus the Neumann
                    // tail ≤ √N·1e-10/(1−ρ) ≈ 2.5e-7 absolute at N = 600.
                    assert_close!(
                        v[c],
                        le[i][c] / (1.0 - rho),
                        rel <= EXACT_TOL,
                        "ρ = {rho}, {} patches, total, patch {i}, channel {c}",
                        a.n()
                    );
                }
            }
        }
    }
}

#[test]
fn furnace_neumann_partial_sums_match_geometric_series() {
    for rho_s in ["0.5", "0.99"] {
        let rho: f64 = rho_s.parse().unwrap();
        for index in 0..FURNACE_COUNTS.len() {
            let a = tight(index);
            let (op, le) = furnace_operator(a, rho_s);
            let sr = op.spectral_radius(1e-9, 10_000);
            for n in [0usize, 1, 2, 5, 8, 16] {
                // A Neumann solve cut off after n iterations returns Sₙ.
                let cfg = SolveConfig {
                    bounces: n,
                    max_iterations: n,
                    ..Default::default()
                };
                let r = solve(&op, &le, &sr, &cfg).expect("furnace solves");
                let expected = (1.0 - rho.powi(n as i32 + 1)) / (1.0 - rho);
                for (i, v) in r.total.iter().enumerate() {
                    // Tolerance: the 1e-6 relative (each of the
                    // n + 1 terms is within n·1e-8 of ρᵏ).
                    assert_close!(
                        v[0],
                        le[i][0] * expected,
                        rel <= EXACT_TOL,
                        "ρ = {rho}, {} patches, S_{n}, patch {i}",
                        a.n()
                    );
                }
                // And Sₙ is the sum of the kept bounce terms; rounding of n + 1
                // additions of positive terms, bound (n + 1)·u, ×10 margin.
                for (i, v) in r.total.iter().enumerate() {
                    let s: f64 = r.bounces.iter().map(|b| b[i][0]).sum();
                    assert_close!(v[0], s, rel <= 10.0 * (n as f64 + 1.0) * crate::common::U);
                }
            }
        }
    }
}

#[test]
fn furnace_bounces_within_row_sum_bounds_at_default_settings() {
    // At default settings: T ≥ 0 with row sums in [r_min, r_max] gives, for
    // Le = 1, (ρ r_min)ᵏ ≤ Lₖ ≤ (ρ r_max)ᵏ and 1/(1 − ρ r_min) ≤ L ≤
    // 1/(1 − ρ r_max), exactly. Slack: rounding of k mat-vecs of N terms,
    // bound k·N·u ≤ 16·600·1.1e-16 ≈ 1e-12 relative; the total's lower bound
    // also allows the Neumann tail, ≤ √N·1e-10·ρ/(1−ρ) absolute (≤ 3e-9
    // relative).
    for rho_s in ["0.5", "0.99"] {
        let rho: f64 = rho_s.parse().unwrap();
        for index in 0..FURNACE_COUNTS.len() {
            let a = furnace_default(index);
            let (lo, hi) = a.row_sum_range();
            let (op, le) = furnace_operator(a, rho_s);
            let sr = op.spectral_radius(1e-9, 10_000);
            let cfg = SolveConfig {
                bounces: BOUNCES,
                ..Default::default()
            };
            let r = solve(&op, &le, &sr, &cfg).expect("furnace solves");
            let round = 1e-12;
            let mut worst_bounce: f64 = 0.0;
            for (k, term) in r.bounces.iter().enumerate() {
                let (b_lo, b_hi) = ((rho * lo).powi(k as i32), (rho * hi).powi(k as i32));
                for (i, v) in term.iter().enumerate() {
                    let x = v[0];
                    assert!(
                        x >= b_lo * (1.0 - round) && x <= b_hi * (1.0 + round),
                        "ρ = {rho}, {} patches, bounce {k}, patch {i}: {x} outside [{b_lo}, {b_hi}]",
                        a.n()
                    );
                    worst_bounce = worst_bounce.max((x / rho.powi(k as i32) - 1.0).abs());
                }
            }
            let (t_lo, t_hi) = (1.0 / (1.0 - rho * lo), 1.0 / (1.0 - rho * hi));
            let mut worst_total: f64 = 0.0;
            for (i, v) in r.total.iter().enumerate() {
                let x = v[0];
                assert!(
                    x >= t_lo * (1.0 - 1e-8) && x <= t_hi * (1.0 + round),
                    "ρ = {rho}, {} patches, total, patch {i}: {x} outside [{t_lo}, {t_hi}]",
                    a.n()
                );
                worst_total = worst_total.max((x * (1.0 - rho) - 1.0).abs());
            }
            eprintln!(
                "furnace default settings, ρ = {rho}, {} patches: rows in [1{:+.1e}, 1{:+.1e}], worst bounce error {worst_bounce:.1e}, worst total error {worst_total:.1e}",
                a.n(),
                lo - 1.0,
                hi - 1.0
            );
        }
    }
}
