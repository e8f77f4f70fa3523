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
//! Secondary rays start from [`offset_point`]: the surface point moved along its normal, to
//! the side the ray leaves from, by [`OFFSET_ULPS`] `f32` ulps of
//! `m = max(|p.x|, |p.y|, |p.z|, 1)`, i.e. between 2⁻¹⁹·m and 2⁻¹⁸·m. Derivation: rounding
//! `p` to `f32` moves it by ≤ ½ ulp per coordinate (≤ 0.87 ulp along any unit normal);
//! the `f32` plane (origin rounded the same way, normal rounded to ~2⁻²⁴ relative) sits
//! within about one more ulp of the true plane over the extent of a scene whose
//! coordinates are ≤ m; the three-term dot products of the plane test add a few more ulps
//! of `|o − origin| ≤ 2m`. The total signed-distance error is thus below ~8 ulps of `m`,
//! and 32 ulps leaves a 4× margin. Because the offset is relative to the magnitude of the
//! coordinates, it is correct at any scene scale; a fixed epsilon
//! ([`offset_point_fixed`]) is not, and shows shadow acne once it drops below the ulp.
//!
//! Note on obvhs 0.4: its node test clamps the entry distance to `1e-4` and mishandles
//! `-0.0` direction components; the Bvh backend works around both (it traverses with a
//! ray started slightly behind the origin and with `-0.0` turned into `+0.0`), so near hits
//! and axis-aligned rays are found exactly as by Flat.

use std::time::Duration;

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

