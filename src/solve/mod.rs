//! Stage 4: solving L = Le + K L, DESIGN (1), (4), (5).
//!
//! Input: an [`Operator`] and the emission Le; output: a [`SolveReport`]
//! with the solution L, the bounce terms Lₖ = Kᵏ Le for k ≤ K, the residual
//! history ‖Le + K x − x‖/‖Le‖ and the time. Five solvers, one enum:
//! - Neumann: Lₖ = K Lₖ₋₁, Sₙ = Σ_{k≤n} Lₖ, every term kept (DESIGN (4));
//! - Jacobi from x⁰ = Le: xⁿ⁺¹ = Le + K xⁿ — the same iterates as Neumann;
//! - Gauss–Seidel: in-place sweeps xᵢ ← Leᵢ + ρᵢ Σⱼ Fᵢⱼ xⱼ;
//! - Southwell (progressive refinement): shoot the largest unshot power
//!   Aᵢ Uᵢ, using Fⱼᵢ = Aᵢ Fᵢⱼ / Aⱼ so a shot reads row i;
//! - LU of I − K per channel: the reference (blocked f32 LU with f64
//!   iterative refinement, faer; see [`lu`]).
//!
//! The solvers reach K only through [`Operator`]'s operations (apply K, a
//! Gauss–Seidel sweep, a Southwell shot, a dense view of I − K, the memory
//! estimate), never its storage, so another operator backend needs no change
//! here. The settings that decide a result (tolerances, the closed-scene
//! test, LU's residual floor) are fields of [`SolveConfig`], recorded in
//! every solve's JSON.
//!
//! A series that cannot converge is refused before iterating, from the
//! Collatz–Wielandt bracket of ρ(K): ρ(K) ≥ 1 diverges, and a closed scene
//! of albedo 1 (ρ(K) = 1) makes I − K singular. Non-convergence within the
//! iteration budget (ρ(K) close to 1) is data: `converged: false`.

use crate::error::{Error, Result};
use crate::operator::{Operator, SpectralRadius};
use crate::radiance::{Rgb, CHANNELS};
use std::time::Instant;

/// The solvers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Solver {
    /// Neumann series, every bounce term kept.
    Neumann,
    /// Jacobi iteration from Le.
    Jacobi,
    /// Gauss–Seidel sweeps.
    GaussSeidel,
    /// Southwell / progressive refinement (shooting).
    Southwell,
    /// Direct LU solve of I − K per channel.
    Lu,
}

impl Solver {
    /// All solvers with their command-line labels.
    pub const ALL: [(Solver, &'static str); 5] = [
        (Solver::Neumann, "neumann"),
        (Solver::Jacobi, "jacobi"),
        (Solver::GaussSeidel, "gauss-seidel"),
        (Solver::Southwell, "southwell"),
        (Solver::Lu, "lu"),
    ];

    /// Its command-line label.
    pub fn label(self) -> &'static str {
        Solver::ALL
            .iter()
            .find(|(s, _)| *s == self)
            .map_or("?", |p| p.1)
    }
}

impl std::fmt::Display for Solver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

impl std::str::FromStr for Solver {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Solver::ALL
            .iter()
            .find(|(_, l)| *l == s)
            .map(|p| p.0)
            .ok_or_else(|| {
                let names: Vec<&str> = Solver::ALL.iter().map(|p| p.1).collect();
                Error::config(
                    "--solver",
                    format!("unknown solver `{s}`; choose one of {}", names.join(", ")),
                )
            })
    }
}

