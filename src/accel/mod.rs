//! Ray-query acceleration for scenes of planar convex primitives.
//!
//! The scene is a list of [`Primitive`]s: parallelograms ("quads", `o + s·u + t·v`,
//! `s, t ∈ [0, 1]`) and triangles (`a + s·(b − a) + t·(c − a)`, `s, t ≥ 0`, `s + t ≤ 1`).
//! Geometry is supplied in `f64` and converted once, in [`Accel::build`], to `f32` for
//! traversal. Every primitive is intersected with the same plane test: the (unit) front
//! normal gives `t = dot(n, o − origin) / dot(n, dir)`, and the hit's own parameters
//! `(s, t)` come from dot products with precomputed dual vectors
//! (`v × N / |N|²` and `N × u / |N|²`, `N = u × v`). The domain test carries a small
//! relative tolerance ([`DOMAIN_TOL`]) so that a ray through the shared edge of two
//! primitives hits at least one of them (no light leaks through seams). Hits are reported
//! on both sides of a surface, with [`Hit::front`] telling which side was struck.
//!
//! # Backends
//! * **Flat** ([`Backend::Flat`]): primitives are stored structure-of-arrays in blocks of
//!   [`LANES`] `f32` lanes and every primitive is tested in a branch-free loop that the
//!   compiler vectorises; best for small scenes (the default for ≤ 64 primitives).
//! * **CwBvh** ([`Backend::Bvh`]): an `obvhs` compressed-wide BVH is built over one
//!   (slightly padded) AABB per primitive (quads are first-class, not split into
//!   triangles), and its leaf callback runs exactly the same intersection as Flat.
//!   Ties in `t` are broken by primitive order in both backends, so the two agree exactly.
//!
//! # Offset rule
//! Secondary rays start from [`offset_point`], [`OFFSET_ULPS`] `f32` ulps of the point's
//! magnitude off its surface (`src/accel/offset.rs` derives the rule).
//!
//! # Batched queries
//! [`RayBatch`] holds rays in packets of [`LANES`]; [`Accel::closest_hits`] and
//! [`Accel::occluded_many`] answer them ray-major (`src/accel/batch.rs`).
//!
//! Note on obvhs 0.4: its node test clamps the entry distance to `1e-4` and mishandles
//! `-0.0` direction components; the Bvh backend works around both (it traverses with a
//! ray started slightly behind the origin and with `-0.0` turned into `+0.0`), so near hits
//! and axis-aligned rays are found exactly as by Flat.

use std::time::Duration;

mod batch;
mod offset;

pub use batch::RayBatch;
pub use offset::{
    between_ray, offset_eps, offset_point, offset_point_fixed, offset_point_parts,
    offset_point_unit, segment_ray, unit_normal,
};

use glam::{DVec3, Vec3A};
use obvhs::{
    aabb::Aabb,
    cwbvh::{builder::build_cwbvh, CwBvh},
    ray::{Ray, RayHit},
    BvhBuildParams,
};

/// Number of `f32` lanes per structure-of-arrays block of the Flat backend.
pub const LANES: usize = 8;

/// Relative tolerance of the `(s, t)` domain test (dimensionless, in units of the edges).
pub const DOMAIN_TOL: f32 = 1e-5;

/// Number of `f32` ulps of `max(|p|∞, 1)` that [`offset_point`] moves a point off its surface.
pub const OFFSET_ULPS: f32 = 32.0;

/// Scenes with at most this many primitives use the Flat backend in [`Accel::build`].
pub const FLAT_MAX_PRIMS: usize = 64;

