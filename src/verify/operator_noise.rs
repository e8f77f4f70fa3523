//! The operator's own noise at each bounce (docs/verdict.md (V6)): the
//! covariance of Lₖ = Kᵏ Le that T's sampled visibility puts into each
//! patch's value, for the verdict to add to the tracer's.
//!
//! A sampled pair's estimate of Gᵢⱼ = AᵢFᵢⱼ carries an error δG of known
//! standard deviation σᵢⱼ ([`crate::operator::PairNoise`]), shared by its
//! two entries (δFᵢⱼ = δG/Aᵢ, δFⱼᵢ = δG/Aⱼ), independent between pairs.
//! To first order in δT the bounce terms' errors follow the recursion
//!
//! ```text
//! δL₀ = 0,   δLₖ = R (δT Lₖ₋₁) + K δLₖ₋₁          (V6a)
//! ```
//!
//! (the second-order term R δT δLₖ₋₁ is smaller by the relative noise of a
//! row, τ ≲ 4e-3). Each δLₖ is linear in the independent δG's, so its
//! covariance is Σₖ,ᵢ = E[δLₖ,ᵢ δLₖ,ᵢᵀ]; the recursion is run for R
//! replicates of δG = σ ξ with independent random signs ξ = ±1
//! (E ξ = 0, E ξ² = 1: the estimate Σ̂ = (1/R) Σᵣ δL⁽ʳ⁾ δL⁽ʳ⁾ᵀ is
//! unbiased, with relative error ≈ √(2/R) per entry). At bounce 1 the
//! recursion is exact: Σ₁,ᵢ = Σⱼ (σᵢⱼ/Aᵢ)² (ρᵢ∘Lₒ,ⱼ)(ρᵢ∘Lₒ,ⱼ)ᵀ over the
//! pairs (i, j), which a test checks the replicates against.
//!
//! Errors of T that are not sampling noise (the quadrature of G, the ratio
//! estimator's O(1/n) bias) are not in Σ: they are what the verdict tests.

use crate::operator::Operator;
use crate::radiance::Rgb;
use crate::sampling::{mix64, Pcg32, RandomStream};
use rand_pcg::rand_core::Rng;

/// A 3×3 covariance of one patch's colour.
pub type Cov3 = [[f64; 3]; 3];

/// Replicates of the recursion (V6a) the cross-check runs by default:
/// Σ to ≈ 25% (√(2/32)); the operator's share of a test's variance is a
/// few per cent, so t² is right to ≲ 1% of itself.
pub const DEFAULT_REPLICATES: usize = 32;

