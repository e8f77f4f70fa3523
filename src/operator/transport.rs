//! The transport operator T of DESIGN (3): the matrix of form factors Fᵢⱼ.
//!
//! Storage sits behind [`TransportMatrix`] (dense, row-major f64 today) so a
//! sparse or hierarchical form stays a change in this file. Assembly
//! computes each unordered pair once, as the symmetric area-weighted factor
//! Gᵢⱼ = Aᵢ Fᵢⱼ = Aⱼ Fⱼᵢ integrated over the smaller patch, so reciprocity
//! holds to rounding by construction; rows run in parallel (rayon) and the
//! result is independent of the thread count (each pair's random stream is
//! derived from the seed and the pair's indices). Visibility is decided
//! before the quadrature (tile pairs first, [`super::visibility::TileShafts`]),
//! so blocked pairs cost no integral. Pairs with few candidate
//! occluders skip the sampling ([`super::exact_visibility`]): their G is
//! deterministic, and so is all of T when every pair is exact.

use super::exact_visibility::{exact_area_form_factor, MAX_OCCLUDERS};
use super::form_factor::{
    clipped_area_form_factor_within, facing_fronts, FormFactorConfig, FrontPart, Polygon,
};
use super::visibility::{
    adaptive_segments, occluder, occluders_of, sample_fraction, sample_fraction_halves, shaft_test,
    Occluder, TileShafts, VisibilityConfig,
};
use crate::patches::PatchSet;
use crate::progress::progress_bar;
use crate::radiance::Rgb;
use crate::sampling::{Pcg32, RandomStream};
use crate::scene::Scene;
use glam::DVec3;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

/// Everything that decides how the operator is built and analysed (T, the
/// point lights' first-bounce source, ρ(K)), recorded with each run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OperatorConfig {
    /// Quadrature of the unoccluded factor.
    pub form_factors: FormFactorConfig,
    /// Shadow segments for occluded pairs.
    pub visibility: VisibilityConfig,
    /// Seed of the visibility sampling (and of the point lights' samples).
    pub seed: u64,
    /// Points per partly lit patch for the direct light E₁ of point lights
    /// ([`super::point_lights::direct_from_point_lights`]; fully lit or fully
    /// shadowed patches are exact). The error of a partly lit patch's E₁
    /// falls like 1/√samples; a square number stratifies best; typical
    /// 1024–16384, default 4096. No effect without point lights.
    #[serde(default = "default_point_light_samples")]
    pub point_light_samples: usize,
    /// Relative width of the Collatz–Wielandt bracket at which the power
    /// iteration for ρ(K) stops ([`super::Operator::spectral_radius`]).
    /// It decides the divergence refusal near ρ(K) = 1 and the reported
    /// ρ(K); typical 1e-9–1e-4, default 1e-6.
    #[serde(default = "default_spectral_tol")]
    pub spectral_tol: f64,
    /// Power-iteration budget for ρ(K) (each one application of K); the
    /// bracket narrows like (ρ₂/ρ₁)ⁿ, so 2000 suffices unless K is nearly
    /// periodic; typical 100–100 000, default 2000.
    #[serde(default = "default_spectral_max_iterations")]
    pub spectral_max_iterations: usize,
    /// The directional operator's bins and quadrature (used only when a
    /// surface is not diffuse; docs/directional.md).
    #[serde(default)]
    pub directional: super::directional::DirectionalConfig,
}

fn default_point_light_samples() -> usize {
    4096
}

fn default_spectral_tol() -> f64 {
    1e-6
}

fn default_spectral_max_iterations() -> usize {
    2000
}

impl Default for OperatorConfig {
    fn default() -> Self {
        OperatorConfig {
            form_factors: FormFactorConfig::default(),
            visibility: VisibilityConfig::default(),
            seed: 0,
            point_light_samples: default_point_light_samples(),
            spectral_tol: default_spectral_tol(),
            spectral_max_iterations: default_spectral_max_iterations(),
            directional: Default::default(),
        }
    }
}