/// Geometry of one planar convex primitive, in `f64`.
#[derive(Clone, Copy, Debug)]
pub enum PrimShape {
    /// Parallelogram `origin + s·u + t·v`, `s, t ∈ [0, 1]`; front normal `normalize(u × v)`.
    Quad {
        /// Corner at `s = t = 0`.
        origin: DVec3,
        /// First edge vector (direction of increasing `s`).
        u: DVec3,
        /// Second edge vector (direction of increasing `t`).
        v: DVec3,
    },
    /// Triangle `a + s·(b − a) + t·(c − a)`, `s, t ≥ 0`, `s + t ≤ 1`;
    /// front normal `normalize((b − a) × (c − a))`.
    Triangle {
        /// First vertex (`s = t = 0`).
        a: DVec3,
        /// Second vertex (`s = 1, t = 0`).
        b: DVec3,
        /// Third vertex (`s = 0, t = 1`).
        c: DVec3,
    },
}

/// A primitive with the caller's id (the surface index); ids are 0..n in the caller's order.
#[derive(Clone, Copy, Debug)]
pub struct Primitive {
    /// The primitive's geometry.
    pub shape: PrimShape,
    /// The caller's id, reported in [`Hit::id`] and used for exclusion.
    pub id: u32,
}

/// A ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit, in units of the ray direction.
    pub t: f32,
    /// Caller's id of the primitive hit.
    pub id: u32,
    /// The primitive's first parameter `s` at the hit point (clamped to the valid domain).
    pub s: f32,
    /// The primitive's second parameter `t` at the hit point (clamped to the valid domain).
    pub t_param: f32,
    /// True when the ray arrives at the front side (`dot(dir, normal) < 0`).
    pub front: bool,
}

/// Which acceleration structure an [`Accel`] uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Structure-of-arrays test of every primitive.
    Flat,
    /// `obvhs` compressed-wide BVH (CwBvh) over per-primitive AABBs.
    Bvh,
}

/// Per-primitive `f32` data shared by both backends.
#[derive(Clone, Copy, Debug)]
struct PrimF32 {
    o: [f32; 3],
    n: [f32; 3],
    du: [f32; 3],
    dv: [f32; 3],
    /// Upper bound of `s + t` (≈ 1 for triangles, never binding for quads).
    smax: f32,
    is_tri: bool,
    id: u32,
}

/// One structure-of-arrays block of [`LANES`] primitives (Flat backend).
#[derive(Clone, Copy, Debug)]
struct Block {
    ox: [f32; LANES],
    oy: [f32; LANES],
    oz: [f32; LANES],
    nx: [f32; LANES],
    ny: [f32; LANES],
    nz: [f32; LANES],
    ux: [f32; LANES],
    uy: [f32; LANES],
    uz: [f32; LANES],
    vx: [f32; LANES],
    vy: [f32; LANES],
    vz: [f32; LANES],
    smax: [f32; LANES],
    id: [u32; LANES],
}

impl Block {
    /// A block of padding lanes: zero normal, so the plane test always rejects them.
    const EMPTY: Block = Block {
        ox: [0.0; LANES],
        oy: [0.0; LANES],
        oz: [0.0; LANES],
        nx: [0.0; LANES],
        ny: [0.0; LANES],
        nz: [0.0; LANES],
        ux: [0.0; LANES],
        uy: [0.0; LANES],
        uz: [0.0; LANES],
        vx: [0.0; LANES],
        vy: [0.0; LANES],
        vz: [0.0; LANES],
        smax: [0.0; LANES],
        id: [u32::MAX; LANES],
    };
}

/// A ray in the form the plane test wants.
#[derive(Clone, Copy, Debug)]
struct RayF {
    o: [f32; 3],
    d: [f32; 3],
    t_max: f32,
    /// Minimum `|dot(n, dir)|` (parallel-ray rejection), relative to `|dir|`.
    par_eps: f32,
}

impl RayF {
    fn new(origin: Vec3A, dir: Vec3A, t_max: f32) -> RayF {
        RayF {
            o: origin.to_array(),
            d: dir.to_array(),
            t_max,
            par_eps: par_eps(dir),
        }
    }
}

/// The plane test's parallel-ray threshold for direction `dir`: `1e-9·|dir|`.
#[inline]
pub fn par_eps(dir: Vec3A) -> f32 {
    par_eps_parts(dir.to_array())
}