/// How to solve.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveConfig {
    /// Which solver.
    pub solver: Solver,
    /// Bounce terms Lₖ kept, k = 0..=bounces (typical 8–16).
    pub bounces: usize,
    /// Stop when ‖Le + K x − x‖₂/‖Le‖₂ ≤ tol (typical 1e-9–1e-12).
    pub tol: f64,
    /// Iteration budget (sweeps for Gauss–Seidel, N shots for Southwell).
    pub max_iterations: usize,
    /// A scene counts as closed (rows of T sum to 1, so albedo 1 everywhere
    /// makes I − K singular and is refused) when every row sum is within this
    /// of 1. The quadrature's row sums of a closed scene are accurate to about
    /// 1e-3 (FormFactorConfig), hence the default; smaller makes the refusal
    /// miss closed scenes, larger refuses nearly closed ones (typical 1e-4–1e-2).
    #[serde(default = "default_closed_tol")]
    pub closed_tol: f64,
    /// LU reports `converged` when its residual is at most max(`tol`, this):
    /// a direct solve's residual is limited by rounding, about cond(I − K)·ε,
    /// not by an iteration tolerance, and 1e-8 covers cond ≈ 10⁷ (ρ(K) up to
    /// about 1 − 1e-7). No effect on the solution; typical 1e-10–1e-6.
    #[serde(default = "default_lu_residual_floor")]
    pub lu_residual_floor: f64,
}

fn default_closed_tol() -> f64 {
    1e-3
}

fn default_lu_residual_floor() -> f64 {
    1e-8
}

impl Default for SolveConfig {
    fn default() -> Self {
        SolveConfig {
            solver: Solver::Neumann,
            bounces: 8,
            tol: 1e-10,
            max_iterations: 100_000,
            closed_tol: default_closed_tol(),
            lu_residual_floor: default_lu_residual_floor(),
        }
    }
}

/// The result of a solve.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SolveReport {
    /// The solver used.
    pub solver: Solver,
    /// The solution L (patch-averaged outgoing radiance), per patch and channel.
    pub total: Vec<Rgb>,
    /// Lₖ = Kᵏ Le for k = 0..=bounces.
    pub bounces: Vec<Vec<Rgb>>,
    /// ‖Le + K x − x‖₂/‖Le‖₂ after each iteration (one entry for LU).
    pub residual_history: Vec<f64>,
    /// Iterations done.
    pub iterations: usize,
    /// True when the residual reached `tol`.
    pub converged: bool,
    /// Wall time of the solve, seconds (bounce terms included).
    pub seconds: f64,
}

