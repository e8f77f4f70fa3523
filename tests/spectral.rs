//! The spectral radius ρ(K) that governs DESIGN (5): power iteration with
//! Collatz–Wielandt bounds (`Operator::spectral_radius`) against an
//! independent eigen-decomposition.
//!
//! Independent reference: K = R T with T = A⁻¹G, G symmetric (reciprocity),
//! so K is similar to the symmetric S = D^½ G D^½, D = R A⁻¹ (diagonal,
//! positive); ρ(K) is the largest |eigenvalue| of S (nalgebra's
//! `SymmetricEigen`).

use crate::common::{assemble, cornell_300, furnace_operator, furnace_tight, scene};
use neumann::operator::{Operator, OperatorConfig};
use neumann::patches::Discretisation;

/// ρ(K) of one channel from the symmetric similar matrix.
fn reference_spectral_radius(op: &Operator, c: usize) -> f64 {
    let n = op.len();
    let d: Vec<f64> = (0..n)
        .map(|i| (op.albedo(i)[c] / op.areas()[i]).sqrt())
        .collect();
    let s = nalgebra::DMatrix::from_fn(n, n, |i, j| {
        // Gᵢⱼ = AᵢFᵢⱼ, symmetrised (the two sides agree to 4u anyway).
        let a = op.areas();
        let g = 0.5 * (a[i] * op.form_factor(i, j) + a[j] * op.form_factor(j, i));
        d[i] * g * d[j]
    });
    s.symmetric_eigenvalues()
        .iter()
        .map(|x| x.abs())
        .fold(0.0, f64::max)
}

#[test]
fn spectral_radius_furnace_equals_albedo() {
    for n in [24, 200] {
        let a = assemble(
            scene("furnace", &[]),
            Discretisation::Count(n),
            &OperatorConfig::default(),
        );
        let (lo, hi) = a.row_sum_range();
        for rho_s in ["0.5", "0.9"] {
            let rho: f64 = rho_s.parse().unwrap();
            let (op, _) = furnace_operator(&a, rho_s);
            let sr = op.spectral_radius(1e-9, 10_000);
            let exact = reference_spectral_radius(&op, 0);
            for c in 0..3 {
                // ρ(K) = ρ for row sums 1; the 1e-3 tolerance (the
                // documented row-sum accuracy, times ρ < 1).
                assert_close!(
                    sr.estimate[c],
                    rho,
                    abs <= 1e-3,
                    "{} patches, channel {c}",
                    a.n()
                );
                // The bracket holds the true ρ(K) of the discretised K
                // (slack: eigen-solver rounding, ~N·u·‖S‖ ≤ 1e-13).
                assert!(
                    sr.lower[c] <= exact + 1e-12 && exact <= sr.upper[c] + 1e-12,
                    "{} patches: ρ(K) = {exact} outside the bracket {sr:?}",
                    a.n()
                );
                // Perron–Frobenius: ρ·r_min ≤ ρ(K) ≤ ρ·r_max, so the bracket
                // must meet that interval.
                assert!(
                    sr.lower[c] <= rho * hi + 1e-12 && sr.upper[c] >= rho * lo - 1e-12,
                    "bracket {sr:?} misses [{}, {}]",
                    rho * lo,
                    rho * hi
                );
                // The estimate meets the requested relative tolerance 1e-9
                // (bracket width ≤ 1e-9·estimate when the iteration stops).
                assert_close!(sr.estimate[c], exact, rel <= 1e-9, "{} patches", a.n());
            }
        }
    }
}

#[test]
fn spectral_radius_tight_furnace_bracket_contains_the_albedo() {
    // With rows within 1e-8 of 1 (tight quadrature), ρ(K) ∈ ρ·[r_min, r_max]
    // is within 1e-8·ρ of ρ; the bracket, converged to 1e-12 relative, holds
    // it within that.
    let a = furnace_tight(1);
    let (lo, hi) = a.row_sum_range();
    for rho_s in ["0.5", "0.99"] {
        let rho: f64 = rho_s.parse().unwrap();
        let (op, _) = furnace_operator(a, rho_s);
        let sr = op.spectral_radius(1e-12, 100_000);
        for c in 0..3 {
            assert!(
                sr.lower[c] <= rho * hi * (1.0 + 1e-12) && sr.upper[c] >= rho * lo * (1.0 - 1e-12),
                "bracket {sr:?} misses ρ·[r_min, r_max] = [{}, {}]",
                rho * lo,
                rho * hi
            );
            assert_close!(sr.lower[c], rho, rel <= 1e-8);
            assert_close!(sr.upper[c], rho, rel <= 1e-8);
        }
    }
}

