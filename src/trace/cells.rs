//! The discrete chain for (patch, direction-bin) cells, docs/directional.md
//! (D10): the analogue of the discrete mode for the directional operator.
//!
//! A gathering walk over cells whose bounce-k expectation is (Kᵏ Le) per
//! cell exactly, K = R∘T as built: from out-cell c an in-cell a' of c's R
//! block is chosen ∝ R[c][a'] (one cell: a' = c, weight its albedo), then
//! the source cell c' of the incoming radiance ∝ T[a'][c'] (weight the row
//! sum). Where a' is a diffuse patch's cell the second step traces a real
//! ray instead — a uniform point of the patch, a cosine direction (the
//! tracer's own `sample_scatter`, planted faults included), the closest
//! hit: it lands on patch j with probability Fᵢⱼ, which is the total of
//! T's block (i, j) (D7 keeps it exact); the cell inside the landed side of
//! j is then drawn ∝ T[a'][·] over that side. Emission enters by a
//! next-event estimate on the table: at each step the expected emission of
//! the next cell, (T Le)[a'], times the weight goes to bounce k (k the
//! step), so no bounce waits for a lucky hit of the light. Every binned or mirror
//! in-cell draws from T's tabulated row: the bin split (D6, D7) is a
//! deterministic quadrature that no ray distribution reproduces exactly.

use super::{add, PathStats, Scatter, Tracer};
use crate::operator::cells::CellKind;
use crate::operator::directional::{CellOperator, CellOwner};
use crate::patches::PatchId;
use crate::radiance::Rgb;
use crate::sampling::{Pcg32, RandomStream};
use crate::stats::moments::MomentSummary;
use crate::trace::probe::{moments_per_item, ProbeResult};
use std::f64::consts::PI;

/// The chain over the cells of one directional operator.
pub struct CellChain<'a> {
    tracer: &'a Tracer<'a>,
    cells: &'a CellOperator,
    le: &'a [Rgb],
    /// Per in-cell a: (T Le)[a], the emission its next step lands on, in
    /// expectation (the chain's next-event estimate).
    tle: Vec<Rgb>,
    /// Per mirror surface: its cells, their cumulative measures, and the
    /// weight Σμ/(π A_s) of the (D8) average.
    mirror_start: Vec<(Vec<usize>, Vec<f64>, f64)>,
}

/// Index of the entry a uniform `u` ∈ [0,1) selects among non-negative
/// `w` (their sum `total` > 0).
fn pick(w: impl Iterator<Item = f64>, total: f64, u: f64) -> usize {
    let target = u * total;
    let mut acc = 0.0;
    let mut last = 0;
    for (k, x) in w.enumerate() {
        if x > 0.0 {
            last = k;
            acc += x;
            if target < acc {
                return k;
            }
        }
    }
    last
}

fn mean(v: Rgb) -> f64 {
    v.iter().sum::<f64>() / 3.0
}

impl<'a> CellChain<'a> {
    /// The chain of `cells` with emission `le` per cell, tracing with `tracer`.
    pub fn new(tracer: &'a Tracer<'a>, cells: &'a CellOperator, le: &'a [Rgb]) -> Self {
        let l = &cells.layout;
        let patches = tracer.patches;
        let mirror_start = l
            .mirrors
            .iter()
            .enumerate()
            .map(|(k, &s)| {
                let area: f64 = patches
                    .of_surface(crate::scene::SurfaceId(s))
                    .map(|p| patches.patches[p].area)
                    .sum();
                let cs: Vec<usize> = l.mirror_cell[k]
                    .iter()
                    .flatten()
                    .map(|&c| c as usize)
                    .collect();
                let mut acc = 0.0;
                let cum = cs
                    .iter()
                    .map(|&c| {
                        acc += l.mu[c];
                        acc
                    })
                    .collect();
                (cs, cum, acc / (PI * area))
            })
            .collect();
        let tle = (0..cells.len())
            .map(|a| {
                let (cols, vals) = cells.t_row(a);
                cols.iter()
                    .zip(vals)
                    .map(|(&j, &t)| le[j as usize] * t)
                    .sum()
            })
            .collect();
        CellChain {
            tracer,
            cells,
            le,
            tle,
            mirror_start,
        }
    }

