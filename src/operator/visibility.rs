//! Visibility V(x, y) of DESIGN (2), sampled with shadow segments, only for
//! pairs that are not provably unoccluded.
//!
//! A surface S cannot block any segment between patches i and j when
//! (a) it is i's or j's own surface or coplanar with either (a segment leaves
//! a plane once), (b) all of i and j lie in one closed half-space of S's
//! plane, (c) S lies in the closed back half-space of i's or j's plane
//! (segments that matter run in front of both), or (d) its bounding box
//! misses theirs. Pairs with no remaining candidate get V = 1 exactly.
//! Each remaining candidate then gets an exact shaft test ([`classify`]):
//! proved clear (dropped), proved blocking (V = 0), or partial. The same
//! test is first applied to tiles of patches ([`TileShafts`]: 4×4 patches
//! of a surface's grid, one rectangle holding them), once per tile pair,
//! so a patch pair tests only the occluders its tiles leave partial, and
//! none when one blocks its tiles. Only pairs
//! with a partial occluder are sampled, with shadow segments that follow
//! the kernel k = cosθₓ cosθᵧ / r² ([`visible_fraction`]):
//!
//!   V̄ = Σₛ wₛ V(xₛ, yₛ) / Σₛ wₛ,   wₛ = Ω(xₛ) cosθₓ(ωₛ),
//!
//! xₛ uniform and stratified on the smaller patch a, ωₛ uniform in the
//! solid angle Ω(xₛ) that the other patch b subtends at xₛ (spherical
//! triangle sampling, Arvo 1995; a quad is two triangles, one picked with
//! probability ∝ its solid angle), yₛ where ωₛ meets b. Since
//! k dy = cosθₓ dω, E[w V] = (1/A_a) ∫∫ k V dy dx and E[w] =
//! (1/A_a) ∫∫ k dy dx, so V̄ is the ratio estimator of the kernel-weighted
//! visible fraction ∫∫ k V / ∫∫ k: consistent, with a bias of order 1/n
//! (n = segments; exact when V is constant: 0 stays 0, 1 stays 1), and
//! the weight no longer carries 1/r², only Ω·cos, which varies little
//! across a pair. Sampling y uniformly on b instead (the estimator before
//! 2026-12-16) leaves the part of a 10 m² triangle next to a chair leg,
//! where most of the kernel is, to the one or two samples that land there
//! (README "Meshes"). Far pairs — bounding spheres at least 2 larger
//! diameters apart, so r varies by at most a factor 2 and the kernel by
//! about 4 over the pair — keep stratified uniform point pairs, V̄ = Σ k V /
//! Σ k with k itself the weight (the same ratio estimator, the same
//! random stream as before): there solid-angle sampling gains little and
//! costs about three times as much per segment (a spherical triangle per
//! point). Segment tests are exact f64 plane crossings of the
//! candidate polygons: no ray offsets are involved. Pairs with few
//! candidates skip the sampling: [`super::exact_visibility`] integrates them
//! exactly (`VisibilityConfig::exact_max_occluders`).

use super::form_factor::Polygon;
use crate::sampling::{Pcg32, PolygonSampler, RandomStream};
use crate::scene::Scene;
use glam::DVec3;

/// Settings of the visibility estimate.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VisibilityConfig {
    /// Stratified shadow segments for a pair that the exact shaft test
    /// ([`classify`]) leaves partly visible — the penumbra pairs (a square
    /// number works best; typical 64–1024). Pairs proved clear or blocked
    /// cast none.
    pub rays: usize,
    /// Multiplier of `rays` for pairs where either patch emits (typical
    /// 1–16): those pairs alone make the direct light (bounce 1), which no
    /// later bounce averages out.
    pub emitter_boost: usize,
    /// A partly visible pair with at most this many candidate occluder
    /// surfaces gets exact visibility ([`super::exact_visibility`]: shadows
    /// clipped from the receiver at each quadrature point, no rays, no
    /// noise) instead of `rays` samples (0 = always sample, the default;
    /// at most 64; 16 makes every pair of the built-in scenes exact, up to
    /// `exact_max_patches`, so their T is deterministic).
    #[serde(default = "default_exact_max_occluders")]
    pub exact_max_occluders: usize,
    /// Accuracy asked of an exact pair, relative to its unoccluded factor:
    /// the adaptive quadrature refines until its error estimates sum below
    /// `exact_tolerance · Gᵢⱼ` (typical 1e-7–1e-5).
    #[serde(default = "default_exact_tolerance")]
    pub exact_tolerance: f64,
    /// Exact visibility only for patch sets of at most this many patches
    /// (typical 200–1000): an exact pair costs ~1–2 ms of CPU where 64
    /// shadow segments cost ~0.1 ms, so at 1000 Cornell patches exact T
    /// takes ~50 s against ~2 s sampled. The default, 500, covers the
    /// cross-check (182 patches), where T's noise would enter the verdict.
    #[serde(default = "default_exact_max_patches")]
    pub exact_max_patches: usize,
    /// Adaptive segments (0 = off, the default: every sampled pair gets
    /// `rays`): the standard deviation asked of each row of T from its
    /// sampled pairs, τ. A pair's `rays` become a pilot; when the pilot's
    /// variance says the pair's entry Fᵢⱼ = F⁰ᵢⱼ·V̄ has a standard
    /// deviation above τ·√F⁰ᵢⱼ, the pair is sampled afresh with as many
    /// segments as that takes, up to `max_rays` ([`adaptive_segments`];
    /// docs/equations.md "Adaptive segments"). Then Σⱼ var Fᵢⱼ ≤ τ² Σⱼ F⁰ᵢⱼ
    /// ≤ τ² for every row. Typical 1e-3–1e-2; the cross-check asks for
    /// `verify::calibrate::check_row_noise(samples)`.
    #[serde(default)]
    pub row_noise: f64,
    /// Most segments one pair gets from `row_noise` (typical 16 384–262 144).
    #[serde(default = "default_max_rays")]
    pub max_rays: usize,
}

fn default_max_rays() -> usize {
    65536
}

fn default_exact_max_patches() -> usize {
    500
}

fn default_exact_max_occluders() -> usize {
    // Off by default: with `exact_tolerance` relative to the unoccluded
    // factor, a pair that is mostly hidden (a floor patch of the two-room
    // scene that sees the lamp through the door) is off by ~0.5% — five
    // standard errors of the cross-check — and the two-room calibration
    // failed 24 of 40 seeds at bounce 1 with it (sampled: 2 of 40).
    0
}

fn default_exact_tolerance() -> f64 {
    1e-5
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        VisibilityConfig {
            rays: 64,
            emitter_boost: 16,
            exact_max_occluders: default_exact_max_occluders(),
            exact_tolerance: default_exact_tolerance(),
            exact_max_patches: default_exact_max_patches(),
            row_noise: 0.0,
            max_rays: default_max_rays(),
        }
    }
}

/// A scene surface as an occluder.
#[derive(Clone, Debug)]
pub struct Occluder {
    pub(crate) poly: Polygon,
    pub(crate) normal: DVec3,
    pub(crate) offset: f64,
    lo: DVec3,
    hi: DVec3,
    /// Edge normals in the plane (for the inside test).
    edges: [(DVec3, f64); 4],
}

/// One occluder per scene surface, indexed like the surfaces.
pub fn occluders_of(scene: &Scene) -> Vec<Occluder> {
    scene
        .surfaces
        .iter()
        .map(|s| {
            let corners = s.shape.corners();
            let poly = Polygon::new(&corners);
            let normal = s.shape.try_normal().expect("validated scene");
            let lo = corners
                .iter()
                .copied()
                .fold(DVec3::splat(f64::MAX), DVec3::min);
            let hi = corners
                .iter()
                .copied()
                .fold(DVec3::splat(f64::MIN), DVec3::max);
            let mut edges = [(DVec3::ZERO, 0.0); 4];
            for k in 0..corners.len() {
                let (a, b) = (corners[k], corners[(k + 1) % corners.len()]);
                let m = normal.cross(b - a); // points inward for CCW corners
                edges[k] = (m, m.dot(a));
            }
            if corners.len() == 3 {
                edges[3] = edges[2];
            }
            Occluder {
                poly,
                normal,
                offset: normal.dot(corners[0]),
                lo,
                hi,
                edges,
            }
        })
        .collect()
}