#[test]
fn spectral_radius_cornell_is_bracketed_per_channel() {
    let a = cornell_300();
    let op = a.operator();
    // The tolerance `run::prepare` asks for.
    let sr = op.spectral_radius(1e-6, 2000);
    for c in 0..3 {
        let exact = reference_spectral_radius(&op, c);
        assert!(
            exact > 0.0 && exact < 1.0,
            "channel {c}: ρ(K) = {exact} (an open box with albedo < 1)"
        );
        // Slack: eigen-solver rounding (~N·u·‖S‖ ≤ 1e-13).
        assert!(
            sr.lower[c] <= exact + 1e-12 && exact <= sr.upper[c] + 1e-12,
            "channel {c}: ρ(K) = {exact} outside the bracket [{}, {}]",
            sr.lower[c],
            sr.upper[c]
        );
        // The estimate meets the tolerance asked for (1e-6 relative).
        assert_close!(sr.estimate[c], exact, rel <= 1e-6, "channel {c}");
    }
    // ρ(K) ≤ ‖K‖∞ = maxᵢ ρᵢ Σⱼ Fᵢⱼ (any matrix norm bounds ρ).
    let norm_inf = (0..op.len())
        .zip(op.row_sums())
        .map(|(i, s)| {
            let r = op.albedo(i);
            r[0].max(r[1]).max(r[2]) * s
        })
        .fold(0.0, f64::max);
    assert!(
        sr.max() <= norm_inf,
        "ρ(K) = {} > ‖K‖∞ = {norm_inf}",
        sr.max()
    );
}

/// Cornell has zero rows (its light: albedo 0 or no patch in view): one pinned the Collatz–Wielandt
/// lower bound at 0, so the "rigorous" bracket said nothing. On the rows
/// that can carry light around a cycle the bound is rigorous and tight.
// See: issue 15 (ρ(K) bracket)
#[test]
fn r15_spectral_radius_lower_bound_is_meaningful_with_zero_rows() {
    let a = cornell_300();
    let op = a.operator();
    let rows = op.row_sums();
    let zero = |i: usize, c: usize| op.albedo(i)[c] * rows[i] == 0.0;
    let zero_rows = (0..op.len())
        .filter(|&i| (0..3).any(|c| zero(i, c)))
        .count();
    assert!(zero_rows > 0, "the fixture lost its zero rows");
    let cyclic = op.cyclic_rows();
    assert!(
        (0..op.len()).all(|i| (0..3).all(|c| !(zero(i, c) && cyclic[i][c]))),
        "a zero row was kept in S"
    );
    let sr = op.spectral_radius(1e-6, 2000);
    for c in 0..3 {
        let exact = reference_spectral_radius(&op, c);
        // Rigorous (slack: eigen-solver rounding, 1e-12) and near ρ(K):
        // the iteration may stop on a settled estimate before the bracket
        // is 1e-6 wide (K_SS is reducible: measured 5e-5 relative in the
        // blue channel on 2026-12-16), so 1e-3 relative.
        assert!(
            sr.lower[c] <= exact + 1e-12 && sr.lower[c] >= exact * (1.0 - 1e-3),
            "channel {c}: lower bound {} for ρ(K) = {exact}",
            sr.lower[c]
        );
        assert!(sr.upper[c] >= exact - 1e-12, "channel {c}: {sr:?}");
    }
    // Albedo 0 everywhere: K = 0 is nilpotent, ρ(K) = 0 exactly.
    let f = scene("furnace", &[("albedo", "0")]);
    let a0 = assemble(f, Discretisation::Count(24), &OperatorConfig::default());
    let sr0 = a0.operator().spectral_radius(1e-6, 100);
    assert_eq!(
        (sr0.lower.0, sr0.upper.0, sr0.estimate.0),
        ([0.0; 3], [0.0; 3], [0.0; 3])
    );
}