/// [`par_eps`] of three `f32` (no SIMD type, so that a loop over lanes that calls it
/// vectorises): the same threshold, bit for bit.
#[inline(always)]
pub fn par_eps_parts(d: [f32; 3]) -> f32 {
    1e-9 * length_parts(d)
}

/// `|d|` with [`Vec3A::length`]'s operations in its order, `√((x² + y²) + z²)`: the
/// same bits, from three `f32` (the lanes' form).
#[inline(always)]
pub fn length_parts(d: [f32; 3]) -> f32 {
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// The plane test shared by both backends (identical arithmetic, hence identical results).
/// Returns `(t, s, t_param, denom, ok)`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn plane_test(
    o: [f32; 3],
    n: [f32; 3],
    du: [f32; 3],
    dv: [f32; 3],
    smax: f32,
    r: &RayF,
) -> (f32, f32, f32, f32, bool) {
    // w = o_prim − origin
    let wx = o[0] - r.o[0];
    let wy = o[1] - r.o[1];
    let wz = o[2] - r.o[2];
    let denom = n[0] * r.d[0] + n[1] * r.d[1] + n[2] * r.d[2];
    let num = n[0] * wx + n[1] * wy + n[2] * wz;
    let t = num / denom;
    // hit − o_prim = t·dir − w
    let px = t * r.d[0] - wx;
    let py = t * r.d[1] - wy;
    let pz = t * r.d[2] - wz;
    let s = px * du[0] + py * du[1] + pz * du[2];
    let tp = px * dv[0] + py * dv[1] + pz * dv[2];
    let hi = 1.0 + DOMAIN_TOL;
    let ok = (denom.abs() > r.par_eps)
        & (t > 0.0)
        & (t < r.t_max)
        & (s >= -DOMAIN_TOL)
        & (tp >= -DOMAIN_TOL)
        & (s <= hi)
        & (tp <= hi)
        & (s + tp <= smax);
    (t, s, tp, denom, ok)
}

impl PrimF32 {
    fn from_prim(p: &Primitive) -> PrimF32 {
        let (o, u, v, is_tri) = match p.shape {
            PrimShape::Quad { origin, u, v } => (origin, u, v, false),
            PrimShape::Triangle { a, b, c } => (a, b - a, c - a, true),
        };
        let nn = u.cross(v);
        let len2 = nn.length_squared();
        // Degenerate primitives get a zero normal: the plane test then never accepts them.
        let (n, du, dv) = if len2 > 0.0 && len2.is_finite() {
            (nn / len2.sqrt(), v.cross(nn) / len2, nn.cross(u) / len2)
        } else {
            (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO)
        };
        let f = |x: DVec3| x.as_vec3().to_array();
        PrimF32 {
            o: f(o),
            n: f(n),
            du: f(du),
            dv: f(dv),
            smax: if is_tri { 1.0 + DOMAIN_TOL } else { 3.0 },
            is_tri,
            id: p.id,
        }
    }

    #[inline(always)]
    fn test(&self, r: &RayF) -> (f32, f32, f32, f32, bool) {
        plane_test(self.o, self.n, self.du, self.dv, self.smax, r)
    }

    /// Builds the reported hit from a raw accepted test result.
    fn hit(&self, t: f32, s: f32, tp: f32, denom: f32) -> Hit {
        let (mut s, mut tp) = (s.max(0.0), tp.max(0.0));
        if self.is_tri {
            let sum = s + tp;
            if sum > 1.0 {
                s /= sum;
                tp /= sum;
            }
        } else {
            s = s.min(1.0);
            tp = tp.min(1.0);
        }
        Hit {
            t,
            id: self.id,
            s,
            t_param: tp,
            front: denom < 0.0,
        }
    }
}

