//! Seeded random streams and the warps the tracers and form factors use.
//!
//! The generator is `rand_pcg`'s [`Pcg32`] (pcg_setseq_64_xsh_rr_32, O'Neill
//! 2014: 64-bit LCG state, XSH-RR output), whose stream the rand project
//! keeps value-stable across versions; [`RandomStream`] adds the few things
//! the tool needs on top of it — a stream per item and the float and
//! integer conversions — and those are ours because every result depends on
//! their exact bits (rand's own `f64` conversion takes different bits).
//! Every stream is derived from the run's master seed plus the item's own
//! indices ([`RandomStream::for_item`]), so results do not depend on the
//! thread count or on scheduling.
//!
//! Warps: one per distribution — uniform on a parallelogram or triangle
//! ([`sample_uniform_polygon`]), cosine-weighted and uniform on the
//! hemisphere — each with its density.

use glam::DVec3;
use rand_pcg::rand_core::Rng;
use std::f64::consts::PI;

pub use rand_pcg::Pcg32;

/// SplitMix64 finaliser: a bijective 64-bit mix, used to hash indices into
/// stream selectors.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
    z ^ (z >> 31)
}

/// The tool's use of a random stream: one stream per item, and uniform
/// floats and integers from its 32-bit outputs. Implemented for [`Pcg32`],
/// whose `new(state, stream)` is the PCG reference's `pcg32_srandom_r`
/// (increment 2·stream + 1, state advanced once past `state + increment`).
pub trait RandomStream: Sized {
    /// The stream for one item (a pixel, a patch, a patch pair, a sample
    /// batch): seed and indices are hashed, so neighbouring items get
    /// unrelated streams.
    fn for_item(seed: u64, a: u64, b: u64) -> Self;

    /// Uniform in [0, 1) with 53 random bits (the first output gives the
    /// high 32 bits, the second the low 21).
    fn next_f64(&mut self) -> f64;

    /// Uniform in [0, 1) as f32 (24 bits).
    fn next_f32(&mut self) -> f32;

    /// Uniform in [0, 1) with 32 random bits (one output), as f64: the
    /// jitter within one of m strata, (i + u)/m, where 53 bits buy nothing
    /// and the second output costs a generator step.
    fn next_f64_32(&mut self) -> f64;

    /// Uniform integer in 0..n (Lemire's multiply-shift without the
    /// rejection step: a bias below n/2³², exact enough for shuffles).
    fn below(&mut self, n: u32) -> u32;
}

impl RandomStream for Pcg32 {
    fn for_item(seed: u64, a: u64, b: u64) -> Self {
        let h = mix64(seed ^ mix64(a.wrapping_add(0x9e3779b97f4a7c15) ^ mix64(b)));
        Pcg32::new(h, mix64(h ^ 0xda942042e4dd58b5))
    }

    fn next_f64(&mut self) -> f64 {
        let hi = (self.next_u32() as u64) << 21;
        let lo = (self.next_u32() >> 11) as u64;
        ((hi | lo) as f64) * (1.0 / (1u64 << 53) as f64)
    }

    fn next_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    fn next_f64_32(&mut self) -> f64 {
        self.next_u32() as f64 * (1.0 / (1u64 << 32) as f64)
    }

    fn below(&mut self, n: u32) -> u32 {
        ((self.next_u32() as u64 * n as u64) >> 32) as u32
    }
}

/// Uniform-by-area warp of the unit square onto a triangle's barycentric
/// parameters (s, t), s, t ≥ 0, s + t ≤ 1 (√u₁ folding): the point
/// a + s(b − a) + t(c − a) is uniform on the triangle abc, density 1/A.
pub fn sample_triangle_barycentric(u1: f64, u2: f64) -> (f64, f64) {
    let r = u1.sqrt();
    (r * (1.0 - u2), r * u2)
}