impl Occluder {
    /// True when the open segment x→y crosses this polygon's interior.
    /// The crossing p = x + (y − x)·t, t = dx/(dx − dy), is tested without
    /// the division: with D = dx − dy and q = x·D + (y − x)·dx = p·D, each
    /// edge's m·p ≥ c is (m·q − c·D)·sign D ≥ 0.
    #[inline]
    pub fn blocks(&self, x: DVec3, y: DVec3) -> bool {
        let dx = self.normal.dot(x) - self.offset;
        let dy = self.normal.dot(y) - self.offset;
        if (dx > 0.0) == (dy > 0.0) || dx == 0.0 || dy == 0.0 {
            return false;
        }
        let den = dx - dy;
        let q = x * den + (y - x) * dx;
        let sign = den.signum();
        self.edges
            .iter()
            .all(|(m, c)| (m.dot(q) - c * den) * sign >= 0.0)
    }
}

fn side_range(points: &[DVec3], n: DVec3, c: f64) -> (f64, f64) {
    points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
        let d = n.dot(*p) - c;
        (lo.min(d), hi.max(d))
    })
}

/// The exact shaft test of a pair: polygons a (on surface sa) and b (on sb),
/// candidate occluders ([`candidates`]) drawn from the smaller of the two
/// surfaces' pools, each classified ([`classify`]). `None` when one occluder
/// fills the shaft (V = 0); otherwise whether any leaves it partly occluded,
/// with exactly those partial occluders in `cands`.
#[allow(clippy::too_many_arguments)]
pub fn shaft_test(
    occ: &[Occluder],
    pool_a: &[u32],
    pool_b: &[u32],
    a: &[DVec3],
    sa: u32,
    b: &[DVec3],
    sb: u32,
    cands: &mut Vec<u32>,
) -> Option<bool> {
    let pool = if pool_a.len() <= pool_b.len() {
        pool_a
    } else {
        pool_b
    };
    if pool.is_empty() {
        cands.clear();
        return Some(false);
    }
    candidates(occ, pool, a, sa, b, sb, cands);
    let mut blocked = false;
    cands.retain(|&s| match classify(occluder(occ, s), a, b) {
        ShaftClass::Clear => false,
        ShaftClass::Blocked => {
            blocked = true;
            true
        }
        ShaftClass::Partial => true,
    });
    (!blocked).then_some(!cands.is_empty())
}

/// Patches of one surface grouped into tiles (4×4 cells of a quad's grid,
/// a level-2 sub-triangle of a triangle's, runs of 16 leaves of an adaptive
/// mesh), each held as a rectangle in its surface's plane that contains
/// its patches, and every pair of tiles classified once against the
/// occluders ([`classify`]). Since a tile's rectangle contains each of its
/// patches, the segments between two patches are among those between their
/// tiles' rectangles: an occluder that the tiles' shaft leaves clear leaves
/// the patches' clear, and one that blocks it blocks theirs. So a pair of
/// patches needs the per-pair tests of [`shaft_test`] only against the
/// tile pair's remaining occluders (`TileShafts::pair`), and none at all
/// when one occluder blocks the tiles — the pair's factor is then 0 and its
/// quadrature is skipped. The per-pair tests against the remaining
/// occluders are unchanged, so the pair's partial occluders — and T — are
/// what the per-pair tests alone give (rectangles are widened by 1e-9 of
/// their extent so that rounding cannot let a patch corner out).
pub struct TileShafts {
    /// Tile of each patch.
    tile_of: Vec<u32>,
    /// Number of tiles.
    tiles: usize,
    /// Per ordered tile pair (a·tiles + b): the occluders left to test,
    /// `lists[start..start + len]`, or `len == BLOCKED`.
    pairs: Vec<(u32, u32)>,
    lists: Vec<u32>,
}

/// One tile's pairs with the tiles after it: (start, len) per pair, and
/// the occluder lists they index.
type TileRow = (Vec<(u32, u32)>, Vec<u32>);

/// `TileShafts::pairs` length of a blocked tile pair.
const BLOCKED: u32 = u32::MAX;

/// Patches per side of a quad's tile.
const TILE_SIDE: u32 = 4;

/// Fewest patches per tile, on average, for which tiles are used.
const MIN_PER_TILE: usize = 4;

impl TileShafts {
    /// Tiles of `patches` and their pairs' occluders, from the occluders
    /// `occ` of the scene's surfaces and their candidate pools (`pools[s]`:
    /// the surfaces with a corner strictly in front of s, ascending).
    /// `None` when the tiles would hold fewer than `MIN_PER_TILE` patches
    /// on average (a mesh of many small surfaces, one tile each): there the
    /// tile pairs would cost as much as the patch pairs they stand for.
    pub fn new(
        scene: &Scene,
        patches: &crate::patches::PatchSet,
        occ: &[Occluder],
        pools: &[Vec<u32>],
    ) -> Option<Self> {
        use crate::patches::SurfaceGrid;
        use rayon::prelude::*;
        let mut tile_of = vec![0u32; patches.len()];
        let mut surface_of_tile = Vec::new();
        for (s, grid) in patches.grids.iter().enumerate() {
            let range = patches.of_surface(crate::scene::SurfaceId(s as u32));
            let base = surface_of_tile.len() as u32;
            let local: Box<dyn Fn(usize) -> u32> = match (*grid, &patches.refinement) {
                (SurfaceGrid::Quad { nu, .. }, None) => {
                    let tu = nu.div_ceil(TILE_SIDE);
                    Box::new(move |k| {
                        let (iu, iv) = (k as u32 % nu, k as u32 / nu);
                        iu / TILE_SIDE + tu * (iv / TILE_SIDE)
                    })
                }
                _ => Box::new(|k| (k / 16) as u32),
            };
            let mut count = 0;
            for (k, i) in range.enumerate() {
                let t = local(k);
                tile_of[i] = base + t;
                count = count.max(t + 1);
            }
            surface_of_tile.resize(surface_of_tile.len() + count as usize, s as u32);
        }
        let tiles = surface_of_tile.len();
        if tiles * MIN_PER_TILE > patches.len() {
            return None;
        }
        let rects = tile_rects(scene, patches, &tile_of, &surface_of_tile, occ);
        // Upper triangle of tile pairs in parallel, one list per tile row.
        let rows: Vec<TileRow> = (0..tiles)
            .into_par_iter()
            .map(|ta| {
                let (mut row, mut list) = (Vec::with_capacity(tiles - ta), Vec::new());
                for tb in ta..tiles {
                    let start = list.len() as u32;
                    let (sa, sb) = (surface_of_tile[ta], surface_of_tile[tb]);
                    let blocked = tile_occluders(
                        occ,
                        &pools[sa as usize],
                        &pools[sb as usize],
                        (&rects[ta], sa),
                        (&rects[tb], sb),
                        &mut list,
                    );
                    if blocked {
                        list.truncate(start as usize);
                        row.push((start, BLOCKED));
                    } else {
                        row.push((start, list.len() as u32 - start));
                    }
                }
                (row, list)
            })
            .collect();
        let mut pairs = vec![(0u32, BLOCKED); tiles * tiles];
        let mut lists = Vec::new();
        for (ta, (row, list)) in rows.into_iter().enumerate() {
            let offset = lists.len() as u32;
            lists.extend_from_slice(&list);
            for (k, (start, len)) in row.into_iter().enumerate() {
                let tb = ta + k;
                let e = (start + offset, len);
                pairs[ta * tiles + tb] = e;
                pairs[tb * tiles + ta] = e;
            }
        }
        Some(TileShafts {
            tile_of,
            tiles,
            pairs,
            lists,
        })
    }

    /// The occluders left to test between patches i and j (ascending), or
    /// `None` when one occluder blocks their tiles' shaft (V = 0).
    #[inline]
    pub fn pair(&self, i: usize, j: usize) -> Option<&[u32]> {
        let (a, b) = (self.tile_of[i] as usize, self.tile_of[j] as usize);
        let (start, len) = self.pairs[a * self.tiles + b];
        (len != BLOCKED).then(|| &self.lists[start as usize..(start + len) as usize])
    }
}

