//! Fits: the least-squares slope of a curve, on linear or logarithmic axes.
//!
//! The experiments measure rates — ln(error) against the bounce count n
//! (DESIGN (5): slope ln ρ(K)), ln(error) against ln(samples) (−½ for
//! Monte Carlo), ln(difference) against ln(patch size) (the order of a
//! discretisation) — and each is this one ordinary least-squares fit.

/// Least-squares slope of y against x; NaN with fewer than two distinct x.
pub fn ls_slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx
}

/// Least-squares slope of ln y against ln x over the points with x > 0 and
/// y > 0 (the others have no place on log axes); NaN with fewer than two.
pub fn log_log_slope(points: &[(f64, f64)]) -> f64 {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.0 > 0.0 && p.1 > 0.0)
        .map(|p| (p.0.ln(), p.1.ln()))
        .collect();
    if logs.len() < 2 {
        return f64::NAN;
    }
    ls_slope(&logs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slopes_of_exact_lines_and_power_laws() {
        // Float-precision bound: exact data, a few ulps of the slope.
        let line: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 3.0 - 0.7 * i as f64)).collect();
        assert!((ls_slope(&line) + 0.7).abs() < 1e-14);
        let power: Vec<(f64, f64)> = [1.0, 4.0, 16.0, 64.0]
            .iter()
            .map(|&x: &f64| (x, 2.0 * x.powf(-0.5)))
            .collect();
        assert!((log_log_slope(&power) + 0.5).abs() < 1e-14);
        // Non-positive points are dropped; one point left is no fit.
        assert!(log_log_slope(&[(1.0, 1.0), (2.0, 0.0)]).is_nan());
        assert!(ls_slope(&[(1.0, 2.0)]).is_nan());
    }
}
