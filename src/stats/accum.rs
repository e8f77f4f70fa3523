//! Moment accumulators: the running mean and spread of a stream of samples,
//! the standard error of their mean, and the batch form of the same from
//! sums and sums of squares.
//!
//! [`Welford`] is Welford's (1962) update: numerically stable at any count,
//! one sample at a time. [`PowerSums`] keeps Σx and Σx² (cheaper per sample,
//! one division at the end) for the render's hot loop, where f64 makes the
//! cancellation in Σx² − (Σx)²/n harmless at radiance magnitudes. Both give
//! M2 = Σ(x − mean)², from which [`stderr_of_mean`] is the one formula.

/// Standard error of the mean of `n` samples with M2 = Σ(x − mean)²:
/// √(M2/(n − 1)/n); 0 when n ≤ 1 (no spread can be estimated, and the
/// callers treat 0 as "untestable").
pub fn stderr_of_mean(m2: f64, n: u64) -> f64 {
    if n > 1 {
        (m2 / (n - 1) as f64 / n as f64).sqrt()
    } else {
        0.0
    }
}

/// Welford's running mean and M2 of one quantity.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Welford {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Welford {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sample: mean += (x − mean)/n, M2 += (x − mean_old)(x − mean_new).
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    /// Samples so far.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// Mean of the samples (0 when empty).
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// M2 = Σ(x − mean)².
    pub fn m2(&self) -> f64 {
        self.m2
    }

    /// Unbiased sample variance M2/(n − 1), with n − 1 taken as at least 1
    /// (so one sample gives 0, not NaN).
    pub fn variance(&self) -> f64 {
        self.m2 / (self.n.max(2) - 1) as f64
    }

    /// Standard error of the mean ([`stderr_of_mean`]).
    pub fn stderr(&self) -> f64 {
        stderr_of_mean(self.m2, self.n)
    }
}

/// Running Σx and Σx² of one quantity; the count is the caller's (the
/// render pushes every bin of every sample, so one count serves them all).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PowerSums {
    /// Σx.
    pub sum: f64,
    /// Σx².
    pub sum_sq: f64,
}

impl PowerSums {
    /// Adds one sample.
    pub fn push(&mut self, x: f64) {
        self.sum += x;
        self.sum_sq += x * x;
    }

    /// (mean, M2) of `n` samples: mean = Σx/n, M2 = max(0, Σx² − Σx·mean).
    pub fn moments(&self, n: u64) -> (f64, f64) {
        let mean = self.sum / n.max(1) as f64;
        (mean, (self.sum_sq - self.sum * mean).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welford_and_power_sums_agree_with_the_two_pass_formulas() {
        let xs = [0.5, 2.0, -1.25, 3.5, 0.0, 7.75];
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let m2: f64 = xs.iter().map(|x| (x - mean).powi(2)).sum();
        let mut w = Welford::new();
        let mut p = PowerSums::default();
        for &x in &xs {
            w.push(x);
            p.push(x);
        }
        // Float-precision bound: a few ulps of the magnitudes involved.
        assert!((w.mean() - mean).abs() < 1e-14);
        assert!((w.m2() - m2).abs() < 1e-12);
        let (pm, pm2) = p.moments(xs.len() as u64);
        assert!((pm - mean).abs() < 1e-14);
        assert!((pm2 - m2).abs() < 1e-12);
        assert_eq!(w.variance(), w.m2() / (n - 1.0));
        assert_eq!(w.stderr(), (w.m2() / (n - 1.0) / n).sqrt());
        assert_eq!(stderr_of_mean(1.0, 1), 0.0);
    }
}
