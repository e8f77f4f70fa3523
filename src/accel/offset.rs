//! The offset rule: where secondary rays start, and the segment between two offset
//! points as a ray.
//!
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

use super::OFFSET_ULPS;
use glam::{DVec3, Vec3A};

/// The shadow ray of [`super::Accel::occluded_between`]: (origin, unit direction, length) of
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
