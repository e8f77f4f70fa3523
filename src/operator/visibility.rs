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
//! proved clear (dropped), proved blocking (V = 0), or partial. Only pairs
//! with a partial occluder are sampled: V is the kernel-weighted visible
//! fraction over stratified point pairs, V̄ = Σ k V / Σ k with k = cosθₓ cosθᵧ / r², a ratio estimator
//! that converges to ∫∫ k V / ∫∫ k. Segment tests are exact f64 plane crossings of
//! the candidate polygons: no ray offsets are involved. Pairs with few
//! candidates skip the sampling: [`super::exact_visibility`] integrates them
//! exactly (`VisibilityConfig::exact_max_occluders`).

use super::form_factor::Polygon;
use crate::sampling::{sample_uniform_polygon, Pcg32, RandomStream};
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
    #[inline]
    pub fn blocks(&self, x: DVec3, y: DVec3) -> bool {
        let dx = self.normal.dot(x) - self.offset;
        let dy = self.normal.dot(y) - self.offset;
        if (dx > 0.0) == (dy > 0.0) || dx == 0.0 || dy == 0.0 {
            return false;
        }
        let t = dx / (dx - dy);
        let p = x + (y - x) * t;
        self.edges.iter().all(|(m, c)| m.dot(p) >= *c)
    }
}

fn side_range(points: &[DVec3], n: DVec3, c: f64) -> (f64, f64) {
    points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
        let d = n.dot(*p) - c;
        (lo.min(d), hi.max(d))
    })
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
    let pts: Vec<DVec3> = a.iter().chain(b.iter()).copied().collect();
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
        let (l, h) = side_range(&pts, o.normal, o.offset);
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
/// with normals) against the given candidate occluders, with `rays`
/// stratified segment pairs; returns (fraction, segments cast).
#[allow(clippy::needless_range_loop)] // stratum index k drives both patches
pub fn visible_fraction(
    occ: &[Occluder],
    cands: &[u32],
    a: (&[DVec3], DVec3),
    b: (&[DVec3], DVec3),
    rays: usize,
    rng: &mut Pcg32,
) -> (f64, usize) {
    let m = (rays as f64).sqrt().ceil().max(1.0) as usize;
    let total = m * m;
    // Latin-style pairing: stratum k on a with a random permutation stratum on b.
    let mut perm: Vec<usize> = (0..total).collect();
    for k in (1..total).rev() {
        perm.swap(k, rng.below(k as u32 + 1) as usize);
    }
    let (mut sum_k, mut sum_kv) = (0.0, 0.0);
    for k in 0..total {
        let (ia, ja) = (k % m, k / m);
        let (ib, jb) = (perm[k] % m, perm[k] / m);
        let x = sample_uniform_polygon(
            a.0,
            (ia as f64 + rng.next_f64()) / m as f64,
            (ja as f64 + rng.next_f64()) / m as f64,
        );
        let y = sample_uniform_polygon(
            b.0,
            (ib as f64 + rng.next_f64()) / m as f64,
            (jb as f64 + rng.next_f64()) / m as f64,
        );
        let d = y - x;
        let r2 = d.length_squared();
        let kernel = (a.1.dot(d) * -b.1.dot(d)).max(0.0) / (r2 * r2);
        if kernel == 0.0 {
            continue;
        }
        sum_k += kernel;
        if !cands.iter().any(|&s| occ[s as usize].blocks(x, y)) {
            sum_kv += kernel;
        }
    }
    let frac = if sum_k > 0.0 { sum_kv / sum_k } else { 1.0 };
    (frac, total)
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
/// it. Otherwise (a or b straddles the plane, or the hull and the occluder
/// overlap partly) the answer is [`ShaftClass::Partial`].
pub fn classify(o: &Occluder, a: &[DVec3], b: &[DVec3]) -> ShaftClass {
    let side = |p: &DVec3| o.normal.dot(*p) - o.offset;
    let da: Vec<f64> = a.iter().map(side).collect();
    let db: Vec<f64> = b.iter().map(side).collect();
    // Both in one closed half-space of the occluder's plane: no segment
    // crosses it.
    let all = |f: &dyn Fn(f64) -> bool| da.iter().chain(&db).all(|&x| f(x));
    if all(&|x| x >= 0.0) || all(&|x| x <= 0.0) {
        return ShaftClass::Clear;
    }
    let strictly = |d: &[f64], pos: bool| d.iter().all(|&x| if pos { x > 0.0 } else { x < 0.0 });
    let opposite = (strictly(&da, true) && strictly(&db, false))
        || (strictly(&da, false) && strictly(&db, true));
    if !opposite {
        return ShaftClass::Partial;
    }
    let mut crossings = [DVec3::ZERO; 64]; // up to 8 × 8 corners (clipped polygons)
    let mut n = 0;
    for (x, dx) in a.iter().zip(&da) {
        for (y, dy) in b.iter().zip(&db) {
            crossings[n] = *x + (*y - *x) * (dx / (dx - dy));
            n += 1;
        }
    }
    let pts = &crossings[..n];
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
}