/// Conservative, padded `f32` AABB of a primitive (covers the domain tolerance and rounding).
fn prim_aabb(p: &Primitive) -> Aabb {
    let (corners, u, v): ([DVec3; 4], DVec3, DVec3) = match p.shape {
        PrimShape::Quad { origin, u, v } => {
            ([origin, origin + u, origin + v, origin + u + v], u, v)
        }
        PrimShape::Triangle { a, b, c } => ([a, b, c, c], b - a, c - a),
    };
    let mut lo = corners[0];
    let mut hi = corners[0];
    for c in &corners[1..] {
        lo = lo.min(*c);
        hi = hi.max(*c);
    }
    let mag = lo.abs().max(hi.abs()).max_element().max(1.0);
    let pad = 2.0 * f64::from(DOMAIN_TOL) * (u.length() + v.length()) + mag * 1e-6;
    Aabb::new((lo - pad).as_vec3a(), (hi + pad).as_vec3a())
}

enum Inner {
    Flat(Vec<Block>),
    Bvh(Option<CwBvh>),
}

/// Ray-query acceleration structure over a list of [`Primitive`]s.
pub struct Accel {
    prims: Vec<PrimF32>,
    inner: Inner,
}

impl Accel {
    /// Builds the structure; picks Flat for <= 64 primitives, Bvh otherwise.
    pub fn build(prims: &[Primitive]) -> Accel {
        let backend = if prims.len() <= FLAT_MAX_PRIMS {
            Backend::Flat
        } else {
            Backend::Bvh
        };
        Self::build_with(prims, backend)
    }

    /// Builds the structure with an explicitly chosen backend.
    pub fn build_with(prims: &[Primitive], backend: Backend) -> Accel {
        let data: Vec<PrimF32> = prims.iter().map(PrimF32::from_prim).collect();
        let inner = match backend {
            Backend::Flat => {
                let mut blocks = Vec::with_capacity(data.len().div_ceil(LANES));
                for chunk in data.chunks(LANES) {
                    let mut b = Block::EMPTY;
                    for (k, p) in chunk.iter().enumerate() {
                        b.ox[k] = p.o[0];
                        b.oy[k] = p.o[1];
                        b.oz[k] = p.o[2];
                        b.nx[k] = p.n[0];
                        b.ny[k] = p.n[1];
                        b.nz[k] = p.n[2];
                        b.ux[k] = p.du[0];
                        b.uy[k] = p.du[1];
                        b.uz[k] = p.du[2];
                        b.vx[k] = p.dv[0];
                        b.vy[k] = p.dv[1];
                        b.vz[k] = p.dv[2];
                        b.smax[k] = p.smax;
                        b.id[k] = p.id;
                    }
                    blocks.push(b);
                }
                Inner::Flat(blocks)
            }
            Backend::Bvh => {
                if prims.is_empty() {
                    Inner::Bvh(None)
                } else {
                    let aabbs: Vec<Aabb> = prims.iter().map(prim_aabb).collect();
                    let bvh = build_cwbvh(
                        &aabbs,
                        BvhBuildParams::medium_build(),
                        &mut Duration::default(),
                    );
                    Inner::Bvh(Some(bvh))
                }
            }
        };
        Accel { prims: data, inner }
    }

