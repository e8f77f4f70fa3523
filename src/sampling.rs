//! Seeded random streams and the warps the tracers and form factors use.
//!
//! One named generator, PCG32 (O'Neill 2014, XSH-RR output, 64-bit LCG
//! state), defined here and nowhere else (STYLE B7): its stream is fixed by
//! this file, not by a crate version. Every stream is derived from the run's
//! master seed plus the item's own indices ([`Pcg32::for_item`]), so results
//! do not depend on the thread count or on scheduling.

use glam::DVec3;
use std::f64::consts::PI;

/// PCG32 random number generator (pcg_setseq_64_xsh_rr_32).
#[derive(Clone, Debug)]
pub struct Pcg32 {
    state: u64,
    inc: u64,
}

const PCG_MULT: u64 = 6364136223846793005;

/// SplitMix64 finaliser: a bijective 64-bit mix, used to hash indices into
/// stream selectors.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
    z ^ (z >> 31)
}

impl Pcg32 {
    /// Generator with an initial state and a stream selector.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut r = Pcg32 {
            state: 0,
            inc: (stream << 1) | 1,
        };
        r.next_u32();
        r.state = r.state.wrapping_add(seed);
        r.next_u32();
        r
    }

    /// The stream for one item (a pixel, a patch, a patch pair, a sample
    /// batch): seed and indices are hashed, so neighbouring items get
    /// unrelated streams.
    pub fn for_item(seed: u64, a: u64, b: u64) -> Self {
        let h = mix64(seed ^ mix64(a.wrapping_add(0x9e3779b97f4a7c15) ^ mix64(b)));
        Pcg32::new(h, mix64(h ^ 0xda942042e4dd58b5))
    }

    /// Next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        let hi = (self.next_u32() as u64) << 21;
        let lo = (self.next_u32() >> 11) as u64;
        ((hi | lo) as f64) * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [0, 1) as f32 (24 bits).
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    /// Uniform integer in 0..n (Lemire's method without the rejection loop
    /// bias correction for n far below 2³²; exact enough for shuffles).
    pub fn below(&mut self, n: u32) -> u32 {
        ((self.next_u32() as u64 * n as u64) >> 32) as u32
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

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn cosine_hemisphere_chi2_against_its_pdf() {
        // Bin cos θ into 10 equal bins; expected fraction of bin [a,b) is
        // b² − a² (CDF of cos θ under pdf cosθ/π is cos²θ). 100k samples,
        // χ² with 9 dof: the 0.1% critical value is 27.9.
        let n = DVec3::new(0.3, -0.5, 0.8).normalize();
        let mut rng = Pcg32::new(7, 1);
        let mut bins = [0usize; 10];
        let total = 100_000;
        for _ in 0..total {
            let d = sample_cosine_hemisphere(n, rng.next_f64(), rng.next_f64());
            assert!((d.length() - 1.0).abs() < 1e-12);
            let c = d.dot(n);
            bins[((c * 10.0) as usize).min(9)] += 1;
        }
        let chi2: f64 = (0..10)
            .map(|k| {
                let (a, b) = (k as f64 / 10.0, (k + 1) as f64 / 10.0);
                let e = total as f64 * (b * b - a * a);
                (bins[k] as f64 - e).powi(2) / e
            })
            .sum();
        assert!(chi2 < 27.9, "chi2 = {chi2}, bins {bins:?}");
    }

    #[test]
    fn uniform_hemisphere_chi2_against_its_pdf() {
        // cos θ is uniform on [0,1) under pdf 1/(2π): 10 bins of 10%.
        let n = DVec3::Z;
        let mut rng = Pcg32::new(9, 3);
        let mut bins = [0usize; 10];
        let total = 100_000;
        for _ in 0..total {
            let d = sample_uniform_hemisphere(n, rng.next_f64(), rng.next_f64());
            bins[((d.z * 10.0) as usize).min(9)] += 1;
        }
        let e = total as f64 / 10.0;
        let chi2: f64 = bins.iter().map(|&b| (b as f64 - e).powi(2) / e).sum();
        assert!(chi2 < 27.9, "chi2 = {chi2}");
    }
}
