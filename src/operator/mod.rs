//! Stage 3: the one-bounce operator K = R∘T of DESIGN (3).
//!
//! Input: a scene and its patches; output: [`Operator`], holding the transport
//! T (form factors, [`transport`]) and the reflection R = diag(ρ) per channel
//! separately. K is applied as R(T x) without being formed
//! ([`Operator::apply_k`]); [`Operator::k_matrix`] materialises one channel
//! when a method needs the matrix (LU, export). The spectral radius ρ(K)
//! that governs DESIGN (5) comes from power iteration with Collatz–Wielandt
//! bounds, which bracket it rigorously for a non-negative K.
//!
//! The storage is private: solvers, verification and output reach T and R
//! only through the operations below (apply K, a Gauss–Seidel sweep, a
//! Southwell shot, a dense view, the non-zero entries, the memory estimate),
//! so another backend (sparse, hierarchical, directional) is a change in this
//! module and a file beside [`transport`], not in its callers.
//!
//! Two backends exist, an enum of storages matched in each operation
//! (STYLE B12: a closed set is an enum): `Dense`, the patch operator of
//! DESIGN (3) (one cell per patch, T dense, R = diag(ρ)), built for every
//! scene whose surfaces are all diffuse; and `Cells`, the directional
//! operator of [`directional`] over (patch, direction-bin) cells
//! (docs/directional.md); and `Hierarchical`, element quadtrees with links
//! ([`hierarchical`], docs/hierarchical.md). For
//! the cell backend "patch i" in the operations below reads "cell i" and
//! the area Aᵢ reads μᵢ/π (the cell's measure over π; Aᵢ for a diffuse
//! cell).

pub mod cells;
pub mod directional;
pub mod exact_visibility;
pub mod form_factor;
pub mod hierarchical;
pub mod point_lights;
pub mod transport;
pub mod visibility;

pub use transport::{
    assemble_transport, AssemblyStats, OperatorConfig, PairNoise, TransportMatrix,
};

use crate::patches::PatchSet;
use crate::radiance::{Rgb, CHANNELS};
use nalgebra::DMatrix;

/// K = R∘T for three colour channels.
#[derive(Clone, Debug)]
pub struct Operator {
    /// The backend.
    storage: Storage,
    /// Patch areas Aᵢ (cells: μᵢ/π), for reciprocity, shooting and
    /// area-weighted norms.
    area: Vec<f64>,
}

/// The storage of K, one variant per backend.
#[derive(Clone, Debug)]
enum Storage {
    /// One cell per patch: T the dense form factors, R = diag(ρ).
    Dense {
        /// Transport T, the form factors.
        t: TransportMatrix,
        /// Reflection R: albedo ρᵢ per patch and channel.
        rho: Vec<Rgb>,
    },
    /// (patch, direction-bin) cells ([`directional`]).
    Cells(Box<directional::CellOperator>),
    /// Patches as the leaves of element quadtrees, T as links between
    /// elements ([`hierarchical`], docs/hierarchical.md).
    Hierarchical(Box<hierarchical::HierarchicalOperator>),
}

/// What an operator of N patches takes in memory, known before it is built
/// (the refusal of a patch count that cannot fit comes before assembly).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryNeed {
    /// N.
    pub patches: usize,
    /// Bytes: the storage of T plus the dense views a method holds at once.
    pub bytes: u128,
    /// Dense N×N f64 matrices counted in `bytes`.
    matrices: u128,
}

impl MemoryNeed {
    /// What the bytes are, for a message: "2 dense 982×982 f64 matrices".
    pub fn describe(&self) -> String {
        let (n, m) = (self.patches, self.matrices);
        format!(
            "{m} dense {n}×{n} f64 matri{}",
            if m == 1 { "x" } else { "ces" }
        )
    }
}