    /// Name of the backend in use: `"flat"` or `"cwbvh"`.
    pub fn backend(&self) -> &'static str {
        match self.inner {
            Inner::Flat(_) => "flat",
            Inner::Bvh(_) => "cwbvh",
        }
    }

    /// Number of primitives.
    pub fn len(&self) -> usize {
        self.prims.len()
    }

    /// True when there are no primitives.
    pub fn is_empty(&self) -> bool {
        self.prims.is_empty()
    }

    /// Closest hit with t in (0, t_max), ignoring primitive `exclude` (u32::MAX = none).
    /// `dir` need not be normalised; t is in units of dir.
    #[inline]
    pub fn closest_hit(&self, origin: Vec3A, dir: Vec3A, t_max: f32, exclude: u32) -> Option<Hit> {
        let r = RayF::new(origin, dir, t_max);
        let best = match &self.inner {
            Inner::Flat(blocks) => {
                // The winning lane's own test result: no second plane test.
                let (i, t, s, tp, denom) = flat_closest(blocks, &r, exclude)?;
                return Some(self.prims[i].hit(t, s, tp, denom));
            }
            Inner::Bvh(None) => None,
            Inner::Bvh(Some(bvh)) => {
                let ray = bvh_ray(origin, dir, t_max);
                let mut rh = RayHit::none();
                let mut best: Option<(usize, f32)> = None;
                bvh.ray_traverse(ray, &mut rh, |_, slot| {
                    let Some(p) = bvh
                        .primitive_indices
                        .get(slot)
                        .and_then(|&i| self.prims.get(i as usize).map(|p| (i as usize, p)))
                    else {
                        return f32::INFINITY;
                    };
                    let (i, p) = p;
                    if p.id == exclude {
                        return f32::INFINITY;
                    }
                    let (t, .., ok) = p.test(&r);
                    if !ok {
                        return f32::INFINITY;
                    }
                    // Tie-break by primitive order, exactly like Flat.
                    let better = match best {
                        None => true,
                        Some((bi, bt)) => t < bt || (t == bt && i < bi),
                    };
                    if better {
                        best = Some((i, t));
                    }
                    // Shrink obvhs' (shifted) ray; `best` is authoritative.
                    t + BVH_T_SHIFT
                });
                best.map(|(i, _)| i)
            }
        };
        let p = self.prims.get(best?)?;
        let (t, s, tp, denom, ok) = p.test(&r);
        ok.then(|| p.hit(t, s, tp, denom))
    }

    /// True when any primitive other than exclude_a/exclude_b is hit with t in (0, t_max).
    #[inline]
    pub fn occluded(
        &self,
        origin: Vec3A,
        dir: Vec3A,
        t_max: f32,
        exclude_a: u32,
        exclude_b: u32,
    ) -> bool {
        let r = RayF::new(origin, dir, t_max);
        match &self.inner {
            Inner::Flat(blocks) => flat_any(blocks, &r, exclude_a, exclude_b),
            Inner::Bvh(None) => false,
            Inner::Bvh(Some(bvh)) => {
                let ray = bvh_ray(origin, dir, t_max);
                !bvh.ray_traverse_miss(ray, |_, slot| {
                    let Some(p) = bvh
                        .primitive_indices
                        .get(slot)
                        .and_then(|&i| self.prims.get(i as usize))
                    else {
                        return f32::INFINITY;
                    };
                    if p.id == exclude_a || p.id == exclude_b {
                        return f32::INFINITY;
                    }
                    // Any value below the shifted t_max reports the hit.
                    if p.test(&r).4 {
                        0.0
                    } else {
                        f32::INFINITY
                    }
                })
            }
        }
    }

    /// Shadow ray between two surface points p (on primitive id_p, front normal n_p) and q
    /// (on id_q, normal n_q): both end points are offset with [`offset_point`], the two
    /// primitives themselves are excluded (a planar primitive cannot occlude a ray leaving
    /// it), and true is returned if anything else blocks the open segment.
    #[inline]
    pub fn occluded_between(
        &self,
        p: DVec3,
        n_p: DVec3,
        id_p: u32,
        q: DVec3,
        n_q: DVec3,
        id_q: u32,
    ) -> bool {
        let Some((a, dir, len)) = between_ray(p, n_p, q, n_q) else {
            return false;
        };
        self.occluded(a, dir, len, id_p, id_q)
    }
}

/// How far (in units of `dir`) the obvhs traversal ray starts behind the query origin.
///
/// The CwBvh node test of obvhs 0.4 clamps a child's entry distance to at least `1e-4`
/// (its private `EPSILON`), so a primitive whose padded box the ray leaves before
/// `t = 1e-4` would be culled — a scale-dependent near miss. Starting the traversal ray
/// `BVH_T_SHIFT > 1e-4` behind the origin (and extending `t_max` by as much) removes that
/// clamp from the valid range `t > 0`; the exact primitive test still uses the true ray.
const BVH_T_SHIFT: f32 = 2e-4;