/// Each tile's rectangle in its surface's plane (frame: the surface's first
/// edge and the normal × it), widened by 1e-9 of its extent plus its
/// distance from the origin (rounding of the patches' corners).
fn tile_rects(
    scene: &Scene,
    patches: &crate::patches::PatchSet,
    tile_of: &[u32],
    surface_of_tile: &[u32],
    occ: &[Occluder],
) -> Vec<[DVec3; 4]> {
    let frames: Vec<(DVec3, DVec3, DVec3)> = scene
        .surfaces
        .iter()
        .zip(occ)
        .map(|(s, o)| {
            let c = s.shape.corners();
            let e1 = (c[1] - c[0]).normalize();
            (c[0], e1, o.normal.cross(e1))
        })
        .collect();
    let mut lo = vec![[f64::MAX; 2]; surface_of_tile.len()];
    let mut hi = vec![[f64::MIN; 2]; surface_of_tile.len()];
    for (p, &t) in patches.patches.iter().zip(tile_of) {
        let (o, e1, e2) = frames[p.surface.0 as usize];
        for v in p.vertices() {
            let (s, u) = ((*v - o).dot(e1), (*v - o).dot(e2));
            let t = t as usize;
            lo[t] = [lo[t][0].min(s), lo[t][1].min(u)];
            hi[t] = [hi[t][0].max(s), hi[t][1].max(u)];
        }
    }
    surface_of_tile
        .iter()
        .enumerate()
        .map(|(t, &s)| {
            let (o, e1, e2) = frames[s as usize];
            let extent = (hi[t][0] - lo[t][0]).max(hi[t][1] - lo[t][1]).max(0.0);
            let m = 1e-9 * (extent + o.length() + hi[t][0].abs().max(hi[t][1].abs()));
            let (s0, s1) = (lo[t][0] - m, hi[t][0] + m);
            let (u0, u1) = (lo[t][1] - m, hi[t][1] + m);
            let at = |s: f64, u: f64| o + e1 * s + e2 * u;
            [at(s0, u0), at(s1, u0), at(s1, u1), at(s0, u1)]
        })
        .collect()
}

/// The occluders that two tiles' rectangles (on surfaces sa, sb) leave
/// partly visible, appended to `out` in ascending order; true when one
/// blocks them all. Candidates are the surfaces in both pools (one with no
/// corner in front of either plane cannot cut a segment between them)
/// other than sa and sb, whose bounding box meets the tiles'.
fn tile_occluders(
    occ: &[Occluder],
    pool_a: &[u32],
    pool_b: &[u32],
    a: (&[DVec3; 4], u32),
    b: (&[DVec3; 4], u32),
    out: &mut Vec<u32>,
) -> bool {
    let lo =
        a.0.iter()
            .chain(b.0)
            .copied()
            .fold(DVec3::splat(f64::MAX), DVec3::min);
    let hi =
        a.0.iter()
            .chain(b.0)
            .copied()
            .fold(DVec3::splat(f64::MIN), DVec3::max);
    let tol = 1e-9 * (hi - lo).length().max(1e-300);
    let (short, long) = if pool_a.len() <= pool_b.len() {
        (pool_a, pool_b)
    } else {
        (pool_b, pool_a)
    };
    for &s in short {
        if s == a.1 || s == b.1 || long.binary_search(&s).is_err() {
            continue;
        }
        let o = &occ[s as usize];
        if o.lo.cmpgt(hi + tol).any() || o.hi.cmplt(lo - tol).any() {
            continue;
        }
        match classify(o, a.0, b.0) {
            ShaftClass::Clear => {}
            ShaftClass::Blocked => return true,
            ShaftClass::Partial => out.push(s),
        }
    }
    false
}

/// Surfaces (from `pool`) that might block a segment between polygons a and
/// b lying on surfaces sa and sb (see module docs for the tests).
pub fn candidates(
    occ: &[Occluder],
    pool: &[u32],
    a: &[DVec3],
    sa: u32,
    b: &[DVec3],
    sb: u32,
    out: &mut Vec<u32>,
) {
    out.clear();
    let mut pts_ = [DVec3::ZERO; 16];
    for (q, p) in pts_.iter_mut().zip(a.iter().chain(b)) {
        *q = *p;
    }
    let pts = &pts_[..(a.len() + b.len()).min(16)];
    let lo = pts.iter().copied().fold(DVec3::splat(f64::MAX), DVec3::min);
    let hi = pts.iter().copied().fold(DVec3::splat(f64::MIN), DVec3::max);
    let scale = (hi - lo).length().max(1e-300);
    let tol = 1e-9 * scale;
    let (oa, ob) = (&occ[sa as usize], &occ[sb as usize]);
    for &s in pool {
        if s == sa || s == sb {
            continue;
        }
        let o = &occ[s as usize];
        // (d) bounding boxes
        if o.lo.cmpgt(hi + tol).any() || o.hi.cmplt(lo - tol).any() {
            continue;
        }
        // (b) a and b on one side of S's plane
        let (l, h) = side_range(pts, o.normal, o.offset);
        if l >= -tol || h <= tol {
            continue;
        }
        // (c) S behind a's or b's plane
        let sv = o.poly.vertices();
        if side_range(sv, oa.normal, oa.offset).1 <= tol
            || side_range(sv, ob.normal, ob.offset).1 <= tol
        {
            continue;
        }
        out.push(s);
    }
}

/// Kernel-weighted visible fraction between two patches (polygons `a`, `b`
/// with unit normals) against the given candidate occluders, with `rays`
/// shadow segments; returns (fraction, segments cast). [`sample_fraction`]
/// with the estimate's variance.
pub fn visible_fraction(
    occ: &[Occluder],
    cands: &[u32],
    a: (&[DVec3], DVec3),
    b: (&[DVec3], DVec3),
    rays: usize,
    rng: &mut Pcg32,
) -> (f64, usize) {
    let f = sample_fraction(occ, cands, a, b, rays, rng);
    (f.value, f.segments)
}

/// One pair's sampled visible fraction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledFraction {
    /// V̄, the ratio estimator of the kernel-weighted visible fraction.
    pub value: f64,
    /// Segments cast (`rays` rounded up to a square).
    pub segments: usize,
    /// Its variance, linearised and as if the segments were independent:
    /// Σ wₛ² (Vₛ − V̄)² / (Σ wₛ)² (an over-estimate under stratification),
    /// at least 1/n² (as if one of the n segments had disagreed, so a pilot
    /// whose segments all agree still asks for more on a large factor).
    /// The refinement ([`adaptive_segments`]) uses this one.
    pub variance: f64,
    /// The estimate's variance as the verdict's operator noise uses it
    /// (docs/verdict.md (V6)): from two independent halves
    /// ([`sample_fraction_halves`]), (V̄_A − V̄_B)²/4, unbiased with one
    /// degree of freedom; from one stratified sample, `variance` (an upper
    /// bound: 2.4× the seeds' spread on the kernel test's pair).
    pub noise_variance: f64,
}

/// Ratio-estimator sums Σw, ΣwV, Σw², Σw²V (V ∈ {0, 1}).
#[derive(Clone, Copy, Default)]
struct RatioSums {
    w: f64,
    wv: f64,
    w2: f64,
    w2v: f64,
}

impl RatioSums {
    #[inline]
    fn add(&mut self, w: f64, visible: bool) {
        self.w += w;
        self.w2 += w * w;
        if visible {
            self.wv += w;
            self.w2v += w * w;
        }
    }

    /// V̄ = ΣwV / Σw and its linearised variance Σw²(V − V̄)² / (Σw)²
    /// (V² = V), floored at 1/n².
    fn fraction(&self, segments: usize) -> SampledFraction {
        let floor = 1.0 / (segments.max(1) as f64).powi(2);
        if self.w <= 0.0 {
            return SampledFraction {
                value: 1.0,
                segments,
                variance: floor,
                noise_variance: floor,
            };
        }
        let r = self.ratio();
        let ss = self.w2v * (1.0 - r) * (1.0 - r) + (self.w2 - self.w2v) * r * r;
        let variance = (ss / (self.w * self.w)).max(floor);
        SampledFraction {
            value: r,
            segments,
            variance,
            noise_variance: variance,
        }
    }

    /// V̄ = ΣwV / Σw (1 where no segment carried weight).
    fn ratio(&self) -> f64 {
        if self.w > 0.0 {
            self.wv / self.w
        } else {
            1.0
        }
    }

    /// The sums of two samples together.
    fn merged(&self, o: &RatioSums) -> RatioSums {
        RatioSums {
            w: self.w + o.w,
            wv: self.wv + o.wv,
            w2: self.w2 + o.w2,
            w2v: self.w2v + o.w2v,
        }
    }
}