/// Dense N×N matrix of form factors, Fᵢⱼ at `data[i·N + j]`, with the
/// sampling noise of its sampled pairs.
#[derive(Clone, Debug, PartialEq)]
pub struct TransportMatrix {
    n: usize,
    data: Vec<f64>,
    noise: Vec<PairNoise>,
}

/// The sampling noise of one pair whose visibility was sampled: the
/// standard deviation of its estimate of Gᵢⱼ = AᵢFᵢⱼ = AⱼFⱼᵢ (the entry's
/// G⁰ times the standard deviation of its visible fraction V̄,
/// [`super::visibility::SampledFraction::variance`]). The two entries of
/// the pair share it: δFᵢⱼ = δG/Aᵢ, δFⱼᵢ = δG/Aⱼ (docs/verdict.md (V6)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairNoise {
    /// The pair, i < j.
    pub i: u32,
    /// The pair's other patch.
    pub j: u32,
    /// Standard deviation of the estimate of Gᵢⱼ.
    pub sd_g: f64,
}

/// Counts and timings of one assembly.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct AssemblyStats {
    /// Unordered patch pairs considered, N(N−1)/2.
    pub pairs: u64,
    /// Pairs with a non-zero unoccluded factor; a pair that faces the
    /// other (each clipped to the other's front) but is blocked counts
    /// without its factor being computed (visibility comes first).
    pub pairs_facing: u64,
    /// Pairs left partly visible by the exact shaft test and sampled with
    /// shadow segments (more candidate occluders than
    /// `VisibilityConfig::exact_max_occluders`).
    pub pairs_sampled: u64,
    /// Pairs left partly visible by the exact shaft test and integrated
    /// with exact visibility (no sampling noise).
    pub pairs_exact: u64,
    /// Sampled pairs whose pilot asked for more segments
    /// (`VisibilityConfig::row_noise`) and were sampled afresh.
    pub pairs_refined: u64,
    /// Refined pairs that reached `VisibilityConfig::max_rays` short of
    /// the target.
    pub pairs_capped: u64,
    /// Shadow segments cast.
    pub segments: u64,
    /// Wall time of the assembly, seconds.
    pub seconds: f64,
}

/// Standard deviations of a row's sampling noise that its sum may exceed
/// 1 by ([`TransportMatrix::validate`]). The recorded noise of the solve's
/// T is the independent-segment formula, itself an over-estimate under
/// stratification, so a correct T essentially never exceeds it.
pub const NOISE_SIGMAS: f64 = 5.0;

/// Bytes a dense N×N f64 matrix takes.
pub fn dense_bytes(n: usize) -> u128 {
    n as u128 * n as u128 * 8
}

impl TransportMatrix {
    /// Matrix from row-major entries.
    ///
    /// # Panics
    /// If `data.len() != n²`.
    pub fn from_row_major(n: usize, data: Vec<f64>) -> Self {
        assert_eq!(data.len(), n * n, "row-major data of an {n}×{n} matrix");
        TransportMatrix {
            n,
            data,
            noise: Vec::new(),
        }
    }

    /// The same matrix with the given sampling noise of its pairs (tests
    /// build small noisy operators with it).
    pub fn with_noise(mut self, noise: Vec<PairNoise>) -> Self {
        self.noise = noise;
        self
    }

    /// The sampled pairs' noise, in row order (empty when every pair was
    /// integrated exactly or proved clear or blocked).
    pub fn noise(&self) -> &[PairNoise] {
        &self.noise
    }