    /// A start cell for patch p and its weight: the (D8) per-patch value is
    /// the expectation of weight × (cell value).
    fn start(&self, p: usize, rng: &mut Pcg32) -> Option<(usize, f64)> {
        let l = &self.cells.layout;
        let f = l.first[p] as usize;
        match l.kind[p] {
            CellKind::Diffuse => Some((f, 1.0)),
            CellKind::Binned { bins, .. } => {
                let m = bins.per_side();
                Some((f + ((rng.next_f64() * m as f64) as usize).min(m - 1), 1.0))
            }
            CellKind::Mirror => {
                let s = self.tracer.patches.patches[p].surface.0;
                let k = l.mirrors.iter().position(|&m| m == s)?;
                let (cs, cum, w) = &self.mirror_start[k];
                let total = *cum.last()?;
                let u = rng.next_f64() * total;
                let j = cum.partition_point(|&x| x <= u).min(cs.len() - 1);
                Some((cs[j], *w))
            }
        }
    }

    /// The cells of the side of patch j a ray from patch `from` landed on
    /// (`front`): the in-cells of T's block, or `None` where the ray is
    /// absorbed (the back of a one-sided patch, a mirror's back).
    fn landed(&self, j: usize, front: bool, from: usize) -> Option<std::ops::Range<usize>> {
        let l = &self.cells.layout;
        let f = l.first[j] as usize;
        match l.kind[j] {
            CellKind::Diffuse => front.then_some(f..f + 1),
            CellKind::Binned { bins, .. } => {
                let m = bins.per_side();
                if front {
                    Some(f..f + m)
                } else if bins.two_sided {
                    Some(f + m..f + 2 * m)
                } else {
                    None
                }
            }
            CellKind::Mirror => {
                if !front {
                    return None;
                }
                let s = self.tracer.patches.patches[j].surface.0;
                let k = l.mirrors.iter().position(|&m| m == s)?;
                let c = l.mirror_cell[k][from]? as usize;
                Some(c..c + 1)
            }
        }
    }