/// Segments for a pair whose pilot of `pilot.segments` gave `pilot`
/// (DESIGN (2), docs/equations.md "Adaptive segments"): the entry
/// F = F⁰·V̄ of the larger factor F⁰ = `f0` (= G⁰ / min(Aᵢ, Aⱼ)) must
/// have var F ≤ τ² F⁰, i.e. var V̄ ≤ τ² / F⁰; the variance falls like
/// 1/n, so n = ⌈n₀ · var₀ / target⌉, capped at `max_rays`. `None` when the
/// pilot already meets the target (or τ = 0). Both entries of the pair
/// meet it then (F⁰ⱼᵢ ≤ F⁰ᵢⱼ), so each row's variance from its sampled
/// pairs is at most τ² Σⱼ F⁰ᵢⱼ ≤ τ². Pairs with an emitting patch pass
/// `f0` = 1 (var V̄ ≤ τ²): bounce 1 rests on each such entry alone, so its
/// error counts against the entry, not against the row.
pub fn adaptive_segments(
    pilot: &SampledFraction,
    f0: f64,
    tau: f64,
    max_rays: usize,
) -> Option<usize> {
    if !(tau > 0.0 && f0 > 0.0) {
        return None;
    }
    let target = tau * tau / f0;
    if pilot.variance <= target {
        return None;
    }
    let n = (pilot.segments as f64 * pilot.variance / target).ceil();
    let n = n.min(max_rays as f64) as usize;
    (n > pilot.segments).then_some(n)
}

/// Kernel-weighted visible fraction between two patches (polygons `a`, `b`
/// with unit normals) against the given candidate occluders, with `rays`
/// shadow segments, and its variance.
///
/// The estimator follows the kernel (module docs): x uniform and stratified
/// on the smaller patch, the direction ω uniform in the solid angle Ω(x)
/// that the other patch subtends at x ([`SphericalTriangle`], Arvo 1995;
/// a quad is two triangles, one chosen ∝ its solid angle), y where ω meets
/// it, weight w = Ω(x)·cosθₓ(ω), and V̄ = Σ w V(x, y) / Σ w. The same
/// value for (a, b) and (b, a): the roles follow the areas.
pub fn sample_fraction(
    occ: &[Occluder],
    cands: &[u32],
    a: (&[DVec3], DVec3),
    b: (&[DVec3], DVec3),
    rays: usize,
    rng: &mut Pcg32,
) -> SampledFraction {
    let m = (rays as f64).sqrt().ceil().max(1.0) as usize;
    stratified_sums(occ, cands, a, b, m, rng).fraction(m * m)
}

/// [`sample_fraction`] as two independent stratified halves of m² segments
/// each (m = ⌈√(rays/2)⌉), pooled into one V̄, with the halves' difference
/// as the estimate's variance: (V̄_A − V̄_B)²/4, unbiased for the variance
/// of their mean, one degree of freedom (`noise_variance`, docs/verdict.md
/// (V6)). The cross-check's T uses it, so that the verdict knows T's noise:
/// one stratified sample cannot estimate its own variance (the
/// independent-segment formula was 2.4× the seeds' spread on the kernel
/// test's pair, 5–7× at the furnished room's bounce 1). Two halves of n/2
/// strata spread a little more per segment than one sample of n (1.15× on
/// that pair).
pub fn sample_fraction_halves(
    occ: &[Occluder],
    cands: &[u32],
    a: (&[DVec3], DVec3),
    b: (&[DVec3], DVec3),
    rays: usize,
    rng: &mut Pcg32,
) -> SampledFraction {
    let m = (rays as f64 / 2.0).sqrt().ceil().max(1.0) as usize;
    let half_a = stratified_sums(occ, cands, a, b, m, rng);
    let half_b = stratified_sums(occ, cands, a, b, m, rng);
    let mut f = half_a.merged(&half_b).fraction(2 * m * m);
    f.noise_variance = (half_a.ratio() - half_b.ratio()).powi(2) / 4.0;
    f
}

/// The ratio sums of one stratified sample of m² segments ([`sample_fraction`]).
#[allow(clippy::needless_range_loop)] // stratum index k drives both patches
fn stratified_sums(
    occ: &[Occluder],
    cands: &[u32],
    a: (&[DVec3], DVec3),
    b: (&[DVec3], DVec3),
    m: usize,
    rng: &mut Pcg32,
) -> RatioSums {
    let (pa, pb) = (Polygon::new(a.0), Polygon::new(b.0));
    let perm = stratum_pairing(m, rng);
    let gap = (pa.vertex_mean() - pb.vertex_mean()).length() - pa.radius() - pb.radius();
    if gap >= FAR_GAP * 2.0 * pa.radius().max(pb.radius()) {
        return uniform_pairs(occ, cands, a, b, m, &perm, rng);
    }
    // Points on the smaller patch (ties keep a), directions to the larger.
    let (src, dst) = if pa.area() <= pb.area() {
        (a, b)
    } else {
        (b, a)
    };
    let (d0, n_d) = (dst.0[0], dst.1);
    let fan = dst.0.len() - 2;
    assert!(
        fan <= MAX_FAN,
        "a patch has at most {} corners",
        MAX_FAN + 2
    );
    let on_src = PolygonSampler::new(src.0);
    let inv_m = 1.0 / m as f64;
    let mut sums = RatioSums::default();
    let mut batch = SegmentLanes::default();
    for (k, &cell) in perm.iter().enumerate() {
        let (ia, ja) = (k % m, k / m);
        let (ib, jb) = unpack_stratum(cell);
        let x = on_src.point(
            (ia as f64 + rng.next_f64_32()) * inv_m,
            (ja as f64 + rng.next_f64_32()) * inv_m,
        );
        let (u1, u2) = (
            (ib + rng.next_f64_32()) * inv_m,
            (jb + rng.next_f64_32()) * inv_m,
        );
        // Seen from behind (one-sided surfaces), the kernel is zero.
        let h = n_d.dot(x - d0);
        if h <= 0.0 {
            continue;
        }
        // The fan (d0, d_t, d_t+1) of the other patch: one triangle or two.
        let mut tris = [None; MAX_FAN];
        let mut omega = 0.0;
        for t in 0..fan {
            tris[t] = SphericalTriangle::new(x, d0, dst.0[t + 1], dst.0[t + 2]);
            omega += tris[t].as_ref().map_or(0.0, |s| s.area);
        }
        if omega <= 0.0 {
            continue;
        }
        // A triangle ∝ its solid angle, u1 rescaled within it so the strata
        // stay strata.
        let (mut t, mut rest) = (0, u1 * omega);
        while t + 1 < fan && rest >= tris[t].as_ref().map_or(0.0, |s| s.area) {
            rest -= tris[t].as_ref().map_or(0.0, |s| s.area);
            t += 1;
        }
        let Some(tri) = &tris[t] else { continue };
        let u1 = (rest / tri.area).clamp(0.0, 1.0);
        let w_dir = tri.sample(u1, u2);
        let cos_x = src.1.dot(w_dir);
        let cos_y = -n_d.dot(w_dir);
        if cos_x <= 0.0 || cos_y <= 0.0 {
            continue;
        }
        let y = x + w_dir * (h / cos_y);
        batch.push(x, y, omega * cos_x);
        if batch.n == LANES {
            batch.flush(occ, cands, &mut sums);
        }
    }
    batch.flush(occ, cands, &mut sums);
    sums
}

/// The Latin-style pairing of one stratified sample of m² segments: for
/// the k-th stratum of the first unit square (row-major), the stratum
/// (i, j) of the second, a uniformly random permutation (Fisher–Yates),
/// packed as i | j << 16 so the loop divides by m only for the first.
fn stratum_pairing(m: usize, rng: &mut Pcg32) -> Vec<u32> {
    assert!(m < 1 << 16, "at most 2³² segments per pair");
    let total = m * m;
    let mut perm = Vec::with_capacity(total);
    for j in 0..m as u32 {
        perm.extend((0..m as u32).map(|i| i | j << 16));
    }
    for k in (1..total).rev() {
        perm.swap(k, rng.below(k as u32 + 1) as usize);
    }
    perm
}

/// The stratum (i, j) of [`stratum_pairing`]'s packed cell, as floats.
#[inline]
fn unpack_stratum(cell: u32) -> (f64, f64) {
    ((cell & 0xffff) as f64, (cell >> 16) as f64)
}