    /// N.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for the 0×0 matrix.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Fᵢⱼ.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.n + j]
    }

    /// Row i, Fᵢ₀ … Fᵢ,N−1.
    #[inline]
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.n..(i + 1) * self.n]
    }

    /// Multiplies every entry, and its noise, by `factor` (tests plant
    /// faults with it).
    pub fn scale(&mut self, factor: f64) {
        self.data.iter_mut().for_each(|x| *x *= factor);
        self.noise.iter_mut().for_each(|p| p.sd_g *= factor.abs());
    }

    /// Row sums Σⱼ Fᵢⱼ (the fraction of light leaving i that lands anywhere).
    pub fn row_sums(&self) -> Vec<f64> {
        (0..self.n).map(|i| self.row(i).iter().sum()).collect()
    }

    /// y = T x for three channels at once, x and y of length N (parallel over rows).
    pub fn apply(&self, x: &[Rgb], y: &mut [Rgb]) {
        y.par_iter_mut().enumerate().for_each(|(i, yi)| {
            let row = self.row(i);
            let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
            for (f, xj) in row.iter().zip(x) {
                a += f * xj[0];
                b += f * xj[1];
                c += f * xj[2];
            }
            *yi = Rgb::new(a, b, c);
        });
    }

    /// Largest reciprocity defect max |AᵢFᵢⱼ − AⱼFⱼᵢ| / max(AᵢFᵢⱼ, tiny).
    pub fn reciprocity_error(&self, areas: &[f64]) -> f64 {
        let mut worst: f64 = 0.0;
        for i in 0..self.n {
            for j in i + 1..self.n {
                let (a, b) = (areas[i] * self.get(i, j), areas[j] * self.get(j, i));
                let m = a.abs().max(b.abs());
                if m > 1e-300 {
                    worst = worst.max((a - b).abs() / m);
                }
            }
        }
        worst
    }

    /// Checks the invariants of a form-factor matrix:
    /// finite, Fᵢⱼ ≥ 0, Fᵢᵢ = 0 (planar patches), row sums ≤ 1 + `tol` +
    /// `NOISE_SIGMAS`·σᵢ, reciprocity within `tol` relative. σᵢ is row i's
    /// sampling noise from the record of its sampled pairs, σᵢ² = Σⱼ
    /// (sd Gᵢⱼ / Aᵢ)² (0 without sampled pairs): a row of a sampled T
    /// exceeds 1 by its noise (at one patch per wall of the Cornell box σᵢ
    /// is ~0.6%, and 3 of 24 seeds had a row above 1 + 1e-2).
    /// Returns a description of the first violation.
    pub fn validate(&self, areas: &[f64], tol: f64) -> Result<(), String> {
        let mut var = vec![0.0; self.n];
        for p in &self.noise {
            let (i, j) = (p.i as usize, p.j as usize);
            var[i] += (p.sd_g / areas[i]).powi(2);
            var[j] += (p.sd_g / areas[j]).powi(2);
        }
        for i in 0..self.n {
            let row = self.row(i);
            if let Some(j) = row.iter().position(|f| !f.is_finite() || *f < 0.0) {
                return Err(format!(
                    "F[{i},{j}] = {} is not a finite non-negative number",
                    row[j]
                ));
            }
            if row[i] != 0.0 {
                return Err(format!(
                    "F[{i},{i}] = {} but a planar patch cannot see itself",
                    row[i]
                ));
            }
            let s: f64 = row.iter().sum();
            let noise = NOISE_SIGMAS * var[i].sqrt();
            if s > 1.0 + tol + noise {
                return Err(format!(
                    "row {i} sums to {s} > 1 + {tol} + {noise:.3e} ({NOISE_SIGMAS} σ of \
                     its sampling noise): the factors over-count"
                ));
            }
        }
        let r = self.reciprocity_error(areas);
        if r > tol {
            return Err(format!("reciprocity AᵢFᵢⱼ = AⱼFⱼᵢ fails by {r:e} relative"));
        }
        Ok(())
    }
}