/// ρ(K) per channel with a rigorous bracket.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SpectralRadius {
    /// Best estimate per channel.
    pub estimate: Rgb,
    /// Collatz–Wielandt lower bound per channel: min over i of (Kx)ᵢ/xᵢ.
    pub lower: Rgb,
    /// Collatz–Wielandt upper bound per channel: max over i of (Kx)ᵢ/xᵢ.
    pub upper: Rgb,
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
            storage: Storage::Dense {
                t,
                rho: patches.patches.iter().map(|p| p.albedo).collect(),
            },
            area: patches.patches.iter().map(|p| p.area).collect(),
        }
    }

    /// The directional operator over cells.
    pub fn from_cells(c: directional::CellOperator) -> Self {
        Operator {
            area: c
                .measures()
                .iter()
                .map(|m| m / std::f64::consts::PI)
                .collect(),
            storage: Storage::Cells(Box::new(c)),
        }
    }

    /// The hierarchical operator over the patches.
    pub fn from_hierarchical(h: hierarchical::HierarchicalOperator, patches: &PatchSet) -> Self {
        Operator {
            area: patches.patches.iter().map(|p| p.area).collect(),
            storage: Storage::Hierarchical(Box::new(h)),
        }
    }

    /// The cell operator, when this is the directional backend.
    pub fn cells(&self) -> Option<&directional::CellOperator> {
        match &self.storage {
            Storage::Cells(c) => Some(c),
            _ => None,
        }
    }

    /// The hierarchical operator, when this is that backend.
    pub fn hierarchical(&self) -> Option<&hierarchical::HierarchicalOperator> {
        match &self.storage {
            Storage::Hierarchical(h) => Some(h),
            _ => None,
        }
    }

    /// The sampling noise of T's sampled pairs, where the backend records
    /// it (dense T; the directional and hierarchical backends do not, and
    /// their verdict leaves the operator's noise out, docs/verdict.md (V6)).
    pub fn transport_noise(&self) -> Option<&[PairNoise]> {
        match &self.storage {
            Storage::Dense { t, .. } => Some(t.noise()),
            _ => None,
        }
    }

    /// Which backend: "dense", "cells" or "hierarchical".
    pub fn backend(&self) -> &'static str {
        match &self.storage {
            Storage::Dense { .. } => "dense",
            Storage::Cells(_) => "cells",
            Storage::Hierarchical(_) => "hierarchical",
        }
    }

    /// K from T and per-patch albedos and areas (tests build small
    /// operators by hand with it).
    ///
    /// # Panics
    /// If `rho` or `area` does not have one entry per row of `t`.
    pub fn from_parts(t: TransportMatrix, rho: Vec<Rgb>, area: Vec<f64>) -> Self {
        assert_eq!(rho.len(), t.len(), "one albedo per patch");
        assert_eq!(area.len(), t.len(), "one area per patch");
        Operator {
            storage: Storage::Dense { t, rho },
            area,
        }
    }

    /// Memory of an N-patch operator plus `dense_views` single-channel dense
    /// N×N views (8·N² bytes each) a method materialises at once (LU holds
    /// the three channels' f32 factors of I − K, 12·N² bytes: two views,
    /// [`crate::solve::Solver::dense_views`]). The dense T is 8·N² bytes.
    pub fn memory_needed(n: usize, dense_views: u128) -> MemoryNeed {
        let matrices = 1 + dense_views;
        MemoryNeed {
            patches: n,
            bytes: transport::dense_bytes(n) * matrices,
            matrices,
        }
    }

    /// The largest N whose [`Operator::memory_needed`] fits in `budget` bytes.
    pub fn max_patches_within(budget: u128, dense_views: u128) -> u128 {
        let matrices = 1 + dense_views;
        ((budget / (8 * matrices)) as f64).sqrt().floor() as u128
    }

    /// N.
    pub fn len(&self) -> usize {
        self.area.len()
    }

    /// Albedo ρᵢ of patch i, per channel (cells: the row sum of R at i,
    /// the cell's directional albedo).
    pub fn albedo(&self, i: usize) -> Rgb {
        match &self.storage {
            Storage::Dense { rho, .. } => rho[i],
            Storage::Cells(c) => (0..c.len()).map(|j| c.r_get(i, j)).sum(),
            Storage::Hierarchical(h) => h.albedo(i),
        }
    }

    /// Patch areas Aᵢ (the measure of area-weighted norms and of power).
    pub fn areas(&self) -> &[f64] {
        &self.area
    }

    /// The form factor Fᵢⱼ = Tᵢⱼ. One entry: the hierarchical backend builds
    /// the whole row for it, so whole rows go through [`Operator::t_row`].
    pub fn form_factor(&self, i: usize, j: usize) -> f64 {
        match &self.storage {
            Storage::Dense { t, .. } => t.get(i, j),
            Storage::Cells(c) => c.t_get(i, j),
            Storage::Hierarchical(h) => h.leaf_row(i)[j],
        }
    }

    /// Row i of T, Fᵢⱼ for every j: borrowed from the dense matrix, built
    /// once from the links for the hierarchical backend (docs/hierarchical.md
    /// (H2)), entry by entry for cells.
    pub fn t_row(&self, i: usize) -> std::borrow::Cow<'_, [f64]> {
        use std::borrow::Cow;
        match &self.storage {
            Storage::Dense { t, .. } => Cow::Borrowed(t.row(i)),
            Storage::Cells(c) => Cow::Owned((0..self.len()).map(|j| c.t_get(i, j)).collect()),
            Storage::Hierarchical(h) => Cow::Owned(h.leaf_row(i)),
        }
    }

    /// Row sums of T, Σⱼ Fᵢⱼ: the fraction of light leaving i that lands
    /// anywhere (1 in a closed scene).
    pub fn row_sums(&self) -> Vec<f64> {
        match &self.storage {
            Storage::Dense { t, .. } => t.row_sums(),
            Storage::Cells(c) => c.row_sums(),
            Storage::Hierarchical(h) => h.row_sums(),
        }
    }

    /// The smallest and largest row sum of T ((0, 0) for an empty operator).
    pub fn row_sum_range(&self) -> (f64, f64) {
        let rows = self.row_sums();
        if rows.is_empty() {
            return (0.0, 0.0);
        }
        rows.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            })
    }

    /// Multiplies every form factor by `factor` (tests plant over-counting
    /// faults with it).
    pub fn scale_transport(&mut self, factor: f64) {
        match &mut self.storage {
            Storage::Dense { t, .. } => t.scale(factor),
            Storage::Cells(c) => c.scale(factor),
            Storage::Hierarchical(h) => h.scale(factor),
        }
    }

    /// True when every row of T sums to 1 within `tol` and every albedo is
    /// exactly 1: light is never absorbed and I − K is singular.
    pub fn is_closed_unit_albedo(&self, tol: f64) -> bool {
        match &self.storage {
            Storage::Dense { rho, .. } => {
                rho.iter().all(|r| r.iter().all(|&a| a == 1.0))
                    && self.row_sums().iter().all(|s| (s - 1.0).abs() <= tol)
            }
            Storage::Hierarchical(h) => {
                h.albedos().iter().all(|r| r.iter().all(|&a| a == 1.0))
                    && self.row_sums().iter().all(|s| (s - 1.0).abs() <= tol)
            }
            Storage::Cells(c) => c.is_closed_unit_albedo(tol),
        }
    }

    /// One Gauss–Seidel sweep in place, patches in index order:
    /// xᵢ ← Leᵢ + ρᵢ Σⱼ Fᵢⱼ xⱼ, each row reading the values already updated.
    /// The hierarchical backend has no row order (its rows come out of one
    /// push–pull at once): there the sweep is a Jacobi step x ← Le + K x,
    /// which converges to the same solution.
    pub fn gauss_seidel_sweep(&self, le: &[Rgb], x: &mut [Rgb]) {
        let (t, rho) = match &self.storage {
            Storage::Dense { t, rho } => (t, rho),
            Storage::Cells(c) => return c.gauss_seidel_sweep(le, x),
            Storage::Hierarchical(h) => {
                let mut y = vec![Rgb::ZERO; x.len()];
                h.apply(x, &mut y);
                for ((xi, yi), l) in x.iter_mut().zip(&y).zip(le) {
                    *xi = *l + *yi;
                }
                return;
            }
        };
        for i in 0..self.len() {
            let row = t.row(i);
            let mut s = Rgb::ZERO;
            for (f, xj) in row.iter().zip(x.iter()) {
                s[0] += f * xj[0];
                s[1] += f * xj[1];
                s[2] += f * xj[2];
            }
            x[i] = le[i] + rho[i] * s;
        }
    }

    /// A Southwell shot (progressive refinement): patch i shoots the unshot
    /// radiance `unshot`, adding ρⱼ Fⱼᵢ Uᵢ to both xⱼ and uⱼ. Fⱼᵢ comes from
    /// reciprocity, Fⱼᵢ = Aᵢ Fᵢⱼ / Aⱼ, so the shot reads row i contiguously.
    pub fn shoot(&self, i: usize, unshot: Rgb, x: &mut [Rgb], u: &mut [Rgb]) {
        let (t, rho) = match &self.storage {
            Storage::Dense { t, rho } => (t, rho),
            Storage::Cells(c) => return c.shoot(i, unshot, x, u),
            Storage::Hierarchical(h) => {
                // Column i of K, (K eᵢ)ⱼ = ρⱼ Tⱼᵢ, by one push–pull: O(links)
                // per shot, correct but slow at scale.
                let mut e = vec![Rgb::ZERO; self.len()];
                e[i] = Rgb::ONE;
                let mut col = vec![Rgb::ZERO; self.len()];
                h.apply(&e, &mut col);
                for ((xj, uj), c) in x.iter_mut().zip(u.iter_mut()).zip(&col) {
                    let d = *c * unshot;
                    *xj += d;
                    *uj += d;
                }
                return;
            }
        };
        let a_i = self.area[i];
        for (j, &f) in t.row(i).iter().enumerate() {
            if f != 0.0 {
                let fji = a_i * f / self.area[j];
                let d = rho[j] * fji * unshot;
                x[j] += d;
                u[j] += d;
            }
        }
    }

    /// The non-zero form factors (i, j, Fᵢⱼ) in row-major order (export).
    pub fn transport_nonzeros(&self) -> Box<dyn Iterator<Item = (usize, usize, f64)> + '_> {
        match &self.storage {
            Storage::Dense { t, .. } => Box::new((0..self.len()).flat_map(move |i| {
                t.row(i)
                    .iter()
                    .enumerate()
                    .filter(|(_, &f)| f != 0.0)
                    .map(move |(j, &f)| (i, j, f))
            })),
            Storage::Cells(c) => Box::new(c.t_nonzeros()),
            Storage::Hierarchical(_) => Box::new((0..self.len()).flat_map(move |i| {
                self.t_row(i)
                    .into_owned()
                    .into_iter()
                    .enumerate()
                    .filter(|&(_, f)| f != 0.0)
                    .map(move |(j, f)| (i, j, f))
            })),
        }
    }

    /// Writes T as Matrix Market `coordinate real general` (1-based indices,
    /// non-zero entries only, 17 significant digits) to `out`.
    pub fn write_matrix_market<W: std::io::Write>(&self, out: &mut W) -> std::io::Result<()> {
        let n = self.len();
        let nnz = self.transport_nonzeros().count();
        writeln!(out, "%%MatrixMarket matrix coordinate real general")?;
        writeln!(
            out,
            "% neumann form factors F_ij (row i receives from column j)"
        )?;
        writeln!(out, "{n} {n} {nnz}")?;
        for (i, j, f) in self.transport_nonzeros() {
            writeln!(out, "{} {} {:.17e}", i + 1, j + 1, f)?;
        }
        Ok(())
    }

    /// True for an empty operator.
    pub fn is_empty(&self) -> bool {
        self.area.is_empty()
    }

    /// y = K x = R (T x), DESIGN (3): (K x)ᵢ = ρᵢ Σⱼ Fᵢⱼ xⱼ (cells:
    /// docs/directional.md (D4)).
    pub fn apply_k(&self, x: &[Rgb], y: &mut [Rgb]) {
        match &self.storage {
            Storage::Dense { t, rho } => {
                t.apply(x, y);
                for (yi, r) in y.iter_mut().zip(rho) {
                    *yi *= *r;
                }
            }
            Storage::Cells(c) => c.apply(x, y),
            Storage::Hierarchical(h) => h.apply(x, y),
        }
    }

    /// The dense matrix of K for one channel.
    pub fn k_matrix(&self, channel: usize) -> DMatrix<f64> {
        match &self.storage {
            Storage::Dense { t, rho } => {
                let n = self.len();
                DMatrix::from_fn(n, n, |i, j| rho[i][channel] * t.get(i, j))
            }
            Storage::Cells(c) => c.k_matrix(channel),
            Storage::Hierarchical(h) => {
                // The leaf matrix (H2) implies, row by row (LU, export).
                let n = self.len();
                let mut m = DMatrix::zeros(n, n);
                for i in 0..n {
                    let r = h.albedo(i)[channel];
                    for (j, &f) in self.t_row(i).iter().enumerate() {
                        m[(i, j)] = r * f;
                    }
                }
                m
            }
        }
    }

    /// The dense matrix of I − K for one channel (LU, conditioning).
    pub fn i_minus_k_matrix(&self, channel: usize) -> DMatrix<f64> {
        let mut m = self.k_matrix(channel);
        m.neg_mut();
        for i in 0..self.len() {
            m[(i, i)] += 1.0;
        }
        m
    }

    /// Per patch and channel, whether the row stays in S: start from every
    /// row, drop those whose row of K into the rows still kept is zero,
    /// repeat until none is dropped. A dropped row has non-zeros only in
    /// columns dropped before it, so the dropped block is strictly
    /// triangular (nilpotent) and ρ(K) = ρ(K_SS).
    pub fn cyclic_rows(&self) -> Vec<[bool; CHANNELS]> {
        let n = self.len();
        let mut keep = vec![[true; CHANNELS]; n];
        let mut x = vec![Rgb::ONE; n];
        let mut y = vec![Rgb::ZERO; n];
        for _ in 0..n.max(1) {
            self.apply_k(&x, &mut y);
            let mut changed = false;
            for i in 0..n {
                for c in 0..CHANNELS {
                    if keep[i][c] && y[i][c] <= 0.0 {
                        keep[i][c] = false;
                        x[i][c] = 0.0;
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        keep
    }

    /// ρ(K) by power iteration (on K + I) from the indicator of S (below), stopping when the
    /// Collatz–Wielandt bracket is narrower than `rel_tol` of the estimate,
    /// or after `max_iterations`.
    ///
    /// Rows that cannot carry light around a cycle (a zero row: albedo 0,
    /// or a patch that sees nothing; then, repeatedly, a row that sees only
    /// such rows) are left out ([`Operator::cyclic_rows`]): ordered by
    /// removal they form a strictly triangular block, so ρ(K) = ρ(K_SS) on
    /// the rest S, and the iteration runs on vectors supported on S, where
    /// x > 0 makes the Collatz–Wielandt lower bound rigorous and non-trivial
    /// (a zero row otherwise pins min (Kx)ᵢ/xᵢ at 0, as it did on cornell).
    pub fn spectral_radius(&self, rel_tol: f64, max_iterations: usize) -> SpectralRadius {
        let n = self.len();
        let cyclic = self.cyclic_rows();
        let mut x: Vec<Rgb> = cyclic
            .iter()
            .map(|m| Rgb(m.map(|on| if on { 1.0 } else { 0.0 })))
            .collect();
        let mut y = vec![Rgb::ZERO; n];
        let mut out = SpectralRadius {
            estimate: Rgb::ZERO,
            lower: Rgb::ZERO,
            upper: Rgb::splat(f64::INFINITY),
            iterations: 0,
        };
        // Nothing cyclic in a channel (or no patches): K is nilpotent there
        // and ρ(K) = 0 exactly.
        let empty: Vec<bool> = (0..CHANNELS)
            .map(|c| cyclic.iter().all(|m| !m[c]))
            .collect();
        for (c, &e) in empty.iter().enumerate() {
            if e {
                out.upper[c] = 0.0;
            }
        }
        if empty.iter().all(|&e| e) {
            return out;
        }
        for it in 1..=max_iterations.max(1) {
            self.apply_k(&x, &mut y);
            let mut done = true;
            for c in 0..CHANNELS {
                if empty[c] {
                    continue;
                }
                let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
                let (mut num, mut den) = (0.0, 0.0);
                for i in 0..n {
                    if !cyclic[i][c] {
                        // Outside S: (Kx)ᵢ = 0 for x supported on S.
                        continue;
                    }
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
                if (0..n).any(|i| cyclic[i][c] && x[i][c] <= 0.0) {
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
            for c in 0..CHANNELS {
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

    /// Three patches of areas 1, 2, 4 with reciprocal factors (AᵢFᵢⱼ = AⱼFⱼᵢ
    /// from a symmetric G) and different albedos per channel.
    fn three_patches() -> Operator {
        let area = vec![1.0, 2.0, 4.0];
        let g = [[0.0, 0.3, 0.4], [0.3, 0.0, 0.8], [0.4, 0.8, 0.0]];
        let data = (0..9).map(|k| g[k / 3][k % 3] / area[k / 3]).collect();
        let t = TransportMatrix::from_row_major(3, data);
        let rho = [[0.5, 0.6, 0.7], [0.8, 0.1, 0.2], [0.3, 0.9, 0.4]]
            .map(Rgb)
            .to_vec();
        Operator::from_parts(t, rho, area)
    }

    #[test]
    fn shoot_adds_the_column_of_k() {
        // Shooting unit radiance from i adds ρⱼ Fⱼᵢ = (K eᵢ)ⱼ to x and u;
        // the shot reads row i and reciprocity, so equality is to rounding.
        let op = three_patches();
        for i in 0..3 {
            let mut e = vec![Rgb::ZERO; 3];
            e[i] = Rgb::ONE;
            let mut ke = vec![Rgb::ZERO; 3];
            op.apply_k(&e, &mut ke);
            let (mut x, mut u) = (vec![Rgb::ZERO; 3], vec![Rgb::ZERO; 3]);
            op.shoot(i, Rgb::ONE, &mut x, &mut u);
            for j in 0..3 {
                for c in 0..CHANNELS {
                    // Float bound: one product and one division, 4 ulps.
                    assert!(
                        (x[j][c] - ke[j][c]).abs() <= 4.0 * f64::EPSILON,
                        "{i} {j} {c}"
                    );
                    assert_eq!(x[j][c], u[j][c]);
                }
            }
        }
    }

    #[test]
    fn gauss_seidel_sweep_uses_the_updated_values() {
        // Row 0 sees the old x, row 1 the new x₀: x₀ = Le₀ + ρ₀ F₀₁ x₁,
        // x₁ = Le₁ + ρ₁ F₁₀ x₀(new).
        let t = TransportMatrix::from_row_major(2, vec![0.0, 1.0, 1.0, 0.0]);
        let op = Operator::from_parts(t, vec![Rgb::splat(0.5), Rgb::splat(0.25)], vec![1.0, 1.0]);
        let le = vec![Rgb::ONE, Rgb::ZERO];
        let mut x = vec![Rgb::ZERO, Rgb::splat(2.0)];
        op.gauss_seidel_sweep(&le, &mut x);
        assert_eq!(x[0], Rgb([2.0; 3]));
        assert_eq!(x[1], Rgb([0.5; 3]));
    }

    #[test]
    fn memory_estimate_and_largest_count_agree() {
        // 8·m·N² bytes for m = 1 + views matrices; max_patches_within is the
        // largest N whose estimate fits.
        for views in [0u128, 1] {
            let budget = 90_000_000u128;
            let n = Operator::max_patches_within(budget, views) as usize;
            assert!(Operator::memory_needed(n, views).bytes <= budget);
            assert!(Operator::memory_needed(n + 1, views).bytes > budget);
        }
        assert_eq!(
            Operator::memory_needed(982, 1).describe(),
            "2 dense 982×982 f64 matrices"
        );
    }

    #[test]
    fn matrix_market_lists_the_nonzero_factors() {
        let t = TransportMatrix::from_row_major(2, vec![0.0, 0.25, 0.5, 0.0]);
        let op = Operator::from_parts(t, vec![Rgb::ONE; 2], vec![1.0, 1.0]);
        let mut out = Vec::new();
        op.write_matrix_market(&mut out).expect("write to a Vec");
        let text = String::from_utf8(out).expect("UTF-8");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "%%MatrixMarket matrix coordinate real general");
        assert_eq!(lines[2], "2 2 2");
        assert_eq!(lines[3], format!("1 2 {:.17e}", 0.25));
        assert_eq!(lines[4], format!("2 1 {:.17e}", 0.5));
    }

    #[test]
    fn spectral_radius_of_a_known_matrix() {
        // T = [[0, 1], [1, 0]] (two patches seeing only each other), ρ = 0.5, 0.8:
        // K = [[0, .5], [.8, 0]], eigenvalues ±√0.4.
        let t = TransportMatrix::from_row_major(2, vec![0.0, 1.0, 1.0, 0.0]);
        let op = Operator::from_parts(t, vec![Rgb::splat(0.5), Rgb::splat(0.8)], vec![1.0, 1.0]);
        let s = op.spectral_radius(1e-12, 10_000);
        for c in 0..CHANNELS {
            assert!(s.lower[c] <= 0.4f64.sqrt() + 1e-12 && s.upper[c] >= 0.4f64.sqrt() - 1e-12);
            assert!((s.estimate[c] - 0.4f64.sqrt()).abs() < 1e-9, "{:?}", s);
        }
    }
}
