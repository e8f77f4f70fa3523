//! Norms of per-patch radiance vectors: the area-weighted L2 norm over
//! patches and channels, ‖x‖ = √(Σᵢ Aᵢ Σ_c xᵢ,c²) — the discrete form of
//! the L2 norm of a radiance function over the surfaces — the relative
//! difference of two solutions in it, and the error curve of the Neumann
//! partial sums Sₙ = Σ_{k≤n} Lₖ against a solution, DESIGN (4)–(5).

use crate::radiance::Rgb;

/// Area-weighted L2 norm over patches and channels.
pub fn area_norm(area: &[f64], x: &[Rgb]) -> f64 {
    x.iter()
        .zip(area)
        .map(|(v, a)| a * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
        .sum::<f64>()
        .sqrt()
}

/// ‖x − reference‖ / ‖reference‖ in the area-weighted norm.
pub fn rel_area_diff(area: &[f64], x: &[Rgb], reference: &[Rgb]) -> f64 {
    let d: Vec<Rgb> = x.iter().zip(reference).map(|(&a, &b)| a - b).collect();
    area_norm(area, &d) / area_norm(area, reference)
}

/// ‖Sₙ − L‖/‖L‖ for n = 0..terms.len(): the partial sums of `terms`
/// (the bounces Lₖ) against the solution `l`.
pub fn partial_sum_errors(area: &[f64], terms: &[Vec<Rgb>], l: &[Rgb]) -> Vec<f64> {
    let mut partial = vec![Rgb::ZERO; l.len()];
    terms
        .iter()
        .map(|t| {
            for (s, x) in partial.iter_mut().zip(t) {
                *s += *x;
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
        let le = [Rgb::new(1.0, 2.0, 0.5), Rgb::new(0.25, 1.0, 4.0)];
        let terms: Vec<Vec<Rgb>> = (0..6)
            .map(|k| le.iter().map(|v| v.map(|x| x * 0.5f64.powi(k))).collect())
            .collect();
        let l: Vec<Rgb> = le.iter().map(|v| v.map(|x| 2.0 * x)).collect();
        let e = partial_sum_errors(&area, &terms, &l);
        for (n, e) in e.iter().enumerate() {
            // Float bound: a handful of sums of exactly representable terms.
            assert!(
                (e - 0.5f64.powi(n as i32 + 1)).abs() < 1e-15,
                "n = {n}: {e}"
            );
        }
        assert_eq!(area_norm(&area, &[Rgb::ZERO; 2]), 0.0);
    }
}