/// Builds T for a patch set (DESIGN "Form factors"), with a progress bar
/// when `progress` and stderr is a terminal.
// Index loops over pairs (i, j) read clearest here (obvhs allows the same).
#[allow(clippy::needless_range_loop)]
pub fn assemble_transport(
    scene: &Scene,
    patches: &PatchSet,
    cfg: &OperatorConfig,
    progress: bool,
) -> (TransportMatrix, AssemblyStats) {
    let start = std::time::Instant::now();
    let n = patches.len();
    let occ = occluders_of(scene);
    let pools = surface_pools(scene, &occ);
    let polys: Vec<Polygon> = patches
        .patches
        .iter()
        .map(|p| Polygon::new(p.vertices()))
        .collect();
    // Surfaces that can face each other: each has a corner strictly in
    // front of the other's plane (in the other's pool). Other pairs of
    // surfaces (coplanar, back to back) have no facing patch pair: their
    // rows stay 0 without a test per pair.
    let ns = scene.surfaces.len();
    let faces: Vec<bool> = (0..ns * ns)
        .map(|k| {
            let (a, b) = (k / ns, k % ns);
            pools[a].binary_search(&(b as u32)).is_ok()
                && pools[b].binary_search(&(a as u32)).is_ok()
        })
        .collect();
    let ranges: Vec<std::ops::Range<usize>> = (0..ns)
        .map(|s| patches.of_surface(crate::scene::SurfaceId(s as u32)))
        .collect();
    let pairs = PairIntegrator {
        patches,
        cfg,
        tiles: TileShafts::new(scene, patches, &occ, &pools),
        pools,
        bounds: polys
            .iter()
            .map(|p| (p.vertex_mean(), p.radius()))
            .collect(),
        polys,
        exact_max: if n <= cfg.visibility.exact_max_patches {
            cfg.visibility.exact_max_occluders.min(MAX_OCCLUDERS)
        } else {
            0
        },
        occ,
    };
    let bar = progress_bar(progress, n as u64, "form factors");
    let counts = [(); 6].map(|_| AtomicU64::new(0));
    let mut data = vec![0.0f64; n * n];
    // Upper triangle: G_ij = A_i F_ij for j > i, and the sampled pairs'
    // noise, row by row (collected in row order: the same for any thread
    // count).
    let noise_rows: Vec<Vec<PairNoise>> = data
        .par_chunks_mut(n.max(1))
        .enumerate()
        .map(|(i, row)| {
            let mut c = PairCounts::default();
            let mut cands = Vec::new();
            let mut noise = Vec::new();
            let sa = patches.patches[i].surface.0 as usize;
            for (sb, r) in ranges.iter().enumerate() {
                if !faces[sa * ns + sb] {
                    continue;
                }
                for j in r.start.max(i + 1)..r.end {
                    let (g, sd_g) = pairs.g(i, j, &mut cands, &mut c);
                    row[j] = g;
                    if sd_g > 0.0 {
                        noise.push(PairNoise {
                            i: i as u32,
                            j: j as u32,
                            sd_g,
                        });
                    }
                }
            }
            for (total, v) in counts.iter().zip([
                c.facing, c.sampled, c.segments, c.exact, c.refined, c.capped,
            ]) {
                total.fetch_add(v, Ordering::Relaxed);
            }
            bar.inc(1);
            noise
        })
        .collect();
    bar.finish_and_clear();
    let inv_area: Vec<f64> = patches.patches.iter().map(|p| 1.0 / p.area).collect();
    reciprocal_rows(&mut data, &inv_area);
    let [facing, sampled, segments, exact, refined, capped] = counts.map(AtomicU64::into_inner);
    let stats = AssemblyStats {
        pairs: (n as u64 * n.saturating_sub(1) as u64) / 2,
        pairs_facing: facing,
        pairs_sampled: sampled,
        pairs_exact: exact,
        pairs_refined: refined,
        pairs_capped: capped,
        segments,
        seconds: start.elapsed().as_secs_f64(),
    };
    let noise = noise_rows.into_iter().flatten().collect();
    (TransportMatrix { n, data, noise }, stats)
}