/// Uniform point on a planar patch spanned from `origin` by the edges `e1`
/// and `e2`: the parallelogram origin + u₁e1 + u₂e2, or, when `triangle`,
/// the triangle with [`sample_triangle_barycentric`]'s (s, t). Returns the
/// point and its parameters (s, t) on the shape; density 1/A per unit area.
pub fn sample_uniform_planar(
    origin: DVec3,
    e1: DVec3,
    e2: DVec3,
    triangle: bool,
    u1: f64,
    u2: f64,
) -> (DVec3, f64, f64) {
    let (s, t) = if triangle {
        sample_triangle_barycentric(u1, u2)
    } else {
        (u1, u2)
    };
    (origin + e1 * s + e2 * t, s, t)
}

/// Uniform point on a parallelogram (4 corners in order) or a triangle (3)
/// from (u₁, u₂) ∈ [0,1)²; density 1/A per unit area.
pub fn sample_uniform_polygon(corners: &[DVec3], u1: f64, u2: f64) -> DVec3 {
    PolygonSampler::new(corners).point(u1, u2)
}

/// [`sample_uniform_polygon`] with the corners' edges set up once, for the
/// many points of one patch (the shadow segments of a pair).
#[derive(Clone, Copy, Debug)]
pub struct PolygonSampler {
    origin: DVec3,
    e1: DVec3,
    e2: DVec3,
    triangle: bool,
}

impl PolygonSampler {
    /// The sampler of a parallelogram (4 corners in order) or a triangle (3).
    pub fn new(corners: &[DVec3]) -> Self {
        let c = corners;
        let far = if c.len() == 4 { c[3] } else { c[2] };
        PolygonSampler {
            origin: c[0],
            e1: c[1] - c[0],
            e2: far - c[0],
            triangle: c.len() == 3,
        }
    }

    /// The point of (u₁, u₂) ∈ [0,1)², as [`sample_uniform_planar`].
    #[inline]
    pub fn point(&self, u1: f64, u2: f64) -> DVec3 {
        let (s, t) = if self.triangle {
            sample_triangle_barycentric(u1, u2)
        } else {
            (u1, u2)
        };
        self.origin + self.e1 * s + self.e2 * t
    }

    /// [`PolygonSampler::point`] for `L` parameter pairs at once, as
    /// structure of arrays (`out[c][l]`, component c of point l), with the
    /// same arithmetic per point (the loops over l vectorise).
    #[inline]
    pub fn points<const L: usize>(&self, u1: &[f64; L], u2: &[f64; L], out: &mut [[f64; L]; 3]) {
        let (mut s, mut t) = (*u1, *u2);
        if self.triangle {
            for l in 0..L {
                (s[l], t[l]) = sample_triangle_barycentric(u1[l], u2[l]);
            }
        }
        let (o, e1, e2) = (
            self.origin.to_array(),
            self.e1.to_array(),
            self.e2.to_array(),
        );
        for c in 0..3 {
            for l in 0..L {
                out[c][l] = o[c] + e1[c] * s[l] + e2[c] * t[l];
            }
        }
    }
}

