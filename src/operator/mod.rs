//! Stage 3: the one-bounce operator K = R∘T of DESIGN (3).
//!
//! Input: a scene and its patches; output: [`Operator`], holding the transport
//! T (form factors, [`transport`]) and the reflection R = diag(ρ) per channel
//! separately. K is applied as R(T x) without being formed
//! ([`Operator::apply_k`]); [`Operator::k_matrix`] materialises one channel
//! when a method needs the matrix (LU, export). The spectral radius ρ(K)
//! that governs DESIGN (5) comes from power iteration with Collatz–Wielandt
//! bounds, which bracket it rigorously for a non-negative K.

pub mod form_factor;
pub mod point_lights;
pub mod transport;
pub mod visibility;

pub use transport::{assemble_transport, AssemblyStats, OperatorConfig, TransportMatrix};

use crate::patches::PatchSet;
use nalgebra::DMatrix;

/// K = R∘T for three colour channels.
#[derive(Clone, Debug)]
pub struct Operator {
    /// Transport T, the form factors.
    pub t: TransportMatrix,
    /// Reflection R: albedo ρᵢ per patch and channel.
    pub rho: Vec<[f64; 3]>,
    /// Patch areas Aᵢ (for reciprocity, shooting and area-weighted norms).
    pub area: Vec<f64>,
}

/// ρ(K) per channel with a rigorous bracket.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SpectralRadius {
    /// Best estimate per channel.
    pub estimate: [f64; 3],
    /// Collatz–Wielandt lower bound per channel: min over i of (Kx)ᵢ/xᵢ.
    pub lower: [f64; 3],
    /// Collatz–Wielandt upper bound per channel: max over i of (Kx)ᵢ/xᵢ.
    pub upper: [f64; 3],
    /// Power iterations used.
    pub iterations: usize,
}

impl SpectralRadius {
    /// The largest estimate over the channels: the one that limits convergence.
    pub fn max(&self) -> f64 {
        self.estimate.iter().copied().fold(0.0, f64::max)
    }

    /// The largest upper bound over the channels.
    pub fn max_upper(&self) -> f64 {
        self.upper.iter().copied().fold(0.0, f64::max)
    }

    /// The largest lower bound over the channels.
    pub fn max_lower(&self) -> f64 {
        self.lower.iter().copied().fold(0.0, f64::max)
    }
}

impl Operator {
    /// K from T and the patches' albedos.
    pub fn new(t: TransportMatrix, patches: &PatchSet) -> Self {
        Operator {
            t,
            rho: patches.patches.iter().map(|p| p.albedo).collect(),
            area: patches.patches.iter().map(|p| p.area).collect(),
        }
    }

    /// N.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True for an empty operator.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// y = K x = R (T x), DESIGN (3): (K x)ᵢ = ρᵢ Σⱼ Fᵢⱼ xⱼ.
    pub fn apply_k(&self, x: &[[f64; 3]], y: &mut [[f64; 3]]) {
        self.t.apply(x, y);
        for (yi, r) in y.iter_mut().zip(&self.rho) {
            for c in 0..3 {
                yi[c] *= r[c];
            }
        }
    }

    /// The dense matrix of K for one channel.
    pub fn k_matrix(&self, channel: usize) -> DMatrix<f64> {
        let n = self.len();
        DMatrix::from_fn(n, n, |i, j| self.rho[i][channel] * self.t.get(i, j))
    }

    /// ρ(K) by power iteration (on K + I) from the all-ones vector, stopping when the
    /// Collatz–Wielandt bracket is narrower than `rel_tol` of the estimate,
    /// or after `max_iterations`.
    pub fn spectral_radius(&self, rel_tol: f64, max_iterations: usize) -> SpectralRadius {
        let n = self.len();
        let mut x = vec![[1.0f64; 3]; n];
        let mut y = vec![[0.0f64; 3]; n];
        let mut out = SpectralRadius {
            estimate: [0.0; 3],
            lower: [0.0; 3],
            upper: [f64::INFINITY; 3],
            iterations: 0,
        };
        if n == 0 {
            out.upper = [0.0; 3];
            return out;
        }
        for it in 1..=max_iterations.max(1) {
            self.apply_k(&x, &mut y);
            let mut done = true;
            for c in 0..3 {
                let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
                let (mut num, mut den) = (0.0, 0.0);
                for i in 0..n {
                    if x[i][c] > 0.0 {
                        let r = y[i][c] / x[i][c];
                        lo = lo.min(r);
                        hi = hi.max(r);
                    } else if y[i][c] > 0.0 {
                        hi = f64::INFINITY;
                    }
                    num += y[i][c] * x[i][c];
                    den += x[i][c] * x[i][c];
                }
                // A vector with zeros gives no valid lower bound (the bound
                // needs x > 0); the Rayleigh-like quotient is the estimate.
                if x.iter().any(|v| v[c] <= 0.0) {
                    lo = 0.0;
                }
                out.lower[c] = out.lower[c].max(lo.min(hi));
                out.upper[c] = out.upper[c].min(hi);
                let prev = out.estimate[c];
                let est = if den > 0.0 { num / den } else { 0.0 };
                let est = est.clamp(out.lower[c], out.upper[c].max(out.lower[c]));
                out.estimate[c] = est;
                // Done when the bracket is narrow, or (for a reducible K whose
                // lower bound stays 0) when the estimate has settled.
                let settled = it > 10 && (est - prev).abs() <= 1e-2 * rel_tol * est.max(1e-300);
                if out.upper[c] - out.lower[c] > rel_tol * est.max(1e-300) && !settled {
                    done = false;
                }
            }
            out.iterations = it;
            // Iterate with the shifted operator K + I (same Perron vector,
            // eigenvalue ρ + 1, and primitive even when K is periodic, as
            // for two plates that only see each other); normalise each
            // channel by its max to avoid under/overflow.
            for c in 0..3 {
                let m = (0..n).map(|i| y[i][c] + x[i][c]).fold(0.0, f64::max);
                for i in 0..n {
                    x[i][c] = if m > 0.0 {
                        (y[i][c] + x[i][c]) / m
                    } else {
                        0.0
                    };
                }
            }
            if done {
                break;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_radius_of_a_known_matrix() {
        // T = [[0, 1], [1, 0]] (two patches seeing only each other), ρ = 0.5, 0.8:
        // K = [[0, .5], [.8, 0]], eigenvalues ±√0.4.
        let t = TransportMatrix::from_row_major(2, vec![0.0, 1.0, 1.0, 0.0]);
        let op = Operator {
            t,
            rho: vec![[0.5; 3], [0.8; 3]],
            area: vec![1.0, 1.0],
        };
        let s = op.spectral_radius(1e-12, 10_000);
        for c in 0..3 {
            assert!(s.lower[c] <= 0.4f64.sqrt() + 1e-12 && s.upper[c] >= 0.4f64.sqrt() - 1e-12);
            assert!((s.estimate[c] - 0.4f64.sqrt()).abs() < 1e-9, "{:?}", s);
        }
    }
}