fn norm2(x: &[Rgb]) -> f64 {
    x.iter()
        .map(|v| v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        .sum::<f64>()
        .sqrt()
}

/// ‖Le + K x − x‖₂ / ‖Le‖₂.
pub fn relative_residual(op: &Operator, le: &[Rgb], x: &[Rgb]) -> f64 {
    let mut kx = vec![Rgb::ZERO; x.len()];
    op.apply_k(x, &mut kx);
    let r: f64 = (0..x.len())
        .map(|i| {
            (0..3)
                .map(|c| (le[i][c] + kx[i][c] - x[i][c]).powi(2))
                .sum::<f64>()
        })
        .sum::<f64>()
        .sqrt();
    r / norm2(le).max(1e-300)
}

/// Refuses operators whose series cannot converge (see module docs).
pub fn check_convergent(sr: &SpectralRadius, closed_unit_albedo: bool) -> Result<()> {
    if closed_unit_albedo {
        return Err(Error::refused(format!(
            "I − K is singular: the scene is closed and every albedo is 1, so ρ(K) = 1 (estimated {:.9}): light is never absorbed and L = Le + K L has no finite solution. Lower some albedo below 1: in a scene file, e.g. albedo = [0.999, 0.999, 0.999] in one [materials.NAME]; for a built-in, --set albedo=0.999",
            sr.max()
        )));
    }
    let lower = sr.max_lower();
    // The bracket is rigorous up to the rounding of N-term sums (typically
    // √N·ε relative, 2e-14 at N = 10⁴; 1e-12 leaves a margin): a lower bound
    // that close to 1 cannot be told from ρ(K) = 1, which diverges as well.
    if lower >= 1.0 - 1e-12 {
        return Err(Error::refused(format!(
            "the Neumann series Σ Kⁱ Le diverges: ρ(K) ≥ {lower:.6} (Collatz–Wielandt lower bound; estimate {:.6}) — each bounce carries at least as much light as the one before. Albedos above 1 or form factors that over-count cause this; lower the albedo",
            sr.max()
        )));
    }
    Ok(())
}

/// True when every patch's row sums to 1 (within `tol`) and every albedo is
/// 1: the singular case ([`Operator::is_closed_unit_albedo`]).
pub fn is_closed_unit_albedo(op: &Operator, tol: f64) -> bool {
    op.is_closed_unit_albedo(tol)
}

/// Lₖ = Kᵏ Le for k = 0..=k_max (DESIGN (4)).
pub fn bounce_terms(op: &Operator, le: &[Rgb], k_max: usize) -> Vec<Vec<Rgb>> {
    let mut terms = vec![le.to_vec()];
    for k in 1..=k_max {
        let mut next = vec![Rgb::ZERO; le.len()];
        op.apply_k(&terms[k - 1], &mut next);
        terms.push(next);
    }
    terms
}

/// Lₖ with a first-bounce source E₁ (direct light of point lights, see
/// [`crate::operator::point_lights`]): L₀ = Le, L₁ = K Le + E₁, Lₖ = K Lₖ₋₁.
pub fn bounce_terms_with_direct(
    op: &Operator,
    le: &[Rgb],
    direct: &[Rgb],
    k_max: usize,
) -> Vec<Vec<Rgb>> {
    let mut terms = vec![le.to_vec()];
    for k in 1..=k_max {
        let mut next = vec![Rgb::ZERO; le.len()];
        op.apply_k(&terms[k - 1], &mut next);
        if k == 1 {
            for (n, d) in next.iter_mut().zip(direct) {
                *n += *d;
            }
        }
        terms.push(next);
    }
    terms
}

/// Solves L = Le + E₁ + K L where E₁ is a first-bounce source (point
/// lights); the bounce terms attribute E₁ to bounce 1.
pub fn solve_with_direct(
    op: &Operator,
    le: &[Rgb],
    direct: &[Rgb],
    sr: &SpectralRadius,
    cfg: &SolveConfig,
) -> Result<SolveReport> {
    if direct.iter().all(|d| d.is_black()) {
        return solve(op, le, sr, cfg);
    }
    let source: Vec<Rgb> = le.iter().zip(direct).map(|(&a, &b)| a + b).collect();
    let mut report = solve(op, &source, sr, cfg)?;
    report.bounces = bounce_terms_with_direct(op, le, direct, cfg.bounces);
    Ok(report)
}

/// Solves L = Le + K L. `sr` is ρ(K) from [`Operator::spectral_radius`];
/// refuses divergent or singular systems before any iteration.
pub fn solve(
    op: &Operator,
    le: &[Rgb],
    sr: &SpectralRadius,
    cfg: &SolveConfig,
) -> Result<SolveReport> {
    // Row sums of a closed scene are 1 only to the quadrature's accuracy
    // (FormFactorConfig: within 1e-3), so "closed" is judged at that level.
    check_convergent(sr, op.is_closed_unit_albedo(cfg.closed_tol))?;
    let start = Instant::now();
    let mut history = Vec::new();
    let mut bounces = Vec::new();
    let (total, iterations, converged) = match cfg.solver {
        Solver::Neumann => neumann_series(op, le, cfg, &mut history, &mut bounces),
        Solver::Jacobi => jacobi(op, le, cfg, &mut history),
        Solver::GaussSeidel => gauss_seidel(op, le, cfg, &mut history),
        Solver::Southwell => southwell(op, le, cfg, &mut history),
        Solver::Lu => lu(op, le, cfg, &mut history)?,
    };
    if total.iter().any(|v| !v.is_finite()) {
        return Err(Error::refused(format!(
            "the {} solve produced non-finite values (ρ(K) ≈ {:.6}); the system is numerically singular",
            cfg.solver.label(),
            sr.max()
        )));
    }
    if cfg.solver != Solver::Neumann {
        bounces = bounce_terms(op, le, cfg.bounces);
    }
    Ok(SolveReport {
        solver: cfg.solver,
        total,
        bounces,
        residual_history: history,
        iterations,
        converged,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// A solver's result: (L, iterations, converged).
type Solution = (Vec<Rgb>, usize, bool);

/// DESIGN (4): S_n = Σ_{k≤n} L_k, L_k = K L_{k−1}; the residual of S_n is
/// exactly ‖L_{n+1}‖/‖Le‖. Keeps L_0..L_bounces in `bounces`.
fn neumann_series(
    op: &Operator,
    le: &[Rgb],
    cfg: &SolveConfig,
    history: &mut Vec<f64>,
    bounces: &mut Vec<Vec<Rgb>>,
) -> Solution {
    let le_norm = norm2(le).max(1e-300);
    let mut term = le.to_vec();
    let mut sum = le.to_vec();
    let mut next = vec![Rgb::ZERO; le.len()];
    bounces.push(term.clone());
    let mut it = 0;
    while it < cfg.max_iterations {
        op.apply_k(&term, &mut next);
        std::mem::swap(&mut term, &mut next);
        it += 1;
        if it <= cfg.bounces {
            bounces.push(term.clone());
        }
        let r = norm2(&term) / le_norm;
        for (s, t) in sum.iter_mut().zip(&term) {
            *s += *t;
        }
        history.push(r);
        if r <= cfg.tol {
            return (sum, it, true);
        }
    }
    (sum, it, false)
}

/// Jacobi: x ← Le + K x, the residual of each x recorded before its update.
fn jacobi(op: &Operator, le: &[Rgb], cfg: &SolveConfig, history: &mut Vec<f64>) -> Solution {
    let n = le.len();
    let le_norm = norm2(le).max(1e-300);
    let mut x = le.to_vec();
    let mut kx = vec![Rgb::ZERO; n];
    let mut it = 0;
    while it < cfg.max_iterations {
        op.apply_k(&x, &mut kx);
        let r = (0..n)
            .map(|i| {
                (0..3)
                    .map(|c| (le[i][c] + kx[i][c] - x[i][c]).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            .sqrt()
            / le_norm;
        if it > 0 {
            history.push(r);
            if r <= cfg.tol {
                return (x, it, true);
            }
        }
        for i in 0..n {
            x[i] = le[i] + kx[i];
        }
        it += 1;
    }
    history.push(relative_residual(op, le, &x));
    let converged = *history.last().unwrap_or(&1.0) <= cfg.tol;
    (x, it, converged)
}

/// Gauss–Seidel sweeps, the residual after each.
fn gauss_seidel(op: &Operator, le: &[Rgb], cfg: &SolveConfig, history: &mut Vec<f64>) -> Solution {
    let mut x = le.to_vec();
    let mut it = 0;
    while it < cfg.max_iterations {
        op.gauss_seidel_sweep(le, &mut x);
        it += 1;
        let r = relative_residual(op, le, &x);
        history.push(r);
        if r <= cfg.tol {
            return (x, it, true);
        }
    }
    (x, it, false)
}

/// Dense LU of I − K per channel, the reference: converged when the
/// residual is within the tolerance or LU's floor.
///
/// Mixed precision: each channel's A = I − K is factored P A = L U in f32 by
/// faer's blocked partial-pivoting LU (channels 0 and 1 side by side,
/// then channel 2 at a fixed parallel degree of 2), then the f64 solution
/// is refined (Wilkinson's iterative
/// refinement) x ← x + (LU)⁻¹ r with the f64 residual r = Le + K x − x from
/// the operator itself, until ‖r_c‖ ≤ 1e-3·min(tol, floor)·‖Le‖/√3 per
/// channel. Each step contracts the error by about cond(A)·ε₃₂ (ε₃₂ = 6e-8;
/// cond(I − K) ≤ (1 + ρ)/(1 − ρ) ≈ 10 in the Cornell box), so 2–3 steps
/// reach f64 rounding. A channel whose refinement stalls (a step that does
/// not halve its residual: cond ≳ 10⁷, ρ(K) within ~1e-7 of 1) or whose
/// f32 factor has a zero pivot is factored again in f64 (faer, the same
/// blocked LU), as the reference always was.
///
/// Why f32 and this schedule (measured side by side, README "Measured
/// figures"): at ~4,000 patches the f32 factor takes about 0.6× the f64
/// one's time; faer's parallel LU follows the degree it is given, so at the
/// pool's thread count it is not bit-identical between one and two
/// threads, but at a fixed degree it is, and three channels on two cores
/// otherwise leave one core idle for the third (1.80 s → 1.35 s at 3967
/// patches, nearly quiet).
///
/// Memory: the three f32 factors (12 N² bytes) at once, built from the
/// operator's entries (the directional backend through one f64 channel of K
/// at a time, 8 N² more): within the two dense views of
/// [`Solver::dense_views`].
fn lu(op: &Operator, le: &[Rgb], cfg: &SolveConfig, history: &mut Vec<f64>) -> Result<Solution> {
    use rayon::prelude::*;
    let n = le.len();
    let le_norm = norm2(le).max(1e-300);
    // Per channel: the target of the refinement, and what converged means.
    let target = 1e-3 * cfg.tol.min(cfg.lu_residual_floor) * le_norm / (CHANNELS as f64).sqrt();
    let mut factors = i_minus_k_f32(op);
    // Three channels on two cores: channels 0 and 1 side by side, each
    // sequential, then channel 2 with faer's parallel LU at a fixed degree
    // of 2 (its blocking follows the degree, not the pool, so the bits do
    // not depend on the thread count; a 1-thread pool runs both halves in
    // turn).
    let perms: Vec<Option<Vec<usize>>> = {
        let [a0, a1, a2] = &mut factors;
        let (p0, p1) = rayon::join(
            || dense_lu::factor(a0, n, faer::Par::Seq),
            || dense_lu::factor(a1, n, faer::Par::Seq),
        );
        let p2 = dense_lu::factor(a2, n, LAST_CHANNEL_PAR);
        vec![p0, p1, p2]
    };
    let mut x = vec![Rgb::ZERO; n];
    // r = Le + K x − x, which is Le at x = 0.
    let mut r = le.to_vec();
    let mut last = [f64::INFINITY; CHANNELS];
    let mut refine: Vec<bool> = perms.iter().map(|p| p.is_some()).collect();
    for _step in 0..MAX_REFINEMENTS {
        let active: Vec<usize> = (0..CHANNELS).filter(|&c| refine[c]).collect();
        if active.is_empty() {
            break;
        }
        let corrections: Vec<Vec<f64>> = active
            .par_iter()
            .map(|&c| {
                let mut d: Vec<f32> = r.iter().map(|v| v[c] as f32).collect();
                let perm = perms[c].as_ref().expect("an f32 factor");
                dense_lu::solve(&factors[c], perm, n, &mut d);
                d.into_iter().map(f64::from).collect()
            })
            .collect();
        for (&c, d) in active.iter().zip(&corrections) {
            for (xi, di) in x.iter_mut().zip(d) {
                xi[c] += di;
            }
        }
        residual_into(op, le, &x, &mut r);
        for &c in &active {
            let rc = r.iter().map(|v| v[c] * v[c]).sum::<f64>().sqrt();
            if rc <= target || rc > 0.5 * last[c] || !rc.is_finite() {
                refine[c] = false;
            }
            last[c] = rc;
        }
    }
    drop(factors);
    // Channels the f32 factor could not bring to the target: f64 LU.
    for c in 0..CHANNELS {
        if last[c] <= target {
            continue;
        }
        let mut m = op.i_minus_k_matrix(c);
        let perm = dense_lu::factor(m.as_mut_slice(), n, faer::Par::Seq).ok_or_else(|| {
            Error::refused("LU: I − K is singular to working precision (a closed scene with albedo 1 in this channel?)")
        })?;
        let mut b: Vec<f64> = le.iter().map(|v| v[c]).collect();
        dense_lu::solve(m.as_slice(), &perm, n, &mut b);
        for (xi, bi) in x.iter_mut().zip(b) {
            xi[c] = bi;
        }
    }
    let res = relative_residual(op, le, &x);
    history.push(res);
    Ok((x, 1, res <= cfg.tol.max(cfg.lu_residual_floor)))
}

/// Refinement steps of [`lu`] at most (2–3 are needed when cond(I − K) is
/// small; a stalled channel stops earlier).
const MAX_REFINEMENTS: usize = 30;

/// r = Le + K x − x.
fn residual_into(op: &Operator, le: &[Rgb], x: &[Rgb], r: &mut [Rgb]) {
    op.apply_k(x, r);
    for ((ri, l), xi) in r.iter_mut().zip(le).zip(x) {
        *ri = *ri + *l - *xi;
    }
}

/// The parallelism of channel 2's factorisation in [`lu`]: two halves,
/// whatever the thread count.
const LAST_CHANNEL_PAR: faer::Par = faer::Par::Rayon(std::num::NonZeroUsize::new(2).unwrap());

/// Each channel of I − K in f32, column-major: from the rows of T for the
/// patch operator (read once for the three channels, in blocks of rows so
/// that the column-major writes stay in cache), through the f64 dense view
/// for the directional one.
fn i_minus_k_f32(op: &Operator) -> [Vec<f32>; CHANNELS] {
    const ROWS: usize = 64;
    let n = op.len();
    let mut a: [Vec<f32>; CHANNELS] = std::array::from_fn(|_| vec![0f32; n * n]);
    if op.cells().is_none() {
        for i0 in (0..n).step_by(ROWS) {
            let i1 = (i0 + ROWS).min(n);
            let rows: Vec<_> = (i0..i1).map(|i| op.t_row(i)).collect();
            for (c, ac) in a.iter_mut().enumerate() {
                let rho: Vec<f64> = (i0..i1).map(|i| op.albedo(i)[c]).collect();
                for j in 0..n {
                    let col = &mut ac[j * n + i0..j * n + i1];
                    for ((out, row), r) in col.iter_mut().zip(&rows).zip(&rho) {
                        *out = (-r * row[j]) as f32;
                    }
                }
                for i in i0..i1 {
                    ac[i * n + i] += 1.0;
                }
            }
        }
    } else {
        for (c, ac) in a.iter_mut().enumerate() {
            let m = op.i_minus_k_matrix(c);
            for (ai, mi) in ac.iter_mut().zip(m.as_slice()) {
                *ai = *mi as f32;
            }
        }
    }
    a
}

/// Blocked partial-pivoting LU in place (faer), sequential so that the
/// result is the same bit for bit whatever the thread count.
mod dense_lu {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::lu::partial_pivoting::{factor as lu_factor, solve as lu_solve};
    use faer::{MatMut, MatRef, Par};

    /// f32 or f64.
    pub trait Real: faer::traits::ComplexField + Copy {
        /// A pivot that makes the factor unusable: zero or not finite.
        fn bad_pivot(self) -> bool;
    }
    impl Real for f32 {
        fn bad_pivot(self) -> bool {
            self == 0.0 || !self.is_finite()
        }
    }
    impl Real for f64 {
        fn bad_pivot(self) -> bool {
            self == 0.0 || !self.is_finite()
        }
    }

    /// Factors the n×n column-major `a` in place, P A = L U (L unit lower,
    /// U upper, both in `a`); returns the permutation (forward then
    /// inverse), or None when a pivot is zero or not finite (singular to
    /// working precision).
    pub fn factor<T: Real>(a: &mut [T], n: usize, par: Par) -> Option<Vec<usize>> {
        let mut fwd = vec![0usize; n];
        let mut inv = vec![0usize; n];
        let m = MatMut::from_column_major_slice_mut(a, n, n);
        let mut buf = MemBuffer::new(lu_factor::lu_in_place_scratch::<usize, T>(
            n,
            n,
            par,
            Default::default(),
        ));
        lu_factor::lu_in_place(
            m,
            &mut fwd,
            &mut inv,
            par,
            MemStack::new(&mut buf),
            Default::default(),
        );
        let singular = (0..n).any(|k| a[k * n + k].bad_pivot());
        (!singular).then(|| [fwd, inv].concat())
    }

    /// Solves A x = b in place from [`factor`]'s output.
    pub fn solve<T: Real>(a: &[T], perm: &[usize], n: usize, b: &mut [T]) {
        let m = MatRef::from_column_major_slice(a, n, n);
        let p = faer::perm::PermRef::new_checked(&perm[..n], &perm[n..], n);
        let mut buf = MemBuffer::new(lu_solve::solve_in_place_scratch::<usize, T>(n, 1, Par::Seq));
        lu_solve::solve_in_place(
            m,
            m,
            p,
            MatMut::from_column_major_slice_mut(b, n, 1),
            Par::Seq,
            MemStack::new(&mut buf),
        );
    }
}

/// Progressive refinement (Cohen et al. 1988), the Southwell iteration on
/// the unshot radiance U: shooting i adds ρⱼ Fⱼᵢ Uᵢ to Lⱼ and Uⱼ; the
/// invariant L = Le + K(L − U) makes the residual ‖K U‖.
fn southwell(
    op: &Operator,
    le: &[Rgb],
    cfg: &SolveConfig,
    history: &mut Vec<f64>,
) -> (Vec<Rgb>, usize, bool) {
    let n = op.len();
    let mut x = le.to_vec();
    let mut u = le.to_vec();
    let le_norm = norm2(le).max(1e-300);
    let mut it = 0;
    let mut converged = false;
    while it < cfg.max_iterations {
        for _ in 0..n.max(1) {
            // Shoot the patch with the most unshot power Aᵢ·|Uᵢ|.
            let (mut best, mut best_v) = (usize::MAX, 0.0);
            for (i, (ui, a)) in u.iter().zip(op.areas()).enumerate() {
                let v = a * (ui[0].abs() + ui[1].abs() + ui[2].abs());
                if v > best_v {
                    best_v = v;
                    best = i;
                }
            }
            if best == usize::MAX {
                break;
            }
            let ub = u[best];
            u[best] = Rgb::ZERO;
            op.shoot(best, ub, &mut x, &mut u);
        }
        it += 1;
        let mut ku = vec![Rgb::ZERO; n];
        op.apply_k(&u, &mut ku);
        let r = norm2(&ku) / le_norm;
        history.push(r);
        if r <= cfg.tol {
            converged = true;
            break;
        }
    }
    (x, it, converged)
}

impl Solver {
    /// Dense single-channel N×N f64 views (8 N² bytes each) the solver
    /// materialises at once, beyond the operator's own storage: LU holds
    /// the three channels' f32 factors of I − K at once (12 N² bytes,
    /// counted as two views; [`lu`]); the iterative solvers only apply K.
    pub fn dense_views(self) -> u128 {
        match self {
            Solver::Lu => 2,
            _ => 0,
        }
    }
}

/// Refuses, before anything is allocated, a patch count whose operator and
/// the solver's dense views ([`Operator::memory_needed`]) would not fit in
/// `available` bytes (with 10% head-room).
pub fn check_memory(n: usize, solver: Solver, available: u128) -> Result<()> {
    let need = Operator::memory_needed(n, solver.dense_views());
    let budget = available / 10 * 9;
    if need.bytes > budget {
        let n_max = Operator::max_patches_within(budget, solver.dense_views());
        return Err(Error::refused(format!(
            "{n} patches need {:.1} GiB for {} ({} solver), but only {:.1} GiB is available; at most {n_max} patches fit — use --patches {n_max} or fewer (or a larger --patch-size)",
            need.bytes as f64 / (1u128 << 30) as f64,
            need.describe(),
            solver.label(),
            available as f64 / (1u128 << 30) as f64,
        )));
    }
    Ok(())
}
