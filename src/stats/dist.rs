//! Distribution functions: tails and quantiles of the normal, χ², F and Beta
//! distributions (statrs), the Šidák threshold, the Clopper–Pearson interval
//! and the Kolmogorov–Smirnov distance from uniform.

use statrs::distribution::{Beta, ChiSquared, ContinuousCDF, FisherSnedecor, Normal};

/// Upper regularised incomplete gamma Q(a, x) = Γ(a, x)/Γ(a).
pub fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    statrs::function::gamma::gamma_ur(a, x)
}

/// P(χ²_dof ≥ x).
pub fn chi2_upper(dof: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    ChiSquared::new(dof).map(|d| d.sf(x)).unwrap_or(f64::NAN)
}

/// P(F(d1, d2) ≥ x).
pub fn f_upper(d1: f64, d2: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    FisherSnedecor::new(d1, d2)
        .map(|d| d.sf(x))
        .unwrap_or(f64::NAN)
}

/// P(N(0,1) > z).
pub fn normal_upper_tail(z: f64) -> f64 {
    standard_normal().sf(z)
}

/// z with P(N(0,1) > z) = p.
pub fn normal_quantile_upper(p: f64) -> f64 {
    -standard_normal().inverse_cdf(p)
}

fn standard_normal() -> Normal {
    Normal::standard()
}

/// Two-sided threshold z* with P(max of n independent |N(0,1)| > z*) = a (Šidák).
pub fn sidak_z(a: f64, n: usize) -> f64 {
    normal_quantile_upper(sidak_per_test(a, n) / 2.0)
}

/// The per-test level 1 − (1 − a)^(1/n) whose n independent tests have a
/// family-wise level a (Šidák); computed without cancellation for small a.
pub fn sidak_per_test(a: f64, n: usize) -> f64 {
    -((-a).ln_1p() / n.max(1) as f64).exp_m1()
}

/// Clopper–Pearson (exact binomial) interval of a proportion: k successes
/// in n trials, two-sided coverage 1 − a.
pub fn clopper_pearson(k: usize, n: usize, a: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (kf, nf) = (k as f64, n as f64);
    let lo = if k == 0 {
        0.0
    } else {
        Beta::new(kf, nf - kf + 1.0)
            .map(|b| b.inverse_cdf(a / 2.0))
            .unwrap_or(0.0)
    };
    let hi = if k == n {
        1.0
    } else {
        Beta::new(kf + 1.0, nf - kf)
            .map(|b| b.inverse_cdf(1.0 - a / 2.0))
            .unwrap_or(1.0)
    };
    [lo, hi]
}

/// P(X ≥ k) for X ~ Binomial(n, p).
pub fn binomial_upper(k: usize, n: usize, p: f64) -> f64 {
    if k == 0 {
        return 1.0;
    }
    // P(X ≥ k) = I_p(k, n − k + 1), the regularised incomplete beta.
    statrs::function::beta::beta_reg(k as f64, (n - k + 1) as f64, p)
}

/// Kolmogorov–Smirnov distance sup |F_n(x) − x| of a sample from U(0, 1).
pub fn ks_uniform(samples: &[f64]) -> f64 {
    let mut s: Vec<f64> = samples.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len() as f64;
    s.iter()
        .enumerate()
        .map(|(i, &x)| (x - i as f64 / n).max((i + 1) as f64 / n - x))
        .fold(0.0, f64::max)
}

/// Asymptotic p-value of a Kolmogorov–Smirnov distance d from n samples:
/// Q_KS(λ) = 2 Σⱼ (−1)^(j−1) exp(−2 j² λ²) with Stephens' small-sample
/// factor λ = (√n + 0.12 + 0.11/√n) d.
pub fn ks_uniform_p(d: f64, n: usize) -> f64 {
    let sn = (n.max(1) as f64).sqrt();
    let lambda = (sn + 0.12 + 0.11 / sn) * d;
    if lambda < 0.2 {
        return 1.0;
    }
    let mut sum = 0.0;
    for j in 1..=100 {
        let term = (-2.0 * (j * j) as f64 * lambda * lambda).exp();
        sum += if j % 2 == 1 { term } else { -term };
        if term < 1e-12 {
            break;
        }
    }
    (2.0 * sum).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_and_gamma_tails_match_tables() {
        // χ² with 1 dof: P(X > 3.841459) = 0.05; with 10 dof: P(X > 23.20925) = 0.01.
        assert!((gamma_q(0.5, 3.841459 / 2.0) - 0.05).abs() < 1e-6);
        assert!((chi2_upper(10.0, 23.20925) - 0.01).abs() < 1e-6);
        assert!((gamma_q(500.0, 500.0) - 0.49405).abs() < 1e-3);
        // F(3, 100) upper 1% point 3.983.
        assert!((f_upper(3.0, 100.0, 3.9837) - 0.01).abs() < 2e-4);
    }

    #[test]
    fn normal_tail_and_sidak() {
        assert!((normal_upper_tail(1.959964) - 0.025).abs() < 1e-6);
        assert!((normal_quantile_upper(0.00135) - 3.0).abs() < 1e-3);
        assert!((sidak_z(0.05, 1) - 1.959964).abs() < 1e-5);
        assert!(sidak_z(0.01, 1000) > sidak_z(0.01, 10));
        assert!((sidak_per_test(1e-3, 1000) - 1.0005e-6).abs() < 1e-9);
    }

    #[test]
    fn clopper_pearson_known_values() {
        // 0 of 40: upper bound 1 − 0.025^(1/40) = 0.0881.
        let [lo, hi] = clopper_pearson(0, 40, 0.05);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.0881).abs() < 1e-3, "{hi}");
        // 13 of 40: (0.186, 0.491) (R's binom.test).
        let [lo, hi] = clopper_pearson(13, 40, 0.05);
        assert!(
            (lo - 0.1857).abs() < 1e-3 && (hi - 0.4913).abs() < 1e-3,
            "{lo} {hi}"
        );
        // P(X ≥ 3 | n = 40, p = 0.01) = 0.0075.
        assert!((binomial_upper(3, 40, 0.01) - 0.0075).abs() < 2e-4);
    }

    #[test]
    fn ks_of_a_grid_is_half_a_step() {
        let g: Vec<f64> = (0..100).map(|i| (i as f64 + 0.5) / 100.0).collect();
        assert!((ks_uniform(&g) - 0.005).abs() < 1e-12);
        assert!((ks_uniform(&[0.0; 10]) - 1.0).abs() < 1e-12);
        // Kolmogorov's distribution: P(√n D > 1.358) = 0.05 for large n.
        assert!((ks_uniform_p(1.358 / 1000.0, 1_000_000) - 0.05).abs() < 2e-3);
    }
}
