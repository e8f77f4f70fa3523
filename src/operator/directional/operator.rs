//! K = R∘T over cells (docs/directional.md (D4)): T as compressed sparse rows
//! (and its transpose), R as per-patch blocks; the applications of K that the
//! solvers use.

use super::CellLayout;
use crate::radiance::Rgb;
use rayon::prelude::*;

/// A compressed sparse row matrix.
#[derive(Clone, Debug, Default)]
pub(super) struct Csr {
    ptr: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
}

impl Csr {
    pub(super) fn from_rows(rows: Vec<Vec<(u32, f64)>>) -> Self {
        let mut m = Csr {
            ptr: vec![0],
            ..Default::default()
        };
        for mut r in rows {
            r.sort_by_key(|e| e.0);
            // Merge duplicates (contributions of several mirror patches).
            let mut last: Option<u32> = None;
            for (c, v) in r {
                if last == Some(c) {
                    *m.val.last_mut().expect("a previous entry") += v;
                } else {
                    m.col.push(c);
                    m.val.push(v);
                    last = Some(c);
                }
            }
            m.ptr.push(m.col.len());
        }
        m
    }

    fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.ptr[i], self.ptr[i + 1]);
        (&self.col[a..b], &self.val[a..b])
    }

    pub(super) fn transpose(&self, n: usize) -> Csr {
        let mut rows = vec![Vec::new(); n];
        for i in 0..self.ptr.len() - 1 {
            let (c, v) = self.row(i);
            for (&j, &x) in c.iter().zip(v) {
                rows[j as usize].push((i as u32, x));
            }
        }
        Csr::from_rows(rows)
    }
}

/// R of one block of consecutive cells.
#[derive(Clone, Copy, Debug)]
pub(super) enum BlockR {
    /// One cell scattering with this albedo.
    Diag(Rgb),
    /// A binned patch: the table index.
    Table(usize),
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Block {
    pub(super) start: usize,
    pub(super) len: usize,
    pub(super) r: BlockR,
}

/// K = R∘T over cells.
#[derive(Clone, Debug)]
pub struct CellOperator {
    /// The cells.
    pub layout: CellLayout,
    pub(super) t: Csr,
    pub(super) tt: Csr,
    pub(super) blocks: Vec<Block>,
    /// Per cell: the block it is in.
    pub(super) block_of: Vec<u32>,
    /// Seconds to build.
    pub seconds: f64,
}

impl CellOperator {
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.layout.len()
    }

    /// True without cells.
    pub fn is_empty(&self) -> bool {
        self.layout.is_empty()
    }

    /// The cells' measures μ.
    pub fn measures(&self) -> &[f64] {
        &self.layout.mu
    }

    /// T[i][j].
    pub fn t_get(&self, i: usize, j: usize) -> f64 {
        let (c, v) = self.t.row(i);
        c.binary_search(&(j as u32)).map_or(0.0, |k| v[k])
    }

    /// Row sums of T.
    pub fn row_sums(&self) -> Vec<f64> {
        (0..self.len())
            .map(|i| self.t.row(i).1.iter().sum())
            .collect()
    }

    /// Scales T (planted faults).
    pub fn scale(&mut self, f: f64) {
        self.t.val.iter_mut().for_each(|x| *x *= f);
        self.tt.val.iter_mut().for_each(|x| *x *= f);
    }

    /// The non-zeros of T in row-major order.
    pub fn t_nonzeros(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        (0..self.len()).flat_map(move |i| {
            let (c, v) = self.t.row(i);
            c.iter().zip(v).map(move |(&j, &x)| (i, j as usize, x))
        })
    }

    /// Row i of T: its columns (ascending) and values — the discrete
    /// chain's transition table (docs/directional.md (D10)).
    pub fn t_row(&self, i: usize) -> (&[u32], &[f64]) {
        self.t.row(i)
    }

    /// The cells of the R block holding cell c (a patch's cells, or c alone).
    pub fn block_cells(&self, c: usize) -> std::ops::Range<usize> {
        let b = self.blocks[self.block_of[c] as usize];
        b.start..b.start + b.len
    }

    /// R[a][a'] of the block holding cells a and a' (0 across blocks).
    pub fn r_get(&self, a: usize, a2: usize) -> Rgb {
        let b = self.blocks[self.block_of[a] as usize];
        if self.block_of[a2] != self.block_of[a] {
            return Rgb::ZERO;
        }
        match b.r {
            BlockR::Diag(r) => r,
            BlockR::Table(t) => self.layout.tables[t].get(a - b.start, a2 - b.start),
        }
    }