    /// Follows the chain from cell `c` with weight `w`: bounce k of the
    /// path goes to `bins[k]` (K + 2 bins, the last `rest`), as
    /// [`Tracer::trace_path`] bins them.
    pub fn trace_cell(
        &self,
        c: usize,
        w: f64,
        rng: &mut Pcg32,
        bins: &mut [Rgb],
        stats: &mut PathStats,
    ) {
        let cfg = &self.tracer.cfg;
        let l = &self.cells.layout;
        let rest = bins.len() - 1;
        let mut c = c;
        let mut beta = Rgb::ONE * w;
        add(bins, 0, beta * self.le[c]);
        let mut depth = 0usize;
        loop {
            depth += 1;
            stats.vertices += 1;
            let bin = if depth <= cfg.max_bounces {
                depth
            } else {
                rest
            };
            // Russian roulette, as the tracer does it (faults included).
            if !self.tracer.roulette(depth, &mut beta, rng) {
                break;
            }
            if depth >= cfg.max_depth {
                break;
            }
            // R: the in-cell a' of c's block.
            let blk = self.cells.block_cells(c);
            let a2 = if blk.len() == 1 {
                c
            } else {
                let total: f64 = blk.clone().map(|a| mean(self.cells.r_get(c, a))).sum();
                if total <= 0.0 {
                    break;
                }
                let k = pick(
                    blk.clone().map(|a| mean(self.cells.r_get(c, a))),
                    total,
                    rng.next_f64(),
                );
                let a = blk.start + k;
                let r = self.cells.r_get(c, a);
                beta *= r * (total / mean(r));
                a
            };
            let (cols, vals) = self.cells.t_row(a2);
            let next = match l.owner[a2] {
                CellOwner::Patch { patch, .. } if l.kind[patch as usize] == CellKind::Diffuse => {
                    // A diffuse patch: ρ and a traced cosine ray.
                    let rho = self.cells.r_get(a2, a2);
                    if rho.is_black() {
                        break;
                    }
                    let i = patch as usize;
                    add(bins, bin, beta * rho * self.tle[a2]);
                    let v = self.tracer.uniform_point_on_patch(PatchId(patch), rng);
                    let Some((dir, _, _)) =
                        self.tracer
                            .sample_scatter(&v, &Scatter::Diffuse(rho), &mut beta, rng)
                    else {
                        break;
                    };
                    stats.rays += 1;
                    let Some((hit, front, _)) = self.tracer.intersect(&v, dir) else {
                        break;
                    };
                    let Some(side) = self.landed(hit.patch.0 as usize, front, i) else {
                        break;
                    };
                    let lo = cols.partition_point(|&x| (x as usize) < side.start);
                    let hi = cols.partition_point(|&x| (x as usize) < side.end);
                    let total: f64 = vals[lo..hi].iter().sum();
                    if total <= 0.0 {
                        // K carries no transport where the ray landed
                        // (never for a front–front pair, (D7)).
                        break;
                    }
                    let k = pick(vals[lo..hi].iter().copied(), total, rng.next_f64());
                    cols[lo + k] as usize
                }
                _ => {
                    let r = self.cells.r_get(a2, a2);
                    if blk.len() == 1 {
                        if r.is_black() {
                            break;
                        }
                        beta *= r;
                    }
                    add(bins, bin, beta * self.tle[a2]);
                    let total: f64 = vals.iter().sum();
                    if total <= 0.0 {
                        break;
                    }
                    let k = pick(vals.iter().copied(), total, rng.next_f64());
                    beta *= total;
                    cols[k] as usize
                }
            };
            c = next;
        }
    }

    /// Per item i of n, `samples` chains ([`moments_per_item`]) from the
    /// stream `item(i).0`, started in the cell `item(i).1` or, without one,
    /// from patch i's (D8) start.
    fn moments(
        &self,
        n: usize,
        samples: usize,
        item: impl Fn(usize) -> (u64, Option<usize>) + Sync,
        progress: bool,
        label: &str,
    ) -> (Vec<Vec<MomentSummary>>, u64) {
        moments_per_item(
            self.tracer,
            n,
            samples,
            |i| item(i).0,
            |i, rng, bins, stats| {
                let start = match item(i).1 {
                    Some(c) => Some((c, 1.0)),
                    None => self.start(i, rng),
                };
                if let Some((c, w)) = start {
                    self.trace_cell(c, w, rng, bins, stats);
                }
            },
            progress,
            label,
        )
    }

    /// The patch probe over cells: per patch, `samples` chains from its
    /// (D8) start, so the means estimate the operator's per-patch values
    /// (sample s of patch i draws from the stream (seed, i, s)).
    pub fn probe(&self, samples: usize, progress: bool) -> ProbeResult {
        let start = std::time::Instant::now();
        let n = self.tracer.patches.len();
        let (moments, rays) =
            self.moments(n, samples, |i| (i as u64, None), progress, "cell chain");
        ProbeResult::from_moments(moments, samples, rays, start.elapsed().as_secs_f64())
    }

    /// Per cell: `samples` chains started in the cell itself (stream
    /// (seed, 2³² + c, s)); the means estimate (Kᵏ Le) per cell.
    pub fn probe_cells(&self, samples: usize) -> ProbeResult {
        let start = std::time::Instant::now();
        let n = self.cells.len();
        let (moments, rays) = self.moments(
            n,
            samples,
            |c| ((1u64 << 32) + c as u64, Some(c)),
            false,
            "cells",
        );
        ProbeResult::from_moments(moments, samples, rays, start.elapsed().as_secs_f64())
    }
}