/// Candidate occluders per surface: the surfaces with a corner strictly in
/// front of its plane (a polygon wholly behind it cannot cut a segment
/// leaving it). Each patch pair's candidates are drawn from the shorter of
/// its two surfaces' pools: a superset, in ascending order, of what
/// `candidates` keeps, so the pair's list is the same as from all surfaces.
/// Per surface rather than per pair of surfaces: O(ns²) time and O(ns·pool)
/// memory, where pairs cost O(ns³) and ns² lists (1.5 GB and most of the
/// time for a 2200-triangle mesh, README "Meshes").
pub(crate) fn surface_pools(scene: &Scene, occ: &[Occluder]) -> Vec<Vec<u32>> {
    let corners: Vec<Vec<glam::DVec3>> = scene.surfaces.iter().map(|s| s.shape.corners()).collect();
    (0..occ.len())
        .into_par_iter()
        .map(|a| {
            let (n, c) = (occ[a].normal, occ[a].offset);
            (0..occ.len() as u32)
                .filter(|&s| {
                    s as usize != a && corners[s as usize].iter().any(|p| n.dot(*p) - c > 0.0)
                })
                .collect()
        })
        .collect()
}

/// G = A F stored in the upper triangle → both triangles of T:
/// F_ij = G/A_i, F_ji = G/A_j, in 64×64 tiles so the transposed writes stay
/// in cache.
fn reciprocal_rows(data: &mut [f64], inv_area: &[f64]) {
    const TILE: usize = 64;
    let n = inv_area.len();
    for bi in (0..n).step_by(TILE) {
        for bj in (bi..n).step_by(TILE) {
            for i in bi..(bi + TILE).min(n) {
                for j in bj.max(i + 1)..(bj + TILE).min(n) {
                    let g = data[i * n + j];
                    data[i * n + j] = g * inv_area[i];
                    data[j * n + i] = g * inv_area[j];
                }
            }
        }
    }
}

/// Pairs counted while integrating one row (AssemblyStats' fields).
#[derive(Default)]
struct PairCounts {
    facing: u64,
    sampled: u64,
    segments: u64,
    exact: u64,
    refined: u64,
    capped: u64,
}

/// What integrating one patch pair needs.
struct PairIntegrator<'a> {
    patches: &'a PatchSet,
    cfg: &'a OperatorConfig,
    occ: Vec<Occluder>,
    /// Tile pairs' occluders, when the patches form tiles
    /// ([`TileShafts::new`]); else each pair tests its surfaces' `pools`.
    tiles: Option<TileShafts>,
    pools: Vec<Vec<u32>>,
    polys: Vec<Polygon>,
    /// Each patch's (vertex mean, radius) ([`facing_parts_within`]).
    bounds: Vec<(DVec3, f64)>,
    exact_max: usize,
}

