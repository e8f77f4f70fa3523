//! Sampling the partly visible pairs of [`super`]'s module docs: the
//! kernel-weighted visible fraction V̄ by stratified shadow segments
//! (spherical triangles for near pairs, uniform point pairs for far ones),
//! its variance, the adaptive segments of a noise target and the two
//! independent halves whose difference tells the verdict T's noise; the
//! shadow tests run over lanes ([`SegmentLanes`]).

use super::Occluder;
use crate::operator::form_factor::{point_kernel, Polygon};
use crate::sampling::{Pcg32, PolygonSampler, RandomStream};
use glam::DVec3;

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
            batch.w[l] = point_kernel(d, na, nb);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operator::visibility::*;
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