    /// Applies block `b` of R to `tin` (the block's in-cells) into `out`.
    fn apply_r(&self, b: &Block, tin: &[Rgb], out: &mut [Rgb]) {
        match b.r {
            BlockR::Diag(r) => out[0] = tin[0] * r,
            BlockR::Table(t) => {
                let tab = &self.layout.tables[t];
                for (a, o) in out.iter_mut().enumerate() {
                    let mut s = Rgb::ZERO;
                    for (a2, v) in tin.iter().enumerate() {
                        s += tab.get(a, a2) * *v;
                    }
                    *o = s;
                }
            }
        }
    }

    fn t_row_dot(&self, i: usize, x: &[Rgb]) -> Rgb {
        let (c, v) = self.t.row(i);
        let mut s = Rgb::ZERO;
        for (&j, &f) in c.iter().zip(v) {
            s += x[j as usize] * f;
        }
        s
    }

    /// y = R (T x).
    pub fn apply(&self, x: &[Rgb], y: &mut [Rgb]) {
        let tx: Vec<Rgb> = (0..self.len())
            .into_par_iter()
            .map(|i| self.t_row_dot(i, x))
            .collect();
        for b in &self.blocks {
            let r = b.start..b.start + b.len;
            self.apply_r(b, &tx[r.clone()], &mut y[r]);
        }
    }

    /// One block Gauss–Seidel sweep: each patch's in-cells read the values
    /// already updated, then its R gives its out-cells.
    pub fn gauss_seidel_sweep(&self, le: &[Rgb], x: &mut [Rgb]) {
        let mut tin = Vec::new();
        let mut out = Vec::new();
        for b in &self.blocks {
            tin.clear();
            tin.extend((b.start..b.start + b.len).map(|i| self.t_row_dot(i, x)));
            out.resize(b.len, Rgb::ZERO);
            self.apply_r(b, &tin, &mut out);
            for k in 0..b.len {
                x[b.start + k] = le[b.start + k] + out[k];
            }
        }
    }

    /// Adds column i of K times `unshot` to x and u (a Southwell shot).
    pub fn shoot(&self, i: usize, unshot: Rgb, x: &mut [Rgb], u: &mut [Rgb]) {
        let (c, v) = self.tt.row(i);
        // T e_i lands in in-cells c; R spreads each over its block.
        let mut touched: Vec<u32> = c.iter().map(|&j| self.block_of[j as usize]).collect();
        touched.dedup();
        touched.sort_unstable();
        touched.dedup();
        let mut tin = Vec::new();
        let mut out = Vec::new();
        for bi in touched {
            let b = self.blocks[bi as usize];
            tin.clear();
            tin.resize(b.len, Rgb::ZERO);
            for (&j, &f) in c.iter().zip(v) {
                let j = j as usize;
                if self.block_of[j] == bi {
                    tin[j - b.start] = unshot * f;
                }
            }
            out.resize(b.len, Rgb::ZERO);
            self.apply_r(&b, &tin, &mut out);
            for k in 0..b.len {
                x[b.start + k] += out[k];
                u[b.start + k] += out[k];
            }
        }
    }

    /// K[i][j] for one channel, dense.
    pub fn k_matrix(&self, channel: usize) -> nalgebra::DMatrix<f64> {
        let n = self.len();
        let mut m = nalgebra::DMatrix::zeros(n, n);
        for b in &self.blocks {
            for a in b.start..b.start + b.len {
                for a2 in b.start..b.start + b.len {
                    let r = self.r_get(a, a2)[channel];
                    if r == 0.0 {
                        continue;
                    }
                    let (c, v) = self.t.row(a2);
                    for (&j, &f) in c.iter().zip(v) {
                        m[(a, j as usize)] += r * f;
                    }
                }
            }
        }
        m
    }

    /// True when every row of K sums to 1 within `tol` in every channel.
    pub fn is_closed_unit_albedo(&self, tol: f64) -> bool {
        let ones = vec![Rgb::ONE; self.len()];
        let mut y = vec![Rgb::ZERO; self.len()];
        self.apply(&ones, &mut y);
        // No cells (a lone mirror sees nothing): nothing is closed.
        !y.is_empty() && y.iter().all(|v| v.iter().all(|&s| (s - 1.0).abs() <= tol))
    }
}