/// An orthonormal basis (t, b, n) around the unit vector n (Duff et al. 2017).
pub fn basis(n: DVec3) -> (DVec3, DVec3) {
    let sign = 1f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        DVec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// Cosine-weighted direction on the hemisphere around n (Malley's method);
/// pdf_solid_angle = cosθ/π.
pub fn sample_cosine_hemisphere(n: DVec3, u1: f64, u2: f64) -> DVec3 {
    let r = u1.sqrt();
    let phi = 2.0 * PI * u2;
    let (t, b) = basis(n);
    let z = (1.0 - u1).max(0.0).sqrt();
    t * (r * phi.cos()) + b * (r * phi.sin()) + n * z
}

/// Density of [`sample_cosine_hemisphere`] per unit solid angle.
pub fn pdf_cosine_hemisphere(cos_theta: f64) -> f64 {
    cos_theta.max(0.0) / PI
}

/// Uniform direction on the hemisphere around n; pdf_solid_angle = 1/(2π).
pub fn sample_uniform_hemisphere(n: DVec3, u1: f64, u2: f64) -> DVec3 {
    let z = u1;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * u2;
    let (t, b) = basis(n);
    t * (r * phi.cos()) + b * (r * phi.sin()) + n * z
}

/// Density of [`sample_uniform_hemisphere`] per unit solid angle.
pub fn pdf_uniform_hemisphere(cos_theta: f64) -> f64 {
    if cos_theta > 0.0 {
        1.0 / (2.0 * PI)
    } else {
        0.0
    }
}

/// Lane samplers: branch-free `f32` versions of the warps above, inlined
/// into the wavefront's structure-of-arrays loops (`trace::lanes`), where
/// they vectorise over 8 lanes. (sin 2πu, cos 2πu) for u ∈ [0, 1): the
/// angle is split into the nearest quarter turn k·π/2 and a remainder
/// a ∈ [−π/4, π/4], whose sine and cosine are Taylor polynomials of
/// degree 7 and 8 (truncation below (π/4)⁹/9! = 3.1e-7 and (π/4)¹⁰/10! =
/// 2.5e-8); the quarter turn swaps and negates them. No table, no branch.
#[inline(always)]
pub fn sincos_2pi_f32(u: f32) -> (f32, f32) {
    let q = (4.0 * u + 0.5).floor();
    let a = (4.0 * u - q) * std::f32::consts::FRAC_PI_2;
    let a2 = a * a;
    // sin a = a(1 − a²/6 + a⁴/120 − a⁶/5040), cos a = 1 − a²/2 + a⁴/24 − a⁶/720 + a⁸/40320 (Horner, FMA).
    let s = a * a2.mul_add(
        a2.mul_add(a2.mul_add(-1.0 / 5040.0, 1.0 / 120.0), -1.0 / 6.0),
        1.0,
    );
    let c = a2.mul_add(
        a2.mul_add(
            a2.mul_add(a2.mul_add(1.0 / 40320.0, -1.0 / 720.0), 1.0 / 24.0),
            -0.5,
        ),
        1.0,
    );
    // Quarter turn q (0..=4, 4 ≡ 0): (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s).
    // In floats, so that the lanes stay vectorised: odd = q mod 2, neg = ⌊q/2⌋ mod 2.
    let half = (0.5 * q).floor();
    let odd = q - 2.0 * half;
    let neg = half - 2.0 * (0.5 * half).floor();
    let (s1, c1) = if odd > 0.5 { (c, -s) } else { (s, c) };
    let sign = 1.0 - 2.0 * neg;
    (s1 * sign, c1 * sign)
}

/// [`basis`] in `f32`: the tangents (t, b) around the unit normal n.
#[inline(always)]
pub fn basis_f32(n: [f32; 3]) -> ([f32; 3], [f32; 3]) {
    let sign = 1f32.copysign(n[2]);
    let a = -1.0 / (sign + n[2]);
    let b = n[0] * n[1] * a;
    (
        [1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]],
        [b, sign + n[1] * n[1] * a, -n[1]],
    )
}