/// Far pairs (module docs): both bounding spheres at least `FAR_GAP`
/// larger diameters apart, so r varies by at most a factor 2 over the pair.
const FAR_GAP: f64 = 2.0;

/// V̄ = Σ k V / Σ k over stratified uniform point pairs (x, y), k =
/// cosθₓ cosθᵧ / r², stratum k of a paired with stratum `perm[k]` of b:
/// for far pairs, whose kernel varies little. `LANES` segments at a time:
/// their jitters drawn in order (x's two, then y's two, per segment), the
/// points, kernels and shadow tests lane by lane ([`SegmentLanes`]), the
/// sums in segment order.
fn uniform_pairs(
    occ: &[Occluder],
    cands: &[u32],
    a: (&[DVec3], DVec3),
    b: (&[DVec3], DVec3),
    m: usize,
    perm: &[u32],
    rng: &mut Pcg32,
) -> RatioSums {
    let (on_a, on_b) = (PolygonSampler::new(a.0), PolygonSampler::new(b.0));
    let inv_m = 1.0 / m as f64;
    let mut sums = RatioSums::default();
    let mut batch = SegmentLanes::default();
    let (mut ia, mut ja) = (0usize, 0usize);
    for cells in perm.chunks(LANES) {
        // Each lane's four coordinates in the unit squares (u₁, u₂ on a; on b).
        let mut u = [[0.0; LANES]; 4];
        for (l, &cell) in cells.iter().enumerate() {
            let (ib, jb) = unpack_stratum(cell);
            u[0][l] = (ia as f64 + rng.next_f64_32()) * inv_m;
            u[1][l] = (ja as f64 + rng.next_f64_32()) * inv_m;
            u[2][l] = (ib + rng.next_f64_32()) * inv_m;
            u[3][l] = (jb + rng.next_f64_32()) * inv_m;
            ia += 1;
            if ia == m {
                (ia, ja) = (0, ja + 1);
            }
        }
        on_a.points(&u[0], &u[1], &mut batch.x);
        on_b.points(&u[2], &u[3], &mut batch.y);
        let (na, nb) = (a.1, b.1);
        for l in 0..LANES {
            let d = [
                batch.y[0][l] - batch.x[0][l],
                batch.y[1][l] - batch.x[1][l],
                batch.y[2][l] - batch.x[2][l],
            ];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let ca = na.x * d[0] + na.y * d[1] + na.z * d[2];
            let cb = nb.x * d[0] + nb.y * d[1] + nb.z * d[2];
            batch.w[l] = (ca * -cb).max(0.0) / (r2 * r2);
        }
        batch.n = cells.len();
        batch.flush(occ, cands, &mut sums);
    }
    sums
}

/// Segments per batch of the lane loops: two AVX2 registers of f64.
const LANES: usize = 8;

/// Up to `LANES` shadow segments x → y with their weights, as structure of
/// arrays (component c of lane l at `x[c][l]`), so that the shadow tests
/// run lane by lane (the compiler vectorises the loops over l).
#[derive(Clone, Copy, Default)]
struct SegmentLanes {
    x: [[f64; LANES]; 3],
    y: [[f64; LANES]; 3],
    w: [f64; LANES],
    /// Lanes in use.
    n: usize,
}

impl SegmentLanes {
    /// Adds one segment (the caller flushes when `n` reaches `LANES`).
    #[inline]
    fn push(&mut self, x: DVec3, y: DVec3, w: f64) {
        let l = self.n;
        (self.x[0][l], self.x[1][l], self.x[2][l]) = (x.x, x.y, x.z);
        (self.y[0][l], self.y[1][l], self.y[2][l]) = (y.x, y.y, y.z);
        self.w[l] = w;
        self.n += 1;
    }

    /// Each lane blocked by some candidate: [`Occluder::blocks`] with the
    /// same arithmetic in the same order (so the same answer to the bit),
    /// without its early exits.
    #[inline]
    fn blocked(&self, occ: &[Occluder], cands: &[u32]) -> [bool; LANES] {
        let (x, y) = (&self.x, &self.y);
        let mut hit = [false; LANES];
        for &s in cands {
            let o = &occ[s as usize];
            let (n, off) = (o.normal, o.offset);
            for l in 0..LANES {
                let dx = n.x * x[0][l] + n.y * x[1][l] + n.z * x[2][l] - off;
                let dy = n.x * y[0][l] + n.y * y[1][l] + n.z * y[2][l] - off;
                let straddles = ((dx > 0.0) != (dy > 0.0)) & (dx != 0.0) & (dy != 0.0);
                let den = dx - dy;
                let q = [
                    x[0][l] * den + (y[0][l] - x[0][l]) * dx,
                    x[1][l] * den + (y[1][l] - x[1][l]) * dx,
                    x[2][l] * den + (y[2][l] - x[2][l]) * dx,
                ];
                let sign = den.signum();
                let mut inside = true;
                for (e, c) in &o.edges {
                    inside &= ((e.x * q[0] + e.y * q[1] + e.z * q[2]) - c * den) * sign >= 0.0;
                }
                hit[l] |= straddles & inside;
            }
        }
        hit
    }

    /// The lanes in use into the ratio sums, in order; empties the batch.
    fn flush(&mut self, occ: &[Occluder], cands: &[u32], sums: &mut RatioSums) {
        if self.n == 0 {
            return;
        }
        let hit = self.blocked(occ, cands);
        for (&w, &blocked) in self.w[..self.n].iter().zip(&hit) {
            if w != 0.0 {
                sums.add(w, !blocked);
            }
        }
        self.n = 0;
    }
}

/// Corners of a patch (or clipped polygon) less two: triangles of its fan.
const MAX_FAN: usize = 6;

/// A spherical triangle: the directions from a point x toward a planar
/// triangle, with what Arvo's (1995) uniform sampling needs.
#[derive(Clone, Copy, Debug)]
pub struct SphericalTriangle {
    /// Unit vectors from x to the three corners.
    a: DVec3,
    b: DVec3,
    c: DVec3,
    /// Cosine and sine of the interior angle α at a.
    cos_alpha: f64,
    sin_alpha: f64,
    /// Solid angle Ω (= α + β + γ − π, Girard), steradians.
    pub area: f64,
}

impl SphericalTriangle {
    /// The triangle (p, q, r) seen from x; `None` when x lies in its plane
    /// (zero solid angle).
    pub fn new(x: DVec3, p: DVec3, q: DVec3, r: DVec3) -> Option<Self> {
        let (a, b, c) = (
            (p - x).normalize_or_zero(),
            (q - x).normalize_or_zero(),
            (r - x).normalize_or_zero(),
        );
        // Ω by Van Oosterom & Strackee (1983), tan(Ω/2) = |a·(b×c)| /
        // (1 + a·b + b·c + c·a) for unit vectors: one atan2, no
        // cancellation in α + β + γ − π for small triangles.
        let det = a.dot(b.cross(c)).abs();
        let area = 2.0 * det.atan2(1.0 + a.dot(b) + b.dot(c) + c.dot(a));
        // The angle at a between the planes (a, b) and (a, c): since
        // |(a×b)×(a×c)| = |a·(b×c)|, cos α and sin α need no trigonometry.
        let (n_ab, n_ac) = (a.cross(b), a.cross(c));
        let norm = n_ab.length() * n_ac.length();
        if !(det > 1e-300 && area > 0.0 && norm > 0.0) {
            return None;
        }
        let (cos_alpha, sin_alpha) = (n_ab.dot(n_ac) / norm, det / norm);
        Some(SphericalTriangle {
            a,
            b,
            c,
            cos_alpha,
            sin_alpha,
            area,
        })
    }