/// The plane test's parallel-ray threshold for direction `dir`: `1e-9·|dir|`
/// (the lanes of [`crate::trace`] compute the same, `(x² + y²) + z²` in that order).
#[inline]
pub fn par_eps(dir: Vec3A) -> f32 {
    1e-9 * dir.length()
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

/// The shadow ray of [`Accel::occluded_between`]: (origin, unit direction, length) of
/// the segment between the offset end points, or `None` when it is empty or not finite
/// (nothing can block it).
pub fn between_ray(p: DVec3, n_p: DVec3, q: DVec3, n_q: DVec3) -> Option<(Vec3A, Vec3A, f32)> {
    segment_ray(offset_point(p, n_p, q - p), offset_point(q, n_q, p - q))
}

/// The segment from `a` to `b` as a ray: (origin `a`, unit direction, length), or `None`
/// when it is empty or not finite (nothing can block it).
#[inline]
pub fn segment_ray(a: Vec3A, b: Vec3A) -> Option<(Vec3A, Vec3A, f32)> {
    let d = b - a;
    let len = d.length();
    // Unit direction: t_max is then a distance (see the module note on obvhs' node test).
    (len > 0.0 && len.is_finite()).then(|| (a, d / len, len))
}

/// Rays in structure-of-arrays `f32` form for the batched queries
/// [`Accel::closest_hits`] and [`Accel::occluded_many`], stored as packets of
/// [`LANES`] rays: each ray has an origin, a direction (need not be unit), a `t_max`
/// and up to two excluded primitive ids.
#[derive(Clone, Debug, Default)]
pub struct RayBatch {
    packets: Vec<Packet>,
    len: usize,
}

/// [`LANES`] rays, one array per coordinate. The lanes past the batch's last ray hold
/// stale rays of an earlier use (or none: `t_max` = 0); the queries drop their answers.
#[derive(Clone, Copy, Debug)]
struct Packet {
    o: [[f32; LANES]; 3],
    d: [[f32; LANES]; 3],
    t_max: [f32; LANES],
    par_eps: [f32; LANES],
    ex_a: [u32; LANES],
    ex_b: [u32; LANES],
}

impl Packet {
    const EMPTY: Packet = Packet {
        o: [[0.0; LANES]; 3],
        d: [[0.0; LANES]; 3],
        t_max: [0.0; LANES],
        par_eps: [0.0; LANES],
        ex_a: [u32::MAX; LANES],
        ex_b: [u32::MAX; LANES],
    };

    /// Lane k as the plane test wants it.
    #[inline(always)]
    fn ray(&self, k: usize) -> RayF {
        RayF {
            o: [self.o[0][k], self.o[1][k], self.o[2][k]],
            d: [self.d[0][k], self.d[1][k], self.d[2][k]],
            t_max: self.t_max[k],
            par_eps: self.par_eps[k],
        }
    }
}

impl RayBatch {
    /// Removes every ray (keeps the storage: the packets are overwritten, not
    /// re-initialised, as the batch fills again).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Number of rays.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are no rays.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Adds a ray with t in (0, t_max) that ignores primitives `ex_a` and `ex_b`
    /// (`u32::MAX` = none); closest-hit queries use `ex_a` only.
    pub fn push(&mut self, origin: Vec3A, dir: Vec3A, t_max: f32, ex_a: u32, ex_b: u32) {
        let r = RayF::new(origin, dir, t_max);
        self.push_prepared(r.o, r.d, t_max, r.par_eps, ex_a, ex_b);
    }

    /// [`RayBatch::push`] with the ray's [`par_eps`] computed by the caller (the
    /// lanes compute it for 8 rays at once): the same ray, bit for bit.
    #[inline]
    pub fn push_prepared(
        &mut self,
        o: [f32; 3],
        d: [f32; 3],
        t_max: f32,
        par_eps: f32,
        ex_a: u32,
        ex_b: u32,
    ) {
        let (q, k) = (self.len / LANES, self.len % LANES);
        if q == self.packets.len() {
            self.packets.push(Packet::EMPTY);
        }
        self.len += 1;
        let p = &mut self.packets[q];
        for c in 0..3 {
            p.o[c][k] = o[c];
            p.d[c][k] = d[c];
        }
        p.t_max[k] = t_max;
        p.par_eps[k] = par_eps;
        p.ex_a[k] = ex_a;
        p.ex_b[k] = ex_b;
    }

    /// The packets with the number of rays in each.
    fn packets(&self) -> impl Iterator<Item = (&Packet, usize)> {
        let len = self.len;
        self.packets[..len.div_ceil(LANES)]
            .iter()
            .enumerate()
            .map(move |(i, p)| (p, LANES.min(len - i * LANES)))
    }
}

impl Accel {
    /// [`Accel::closest_hit`] of every ray of `rays` (each with its own `t_max`,
    /// excluding its `ex_a`), into `out` (cleared first): the same hits, bit for bit.
    ///
    /// Flat backend: ray-major packets — [`LANES`] rays in the SIMD lanes against one
    /// primitive at a time, in primitive order with a strict `<`, so each lane ends on
    /// the smallest `t`, ties to the smallest primitive index, as the scalar query; no
    /// horizontal reduction. The Bvh backend answers ray by ray.
    pub fn closest_hits(&self, rays: &RayBatch, out: &mut Vec<Option<Hit>>) {
        out.clear();
        for (p, n) in rays.packets() {
            if let Inner::Flat(_) = &self.inner {
                let best = packet_closest(&self.prims, p);
                out.extend(best[..n].iter().map(|&(i, t, s, tp, den)| {
                    (i != u32::MAX).then(|| self.prims[i as usize].hit(t, s, tp, den))
                }));
            } else {
                out.extend((0..n).map(|k| {
                    let r = p.ray(k);
                    let (o, d) = (Vec3A::from_array(r.o), Vec3A::from_array(r.d));
                    self.closest_hit(o, d, r.t_max, p.ex_a[k])
                }));
            }
        }
    }

    /// [`Accel::occluded`] of every ray of `rays` (excluding its `ex_a` and `ex_b`),
    /// into `out` (cleared first); Flat answers ray-major packets as
    /// [`Accel::closest_hits`], stopping once every lane is blocked.
    pub fn occluded_many(&self, rays: &RayBatch, out: &mut Vec<bool>) {
        out.clear();
        for (p, n) in rays.packets() {
            if let Inner::Flat(_) = &self.inner {
                out.extend_from_slice(&packet_any(&self.prims, p)[..n]);
            } else {
                out.extend((0..n).map(|k| {
                    let r = p.ray(k);
                    let (o, d) = (Vec3A::from_array(r.o), Vec3A::from_array(r.d));
                    self.occluded(o, d, r.t_max, p.ex_a[k], p.ex_b[k])
                }));
            }
        }
    }
}

/// Per lane of a ray packet: (primitive index or `u32::MAX`, t, s, t_param, denom) of
/// its nearest accepted primitive (see [`Accel::closest_hits`]).
fn packet_closest(prims: &[PrimF32], rays: &Packet) -> [(u32, f32, f32, f32, f32); LANES] {
    let mut lane_t = [f32::INFINITY; LANES];
    let mut lane_s = [0.0f32; LANES];
    let mut lane_tp = [0.0f32; LANES];
    let mut lane_den = [0.0f32; LANES];
    let mut lane_i = [u32::MAX; LANES];
    for (i, p) in prims.iter().enumerate() {
        for k in 0..LANES {
            let (t, s, tp, den, ok) = p.test(&rays.ray(k));
            let better = ok & (p.id != rays.ex_a[k]) & (t < lane_t[k]);
            lane_t[k] = if better { t } else { lane_t[k] };
            lane_s[k] = if better { s } else { lane_s[k] };
            lane_tp[k] = if better { tp } else { lane_tp[k] };
            lane_den[k] = if better { den } else { lane_den[k] };
            lane_i[k] = if better { i as u32 } else { lane_i[k] };
        }
    }
    std::array::from_fn(|k| (lane_i[k], lane_t[k], lane_s[k], lane_tp[k], lane_den[k]))
}

/// Per lane of a ray packet: whether a primitive other than its two excluded ones
/// blocks it; checks after every [`LANES`] primitives whether all lanes are blocked.
fn packet_any(prims: &[PrimF32], rays: &Packet) -> [bool; LANES] {
    let mut blocked = [false; LANES];
    for chunk in prims.chunks(LANES) {
        for p in chunk {
            for (k, b) in blocked.iter_mut().enumerate() {
                let (.., ok) = p.test(&rays.ray(k));
                *b |= ok & (p.id != rays.ex_a[k]) & (p.id != rays.ex_b[k]);
            }
        }
        if blocked.iter().all(|&b| b) {
            break;
        }
    }
    blocked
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

/// The unit normal the offsets move along: `n` itself when |n|² is exactly 1 (the usual
/// case: normalising would give it back bit for bit, so the square root and division are
/// skipped), else `n` normalised (zero for a zero vector).
#[inline]
pub fn unit_normal(n: DVec3) -> DVec3 {
    if n.length_squared() == 1.0 {
        n
    } else {
        n.normalize_or_zero()
    }
}

/// The unit normal `n` (already through [`unit_normal`]) flipped to the side `towards`
/// points into (`+n` when perpendicular).
#[inline(always)]
fn flip_towards(n: DVec3, towards: DVec3) -> DVec3 {
    if towards.dot(n) < 0.0 {
        -n
    } else {
        n
    }
}

/// Robust ray origin: moves p off its surface along the normal n, to the side `towards`
/// points into (sign of dot(towards, n)), by [`OFFSET_ULPS`] = 32 `f32` ulps of
/// `max(|p.x|, |p.y|, |p.z|, 1)` (between 2⁻¹⁹ and 2⁻¹⁸ of that magnitude; see the module
/// docs for the derivation), so the offset stays correct at any scene scale. Returns f32.
#[inline]
pub fn offset_point(p: DVec3, n: DVec3, towards: DVec3) -> Vec3A {
    offset_point_unit(p, unit_normal(n), towards)
}

/// [`offset_point`] with its normal already through [`unit_normal`] (a light's, computed
/// once): the same point, bit for bit.
#[inline]
pub fn offset_point_unit(p: DVec3, n_unit: DVec3, towards: DVec3) -> Vec3A {
    Vec3A::from_array(offset_point_parts(p, n_unit, towards))
}

/// [`offset_point_unit`] as three `f32` (no SIMD type, so that a loop over
/// lanes that calls it vectorises): the same point, bit for bit.
#[inline(always)]
pub fn offset_point_parts(p: DVec3, n_unit: DVec3, towards: DVec3) -> [f32; 3] {
    let eps = offset_eps(p.to_array());
    let q = p + flip_towards(n_unit, towards) * f64::from(eps);
    [q.x as f32, q.y as f32, q.z as f32]
}

/// The length of [`offset_point`]'s step at `p`: [`OFFSET_ULPS`] `f32` ulps of
/// `max(|p.x|, |p.y|, |p.z|, 1)` (0 where that is not finite). Scalar, so that
/// the lanes of [`crate::trace`] call it in their loops and vectorise it.
#[inline(always)]
pub fn offset_eps(p: [f64; 3]) -> f32 {
    // max_element's order and comparison (a NaN coordinate gives way).
    let max = |a: f64, b: f64| if a > b { a } else { b };
    let m = max(max(p[0].abs(), p[1].abs()), p[2].abs()).max(1.0) as f32;
    if m.is_finite() {
        // ulp of m in f32 (m >= 1, finite, so the next representable value exists).
        (f32::from_bits(m.to_bits() + 1) - m) * OFFSET_ULPS
    } else {
        0.0
    }
}

/// Same rule as [`offset_point`], but with a caller-chosen fixed epsilon (absolute units);
/// used by a stability experiment to show shadow acne.
pub fn offset_point_fixed(p: DVec3, n: DVec3, towards: DVec3, eps: f32) -> Vec3A {
    (p + flip_towards(unit_normal(n), towards) * f64::from(eps)).as_vec3a()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{dvec3, vec3a, DMat3};

    /// Tiny xorshift64* generator.
    struct Rng(u64);
    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        /// Uniform in [0, 1).
        fn f(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, a: f64, b: f64) -> f64 {
            a + (b - a) * self.f()
        }
        fn dir(&mut self) -> DVec3 {
            loop {
                let d = dvec3(
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                );
                let l = d.length_squared();
                if l > 1e-4 && l <= 1.0 {
                    return d / l.sqrt();
                }
            }
        }
    }

    fn quad(origin: DVec3, u: DVec3, v: DVec3, id: u32) -> Primitive {
        Primitive {
            shape: PrimShape::Quad { origin, u, v },
            id,
        }
    }

    /// Appends the 6 faces of the box [lo, hi], each split into `k × k` tiles, with front
    /// normals pointing inward (`inward`) or outward, mapped through `x ↦ xf(x)` (affine).
    fn push_box(
        out: &mut Vec<Primitive>,
        lo: DVec3,
        hi: DVec3,
        k: usize,
        inward: bool,
        rot: DMat3,
        shift: DVec3,
    ) {
        let ext = hi - lo;
        for axis in 0..3 {
            let b = (axis + 1) % 3;
            let c = (axis + 2) % 3;
            for side in 0..2 {
                let mut o = lo;
                if side == 1 {
                    o[axis] = hi[axis];
                }
                let mut eu = DVec3::ZERO;
                eu[b] = ext[b] / k as f64;
                let mut ev = DVec3::ZERO;
                ev[c] = ext[c] / k as f64;
                // e_b × e_c = +e_axis: inward for the min side.
                let swap = (side == 1) == inward;
                for i in 0..k {
                    for j in 0..k {
                        let oo = o + eu * i as f64 + ev * j as f64;
                        let (u, v) = if swap { (ev, eu) } else { (eu, ev) };
                        let id = out.len() as u32;
                        out.push(quad(rot * oo + shift, rot * u, rot * v, id));
                    }
                }
            }
        }
    }

    fn rotation() -> DMat3 {
        DMat3::from_axis_angle(dvec3(1.0, 2.0, 3.0).normalize(), 0.7)
    }

    fn unit_quad() -> Vec<Primitive> {
        vec![quad(DVec3::ZERO, DVec3::X, DVec3::Y, 0)]
    }

    fn both(prims: &[Primitive]) -> [Accel; 2] {
        [
            Accel::build_with(prims, Backend::Flat),
            Accel::build_with(prims, Backend::Bvh),
        ]
    }

    /// A batch reused after a longer one (its packets overwritten, not
    /// re-initialised, and its last packet's padding lanes stale) answers
    /// exactly the scalar queries, with one answer per ray: closest hits and
    /// shadow rays, both backends, batch lengths on and off a packet boundary.
    #[test]
    fn reused_ray_batches_answer_the_scalar_queries() {
        let mut prims = Vec::new();
        push_box(
            &mut prims,
            DVec3::splat(-1.0),
            DVec3::splat(1.0),
            3,
            true,
            rotation(),
            DVec3::ZERO,
        );
        push_box(
            &mut prims,
            dvec3(-0.3, -1.0, -0.2),
            dvec3(0.2, -0.4, 0.3),
            1,
            false,
            rotation(),
            DVec3::ZERO,
        );
        let mut rng = Rng(0x5eed);
        let rays: Vec<(Vec3A, Vec3A, f32, u32, u32)> = (0..45)
            .map(|i| {
                let o = rotation()
                    * dvec3(
                        rng.range(-0.9, 0.9),
                        rng.range(-0.3, 0.9),
                        rng.range(-0.9, 0.9),
                    );
                let d = dvec3(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                );
                let t_max = if i % 3 == 0 {
                    f32::INFINITY
                } else {
                    rng.range(0.1, 2.0) as f32
                };
                let ex = if i % 5 == 0 {
                    i as u32 % prims.len() as u32
                } else {
                    u32::MAX
                };
                (o.as_vec3a(), d.as_vec3a(), t_max, ex, u32::MAX)
            })
            .collect();
        for acc in both(&prims) {
            let mut batch = RayBatch::default();
            let (mut hits, mut blocked) = (Vec::new(), Vec::new());
            let (mut any_hit, mut any_blocked) = (0, 0);
            for n in [45, 13, 8, 0, 21, 45] {
                batch.clear();
                for &(o, d, t, a, b) in &rays[..n] {
                    batch.push(o, d, t, a, b);
                }
                assert_eq!(batch.len(), n);
                acc.closest_hits(&batch, &mut hits);
                acc.occluded_many(&batch, &mut blocked);
                assert_eq!((hits.len(), blocked.len()), (n, n));
                for (k, &(o, d, t, a, b)) in rays[..n].iter().enumerate() {
                    let want = acc.closest_hit(o, d, t, a);
                    let got = hits[k];
                    assert_eq!(
                        got.map(|h| (h.id, h.t.to_bits(), h.s.to_bits(), h.t_param.to_bits())),
                        want.map(|h| (h.id, h.t.to_bits(), h.s.to_bits(), h.t_param.to_bits())),
                        "ray {k} of {n}"
                    );
                    any_hit += usize::from(got.is_some());
                    any_blocked += usize::from(blocked[k]);
                    assert_eq!(
                        blocked[k],
                        acc.occluded(o, d, t, a, b),
                        "shadow ray {k} of {n}"
                    );
                }
            }
            // 132 rays from inside the room; two thirds end at a finite
            // t_max, so some find nothing and some shadow rays are clear.
            assert!(any_hit > 60, "the rays find the boxes ({any_hit} hits)");
            assert!(
                (20..112).contains(&any_blocked),
                "shadow rays both blocked and clear ({any_blocked} of 132 blocked)"
            );
        }
    }

    #[test]
    fn quad_front_back_miss() {
        for acc in both(&unit_quad()) {
            let h = acc
                .closest_hit(
                    vec3a(0.25, 0.75, 2.0),
                    vec3a(0.0, 0.0, -0.5),
                    f32::INFINITY,
                    u32::MAX,
                )
                .expect("hit");
            assert_eq!(h.id, 0);
            assert!((h.t - 4.0).abs() < 1e-6, "t = {}", h.t);
            assert!((h.s - 0.25).abs() < 1e-6 && (h.t_param - 0.75).abs() < 1e-6);
            assert!(h.front);
            let h = acc
                .closest_hit(
                    vec3a(0.5, 0.1, -3.0),
                    vec3a(0.0, 0.0, 1.0),
                    f32::INFINITY,
                    u32::MAX,
                )
                .expect("hit from behind");
            assert!(!h.front);
            assert!((h.t - 3.0).abs() < 1e-6 && (h.s - 0.5).abs() < 1e-6);
            assert!((h.t_param - 0.1).abs() < 1e-6);
            // t_max shorter than the hit.
            assert!(acc
                .closest_hit(vec3a(0.5, 0.5, 3.0), -Vec3A::Z, 2.9, u32::MAX)
                .is_none());
            // Past the edge.
            assert!(acc
                .closest_hit(vec3a(1.01, 0.5, 1.0), -Vec3A::Z, f32::INFINITY, u32::MAX)
                .is_none());
            assert!(acc
                .closest_hit(vec3a(0.5, -0.01, 1.0), -Vec3A::Z, f32::INFINITY, u32::MAX)
                .is_none());
            // Pointing away.
            assert!(acc
                .closest_hit(vec3a(0.5, 0.5, 1.0), Vec3A::Z, f32::INFINITY, u32::MAX)
                .is_none());
            // Parallel.
            assert!(acc
                .closest_hit(vec3a(-1.0, 0.5, 0.0), Vec3A::X, f32::INFINITY, u32::MAX)
                .is_none());
            assert!(acc.occluded(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, 2.0, u32::MAX, u32::MAX));
            assert!(!acc.occluded(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, 2.0, 0, u32::MAX));
            assert!(!acc.occluded(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, 0.9, u32::MAX, u32::MAX));
        }
    }

    #[test]
    fn triangle_inside_and_hypotenuse() {
        let tri = [Primitive {
            shape: PrimShape::Triangle {
                a: dvec3(1.0, 1.0, 1.0),
                b: dvec3(3.0, 1.0, 1.0),
                c: dvec3(1.0, 3.0, 1.0),
            },
            id: 7,
        }];
        for acc in both(&tri) {
            let h = acc
                .closest_hit(
                    vec3a(1.5, 2.0, 0.0),
                    Vec3A::Z * 2.0,
                    f32::INFINITY,
                    u32::MAX,
                )
                .expect("inside");
            assert_eq!(h.id, 7);
            assert!((h.t - 0.5).abs() < 1e-6);
            assert!((h.s - 0.25).abs() < 1e-6 && (h.t_param - 0.5).abs() < 1e-6);
            // Normal is +z, the ray travels +z: back side.
            assert!(!h.front);
            // Just outside the hypotenuse s + t = 1 (x + y = 4).
            assert!(acc
                .closest_hit(vec3a(2.01, 2.0, 0.0), Vec3A::Z, f32::INFINITY, u32::MAX)
                .is_none());
            // Just inside it.
            assert!(acc
                .closest_hit(vec3a(1.99, 2.0, 0.0), Vec3A::Z, f32::INFINITY, u32::MAX)
                .is_some());
        }
    }

    #[test]
    fn exclude_skips_to_next() {
        let prims = vec![
            quad(DVec3::ZERO, DVec3::X, DVec3::Y, 0),
            quad(dvec3(0.0, 0.0, -2.0), DVec3::X, DVec3::Y, 1),
        ];
        for acc in both(&prims) {
            let o = vec3a(0.5, 0.5, 0.0); // exactly on quad 0
            let h = acc
                .closest_hit(o, -Vec3A::Z, f32::INFINITY, 0)
                .expect("hit");
            assert_eq!(h.id, 1);
            assert!((h.t - 2.0).abs() < 1e-6);
            let h = acc
                .closest_hit(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, f32::INFINITY, u32::MAX)
                .expect("hit");
            assert_eq!(h.id, 0);
            let h = acc
                .closest_hit(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, f32::INFINITY, 0)
                .expect("hit");
            assert_eq!(h.id, 1);
            assert!((h.t - 3.0).abs() < 1e-6);
            assert!(!acc.occluded(o, -Vec3A::Z, 10.0, 0, 1));
            assert!(acc.occluded(o, -Vec3A::Z, 10.0, 0, u32::MAX));
        }
    }

    /// Regression: obvhs' node test culls boxes left before t = 1e-4 and mishandles -0.0.
    #[test]
    fn near_hits_and_negative_zero_dirs() {
        let mut prims = Vec::new();
        push_box(
            &mut prims,
            DVec3::ZERO,
            DVec3::splat(1e-3),
            1,
            true,
            DMat3::IDENTITY,
            DVec3::ZERO,
        );
        for acc in both(&prims) {
            // 1e-6 above the floor (id 2, y = 0), straight down: t = 1e-6.
            let o = vec3a(5e-4, 1e-6, 5e-4);
            let h = acc
                .closest_hit(o, -Vec3A::Y, f32::INFINITY, u32::MAX)
                .expect("near hit");
            assert_eq!(h.id, 2, "{}", acc.backend());
            assert!((h.t - 1e-6).abs() < 1e-9 && h.front);
            assert!(acc.occluded(o, vec3a(0.3, -1.0, 0.2), 1.0, u32::MAX, u32::MAX));
            // -0.0 components along every axis.
            for (d, id) in [
                (-Vec3A::X, 0),
                (Vec3A::X, 1),
                (Vec3A::Y, 3),
                (-Vec3A::Z, 4),
                (Vec3A::Z, 5),
            ] {
                let h = acc.closest_hit(vec3a(5e-4, 5e-4, 5e-4), d, f32::INFINITY, u32::MAX);
                assert_eq!(h.map(|h| h.id), Some(id), "{} {d:?}", acc.backend());
                assert!((h.map_or(0.0, |h| h.t) - 5e-4).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn empty_and_single() {
        for acc in both(&[]) {
            assert!(acc.is_empty());
            assert!(acc
                .closest_hit(Vec3A::ZERO, Vec3A::Z, f32::INFINITY, u32::MAX)
                .is_none());
            assert!(!acc.occluded(Vec3A::ZERO, Vec3A::Z, f32::INFINITY, u32::MAX, u32::MAX));
        }
        let [f, b] = both(&unit_quad());
        assert_eq!((f.backend(), b.backend()), ("flat", "cwbvh"));
        assert_eq!(b.len(), 1);
        assert_eq!(Accel::build(&unit_quad()).backend(), "flat");
    }

    fn compare_backends(prims: &[Primitive], rays: usize, seed: u64, lo: f64, hi: f64) -> usize {
        let [flat, bvh] = both(prims);
        assert_eq!(flat.backend(), "flat");
        assert_eq!(bvh.backend(), "cwbvh");
        let mut rng = Rng(seed);
        let mut hits = 0;
        for i in 0..rays {
            let o = dvec3(rng.range(lo, hi), rng.range(lo, hi), rng.range(lo, hi)).as_vec3a();
            let d = (rng.dir() * rng.range(0.1, 10.0)).as_vec3a();
            let t_max = if i % 4 == 0 {
                rng.range(0.0, 2.0) as f32
            } else {
                f32::INFINITY
            };
            let ex = if i % 3 == 0 {
                (rng.next_u64() % prims.len() as u64) as u32
            } else {
                u32::MAX
            };
            let a = flat.closest_hit(o, d, t_max, ex);
            let b = bvh.closest_hit(o, d, t_max, ex);
            match (a, b) {
                (None, None) => {}
                (Some(a), Some(b)) => {
                    assert_eq!(a.id, b.id, "ray {i}: {a:?} vs {b:?}");
                    assert!(
                        (a.t - b.t).abs() <= 1e-5 * a.t.abs(),
                        "ray {i}: {a:?} vs {b:?}"
                    );
                    assert_eq!((a.s, a.t_param, a.front), (b.s, b.t_param, b.front));
                    assert!(a.t > 0.0 && a.t < t_max && a.id != ex);
                    hits += 1;
                }
                _ => {
                    panic!("ray {i}: flat {a:?} vs bvh {b:?} o={o:?} d={d:?} tmax={t_max} ex={ex}")
                }
            }
            let hit = a.is_some();
            assert_eq!(flat.occluded(o, d, t_max, ex, u32::MAX), hit, "ray {i}");
            assert_eq!(bvh.occluded(o, d, t_max, ex, u32::MAX), hit, "ray {i}");
        }
        hits
    }

    #[test]
    fn flat_and_bvh_agree_boxes() {
        let mut prims = Vec::new();
        push_box(
            &mut prims,
            DVec3::ZERO,
            DVec3::splat(10.0),
            1,
            true,
            DMat3::IDENTITY,
            DVec3::ZERO,
        );
        let mut rng = Rng(0x1234_5678);
        for _ in 0..20 {
            let c = dvec3(
                rng.range(1.0, 9.0),
                rng.range(1.0, 9.0),
                rng.range(1.0, 9.0),
            );
            let h = dvec3(
                rng.range(0.2, 1.0),
                rng.range(0.2, 1.0),
                rng.range(0.2, 1.0),
            );
            push_box(&mut prims, c - h, c + h, 1, false, rotation(), DVec3::ZERO);
        }
        assert_eq!(prims.len(), 126);
        let hits = compare_backends(&prims, 100_000, 42, 0.0, 10.0);
        // Rays with infinite t_max inside a closed box always hit (unless excluded wall).
        assert!(hits > 70_000, "hits = {hits}");
    }

    #[test]
    fn flat_and_bvh_agree_triangles() {
        let mut rng = Rng(99);
        let prims: Vec<Primitive> = (0..2000)
            .map(|i| {
                let a = dvec3(rng.f(), rng.f(), rng.f());
                let b = a + rng.dir() * 0.05;
                let c = a + rng.dir() * 0.05;
                Primitive {
                    shape: PrimShape::Triangle { a, b, c },
                    id: i,
                }
            })
            .collect();
        let hits = compare_backends(&prims, 100_000, 7, 0.0, 1.0);
        assert!(hits > 10_000, "hits = {hits}");
    }

    #[test]
    fn seams_never_leak() {
        let mut rng = Rng(5);
        // Axis-aligned and rotated pairs of coplanar quads sharing an edge.
        for (rot, shift) in [
            (DMat3::IDENTITY, DVec3::ZERO),
            (rotation(), dvec3(3.3, -1.7, 2.9)),
        ] {
            let (u, v) = (rot * dvec3(1.0, 0.0, 0.0), rot * dvec3(0.0, 1.0, 0.0));
            let o = shift;
            let prims = vec![quad(o, u, v, 0), quad(o + u, u * 0.7, v, 1)];
            for acc in both(&prims) {
                for _ in 0..10_000 {
                    let target = o + u + v * rng.f();
                    let mut d = rng.dir();
                    if d.dot(u.cross(v)).abs() < 0.05 {
                        d = u.cross(v);
                    }
                    let origin = target + d * rng.range(0.1, 5.0);
                    let h = acc.closest_hit(
                        origin.as_vec3a(),
                        (target - origin).as_vec3a(),
                        f32::INFINITY,
                        u32::MAX,
                    );
                    let h = h.expect("ray through the seam leaked");
                    assert!((h.t - 1.0).abs() < 1e-4);
                }
            }
        }
    }

    /// Shadow rays between the floor and the back wall of a tiled, rotated, shifted box.
    /// Returns the fraction reported occluded; `fixed` uses `offset_point_fixed`.
    fn acne_fraction(acc: &Accel, prims: &[Primitive], scale: f64, fixed: Option<f32>) -> f64 {
        const K: usize = 8;
        let rot = rotation();
        let shift = dvec3(0.31, 0.47, 0.23) * scale;
        let to_world = |x: DVec3| rot * (x * scale) + shift;
        // Face order in push_box: axis 0 min, max, axis 1 min (floor, y = 0), max, axis 2 ...
        let floor = 2 * K * K..3 * K * K;
        let back = 5 * K * K..6 * K * K; // z = 1
        let locate = |range: std::ops::Range<usize>, p: DVec3| -> (u32, DVec3) {
            for pr in &prims[range] {
                if let PrimShape::Quad { origin, u, v } = pr.shape {
                    let n = u.cross(v);
                    let w = p - origin;
                    let s = w.dot(v.cross(n)) / n.length_squared();
                    let t = w.dot(n.cross(u)) / n.length_squared();
                    if (-1e-12..=1.0 + 1e-12).contains(&s) && (-1e-12..=1.0 + 1e-12).contains(&t) {
                        return (pr.id, n.normalize());
                    }
                }
            }
            panic!("point not on face");
        };
        let mut rng = Rng(2024);
        let n_pairs = 20_000;
        let mut blocked = 0;
        for i in 0..n_pairs {
            // Near-edge distances are log-uniform in [1e-5, 1e-4] of the box size.
            let near = |rng: &mut Rng| 1e-5 * 10f64.powf(rng.f());
            let pz = if i % 2 == 0 {
                1.0 - near(&mut rng)
            } else {
                rng.range(0.0, 1.0)
            };
            let qy = if i % 3 == 0 {
                near(&mut rng)
            } else {
                rng.range(0.0, 1.0)
            };
            let p = to_world(dvec3(rng.f(), 0.0, pz));
            let q = to_world(dvec3(rng.f(), qy, 1.0));
            let (id_p, n_p) = locate(floor.clone(), p);
            let (id_q, n_q) = locate(back.clone(), q);
            let occ = match fixed {
                None => acc.occluded_between(p, n_p, id_p, q, n_q, id_q),
                Some(eps) => {
                    let a = offset_point_fixed(p, n_p, q - p, eps);
                    let b = offset_point_fixed(q, n_q, p - q, eps);
                    let d = b - a;
                    acc.occluded(a, d.normalize(), d.length(), id_p, id_q)
                }
            };
            blocked += occ as usize;
        }
        blocked as f64 / n_pairs as f64
    }

    #[test]
    fn offset_is_scale_robust_and_fixed_eps_acnes() {
        for scale in [1.0, 1e3, 1e5] {
            let mut prims = Vec::new();
            push_box(
                &mut prims,
                DVec3::ZERO,
                DVec3::splat(scale),
                8,
                true,
                rotation(),
                dvec3(0.31, 0.47, 0.23) * scale,
            );
            for acc in both(&prims) {
                let f = acne_fraction(&acc, &prims, scale, None);
                assert_eq!(f, 0.0, "scale {scale} backend {}: {f}", acc.backend());
                if scale == 1e5 {
                    let f = acne_fraction(&acc, &prims, scale, Some(1e-7));
                    eprintln!("fixed eps acne at 1e5 ({}): {f}", acc.backend());
                    assert!(f > 0.0, "fixed epsilon should show acne");
                }
            }
        }
    }

    #[test]
    fn offset_point_magnitude() {
        // Scale 1: 32 ulps of 1.0 = 2^-18 along +z.
        let p = offset_point(DVec3::ZERO, DVec3::Z, DVec3::Z);
        assert_eq!(p, vec3a(0.0, 0.0, 2f32.powi(-18)));
        // Flipped side.
        let p = offset_point(DVec3::ZERO, DVec3::Z * 5.0, -DVec3::ONE);
        assert_eq!(p, vec3a(0.0, 0.0, -2f32.powi(-18)));
        // At 1e5 the offset is 32 ulps of 1e5 = 32 · 2^-7 = 0.25.
        let p = offset_point(dvec3(1e5, 0.0, 0.0), DVec3::Y, DVec3::Y);
        assert_eq!(p, vec3a(1e5, 0.25, 0.0));
        let p = offset_point_fixed(dvec3(1.0, 2.0, 3.0), DVec3::X, DVec3::X, 0.5);
        assert_eq!(p, vec3a(1.5, 2.0, 3.0));
    }
}