/// The (shifted, see [`BVH_T_SHIFT`]) obvhs ray for a query. `-0.0` direction components
/// are also turned into `+0.0`: obvhs takes the octant from `d < 0` but the reciprocal's
/// sign from the sign bit, so a `-0.0` component makes its slab test miss axis-aligned rays.
fn bvh_ray(origin: Vec3A, dir: Vec3A, t_max: f32) -> Ray {
    let d = dir + Vec3A::ZERO;
    Ray::new(origin - d * BVH_T_SHIFT, d, 0.0, t_max + BVH_T_SHIFT)
}

/// Flat closest hit: index (into the primitive list) of the nearest accepted primitive,
/// with its plane test's `(t, s, t_param, denom)`.
///
/// Branch-free over lanes: each of the [`LANES`] lanes keeps its own nearest `t` (with the
/// test's other results) and block number across the blocks (a strict `<`, so within a
/// lane the earlier block wins a tie), which the compiler keeps in AVX2 registers; one
/// horizontal reduction at the end picks the smallest `t`, ties to the smallest primitive
/// index — the same primitive as a scan in primitive order. (Culling blocks by their boxes
/// was measured slower here: one 8-lane test costs about as much as the slab test and
/// its unpredictable branch.)
fn flat_closest(blocks: &[Block], r: &RayF, exclude: u32) -> Option<(usize, f32, f32, f32, f32)> {
    let mut lane_t = [f32::INFINITY; LANES];
    let mut lane_s = [0.0f32; LANES];
    let mut lane_tp = [0.0f32; LANES];
    let mut lane_den = [0.0f32; LANES];
    let mut lane_b = [u32::MAX; LANES];
    for (bi, b) in blocks.iter().enumerate() {
        for k in 0..LANES {
            let (t, s, tp, den, ok) = plane_test(
                [b.ox[k], b.oy[k], b.oz[k]],
                [b.nx[k], b.ny[k], b.nz[k]],
                [b.ux[k], b.uy[k], b.uz[k]],
                [b.vx[k], b.vy[k], b.vz[k]],
                b.smax[k],
                r,
            );
            let better = ok & (b.id[k] != exclude) & (t < lane_t[k]);
            lane_t[k] = if better { t } else { lane_t[k] };
            lane_s[k] = if better { s } else { lane_s[k] };
            lane_tp[k] = if better { tp } else { lane_tp[k] };
            lane_den[k] = if better { den } else { lane_den[k] };
            lane_b[k] = if better { bi as u32 } else { lane_b[k] };
        }
    }
    let mut best_t = f32::INFINITY;
    let mut best: Option<(usize, usize)> = None; // (primitive, lane)
    for k in 0..LANES {
        if lane_b[k] == u32::MAX {
            continue;
        }
        let i = lane_b[k] as usize * LANES + k;
        if lane_t[k] < best_t || (lane_t[k] == best_t && best.is_none_or(|(bi, _)| i < bi)) {
            best_t = lane_t[k];
            best = Some((i, k));
        }
    }
    best.map(|(i, k)| (i, lane_t[k], lane_s[k], lane_tp[k], lane_den[k]))
}

/// Flat any-hit test (early exit per block).
fn flat_any(blocks: &[Block], r: &RayF, ex_a: u32, ex_b: u32) -> bool {
    for b in blocks {
        let mut any = false;
        for k in 0..LANES {
            let (.., ok) = plane_test(
                [b.ox[k], b.oy[k], b.oz[k]],
                [b.nx[k], b.ny[k], b.nz[k]],
                [b.ux[k], b.uy[k], b.uz[k]],
                [b.vx[k], b.vy[k], b.vz[k]],
                b.smax[k],
                r,
            );
            any |= ok & (b.id[k] != ex_a) & (b.id[k] != ex_b);
        }
        if any {
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests;
