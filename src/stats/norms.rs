//! Norms of per-patch radiance vectors: the area-weighted L2 norm over
//! patches and channels, ‖x‖ = √(Σᵢ Aᵢ Σ_c xᵢ,c²) — the discrete form of
//! the L2 norm of a radiance function over the surfaces — the relative
//! difference of two solutions in it, and the error curve of the Neumann
//! partial sums Sₙ = Σ_{k≤n} Lₖ against a solution, DESIGN (4)–(5).

/// Area-weighted L2 norm over patches and channels.
pub fn area_norm(area: &[f64], x: &[[f64; 3]]) -> f64 {
    x.iter()
        .zip(area)
        .map(|(v, a)| a * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
        .sum::<f64>()
        .sqrt()
}

/// ‖x − reference‖ / ‖reference‖ in the area-weighted norm.
pub fn rel_area_diff(area: &[f64], x: &[[f64; 3]], reference: &[[f64; 3]]) -> f64 {
    let d: Vec<[f64; 3]> = x
        .iter()
        .zip(reference)
        .map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]])
        .collect();
    area_norm(area, &d) / area_norm(area, reference)
}

/// ‖Sₙ − L‖/‖L‖ for n = 0..terms.len(): the partial sums of `terms`
/// (the bounces Lₖ) against the solution `l`.
pub fn partial_sum_errors(area: &[f64], terms: &[Vec<[f64; 3]>], l: &[[f64; 3]]) -> Vec<f64> {
    let mut partial = vec![[0.0; 3]; l.len()];
    terms
        .iter()
        .map(|t| {
            for (s, x) in partial.iter_mut().zip(t) {
                for c in 0..3 {
                    s[c] += x[c];
                }
            }
            rel_area_diff(area, &partial, l)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_sums_of_a_geometric_series_approach_its_sum() {
        // Lₖ = ρᵏ Le with ρ = 1/2 on two patches: L = 2 Le, and
        // ‖Sₙ − L‖/‖L‖ = ρⁿ⁺¹ exactly (every entry scales alike).
        let area = [1.0, 3.0];
        let le = [[1.0, 2.0, 0.5], [0.25, 1.0, 4.0]];
        let terms: Vec<Vec<[f64; 3]>> = (0..6)
            .map(|k| le.iter().map(|v| v.map(|x| x * 0.5f64.powi(k))).collect())
            .collect();
        let l: Vec<[f64; 3]> = le.iter().map(|v| v.map(|x| 2.0 * x)).collect();
        let e = partial_sum_errors(&area, &terms, &l);
        for (n, e) in e.iter().enumerate() {
            // Float bound: a handful of sums of exactly representable terms.
            assert!(
                (e - 0.5f64.powi(n as i32 + 1)).abs() < 1e-15,
                "n = {n}: {e}"
            );
        }
        assert_eq!(area_norm(&area, &[[0.0; 3]; 2]), 0.0);
    }
}
