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

//!
//! The module is in two parts: [`shaft`] proves a pair clear of an
//! occluder, blocked by it or partly visible (the candidates, the exact
//! shaft tests, the tiles); [`segments`] samples the partly visible pairs
//! (stratified segments, spherical triangles, adaptive and split samples,
//! the shadow tests over lanes). This file holds what both use: the
//! settings and the occluders with their segment test.

pub mod segments;
pub mod shaft;

pub use segments::{
    adaptive_segments, sample_fraction, sample_fraction_halves, visible_fraction, SampledFraction,
    SphericalTriangle,
};
pub use shaft::{candidates, classify, shaft_test, ShaftClass, TileShafts};

use super::form_factor::Polygon;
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

/// The occluder with this index.
pub fn occluder(occ: &[Occluder], s: u32) -> &Occluder {
    &occ[s as usize]
}