    /// The direction for (u1, u2) ∈ [0,1)², uniform in solid angle (Arvo
    /// 1995): u1 fixes the sub-triangle (a, b, ĉ) of area u1·Ω, ĉ on the
    /// arc a→c, and u2 places the point on the arc b→ĉ so that the area
    /// it sweeps grows linearly (z = 1 − u2(1 − ĉ·b)).
    pub fn sample(&self, u1: f64, u2: f64) -> DVec3 {
        let (a, b, c) = (self.a, self.b, self.c);
        // sin and cos of Â − α, Â = u1·Ω the sub-triangle's area.
        let (sa, ca) = (u1 * self.area).sin_cos();
        let s = sa * self.cos_alpha - ca * self.sin_alpha;
        let t = ca * self.cos_alpha + sa * self.sin_alpha;
        let u = t - self.cos_alpha;
        let v = s + self.sin_alpha * a.dot(b);
        let den = (v * s + u * t) * self.sin_alpha;
        let q = if den != 0.0 {
            (((v * t - u * s) * self.cos_alpha - v) / den).clamp(-1.0, 1.0)
        } else {
            1.0
        };
        let c_hat = a * q + (c - a * c.dot(a)).normalize_or_zero() * (1.0 - q * q).max(0.0).sqrt();
        let z = (1.0 - u2 * (1.0 - c_hat.dot(b))).clamp(-1.0, 1.0);
        let perp = (c_hat - b * c_hat.dot(b)).normalize_or_zero();
        (b * z + perp * (1.0 - z * z).max(0.0).sqrt()).normalize()
    }
}

/// What one occluder does to the segments between two patches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShaftClass {
    /// Blocks none of them (proved).
    Clear,
    /// Blocks all of them (proved).
    Blocked,
    /// May block some: sample.
    Partial,
}

/// Exact shaft test of one occluder against the segments between convex
/// patches a and b. When a and b lie strictly on opposite sides of the
/// occluder's plane, every segment crosses that plane inside the convex hull
/// of the crossings of the corner-to-corner segments (the hull of a ∪ b cut
/// by the plane); so the occluder blocks all segments when that hull lies in
/// the (convex) occluder, and none when one of the occluder's edges separates
/// it. When a or b straddles the plane, only segments from a⁺ to b⁻ or from
/// a⁻ to b⁺ cross it (a⁺, a⁻ the parts of a on either side, cut along the
/// plane), and the same hull argument holds for each of the two: the
/// occluder is clear when an edge separates each non-empty one's crossings
/// (it cannot block every segment: some stay on one side). Otherwise (the
/// hull and the occluder overlap partly) the answer is
/// [`ShaftClass::Partial`].
pub fn classify(o: &Occluder, a: &[DVec3], b: &[DVec3]) -> ShaftClass {
    let side = |p: &DVec3| o.normal.dot(*p) - o.offset;
    let (mut da_, mut db_) = ([0.0; 8], [0.0; 8]);
    for (d, p) in da_.iter_mut().zip(a).chain(db_.iter_mut().zip(b)) {
        *d = side(p);
    }
    let (da, db) = (&da_[..a.len()], &db_[..b.len()]);
    // Both in one closed half-space of the occluder's plane: no segment
    // crosses it.
    let all = |f: &dyn Fn(f64) -> bool| da.iter().chain(db).all(|&x| f(x));
    if all(&|x| x >= 0.0) || all(&|x| x <= 0.0) {
        return ShaftClass::Clear;
    }
    let strictly = |d: &[f64], pos: bool| d.iter().all(|&x| if pos { x > 0.0 } else { x < 0.0 });
    let opposite =
        (strictly(da, true) && strictly(db, false)) || (strictly(da, false) && strictly(db, true));
    if opposite {
        let mut crossings = [DVec3::ZERO; 64]; // up to 8 × 8 corners (clipped polygons)
        let mut n = 0;
        for (x, dx) in a.iter().zip(da) {
            for (y, dy) in b.iter().zip(db) {
                crossings[n] = *x + (*y - *x) * (dx / (dx - dy));
                n += 1;
            }
        }
        return crossing_class(o, &crossings[..n]);
    }
    // a or b straddles the plane (or touches it): the two half-shafts.
    let on_plane = o.normal * o.offset;
    let halves = |p: &[DVec3]| {
        let poly = Polygon::new(p);
        (
            poly.clip_front(on_plane, o.normal, 0.0),
            poly.clip_front(on_plane, -o.normal, 0.0),
        )
    };
    let ((a_pos, a_neg), (b_pos, b_neg)) = (halves(a), halves(b));
    for (x_half, y_half) in [(&a_pos, &b_neg), (&a_neg, &b_pos)] {
        if x_half.n == 0 || y_half.n == 0 {
            continue;
        }
        let mut crossings = [DVec3::ZERO; 128];
        let mut n = 0;
        for x in x_half.vertices() {
            for y in y_half.vertices() {
                let (dx, dy) = (side(x), side(y));
                if dx == dy {
                    // Both on the plane (dx = dy = 0 on these halves): the
                    // segment lies in it and crosses nothing; its ends are
                    // crossings of their other segments.
                    crossings[n] = *x;
                    crossings[n + 1] = *y;
                    n += 2;
                } else {
                    crossings[n] = *x + (*y - *x) * (dx / (dx - dy));
                    n += 1;
                }
            }
        }
        if crossing_class(o, &crossings[..n]) != ShaftClass::Clear {
            return ShaftClass::Partial;
        }
    }
    ShaftClass::Clear
}

/// Where the crossings (points of the occluder's plane) lie against the
/// occluder: Clear when one edge has them all outside, Blocked when all
/// are inside, Partial otherwise.
fn crossing_class(o: &Occluder, pts: &[DVec3]) -> ShaftClass {
    let n_edges = o.poly.n;
    let mut all_inside = true;
    for (m, c) in &o.edges[..n_edges] {
        let mut any_inside = false;
        for p in pts {
            if m.dot(*p) >= *c {
                any_inside = true;
            } else {
                all_inside = false;
            }
        }
        if !any_inside {
            return ShaftClass::Clear;
        }
    }
    if all_inside {
        ShaftClass::Blocked
    } else {
        ShaftClass::Partial
    }
}