impl PairIntegrator<'_> {
    /// G_ij = A_i F_ij with visibility, DESIGN (2): the unoccluded double
    /// integral over the smaller patch, times the visible fraction (0 when
    /// an occluder blocks the whole shaft, sampled when it stays partial), or
    /// integrated whole with exact visibility when few occluders remain.
    /// Visibility is decided before the quadrature, so a blocked pair costs
    /// no integral: first the patches' tiles ([`TileShafts`]), then the
    /// per-pair shaft tests against the occluders the tiles leave. Returns
    /// G and the standard deviation of its estimate (0 unless sampled).
    fn g(&self, i: usize, j: usize, cands: &mut Vec<u32>, c: &mut PairCounts) -> (f64, f64) {
        let (cfg, occ) = (self.cfg, &self.occ);
        let (pi, pj) = (&self.patches.patches[i], &self.patches.patches[j]);
        // Integrate over the smaller patch (fewer cells for the same accuracy).
        let (o, q) = if pi.area <= pj.area { (i, j) } else { (j, i) };
        let (po, pq) = (&self.patches.patches[o], &self.patches.patches[q]);
        let (poly_o, poly_q) = (&self.polys[o], &self.polys[q]);
        let (bo, bq) = (self.bounds[o], self.bounds[q]);
        // The parts that face each other, kept as clips until the pair
        // proves visible.
        let Some((front_o, front_q)) = facing_fronts(poly_o, po.normal, bo, poly_q, pq.normal, bq)
        else {
            return (0.0, 0.0);
        };
        let (sa, sb) = (pi.surface.0, pj.surface.0);
        let (pa, pb) = match &self.tiles {
            Some(tiles) => match tiles.pair(i, j) {
                Some(pool) => (pool, pool),
                None => {
                    c.facing += 1;
                    return (0.0, 0.0);
                }
            },
            None => (&self.pools[sa as usize][..], &self.pools[sb as usize][..]),
        };
        // Exact shaft test per candidate; sample only what stays partial.
        let shaft = shaft_test(occ, pa, pb, pi.vertices(), sa, pj.vertices(), sb, cands);
        let Some(partial) = shaft else {
            c.facing += 1;
            return (0.0, 0.0);
        };
        let part = |front: FrontPart, poly: &Polygon, b: (DVec3, f64)| match front {
            FrontPart::Part(p) => (p, (p.vertex_mean(), p.radius())),
            _ => (*poly, b),
        };
        let ((clip_o, bo), (clip_q, bq)) = (part(front_o, poly_o, bo), part(front_q, poly_q, bq));
        let g = clipped_area_form_factor_within(
            &clip_o,
            po.normal,
            bo,
            &clip_q,
            pq.normal,
            bq,
            &cfg.form_factors,
        );
        if g <= 0.0 {
            return (0.0, 0.0);
        }
        c.facing += 1;
        if !partial {
            (g, 0.0)
        } else if cands.len() <= self.exact_max {
            // Few occluders: exact visibility, G integrated whole.
            c.exact += 1;
            let os: Vec<_> = cands.iter().map(|&s| occluder(occ, s)).collect();
            let tol = cfg.visibility.exact_tolerance * g;
            let g = exact_area_form_factor(
                &os,
                poly_o,
                po.normal,
                poly_q,
                pq.normal,
                &cfg.form_factors,
                tol,
            );
            (g, 0.0)
        } else {
            c.sampled += 1;
            let mut rng = Pcg32::for_item(cfg.seed, i as u64, j as u64);
            let emits = |e: Rgb| e.iter().any(|&x| x > 0.0);
            let vis = &cfg.visibility;
            let emitter = emits(pi.emission) || emits(pj.emission);
            let boost = if emitter { vis.emitter_boost.max(1) } else { 1 };
            let (a, b) = ((pi.vertices(), pi.normal), (pj.vertices(), pj.normal));
            // With a noise target (the cross-check's T) every sample is two
            // independent halves, so that the verdict knows each pair's
            // noise (docs/verdict.md (V6)); else one stratified sample.
            let sample = if vis.row_noise > 0.0 {
                sample_fraction_halves
            } else {
                sample_fraction
            };
            let mut f = sample(occ, cands, a, b, vis.rays * boost, &mut rng);
            c.segments += f.segments as u64;
            // Adaptive segments: the pilot's variance decides how many the
            // pair needs; the pair is then sampled afresh (the pilot is
            // dropped, so the estimate is the fixed-n estimator at that n).
            // F⁰ of the larger entry; 1 for emitter pairs (their error
            // counts against the entry: bounce 1 rests on it alone).
            let f0 = if emitter { 1.0 } else { g / po.area };
            if let Some(n) = adaptive_segments(&f, f0, vis.row_noise, vis.max_rays) {
                f = sample(occ, cands, a, b, n, &mut rng);
                c.segments += f.segments as u64;
                c.refined += 1;
                c.capped += (n >= vis.max_rays) as u64;
            }
            (g * f.value, g * f.noise_variance.sqrt())
        }
    }
}