/// A direction around the unit normal n from its local polar form: sine
/// and cosine of the polar angle (sin θ = r, cos θ = z) and the azimuth
/// u ∈ [0, 1) → φ = 2πu; with r = √u₁, z = √(1 − u₁) it is
/// [`sample_cosine_hemisphere`], with z = u₁, r = √(1 − z²)
/// [`sample_uniform_hemisphere`]. Not renormalised: |d| = 1 to f32 rounding.
#[inline(always)]
pub fn hemisphere_dir_f32(n: [f32; 3], r: f32, z: f32, u: f32) -> [f32; 3] {
    let (s, c) = sincos_2pi_f32(u);
    let (t, b) = basis_f32(n);
    let (x, y) = (r * c, r * s);
    [
        t[0].mul_add(x, b[0].mul_add(y, n[0] * z)),
        t[1].mul_add(x, b[1].mul_add(y, n[1] * z)),
        t[2].mul_add(x, b[2].mul_add(y, n[2] * z)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_pcg::rand_core::Rng;

    #[test]
    fn polygon_sampler_lanes_give_its_points_to_the_bit() {
        let mut r = Pcg32::new(4, 4);
        for corners in [
            vec![
                DVec3::new(0.1, 0.2, 0.3),
                DVec3::new(1.3, 0.2, 0.1),
                DVec3::new(0.4, 2.0, 0.5),
            ],
            vec![
                DVec3::new(0.0, 0.0, 1.0),
                DVec3::new(0.5, 0.0, 1.0),
                DVec3::new(0.5, 0.7, 1.2),
                DVec3::new(0.0, 0.7, 1.2),
            ],
        ] {
            let s = PolygonSampler::new(&corners);
            let u: [[f64; 8]; 2] = [(); 2].map(|_| [(); 8].map(|_| r.next_f64_32()));
            let mut out = [[0.0; 8]; 3];
            s.points(&u[0], &u[1], &mut out);
            for l in 0..8 {
                let p = s.point(u[0][l], u[1][l]);
                assert_eq!([out[0][l], out[1][l], out[2][l]], p.to_array());
                assert_eq!(p, sample_uniform_polygon(&corners, u[0][l], u[1][l]));
            }
        }
    }

    #[test]
    fn pcg32_matches_the_reference_stream() {
        // pcg32-global demo: seed 42, stream 54 gives 0xa15c02b7 0x7b47f409 …
        let mut r = Pcg32::new(42, 54);
        let got: Vec<u32> = (0..3).map(|_| r.next_u32()).collect();
        assert_eq!(got, vec![0xa15c02b7, 0x7b47f409, 0xba1d3330]);
    }

    /// Today's streams, recorded from the generator as it stood before
    /// rand_pcg replaced it (commit 89621c0): every result of the tool
    /// depends on these bits, so a change of generator or of a helper must
    /// leave them exactly as they are.
    #[test]
    fn streams_match_the_recorded_reference_values() {
        type Case = (u64, u64, u64, [u32; 4], [u64; 2], u32, u32);
        let cases: [Case; 5] = [
            (
                0,
                0,
                0,
                [0xb45cb52e, 0x536e54ed, 0x7035fdd4, 0x4062605d],
                [4604439720422441897, 4606009377263780070],
                0x3dfb92e0,
                536,
            ),
            (
                1,
                0,
                0x5eed,
                [0x635a4f9c, 0xa8916846, 0x0b41d86a, 0xd2710449],
                [4599758320432141096, 4604572697686863089],
                0x3f0a0f2c,
                450,
            ),
            (
                1,
                12345,
                7,
                [0xfcf8ea59, 0xd65a8e64, 0xa818b3ac, 0xb13f1cdb],
                [4598504091209304518, 4595672429775884728],
                0x3d852ce0,
                39,
            ),
            (
                42,
                3,
                0x9017,
                [0x02f8b6db, 0x69dc9f14, 0x2b2c8890, 0x8b23545a],
                [4606072552199412475, 4606696249893956174],
                0x3f37d1db,
                686,
            ),
            (
                0xdeadbeef,
                u64::MAX,
                1,
                [0x42347b57, 0xa007de7a, 0xa3a69fb1, 0x2180f3c1],
                [4592671128258650272, 4606490418332998391],
                0x3f510ed4,
                142,
            ),
        ];
        for (seed, a, b, u32s, f64s, f32bits, below) in cases {
            let mut r = Pcg32::for_item(seed, a, b);
            let got: Vec<u32> = (0..4).map(|_| r.next_u32()).collect();
            assert_eq!(got, u32s, "for_item({seed}, {a}, {b}) next_u32");
            let got: Vec<u64> = (0..2).map(|_| r.next_f64().to_bits()).collect();
            assert_eq!(got, f64s, "for_item({seed}, {a}, {b}) next_f64");
            assert_eq!(r.next_f32().to_bits(), f32bits, "next_f32");
            assert_eq!(r.below(1000), below, "below");
        }
        // A long run over many streams: 64 items × 1000 outputs, folded.
        let mut h = 0u64;
        for s in 0..64u64 {
            let mut r = Pcg32::for_item(7, s, s * 3);
            for _ in 0..1000 {
                h = h.rotate_left(5) ^ r.next_u32() as u64;
            }
        }
        assert_eq!(h, 0x4ce92d716acf256a);
    }

    /// χ² of observed counts against expected ones, and its upper-tail
    /// p-value (`dof` = cells − 1: the counts are multinomial with a fixed
    /// total).
    fn chi2_p(observed: &[usize], expected: &[f64]) -> (f64, f64) {
        let chi2: f64 = observed
            .iter()
            .zip(expected)
            .map(|(&o, &e)| (o as f64 - e).powi(2) / e)
            .sum();
        let dof = (observed.len() - 1) as f64;
        (chi2, crate::stats::dist::chi2_upper(dof, chi2))
    }

    /// Significance of the sample-versus-pdf χ² tests below. Each runs on a
    /// fixed stream, so it is deterministic; a correct warp would fail at
    /// this level for 1 seed in 10 000, and a wrong density (a missing √, a
    /// swapped parameter, a φ confined to half the circle) gives p < 1e-100
    /// at these sample counts.
    const CHI2_ALPHA: f64 = 1e-4;

    /// Bins directions on the hemisphere around `n` into `nu` bands of
    /// cos θ and `nphi` sectors of φ, with φ measured in a frame of our own
    /// (not the sampler's `basis`), and compares the counts with the
    /// probability of each cell under `pdf(cos θ)` per unit solid angle,
    /// integrated by the midpoint rule over dω = d(cos θ) dφ.
    fn hemisphere_chi2(
        n: DVec3,
        sample: fn(DVec3, f64, f64) -> DVec3,
        pdf: fn(f64) -> f64,
        seed: u64,
    ) -> (f64, f64) {
        let (nu, nphi, total) = (10, 8, 200_000);
        let t = n.cross(DVec3::new(0.6, 0.0, 0.8)).normalize();
        let b = n.cross(t);
        let mut rng = Pcg32::for_item(seed, 0, 0);
        let mut counts = vec![0usize; nu * nphi];
        for _ in 0..total {
            let d = sample(n, rng.next_f64(), rng.next_f64());
            assert!((d.length() - 1.0).abs() < 1e-12);
            let cos = d.dot(n);
            assert!(cos >= 0.0, "direction below the surface");
            let phi = d.dot(b).atan2(d.dot(t)).rem_euclid(2.0 * PI);
            let iu = ((cos * nu as f64) as usize).min(nu - 1);
            let ip = ((phi / (2.0 * PI) * nphi as f64) as usize).min(nphi - 1);
            counts[iu * nphi + ip] += 1;
        }
        let sub = 64;
        let expected: Vec<f64> = (0..nu * nphi)
            .map(|cell| {
                let iu = cell / nphi;
                let du = 1.0 / (nu * sub) as f64;
                let mass: f64 = (0..sub)
                    .map(|k| pdf((iu * sub + k) as f64 * du + 0.5 * du) * du)
                    .sum();
                total as f64 * mass * (2.0 * PI / nphi as f64)
            })
            .collect();
        let mass: f64 = expected.iter().sum::<f64>() / total as f64;
        // The pdf integrates to 1 over the hemisphere (midpoint rule: exact
        // for the cosine's linear pdf, to rounding for the uniform one).
        assert!((mass - 1.0).abs() < 1e-12, "pdf integrates to {mass}");
        chi2_p(&counts, &expected)
    }

    #[test]
    fn cosine_hemisphere_chi2_over_theta_and_phi_against_its_pdf() {
        let n = DVec3::new(0.3, -0.5, 0.8).normalize();
        let (chi2, p) = hemisphere_chi2(n, sample_cosine_hemisphere, pdf_cosine_hemisphere, 7);
        assert!(p > CHI2_ALPHA, "χ² = {chi2} (79 dof), p = {p}");
    }

    #[test]
    fn uniform_hemisphere_chi2_over_theta_and_phi_against_its_pdf() {
        let n = DVec3::new(-0.2, 0.9, 0.1).normalize();
        let (chi2, p) = hemisphere_chi2(n, sample_uniform_hemisphere, pdf_uniform_hemisphere, 9);
        assert!(p > CHI2_ALPHA, "χ² = {chi2} (79 dof), p = {p}");
    }

    /// Points from [`sample_uniform_planar`] on a skewed triangle and a
    /// parallelogram, binned in the shape's own parameters into cells of
    /// equal area (for the triangle, the m² sub-triangles of an m-fold
    /// grid), against cell area × the density 1/A.
    #[test]
    fn planar_warps_chi2_against_the_uniform_area_density() {
        let (o, e1, e2) = (
            DVec3::new(0.2, -1.0, 0.5),
            DVec3::new(2.0, 0.3, 0.0),
            DVec3::new(0.7, 1.1, 0.4),
        );
        let area_para = e1.cross(e2).length();
        let m = 6;
        let total = 120_000;
        for triangle in [true, false] {
            let mut rng = Pcg32::for_item(11, triangle as u64, 0);
            // m² cells either way: the triangle's m(m+1)/2 "up" and
            // m(m−1)/2 "down" sub-triangles, or the parallelogram's grid.
            let cells = m * m;
            let mut counts = vec![0usize; cells];
            for _ in 0..total {
                let (p, s, t) =
                    sample_uniform_planar(o, e1, e2, triangle, rng.next_f64(), rng.next_f64());
                // The point is where its parameters say (float bound).
                assert!((p - (o + e1 * s + e2 * t)).length() < 1e-12);
                assert!(s >= 0.0 && t >= 0.0 && (!triangle || s + t <= 1.0 + 1e-15));
                let (i, j) = (
                    ((s * m as f64) as usize).min(m - 1),
                    ((t * m as f64) as usize).min(m - 1),
                );
                let cell = if triangle {
                    // Row j holds 2(m − j) − 1 sub-triangles: "up" ones at
                    // even offsets, "down" ones (fs + ft ≥ 1) between them.
                    let (fs, ft) = (s * m as f64 - i as f64, t * m as f64 - j as f64);
                    let i = i.min(m - 1 - j);
                    let down = fs + ft >= 1.0 && i + j < m - 1;
                    (0..j).map(|r| 2 * (m - r) - 1).sum::<usize>() + 2 * i + down as usize
                } else {
                    j * m + i
                };
                counts[cell] += 1;
            }
            // Every cell is 1/m² of the shape; its probability is its area
            // times the density 1/A.
            let area = if triangle { 0.5 * area_para } else { area_para };
            let cell_area = area / cells as f64;
            let expected = vec![total as f64 * cell_area * (1.0 / area); cells];
            let (chi2, p) = chi2_p(&counts, &expected);
            assert!(p > CHI2_ALPHA, "triangle {triangle}: χ² = {chi2}, p = {p}");
        }
    }
    /// The lane sincos against f64's to 1e-6 (its polynomials truncate
    /// below 3.1e-7, and f32 rounding of a ≤ 1 adds about 1e-7) over a
    /// fine grid of u, and the lane cosine direction against the f64 warp
    /// to 2e-6 for a few normals (a wrong quarter turn or basis gives O(1)).
    #[test]
    fn lane_samplers_match_the_f64_warps() {
        for i in 0..=100_000 {
            let u = i as f32 / 100_000.0 * 0.999_999;
            let (s, c) = sincos_2pi_f32(u);
            let phi = 2.0 * PI * u as f64;
            assert!((s as f64 - phi.sin()).abs() < 1e-6, "sin at u = {u}: {s}");
            assert!((c as f64 - phi.cos()).abs() < 1e-6, "cos at u = {u}: {c}");
        }
        let normals = [
            DVec3::Z,
            -DVec3::Z,
            DVec3::X,
            DVec3::new(0.3, -0.5, 0.2).normalize(),
            DVec3::new(-0.1, 0.2, -0.9).normalize(),
        ];
        for n in normals {
            for (u1, u2) in [(0.1, 0.2), (0.5, 0.77), (0.93, 0.4), (0.01, 0.99)] {
                let want = sample_cosine_hemisphere(n, u1, u2);
                let nf = [n.x as f32, n.y as f32, n.z as f32];
                let (r, z) = ((u1 as f32).sqrt(), (1.0 - u1 as f32).sqrt());
                let got = hemisphere_dir_f32(nf, r, z, u2 as f32);
                let got = DVec3::new(got[0] as f64, got[1] as f64, got[2] as f64);
                assert!(
                    (got - want).length() < 2e-6,
                    "n {n} u ({u1}, {u2}): {got} vs {want}"
                );
            }
        }
    }
}