/// The occluder with this index.
pub fn occluder(occ: &[Occluder], s: u32) -> &Occluder {
    &occ[s as usize]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::builtin;

    #[test]
    fn segment_lanes_block_exactly_where_the_scalar_test_does() {
        // SegmentLanes::blocked against Occluder::blocks on the Cornell
        // box's surfaces: random segments, and segments whose ends lie on
        // an occluder's plane or whose crossing lies on its edge lines
        // (the ties of the strict and closed comparisons).
        let scene = builtin::cornell();
        let occ = occluders_of(&scene);
        let cands: Vec<u32> = (0..occ.len() as u32).collect();
        let mut rng = Pcg32::new(5, 9);
        let mut r = |s: f64| DVec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()) * s;
        let (mut batch, mut segs) = (SegmentLanes::default(), Vec::new());
        let (mut blocked, mut total) = (0, 0);
        for k in 0..4000 {
            let (x, mut y) = (r(0.56), r(0.56));
            let o = &occ[k % occ.len()];
            match k % 4 {
                // y on the occluder's plane.
                1 => y -= o.normal * (o.normal.dot(y) - o.offset),
                // Through a corner of the occluder.
                2 => y = x + (o.poly.v[k % o.poly.n] - x) * 2.0,
                _ => {}
            }
            batch.push(x, y, 1.0);
            segs.push((x, y));
            if batch.n == LANES {
                let hit = batch.blocked(&occ, &cands);
                for (l, &(x, y)) in segs.iter().enumerate() {
                    let scalar = cands.iter().any(|&s| occ[s as usize].blocks(x, y));
                    assert_eq!(hit[l], scalar, "segment {x} → {y}");
                    blocked += scalar as usize;
                    total += 1;
                }
                batch.n = 0;
                segs.clear();
            }
        }
        assert!(
            blocked > total / 10 && blocked < total,
            "{blocked} of {total} blocked"
        );
    }

    #[test]
    fn tile_shafts_agree_with_the_per_pair_tests() {
        // Every pair of the Cornell box at ~600 patches: the shaft test
        // against the occluders its tiles leave gives what it gives against
        // the surfaces' pools (the tiles drop only occluders the per-pair
        // test drops, and block only pairs it blocks), with the same
        // partial occluders; and the tiles do block and drop some.
        use crate::patches::{discretise, Discretisation};
        let scene = builtin::cornell();
        let patches = discretise(&scene, Discretisation::Count(600)).unwrap();
        let occ = occluders_of(&scene);
        let pools = crate::operator::transport::surface_pools(&scene, &occ);
        let tiles = TileShafts::new(&scene, &patches, &occ, &pools).expect("4×4 tiles");
        let (mut c1, mut c2) = (Vec::new(), Vec::new());
        let (mut blocked, mut dropped) = (0, 0);
        let n = patches.len();
        for i in 0..n {
            for j in i + 1..n {
                let (pi, pj) = (&patches.patches[i], &patches.patches[j]);
                let (sa, sb) = (pi.surface.0, pj.surface.0);
                let (a, b) = (pi.vertices(), pj.vertices());
                let (pa, pb) = (&pools[sa as usize], &pools[sb as usize]);
                let per_pair = shaft_test(&occ, pa, pb, a, sa, b, sb, &mut c1);
                let tiled = tiles
                    .pair(i, j)
                    .and_then(|l| shaft_test(&occ, l, l, a, sa, b, sb, &mut c2));
                assert_eq!(per_pair, tiled, "pair {i}, {j}");
                if per_pair == Some(true) {
                    assert_eq!(c1, c2, "pair {i}, {j}");
                }
                match tiles.pair(i, j) {
                    None => blocked += 1,
                    Some(l) => dropped += (l.len() < pa.len().min(pb.len())) as usize,
                }
            }
        }
        assert!(
            blocked > 0 && dropped > 0,
            "{blocked} blocked, {dropped} dropped"
        );
    }

    #[test]
    fn a_straddling_patch_is_clear_of_an_occluder_beside_its_shaft() {
        // The occluder: a unit square in the plane x = 0 (y, z ∈ [0, 1]).
        // Patch a straddles that plane (x ∈ [−1, 1]) at z = −1, b lies at
        // z = 2, both at y ∈ [5, 6]: every segment crosses x = 0 at
        // y ∈ [5, 6], beside the occluder, so the half-shafts prove it
        // clear (before them: partial, and 4096 segments to learn V = 1).
        // Moved to y ∈ [0.2, 0.8], the shaft meets it: partial.
        let mut s = builtin::plates([0.5; 3], [1.0; 3]);
        s.surfaces.truncate(0);
        s.surfaces.push(crate::scene::Surface {
            name: "occluder".into(),
            shape: crate::scene::Shape::Quad {
                origin: DVec3::ZERO,
                u: DVec3::Y,
                v: DVec3::Z,
            },
            material: crate::scene::MaterialId(0),
        });
        let occ = occluders_of(&s);
        let quad = |x0: f64, x1: f64, y0: f64, y1: f64, z: f64| {
            vec![
                DVec3::new(x0, y0, z),
                DVec3::new(x1, y0, z),
                DVec3::new(x1, y1, z),
                DVec3::new(x0, y1, z),
            ]
        };
        let (a, b) = (
            quad(-1.0, 1.0, 5.0, 6.0, -1.0),
            quad(-0.5, 0.7, 5.0, 6.0, 2.0),
        );
        assert_eq!(classify(&occ[0], &a, &b), ShaftClass::Clear);
        let mut rng = Pcg32::new(3, 4);
        let f = sample_fraction(&occ, &[0], (&a, DVec3::Z), (&b, -DVec3::Z), 4096, &mut rng);
        assert_eq!(f.value, 1.0);
        let (a, b) = (
            quad(-1.0, 1.0, 0.2, 0.8, -1.0),
            quad(-0.5, 0.7, 0.2, 0.8, 2.0),
        );
        assert_eq!(classify(&occ[0], &a, &b), ShaftClass::Partial);
        let f = sample_fraction(&occ, &[0], (&a, DVec3::Z), (&b, -DVec3::Z), 4096, &mut rng);
        assert!(f.value > 0.0 && f.value < 1.0, "{}", f.value);
    }

    #[test]
    fn furnace_walls_have_no_candidate_occluders() {
        let s = builtin::furnace([0.5; 3], [1.0; 3]);
        let occ = occluders_of(&s);
        let pool: Vec<u32> = (0..6).collect();
        let mut out = Vec::new();
        for a in 0..6u32 {
            for b in 0..6u32 {
                let (ca, cb) = (
                    s.surfaces[a as usize].shape.corners(),
                    s.surfaces[b as usize].shape.corners(),
                );
                candidates(&occ, &pool, &ca, a, &cb, b, &mut out);
                assert!(out.is_empty(), "walls {a},{b}: {out:?}");
            }
        }
    }

    #[test]
    fn a_plate_between_two_plates_blocks_everything() {
        let mut s = builtin::plates([0.5; 3], [1.0; 3]);
        // A large blocker at z = 0.5 facing down.
        s.surfaces.push(crate::scene::Surface {
            name: "blocker".into(),
            shape: crate::scene::Shape::Quad {
                origin: DVec3::new(-1.0, -1.0, 0.5),
                u: DVec3::Y * 3.0,
                v: DVec3::X * 3.0,
            },
            material: crate::scene::MaterialId(0),
        });
        let occ = occluders_of(&s);
        let (a, b) = (s.surfaces[0].shape.corners(), s.surfaces[1].shape.corners());
        let mut c = Vec::new();
        candidates(&occ, &[0, 1, 2], &a, 0, &b, 1, &mut c);
        assert_eq!(c, vec![2]);
        let mut rng = Pcg32::new(1, 2);
        let (v, _) = visible_fraction(&occ, &c, (&a, DVec3::Z), (&b, -DVec3::Z), 64, &mut rng);
        assert_eq!(v, 0.0);
    }

    #[test]
    fn spherical_triangle_samples_are_uniform_in_solid_angle() {
        // Ω against the point lights' closed form (Van Oosterom–Strackee),
        // and Ω·E[cosθ] against Lambert's contour formula, π F(x → T):
        // 40 000 stratified samples of a smooth integrand, error ~1e-6;
        // tolerance 1e-4 relative. The share landing in the corner
        // sub-triangle (a, mid ab, mid ac) must be its share of Ω: a binomial
        // with σ ≈ 2.4e-3 at p ≈ 0.3, tolerance 1e-2 (> 4σ).
        use crate::operator::form_factor::point_to_polygon;
        use crate::operator::point_lights::polygon_solid_angle;
        let x = DVec3::new(0.1, -0.2, 0.0);
        let (p, q, r) = (
            DVec3::new(-0.5, 0.3, 0.2),
            DVec3::new(1.5, 0.1, 0.9),
            DVec3::new(0.2, 1.2, 0.05),
        );
        let n_t = (q - p).cross(r - p).normalize();
        let (p, q, r, n_t) = if n_t.dot(x - p) > 0.0 {
            (p, q, r, n_t)
        } else {
            (p, r, q, -n_t)
        };
        let tri = SphericalTriangle::new(x, p, q, r).unwrap();
        let omega = polygon_solid_angle(&[p, q, r], n_t, x);
        assert!(
            (tri.area / omega - 1.0).abs() < 1e-12,
            "{} vs {omega}",
            tri.area
        );
        let m = 200;
        let (mut cos_sum, mut inside) = (0.0, 0usize);
        let n_sub = [
            (p, (p + q) * 0.5),
            ((p + q) * 0.5, (p + r) * 0.5),
            ((p + r) * 0.5, p),
        ];
        for i in 0..m {
            for j in 0..m {
                let w = tri.sample((i as f64 + 0.5) / m as f64, (j as f64 + 0.5) / m as f64);
                cos_sum += w.z;
                // Inside the sub-triangle's cone: on the inner side of each
                // plane through x and an edge.
                let c = (p * 4.0 + q + r) / 6.0 - x; // the sub-triangle's centroid
                inside += n_sub.iter().all(|(e0, e1)| {
                    let nrm = (*e0 - x).cross(*e1 - x);
                    nrm.dot(w) * nrm.dot(c) >= 0.0
                }) as usize;
            }
        }
        let f = point_to_polygon(x, DVec3::Z, &Polygon::new(&[p, q, r]));
        let est = tri.area * cos_sum / (m * m) as f64 / std::f64::consts::PI;
        assert!((est / f - 1.0).abs() < 1e-4, "Ω E[cos]/π = {est}, F = {f}");
        let share = inside as f64 / (m * m) as f64;
        let expect = SphericalTriangle::new(x, p, (p + q) * 0.5, (p + r) * 0.5)
            .unwrap()
            .area
            / tri.area;
        assert!((share - expect).abs() < 1e-2, "share {share} vs {expect}");
    }

    #[test]
    fn kernel_sampling_resolves_a_small_face_beside_a_large_one() {
        // A 1 cm × 1 cm vertical face standing on the edge of a 4 m × 4 m
        // floor, a 2 cm high wall 1 cm in front of it hiding the floor near
        // the face: most of the kernel is within a few cm of the face. The
        // visible fraction against exact visibility
        // ([`super::super::exact_visibility`], 0.5886): 64 kernel-sampled
        // segments land where the kernel is. Measured over 256 seeds: mean
        // 0.5890, standard deviation 0.047 per seed, so the mean's σ is
        // 0.003 (0.5%); tolerance 2% on the mean (4σ) and 0.1 on the
        // spread. The uniform segment pairs of the estimator before
        // 2026-12-16 gave mean 0.044 ± 0.13: they almost never land in the
        // few cm of floor next to the face, which carry most of the kernel.
        use crate::operator::exact_visibility::exact_area_form_factor;
        use crate::operator::form_factor::{area_form_factor, FormFactorConfig};
        let mut s = builtin::plates([0.5; 3], [1.0; 3]);
        let face = vec![
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(0.0, 0.01, 0.0),
            DVec3::new(0.0, 0.01, 0.01),
            DVec3::new(0.0, 0.0, 0.01),
        ];
        let n_face = DVec3::X;
        let floor = vec![
            DVec3::new(0.0, -2.0, 0.0),
            DVec3::new(4.0, -2.0, 0.0),
            DVec3::new(4.0, 2.0, 0.0),
            DVec3::new(0.0, 2.0, 0.0),
        ];
        let n_floor = DVec3::Z;
        // The blocking wall faces the face (−x), at x = 0.01.
        s.surfaces.truncate(0);
        for (name, origin, u, v) in [
            ("face", face[0], DVec3::Y * 0.01, DVec3::Z * 0.01),
            ("floor", floor[0], DVec3::X * 4.0, DVec3::Y * 4.0),
            (
                "wall",
                DVec3::new(0.01, -0.05, 0.0),
                DVec3::Z * 0.02,
                DVec3::Y * 0.1,
            ),
        ] {
            s.surfaces.push(crate::scene::Surface {
                name: name.into(),
                shape: crate::scene::Shape::Quad { origin, u, v },
                material: crate::scene::MaterialId(0),
            });
        }
        let occ = occluders_of(&s);
        assert!((occ[0].normal - n_face).length() < 1e-12);
        assert!((occ[1].normal - n_floor).length() < 1e-12);
        let mut c = Vec::new();
        candidates(&occ, &[0, 1, 2], &face, 0, &floor, 1, &mut c);
        assert_eq!(c, vec![2]);
        let cfg = FormFactorConfig::default();
        let (pf, pl) = (Polygon::new(&face), Polygon::new(&floor));
        let g = area_form_factor(&pf, n_face, &pl, n_floor, &cfg);
        let exact = exact_area_form_factor(&[&occ[2]], &pf, n_face, &pl, n_floor, &cfg, 1e-9 * g);
        let v_exact = exact / g;
        let seeds = 256;
        let v: Vec<f64> = (0..seeds)
            .map(|k| {
                let mut rng = Pcg32::for_item(11, k, 0);
                visible_fraction(&occ, &c, (&face, n_face), (&floor, n_floor), 64, &mut rng).0
            })
            .collect();
        let mean = v.iter().sum::<f64>() / seeds as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (seeds - 1) as f64).sqrt();
        assert!(
            (mean / v_exact - 1.0).abs() < 0.02 && sd < 0.1,
            "sampled {mean} ± {sd} vs exact {v_exact}"
        );
        // The verdict's estimate of T's noise (docs/verdict.md (V6)): two
        // independent halves of 36 segments each; over 256 seeds the mean of
        // their (V̄_A − V̄_B)²/4 must match the spread of their pooled V̄
        // (each side has a relative σ of about √(2/256) ≈ 9%, 1-dof
        // estimates a little more: 0.7–1.4 is beyond 3σ), where the
        // independent-segment variance of one sample over-estimates.
        let (mut vals, mut est, mut iid) = (Vec::new(), 0.0, 0.0);
        for k in 0..seeds {
            let mut rng = Pcg32::for_item(13, k, 0);
            let f =
                sample_fraction_halves(&occ, &c, (&face, n_face), (&floor, n_floor), 72, &mut rng);
            assert_eq!(f.segments, 72, "two halves of 6 × 6");
            vals.push(f.value);
            est += f.noise_variance / seeds as f64;
            iid += f.variance / seeds as f64;
        }
        let mh = vals.iter().sum::<f64>() / seeds as f64;
        let spread = vals.iter().map(|x| (x - mh).powi(2)).sum::<f64>() / (seeds - 1) as f64;
        eprintln!(
            "var V̄: one sample {:.3e}, halves {spread:.3e}, halves' estimate {est:.3e}, independent-segment {iid:.3e}",
            sd * sd
        );
        assert!(
            est > 0.7 * spread && est < 1.4 * spread,
            "{est:e} vs {spread:e}"
        );
        assert!(iid > 1.4 * spread, "{iid:e} vs {spread:e}");
        // Adaptive segments on the same pair: a pilot of 64, then as many
        // as var F ≤ τ² F⁰ asks (τ = 1e-2). Over 64 seeds the spread of
        // F = F⁰ V̄ must be at most τ √F⁰ (the bound, times 1.3: the sample
        // standard deviation of 64 seeds has a relative σ of 9%, so 1.3 is
        // over 3σ; the variance estimate over-asks under stratification, so
        // the spread is usually well below), and the mean within 1% of
        // exact (4σ of the bound's mean, σ ≤ τ √F⁰ / 8 / F⁰). The 64-segment
        // spread above is several times the bound, so the test needs the
        // second stage.
        let f0 = g / pf.area();
        let tau = 1e-2;
        let bound = tau * f0.sqrt();
        assert!(sd * f0 > 2.0 * bound, "pilot spread {} vs {bound}", sd * f0);
        let (mut refined, mut vs) = (0, Vec::new());
        for k in 0..64 {
            let mut rng = Pcg32::for_item(12, k, 0);
            let (a, b) = ((&face[..], n_face), (&floor[..], n_floor));
            let mut f = sample_fraction(&occ, &c, a, b, 64, &mut rng);
            if let Some(n) = adaptive_segments(&f, f0, tau, 1 << 20) {
                f = sample_fraction(&occ, &c, a, b, n, &mut rng);
                refined += 1;
            }
            vs.push(f.value * f0);
        }
        let mean = vs.iter().sum::<f64>() / vs.len() as f64;
        let sd = (vs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 63.0).sqrt();
        assert_eq!(refined, 64, "every pilot asks for more");
        assert!(sd < 1.3 * bound, "adaptive spread {sd} vs bound {bound}");
        assert!(
            (mean / (v_exact * f0) - 1.0).abs() < 0.01,
            "adaptive mean {mean} vs exact {}",
            v_exact * f0
        );
    }

    #[test]
    fn adaptive_segments_follow_the_pilot_variance() {
        // n = n₀ σ̂² F⁰ / τ²: a pilot of 64 with variance 1e-3 on F⁰ = 0.5
        // at τ = 1e-2 asks for 64·1e-3·0.5/1e-4 = 320; an emitter pair
        // (F⁰ passed as 1) for 640, or the cap; a pilot within the target
        // for none.
        let pilot = SampledFraction {
            value: 0.5,
            segments: 64,
            variance: 1e-3,
            noise_variance: 1e-3,
        };
        assert_eq!(adaptive_segments(&pilot, 0.5, 1e-2, 1 << 20), Some(320));
        assert_eq!(adaptive_segments(&pilot, 1.0, 1e-2, 1 << 20), Some(640));
        assert_eq!(adaptive_segments(&pilot, 1.0, 1e-2, 500), Some(500));
        assert_eq!(adaptive_segments(&pilot, 0.05, 1e-2, 1 << 20), None);
        assert_eq!(adaptive_segments(&pilot, 0.5, 0.0, 1 << 20), None);
        // The floor 1/n²: a pilot whose 64 segments all agree.
        let mut sums = RatioSums::default();
        (0..64).for_each(|_| sums.add(1.0, true));
        let f = sums.fraction(64);
        assert_eq!((f.value, f.variance), (1.0, 1.0 / 4096.0));
        // Binary V at 1/4 of equal weights: Σw²(V − V̄)²/(Σw)² = p(1 − p)/n.
        let mut sums = RatioSums::default();
        (0..64).for_each(|s| sums.add(2.0, s % 4 == 0));
        let f = sums.fraction(64);
        assert!((f.value - 0.25).abs() < 1e-15);
        assert!((f.variance - 0.25 * 0.75 / 64.0).abs() < 1e-15);
    }
}