/// Σₖ,ᵢ for k = 0..terms.len() (indexed [k][i]) from `replicates` runs of
/// (V6a) with random signs seeded by `seed`; `None` when the operator
/// records no sampling noise (no pair sampled, or a backend without the
/// record) or `replicates` is 0. The same for any thread count: each
/// replicate's signs come from its own stream and the replicates are
/// summed in order.
pub fn bounce_covariances(
    op: &Operator,
    terms: &[Vec<Rgb>],
    replicates: usize,
    seed: u64,
) -> Option<Vec<Vec<Cov3>>> {
    let noise = op.transport_noise()?;
    if noise.is_empty() || replicates == 0 || terms.is_empty() {
        return None;
    }
    let n = op.len();
    let areas = op.areas();
    let rho: Vec<Rgb> = (0..n).map(|i| op.albedo(i)).collect();
    let mut cov = vec![vec![[[0.0; 3]; 3]; n]; terms.len()];
    let mut delta = vec![Rgb::ZERO; n];
    let mut next = vec![Rgb::ZERO; n];
    let mut xi = vec![0.0f64; noise.len()];
    for r in 0..replicates {
        let mut rng = Pcg32::for_item(mix64(seed ^ 0x6f70_6e6f_6973_6531), r as u64, 0);
        for chunk in xi.chunks_mut(32) {
            let bits = rng.next_u32();
            for (b, v) in chunk.iter_mut().enumerate() {
                *v = if (bits >> b) & 1 == 1 { 1.0 } else { -1.0 };
            }
        }
        delta.iter_mut().for_each(|d| *d = Rgb::ZERO);
        for k in 1..terms.len() {
            // K δLₖ₋₁, then + R (δT Lₖ₋₁) pair by pair.
            op.apply_k(&delta, &mut next);
            let prev = &terms[k - 1];
            for (p, &x) in noise.iter().zip(&xi) {
                let (i, j) = (p.i as usize, p.j as usize);
                let dg = p.sd_g * x;
                next[i] += rho[i] * prev[j] * (dg / areas[i]);
                next[j] += rho[j] * prev[i] * (dg / areas[j]);
            }
            std::mem::swap(&mut delta, &mut next);
            for (c, d) in cov[k].iter_mut().zip(&delta) {
                for a in 0..3 {
                    for b in 0..3 {
                        c[a][b] += d[a] * d[b];
                    }
                }
            }
        }
    }
    let inv = 1.0 / replicates as f64;
    for c in cov.iter_mut().flatten() {
        c.iter_mut().flatten().for_each(|x| *x *= inv);
    }
    Some(cov)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operator::{PairNoise, TransportMatrix};

    /// Three patches, patch 0 emitting; pairs (0, 1) and (1, 2) sampled.
    fn noisy_operator() -> (Operator, Vec<Rgb>, [f64; 3]) {
        let areas = [1.0, 2.0, 0.5];
        // G symmetric, F_ij = G_ij / A_i.
        let g = [[0.0, 0.3, 0.1], [0.3, 0.0, 0.2], [0.1, 0.2, 0.0]];
        let data: Vec<f64> = (0..9).map(|k| g[k / 3][k % 3] / areas[k / 3]).collect();
        let noise = vec![
            PairNoise {
                i: 0,
                j: 1,
                sd_g: 0.01,
            },
            PairNoise {
                i: 1,
                j: 2,
                sd_g: 0.004,
            },
        ];
        let t = TransportMatrix::from_row_major(3, data).with_noise(noise);
        let rho = vec![
            Rgb::new(0.5, 0.4, 0.3),
            Rgb::new(0.7, 0.2, 0.1),
            Rgb::new(0.3, 0.6, 0.9),
        ];
        let op = Operator::from_parts(t, rho, areas.to_vec());
        let le = vec![Rgb::new(1.0, 1.0, 1.0), Rgb::ZERO, Rgb::ZERO];
        (op, le, areas)
    }

    #[test]
    fn bounce_one_covariance_matches_its_closed_form() {
        let (op, le, areas) = noisy_operator();
        let terms = crate::solve::bounce_terms(&op, &le, 3);
        let cov = bounce_covariances(&op, &terms, 4096, 7).expect("noise recorded");
        // Σ₁: only pair (0, 1) reaches the emitter: patch 1 gets
        // ρ₁ Le₀ δG/A₁, so Σ₁,₁ = (0.01/2)² (ρ₁∘Le₀)(ρ₁∘Le₀)ᵀ and the other
        // rows 0 (patch 0 sees no emitter through a sampled pair with
        // non-zero L₀ at its other end; patch 2's pair is with patch 1).
        let r1 = op.albedo(1);
        let s2 = (0.01 / areas[1]) * (0.01 / areas[1]);
        for a in 0..3 {
            for b in 0..3 {
                let want = s2 * r1[a] * r1[b];
                let got = cov[1][1][a][b];
                // Random signs on one pair: every replicate gives the same
                // square, so the estimate is exact.
                assert!(
                    (got - want).abs() <= 1e-12 * want.abs().max(1e-30),
                    "{a}{b}: {got} vs {want}"
                );
                assert_eq!(cov[1][0][a][b], 0.0);
                assert_eq!(cov[1][2][a][b], 0.0);
            }
        }
    }

    #[test]
    fn later_bounces_match_the_first_order_propagation() {
        // Σ₂ exactly, by linearity: δL₂ = Σ_p ξ_p v_p with v_p the response
        // to a unit δG on pair p alone, so Σ₂ = Σ_p v_p v_pᵀ. The replicate
        // estimate must agree within its relative error √(2/R) ≈ 2.2% at
        // R = 4096 (5σ: 11%).
        let (op, le, _) = noisy_operator();
        let terms = crate::solve::bounce_terms(&op, &le, 2);
        let cov = bounce_covariances(&op, &terms, 4096, 11).expect("noise recorded");
        let noise = op.transport_noise().unwrap().to_vec();
        let mut exact = vec![[[0.0; 3]; 3]; 3];
        for p in &noise {
            // One pair's noise alone, through (V6a) with ξ = 1.
            let t = TransportMatrix::from_row_major(
                3,
                (0..9).map(|k| op.form_factor(k / 3, k % 3)).collect(),
            )
            .with_noise(vec![*p]);
            let one = Operator::from_parts(
                t,
                (0..3).map(|i| op.albedo(i)).collect(),
                op.areas().to_vec(),
            );
            let c = bounce_covariances(&one, &terms, 1, 0).unwrap();
            for (e, ci) in exact.iter_mut().zip(&c[2]) {
                for a in 0..3 {
                    for b in 0..3 {
                        e[a][b] += ci[a][b];
                    }
                }
            }
        }
        for i in 0..3 {
            for a in 0..3 {
                let (got, want) = (cov[2][i][a][a], exact[i][a][a]);
                assert!(want > 0.0, "patch {i} channel {a} has noise at bounce 2");
                assert!(
                    (got / want - 1.0).abs() < 0.11,
                    "patch {i} channel {a}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn no_record_no_covariance() {
        let t = TransportMatrix::from_row_major(2, vec![0.0, 0.5, 0.5, 0.0]);
        let op = Operator::from_parts(t, vec![Rgb::new(0.5, 0.5, 0.5); 2], vec![1.0, 1.0]);
        let terms = crate::solve::bounce_terms(&op, &[Rgb::new(1.0, 1.0, 1.0), Rgb::ZERO], 2);
        assert!(bounce_covariances(&op, &terms, 32, 1).is_none());
    }
}
