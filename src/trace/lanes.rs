//! Shading over lanes: the diffuse, smooth-plastic and GGX rough-conductor
//! vertices of a wavefront batch ([`super::wavefront`]) scatter in
//! structure-of-arrays `f32` loops that the compiler vectorises 8 lanes
//! wide (AVX2), its mirror and glass vertices in a loop of `f64` lanes
//! (the delta pass, below), the rest of the batch (Beckmann or
//! non-visible-normal rough conductors, vertices of those, of plastic or
//! of a mirror seen from behind) through the scalar `f64` steps of
//! [`Tracer::trace_path`].
//!
//! At a diffuse vertex (ρ/π, no BSDF) or a plastic one seen from its front
//! ([`LaneBsdf::of`]), with area lights only, one light sample per vertex
//! chosen ∝ power, and no environment ([`LaneLights::new`] says when), one
//! pass over the lanes computes, for every lane at once:
//! - the next-event sample: the point y = o + s·e₁ + t·e₂ on the chosen
//!   light, uniform by area (the triangle's √u fold), the cosines cos θₓ,
//!   cos θ_y, the solid-angle pdf p_L = pdf_A·r²/cos θ_y and the power
//!   heuristic w = p_L²/(p_L² + p_B²) against the cosine pdf
//!   p_B = cos θₓ/π, so that the contribution is ρ·Le·g with
//!   g = (cos θₓ/π)·w/p_L (0 where the sample cannot count);
//! - the scattered direction: Malley's cosine warp (or the uniform
//!   hemisphere) with [`crate::sampling::sincos_2pi_f32`] and the Duff et
//!   al. basis, its cosine (the pdf cos θ/π);
//! - for plastic (docs/bsdf.md (B18)–(B20)), whose diffuse lobe is
//!   f·cos = ρ'(1 − Fi)(1 − Fo)/η² · cos θo/π, sampled with probability
//!   1 − P_spec: the BSDF pdf in the MIS weight is (1 − P_spec) cos θₓ/π
//!   and the coating's transmissions 1 − F(cos θₓ) toward the light and
//!   1 − F(cos θo) along the direction ([`fresnel_dielectric_f32`]); the
//!   factor ρ'(1 − Fi)/η², P_spec and the lobe's choice are f64 and
//!   scalar, at [`LaneShading::push`], and a lane that chose the specular
//!   lobe takes the mirror ray (weight s·Fi/P_spec) instead of the
//!   kernel's direction. At a diffuse vertex η = 1 and P_spec = 0, so the
//!   factors are exactly 1 and its results those of the diffuse kernel
//!   bit for bit.
//! - for the GGX rough conductor (docs/bsdf.md (B13)–(B16)), in a pass of
//!   its own so that its arithmetic runs on rough lanes only
//!   ([`LaneShading::rough`]): toward the light sample, in the shading
//!   frame, the half vector h, f·cos = s·F(wi·h)·D(h)·G₁(wi, h)·G₁(wo, h)
//!   /(4 cos θi) and the MIS weight against the visible-normal pdf
//!   D(h)·G₁(wi, h)/(4 cos θi); the direction from a visible normal m
//!   (Heitz 2018 with the lanes' sine and cosine), its weight
//!   s·F(wi·m)·G₁(wo, m) and pdf — the `f32` forms of
//!   [`crate::bsdf::microfacet`] and [`fresnel_conductor_f32`], tested
//!   against [`RoughConductor`]'s f64 methods lane by lane.
//!
//! The same pass builds both rays in `f64` lanes, with the arithmetic of
//! the scalar tracer (so the same bits): the offset origin
//! ([`crate::accel::offset_point`] from the vertex's f64 position), the
//! shadow ray to the light point offset back towards the vertex (as
//! [`crate::accel::between_ray`]; the light point is widened from f32, an
//! error of an f32 ulp of the scene's extent, below the offsets' 32 ulps)
//! and each ray's parallel-ray threshold ([`crate::accel::par_eps`]).
//!
//! What stays `f64` and scalar, per lane, after that pass: the light's
//! choice from the power CDF (a gather), Russian roulette
//! ([`Tracer::roulette`], with its planted faults), the throughput β and
//! the contribution ρ·Le·g (per-pixel sums stay f64 power sums), and
//! the emission an arriving ray finds with its MIS weight (scalar
//! `path_arrive`). The f32 rounding changes each sample's value by a
//! relative 1e-6 or so (up to 2e-4 at a rough lane, where GGX's D is
//! steep), not its expectation beyond that: the equivalence with the
//! scalar integrator is a statistical test (tests/trace.rs), and the rough
//! kernel is also compared with the f64 BSDF lane by lane (`lanes/tests.rs`).
//!
//! Random numbers: every path keeps its own stream (seed, pixel, sample);
//! a lane vertex draws, in this order, the light choice and its point
//! (three `f32`) when it samples lights, plastic's lobe (one `f32`), the
//! direction (two `f32`; the rough conductor's visible normal), then the
//! roulette's `f64` — so images do not depend on the batch or the thread
//! count.
//!
//! The delta pass ([`LaneShading::delta`]): a smooth conductor seen from
//! its front or glass from either side has no light sample (its BSDF is a
//! delta) and one direction, computed for every lane at once in `f64`
//! without branches ([`LaneShading::kernel_delta`]): cos θi = n·wi (the
//! scalar step's local wi.z, to the bit), glass's Fresnel R, cos θt and
//! η_ti ([`fresnel_dielectric`], docs/bsdf.md (B3)), the lobe u < R (a
//! mirror always reflects), the mirror direction or the refracted one in
//! the world (B5), and the ray's origin offset to the side it leaves by.
//! The weights are the scalar step's: the mirror's s·F(cos θi) (B4), glass's
//! s_r, or s_t·η_ti² on refraction (B21). A glass lane draws its lobe's
//! number (one `f64`), then the roulette's. The kernel is compared with
//! [`Bsdf::sample`] lane by lane (`lanes/tests.rs`).

use super::wavefront::{Extensions, Lane, Shadows};
use super::{DirectStrategy, PathRay, PathState, PathStats, Tracer, VertexMaterial};
use crate::accel::{length_parts, offset_point_parts, par_eps_parts, unit_normal, LANES};
use crate::bsdf::fresnel::reflect;
use crate::bsdf::fresnel::{fresnel_conductor_f32, fresnel_dielectric, fresnel_dielectric_f32};
use crate::bsdf::microfacet::{
    ggx_d_f32, ggx_g1_f32, ggx_sample_visible_f32, normalize_f32, MicrofacetType,
};
use crate::bsdf::{Bsdf, Conductor, Dielectric, Frame, Plastic, RoughConductor};
use crate::radiance::Rgb;
use crate::sampling::{hemisphere_dir_f32, RandomStream};
use crate::scene::{Shape, SurfaceId};
use glam::DVec3;
use std::f32::consts::FRAC_1_PI;

/// One area light as the lanes read it.
#[derive(Clone, Copy, Debug)]
struct LaneLight {
    origin: [f32; 3],
    e1: [f32; 3],
    e2: [f32; 3],
    triangle: bool,
    /// Unit front normal.
    n: DVec3,
    /// The same through [`unit_normal`], for the shadow ray's offset.
    n_offset: DVec3,
    /// pdf per unit area with the choice: P(s)/A_s.
    pdf_area: f32,
    surface: u32,
    /// Emission (constant over the surface).
    le: Rgb,
}

/// The lights in lane form, or why the lanes do not apply.
#[derive(Clone, Debug)]
pub(super) struct LaneLights {
    lights: Vec<LaneLight>,
    /// Light sampling at every vertex (Mis, Light).
    sample_lights: bool,
    mis: bool,
    uniform: bool,
}

impl LaneLights {
    /// The lane form of the tracer's lights, when the lanes implement its
    /// estimator: area lights only (at least one), one sample per vertex
    /// chosen ∝ power, no environment. `None` sends every vertex to the
    /// scalar steps (bit-identical to [`Tracer::trace_path`]).
    pub(super) fn new(tracer: &Tracer) -> Option<LaneLights> {
        let cfg = &tracer.cfg;
        if tracer.lights.is_empty()
            || tracer.lights.has_point_lights()
            || cfg.all_lights
            || cfg.light_samples != 1
            || tracer.scene.environment.is_some()
        {
            return None;
        }
        let f = |v: DVec3| v.as_vec3().to_array();
        let lights = tracer
            .lights
            .area_lights()
            .map(|(id, shape, area, n, prob)| {
                let (origin, e1, e2, triangle) = match shape {
                    Shape::Quad { origin, u, v } => (origin, u, v, false),
                    Shape::Triangle {
                        vertices: [a, b, c],
                    } => (a, b - a, c - a, true),
                };
                #[allow(unused_mut)]
                let mut choice = prob;
                #[cfg(feature = "faults")]
                if cfg.fault == Some(super::Fault::LightChoiceNoPdf) {
                    choice = 1.0;
                }
                LaneLight {
                    origin: f(origin),
                    e1: f(e1),
                    e2: f(e2),
                    triangle,
                    n,
                    n_offset: unit_normal(n),
                    pdf_area: (choice / area) as f32,
                    surface: id.0,
                    le: tracer.scene.material_of(id).emission,
                }
            })
            .collect();
        Some(LaneLights {
            lights,
            sample_lights: matches!(cfg.strategy, DirectStrategy::Mis | DirectStrategy::Light),
            mis: cfg.strategy == DirectStrategy::Mis,
            uniform: cfg.strategy == DirectStrategy::UniformHemisphere,
        })
    }
}

/// [`LANES`] lanes of one `f32` quantity.
type L = [f32; LANES];

/// The kernel's inputs for one packet of [`LANES`] lanes (lane k of every
/// quantity at `[k]`): one lookup per packet, and the kernel's fixed-width
/// inner loop vectorises as the ray queries' do.
#[derive(Clone, Copy)]
struct PacketIn {
    /// The chosen light: origin, edges, unit normal.
    lo: [L; 3],
    le1: [L; 3],
    le2: [L; 3],
    ln: [L; 3],
    /// 1 on a triangle light, else 0 (masks are f32 so the kernel vectorises).
    tri: L,
    /// 1 where the light is the vertex's own surface (it cannot light itself).
    same: L,
    pdf_a: L,
    /// The vertex's BSDF over lanes: the coating's relative index η
    /// (plastic; 1 at a diffuse vertex, where 1 − F is exactly 1) and the
    /// probability 1 − P_spec that it samples its diffuse lobe (1 at a
    /// diffuse vertex), which scales its cosine pdf in the MIS weight.
    eta: L,
    pb: L,
    /// A rough-conductor lane's BSDF (written only in the rough pass's
    /// packets, [`LaneShading::rough`]): the GGX roughness α, the complex
    /// index η + ik per channel, the view wi in the shading frame and the
    /// frame's tangents t, b (its normal is the vertex's).
    alpha: L,
    ceta: [L; 3],
    ck: [L; 3],
    wi: [L; 3],
    ft: [L; 3],
    fb: [L; 3],
    /// The light point's and the direction's uniform numbers.
    ul: [L; 2],
    ud: [L; 2],
    /// A delta lane's scattering (written only in the delta pass's
    /// packets, [`LaneShading::delta`]), in `f64`: the view wi (world,
    /// unit, towards the previous vertex), the glass's relative index η
    /// (1 at a mirror lane) and its lobe's uniform number (−1 at a mirror
    /// lane, which always reflects).
    dwi: [[f64; LANES]; 3],
    deta: [f64; LANES],
    dlobe: [f64; LANES],
    /// The vertex (position, unit normal; the f32 kernel rounds them) and
    /// the light's offset normal, in `f64` for the rays' offset origins.
    pd: [[f64; LANES]; 3],
    nd: [[f64; LANES]; 3],
    lno: [[f64; LANES]; 3],
    /// The light whose geometry (lo, le1, le2, ln, tri, pdf_a) the lane
    /// holds (`u32::MAX`: none yet): rewritten only when the light
    /// changes, as the packets are reused pass after pass.
    light: [u32; LANES],
}

/// A fresh input packet: its padding lanes sample nothing (`same` = 1).
const EMPTY_IN: PacketIn = PacketIn {
    lo: [[0.0; LANES]; 3],
    le1: [[0.0; LANES]; 3],
    le2: [[0.0; LANES]; 3],
    ln: [[0.0; LANES]; 3],
    tri: [0.0; LANES],
    same: [1.0; LANES],
    pdf_a: [0.0; LANES],
    eta: [1.0; LANES],
    pb: [1.0; LANES],
    alpha: [1.0; LANES],
    ceta: [[0.0; LANES]; 3],
    ck: [[1.0; LANES]; 3],
    wi: [[0.0; LANES], [0.0; LANES], [1.0; LANES]],
    ft: [[0.0; LANES]; 3],
    fb: [[0.0; LANES]; 3],
    ul: [[0.0; LANES]; 2],
    ud: [[0.0; LANES]; 2],
    dwi: [[0.0; LANES]; 3],
    deta: [1.0; LANES],
    dlobe: [-1.0; LANES],
    pd: [[0.0; LANES]; 3],
    nd: [[0.0; LANES]; 3],
    lno: [[0.0; LANES]; 3],
    light: [u32::MAX; LANES],
};

/// The kernel's outputs for one packet.
#[derive(Clone, Copy)]
struct PacketOut {
    /// The vertex's front offset point, both rays' origin.
    o: [L; 3],
    /// The next-event factor g (0 where the sample cannot count) and the
    /// coating's transmission 1 − F(cos θₓ) toward the light (1 at a
    /// diffuse vertex).
    g: L,
    tl: L,
    /// The shadow ray: unit direction, length (the segment is empty where
    /// it is not > 0 and finite) and the plane test's threshold.
    sd: [L; 3],
    slen: L,
    seps: L,
    /// The scattered direction, its cosine and its threshold.
    dir: [L; 3],
    cos: L,
    /// The coating's transmission 1 − F(cos θo) along it (1 at a diffuse vertex).
    td: L,
    deps: L,
    /// A rough-conductor lane's Fresnel reflectance F(wi·h) per channel at
    /// the light sample's half vector h; its sampled direction's weight
    /// F(wi·m)·G₁(wo, m) per channel and pdf (0 where the sample failed).
    fr: [L; 3],
    rw: [L; 3],
    rpdf: L,
    /// A delta lane's direction in `f64` (its `f32` copy in `dir`, its
    /// origin in `o`, on the side it leaves by); 1 where it reflected, 0
    /// where it refracted; the lobe's probability (R or 1 − R) and the
    /// refraction's radiance factor η_ti² (1 where it reflected).
    ddir: [[f64; LANES]; 3],
    drefl: [f64; LANES],
    dpdf: [f64; LANES],
    dw: [f64; LANES],
}

const EMPTY_OUT: PacketOut = PacketOut {
    o: [[0.0; LANES]; 3],
    g: [0.0; LANES],
    tl: [0.0; LANES],
    sd: [[0.0; LANES]; 3],
    slen: [0.0; LANES],
    seps: [0.0; LANES],
    dir: [[0.0; LANES]; 3],
    cos: [0.0; LANES],
    td: [0.0; LANES],
    deps: [0.0; LANES],
    fr: [[0.0; LANES]; 3],
    rw: [[0.0; LANES]; 3],
    rpdf: [0.0; LANES],
    ddir: [[0.0; LANES]; 3],
    drefl: [0.0; LANES],
    dpdf: [0.0; LANES],
    dw: [0.0; LANES],
};

/// How a lane's vertex reflects (what [`LaneShading::push`] takes).
#[derive(Clone, Copy, Debug)]
pub(super) enum LaneBsdf<'a> {
    /// The diffuse reflector ρ/π.
    Diffuse(Rgb),
    /// Smooth plastic (docs/bsdf.md (B18)–(B20)) seen at cos θi > 0.
    Plastic { bsdf: &'a Plastic, cos_i: f64 },
    /// A GGX rough conductor sampled by visible normals (docs/bsdf.md
    /// (B14)–(B16)) seen at cos θi > 0: its shading frame and the view in it.
    /// (Its shading frame and the view in it are built at
    /// [`LaneShading::push`], as [`Tracer::path_vertex`] builds them.)
    Rough(&'a RoughConductor),
    /// A smooth conductor (docs/bsdf.md (B4), (B5)) seen at cos θi > 0.
    Mirror { bsdf: &'a Conductor, cos_i: f64 },
    /// Smooth glass (B3), (B5), (B21), seen from either side.
    Glass(&'a Dielectric),
}

impl<'a> LaneBsdf<'a> {
    /// The lane form of a vertex's scattering, or `None` where it takes
    /// the scalar steps: the diffuse reflector, plastic seen from its
    /// front (its diffuse lobe is cosine-sampled, so not under the uniform
    /// strategy, whose lanes sample the hemisphere uniformly) and the GGX
    /// rough conductor with visible-normal sampling seen from its front
    /// (it samples its own lobe under every strategy, as the scalar steps
    /// do). Rough lanes go to their own pass ([`LaneShading::rough`]).
    /// Mirrors (seen from their front) and glass go to the delta pass
    /// ([`LaneShading::push_delta`]). It reads the vertex's material and
    /// path state (`st`: cos θi = n·wi, the local wi.z of
    /// [`Tracer::path_vertex`]'s frame to the bit) and builds no frame.
    pub(super) fn of(
        m: VertexMaterial<'a>,
        st: &PathState,
        ll: &LaneLights,
    ) -> Option<LaneBsdf<'a>> {
        let bsdf = match m {
            VertexMaterial::Diffuse(rho) => return Some(LaneBsdf::Diffuse(*rho)),
            VertexMaterial::Bsdf(bsdf) => bsdf,
        };
        let cos_i = st.wi.dot(st.v.n);
        match bsdf {
            Bsdf::Plastic(bsdf) if cos_i > 0.0 && !ll.uniform => {
                Some(LaneBsdf::Plastic { bsdf, cos_i })
            }
            Bsdf::RoughConductor(bsdf)
                if cos_i > 0.0
                    && bsdf.distribution.kind == MicrofacetType::Ggx
                    && bsdf.distribution.sample_visible =>
            {
                Some(LaneBsdf::Rough(bsdf))
            }
            Bsdf::Conductor(bsdf) if cos_i > 0.0 => Some(LaneBsdf::Mirror { bsdf, cos_i }),
            Bsdf::Dielectric(bsdf) => Some(LaneBsdf::Glass(bsdf)),
            _ => None,
        }
    }
}

/// The scattered direction a lane takes after the kernel.
#[derive(Clone, Copy, Debug)]
enum Lobe {
    /// The kernel's direction, cosine (or uniform) about the normal.
    Diffuse,
    /// Plastic's diffuse lobe, chosen with probability `pd` = 1 − P_spec:
    /// the kernel's cosine direction, pdf pd·cos θo/π.
    PlasticDiffuse { pd: f32 },
    /// Plastic's specular lobe (probability `ps`, the reflectance Fi at
    /// wi): the mirror direction, its weight s·Fi/P_spec (B20).
    PlasticSpecular { ps: f32, fi: f32 },
    /// The rough conductor's visible-normal sample (the kernel's rough
    /// direction, weight s·F·G₁(wo, m), pdf D·G₁(wi, m)/(4 cos θi)).
    Rough,
    /// The smooth conductor's mirror direction, weight s·F(cos θi) (B4).
    Mirror,
    /// Glass: the mirror direction with probability R, weight s_r, else
    /// the refracted one, weight s_t·η_ti² (B21).
    Glass,
}

/// One queued lane: its path in the batch, the factor its next-event
/// sample and its direction carry (ρ, plastic's ρ'(1 − Fi)/η² of (B18),
/// or the rough conductor's specular reflectance s), its light's index
/// and its lobe.
#[derive(Clone, Copy, Debug)]
struct Item {
    path: u32,
    light: u32,
    pre: Rgb,
    lobe: Lobe,
}

/// Which kernel a pass runs: each BSDF family's arithmetic runs on its
/// own lanes only, 8 at a time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
enum Pass {
    /// Diffuse lanes: the light sample, the cosine (or uniform) lobe.
    #[default]
    Cosine,
    /// Plastic lanes: the same with the coating's Fresnel transmissions
    /// (kept apart so that diffuse lanes do not compute them: at a
    /// diffuse lane they are exactly 1).
    Coated,
    /// GGX rough-conductor lanes: the light sample, the visible normal.
    Rough,
    /// Mirror and glass lanes: no light sample (a delta BSDF gives it
    /// nothing), the reflected or refracted direction.
    Delta,
}

/// The packets of one pass, reused between bounces: lane i is lane
/// `i % LANES` of packet `i / LANES`.
#[derive(Default)]
pub(super) struct LaneShading {
    items: Vec<Item>,
    inputs: Vec<PacketIn>,
    outputs: Vec<PacketOut>,
    pass: Pass,
}

impl LaneShading {
    /// The pass for the diffuse lanes.
    pub(super) fn diffuse() -> Self {
        LaneShading::default()
    }

    /// The pass for the plastic lanes.
    pub(super) fn plastic() -> Self {
        LaneShading {
            pass: Pass::Coated,
            ..LaneShading::default()
        }
    }

    /// The pass for the rough-conductor lanes.
    pub(super) fn rough() -> Self {
        LaneShading {
            pass: Pass::Rough,
            ..LaneShading::default()
        }
    }

    /// The pass for the mirror and glass lanes.
    pub(super) fn delta() -> Self {
        LaneShading {
            pass: Pass::Delta,
            ..LaneShading::default()
        }
    }

    /// Forgets the last pass's lanes.
    pub(super) fn clear(&mut self) {
        self.items.clear();
    }

    /// Queues path `j` (its vertex reflecting as `bsdf`) for this pass
    /// and gathers its lane at once, while the path is in cache: the
    /// vertex, its random numbers (from its own stream), its light's
    /// geometry and, for plastic, the coating's Fresnel factor at wi and
    /// the lobe (docs/bsdf.md (B18)–(B20), as [`Plastic::sample`]).
    pub(super) fn push(
        &mut self,
        tracer: &Tracer,
        ll: &LaneLights,
        j: usize,
        bsdf: LaneBsdf<'_>,
        lane: &mut Lane,
    ) {
        let pass = self.pass;
        let (pk, k) = self.slot(lane);
        let (v, rng) = (&lane.st.v, &mut lane.rng);
        let mut li = 0;
        if ll.sample_lights {
            li = tracer.lights.choose(rng.next_f32() as f64);
            let l = &ll.lights[li];
            if pk.light[k] != li as u32 {
                pk.light[k] = li as u32;
                for c in 0..3 {
                    pk.lo[c][k] = l.origin[c];
                    pk.le1[c][k] = l.e1[c];
                    pk.le2[c][k] = l.e2[c];
                    pk.ln[c][k] = l.n[c] as f32;
                    pk.lno[c][k] = l.n_offset[c];
                }
                pk.tri[k] = if l.triangle { 1.0 } else { 0.0 };
                pk.pdf_a[k] = l.pdf_area;
            }
            // A planar surface cannot light itself.
            pk.same[k] = if l.surface == v.surface.0 { 1.0 } else { 0.0 };
            pk.ul[0][k] = rng.next_f32();
            pk.ul[1][k] = rng.next_f32();
        }
        let (pre, lobe) = match bsdf {
            LaneBsdf::Diffuse(rho) => {
                debug_assert_eq!(pass, Pass::Cosine, "a diffuse lane in another pass");
                (rho, Lobe::Diffuse)
            }
            LaneBsdf::Plastic { bsdf: p, cos_i } => {
                debug_assert_eq!(pass, Pass::Coated, "a plastic lane in another pass");
                // Fi, P_spec (B20) and ρ'(1 − Fi)/η² (B18) in f64.
                let fi = fresnel_dielectric(cos_i, p.eta).r;
                let ps = p.prob_specular(fi);
                let pre = p.effective_diffuse() * ((1.0 - fi) / (p.eta * p.eta));
                (pk.eta[k], pk.pb[k]) = (p.eta as f32, (1.0 - ps) as f32);
                let lobe = if (rng.next_f32() as f64) < ps {
                    Lobe::PlasticSpecular {
                        ps: ps as f32,
                        fi: fi as f32,
                    }
                } else {
                    Lobe::PlasticDiffuse {
                        pd: (1.0 - ps) as f32,
                    }
                };
                (pre, lobe)
            }
            LaneBsdf::Rough(r) => {
                debug_assert_eq!(pass, Pass::Rough, "a rough lane in another pass");
                let frame = Frame::from_normal(v.n);
                let wi = frame.to_local(lane.st.wi);
                let [wi, t, b] = [wi, frame.t, frame.b].map(|v| v.as_vec3().to_array());
                for c in 0..3 {
                    pk.ceta[c][k] = r.eta[c] as f32;
                    pk.ck[c][k] = r.k[c] as f32;
                    pk.wi[c][k] = wi[c];
                    pk.ft[c][k] = t[c];
                    pk.fb[c][k] = b[c];
                }
                pk.alpha[k] = r.distribution.alpha as f32;
                (r.specular_reflectance, Lobe::Rough)
            }
            LaneBsdf::Mirror { .. } | LaneBsdf::Glass(_) => {
                unreachable!("delta lanes go to LaneShading::push_delta")
            }
        };
        pk.ud[0][k] = rng.next_f32();
        pk.ud[1][k] = rng.next_f32();
        self.items.push(Item {
            path: j as u32,
            light: li as u32,
            pre,
            lobe,
        });
    }

    /// Queues path `j`, whose vertex is a mirror or glass (`bsdf`), for
    /// the delta pass: the vertex, the view wi, the glass's index and its
    /// lobe's uniform number (one f64 from the path's stream; −1 at a
    /// mirror, for which u < R always holds), and the factor its direction
    /// carries: the mirror's s·F(cos θi) (B4, in f64 here), glass's s_t.
    pub(super) fn push_delta(&mut self, j: usize, bsdf: LaneBsdf<'_>, lane: &mut Lane) {
        debug_assert_eq!(self.pass, Pass::Delta, "a delta lane in another pass");
        let (pre, lobe, eta, u) = match bsdf {
            LaneBsdf::Mirror { bsdf: c, cos_i } => (c.reflectance(cos_i), Lobe::Mirror, 1.0, -1.0),
            LaneBsdf::Glass(g) => (
                g.specular_transmittance,
                Lobe::Glass,
                g.eta,
                lane.rng.next_f64(),
            ),
            _ => unreachable!("only mirror and glass lanes are delta lanes"),
        };
        let (pk, k) = self.slot(lane);
        for c in 0..3 {
            pk.dwi[c][k] = lane.st.wi[c];
        }
        (pk.deta[k], pk.dlobe[k]) = (eta, u);
        self.items.push(Item {
            path: j as u32,
            light: 0,
            pre,
            lobe,
        });
    }

    /// The packet and lane of the next queued lane, with the vertex's
    /// position and normal (f64) written into it.
    #[inline(always)]
    fn slot(&mut self, lane: &Lane) -> (&mut PacketIn, usize) {
        let (q, k) = (self.items.len() / LANES, self.items.len() % LANES);
        // Grown, never cleared: every lane of a pass is written here, and
        // the padding lanes of its last packet (stale from an earlier pass,
        // or fresh) give results nobody reads.
        if q == self.inputs.len() {
            self.inputs.push(EMPTY_IN);
            self.outputs.push(EMPTY_OUT);
        }
        let pk = &mut self.inputs[q];
        let v = &lane.st.v;
        for c in 0..3 {
            pk.pd[c][k] = v.p[c];
            pk.nd[c][k] = v.n[c];
        }
        (pk, k)
    }

    /// Whether no lane is queued.
    pub(super) fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// One pass over the queued (and gathered) lanes: the f32 kernel, then
    /// each lane's next-event sample and estimate into `shadows` (its
    /// shadow ray as [`crate::accel::between_ray`] would build it) and its
    /// scattered ray into `ext`.
    /// Both leave from the vertex's front offset point: the light and the
    /// direction are on its front side, where [`offset_point`] gives the
    /// same point, so it is computed once.
    pub(super) fn shade(
        &mut self,
        tracer: &Tracer,
        ll: &LaneLights,
        lanes: &mut [Lane],
        stats: &mut PathStats,
        shadows: &mut Shadows,
        ext: &mut Extensions,
    ) {
        self.kernel(ll);
        if self.pass == Pass::Delta {
            return self.shade_delta(tracer, lanes, stats, ext);
        }
        for (i, it) in self.items.iter().enumerate() {
            let (out, k, j) = (&self.outputs[i / LANES], i % LANES, it.path as usize);
            let lane = &mut lanes[j];
            let surface = lane.st.v.surface.0;
            let o = lane3(&out.o, k);
            if ll.sample_lights {
                // f·cos/p_L·w = pre·(1 − F(cos θₓ))·g (the factor is 1
                // where diffuse), or s·F(wi·h)·g at a rough lane.
                let g = out.g[k] * out.tl[k];
                if g > 0.0 {
                    stats.rays += 1;
                    let light = &ll.lights[it.light as usize];
                    let len = out.slen[k];
                    let ray = (len > 0.0 && len.is_finite()).then(|| {
                        let d = lane3(&out.sd, k);
                        (o, d, len, out.seps[k], surface, light.surface)
                    });
                    let mut pre = it.pre;
                    if let Lobe::Rough = it.lobe {
                        pre *= rgb_lane(&out.fr, k);
                    }
                    shadows.push_prepared(ray, pre * light.le * g as f64);
                }
                shadows.end_estimate(j, lane.st.beta, lane.st.bin);
            }
            // Russian roulette and the depth cap, then β ← β·f·cos/pdf.
            if !tracer.roulette(lane.st.depth, &mut lane.st.beta, &mut lane.rng)
                || lane.st.depth >= tracer.cfg.max_depth
            {
                continue;
            }
            let cos = out.cos[k] as f64;
            let (weight, pdf) = match it.lobe {
                // No direction above the surface: the path ends (as
                // RoughConductor::sample's None).
                Lobe::Rough if out.rpdf[k] <= 0.0 => continue,
                Lobe::Rough => (it.pre * rgb_lane(&out.rw, k), out.rpdf[k] as f64),
                Lobe::PlasticSpecular { ps, fi } => {
                    // The mirror direction 2(wi·n)n − wi about the normal,
                    // weight s·Fi/P_spec (the surface's plastic, B20).
                    let Some(Bsdf::Plastic(p)) = tracer.scene.material_of(SurfaceId(surface)).bsdf
                    else {
                        unreachable!("a plastic lane's surface is plastic")
                    };
                    let (ps, fi) = (ps as f64, fi as f64);
                    lane.st.beta *= p.specular_reflectance * (fi / ps);
                    let (n, wi) = (lane.st.v.n, lane.st.wi);
                    let mut ray = PathRay::from_vertex(&lane.st.v, reflect(wi, n));
                    (ray.pdf, ray.delta) = (ps, true);
                    ext.push(j, ray, stats);
                    continue;
                }
                Lobe::PlasticDiffuse { pd } => (
                    it.pre * ((out.td[k] / pd) as f64),
                    pd as f64 * cos / std::f64::consts::PI,
                ),
                Lobe::Diffuse if ll.uniform => {
                    (it.pre * (2.0 * cos), 1.0 / (2.0 * std::f64::consts::PI))
                }
                Lobe::Diffuse => (
                    it.pre * cosine_weight(tracer, cos),
                    cos / std::f64::consts::PI,
                ),
                Lobe::Mirror | Lobe::Glass => unreachable!("delta lanes: shade_delta"),
            };
            lane.st.beta *= weight;
            let [dx, dy, dz] = lane3(&out.dir, k);
            let ray = PathRay {
                o: glam::Vec3A::from_array(o),
                d: glam::Vec3A::new(dx, dy, dz),
                dir: DVec3::new(dx as f64, dy as f64, dz as f64),
                exclude: surface,
                pdf,
                delta: false,
            };
            ext.push_prepared(j, ray, out.deps[k], stats);
        }
    }
    /// [`LaneShading::shade`] for the delta pass (after its kernel): per
    /// lane Russian roulette and the depth cap, then β times the lobe's
    /// weight — the mirror's s·F (B4), pdf 1; glass's s_r with
    /// probability R or s_t·η_ti² with 1 − R (B21) — and the ray, delta.
    fn shade_delta(
        &self,
        tracer: &Tracer,
        lanes: &mut [Lane],
        stats: &mut PathStats,
        ext: &mut Extensions,
    ) {
        for (i, it) in self.items.iter().enumerate() {
            let (out, k, j) = (&self.outputs[i / LANES], i % LANES, it.path as usize);
            let lane = &mut lanes[j];
            if !tracer.roulette(lane.st.depth, &mut lane.st.beta, &mut lane.rng)
                || lane.st.depth >= tracer.cfg.max_depth
            {
                continue;
            }
            let surface = lane.st.v.surface.0;
            let (weight, pdf) = match it.lobe {
                Lobe::Mirror => (it.pre, 1.0),
                _ if out.drefl[k] > 0.5 => {
                    let Some(Bsdf::Dielectric(g)) =
                        tracer.scene.material_of(SurfaceId(surface)).bsdf
                    else {
                        unreachable!("a glass lane's surface is glass")
                    };
                    (g.specular_reflectance, out.dpdf[k])
                }
                _ => (it.pre * out.dw[k], out.dpdf[k]),
            };
            lane.st.beta *= weight;
            let ray = PathRay {
                o: glam::Vec3A::from_array(lane3(&out.o, k)),
                d: lane3(&out.dir, k).into(),
                dir: DVec3::new(out.ddir[0][k], out.ddir[1][k], out.ddir[2][k]),
                exclude: surface,
                pdf,
                delta: true,
            };
            ext.push_prepared(j, ray, out.deps[k], stats);
        }
    }

    /// The f32 kernel over the packets (branch-free; each inner loop over
    /// [`LANES`] is one ymm instruction per operation).
    fn kernel(&mut self, ll: &LaneLights) {
        match self.pass {
            Pass::Rough => self.kernel_rough(ll),
            Pass::Delta => self.kernel_delta(),
            Pass::Coated => self.kernel_with::<true>(ll),
            Pass::Cosine => self.kernel_with::<false>(ll),
        }
    }

    /// [`LaneShading::kernel`] with the coating's Fresnel factors
    /// (`COATED`: the plastic pass) or without (the diffuse pass: they
    /// are 1, and the lanes' η and pb keep their padding values, 1).
    fn kernel_with<const COATED: bool>(&mut self, ll: &LaneLights) {
        let (mis, uniform) = (ll.mis, ll.uniform);
        let m = self.items.len().div_ceil(LANES);
        for (pk, out) in self.inputs[..m].iter().zip(&mut self.outputs[..m]) {
            let (p, [nx, ny, nz]) = (&f32_lanes(&pk.pd), &f32_lanes(&pk.nd));
            let [u1, u2] = &pk.ud;
            let (eta, pb) = (&pk.eta, &pk.pb);
            let (mut y, mut dir, mut g, mut cos) = (
                [[0.0; LANES]; 3],
                [[0.0; LANES]; 3],
                [0.0; LANES],
                [0.0; LANES],
            );
            let (mut tl, mut td) = ([0.0; LANES], [0.0; LANES]);
            for i in 0..LANES {
                let n = [nx[i], ny[i], nz[i]];
                let ls = light_sample(pk, i, [p[0][i], p[1][i], p[2][i]], n);
                // The BSDF's pdf p_B = (1 − P_spec) cos θₓ/π (pb = 1 where
                // diffuse), w = p_L²/(p_L² + p_B²); g carries cos θₓ/π.
                let p_l = ls.p_l;
                let p_b = ls.cos_x * FRAC_1_PI;
                let p_bsdf = pb[i] * p_b;
                let w = if mis {
                    p_l * p_l / p_l.mul_add(p_l, p_bsdf * p_bsdf)
                } else {
                    1.0
                };
                // The coating's transmission toward the light (B18).
                tl[i] = if COATED {
                    1.0 - fresnel_dielectric_f32(ls.cos_x, eta[i])
                } else {
                    1.0
                };
                g[i] = if ls.ok { p_b * w / p_l } else { 0.0 };
                (y[0][i], y[1][i], y[2][i]) = (ls.y[0], ls.y[1], ls.y[2]);
                // The scattered direction: cosine (r = √u₁, z = √(1−u₁)) or
                // uniform (z = u₁, r = √(1−z²)).
                let (r, z) = if uniform {
                    ((1.0 - u1[i] * u1[i]).max(0.0).sqrt(), u1[i])
                } else {
                    (u1[i].sqrt(), (1.0 - u1[i]).max(0.0).sqrt())
                };
                let o = hemisphere_dir_f32(n, r, z, u2[i]);
                let inv = 1.0 / o[0].mul_add(o[0], o[1].mul_add(o[1], o[2] * o[2])).sqrt();
                (dir[0][i], dir[1][i], dir[2][i]) = (o[0] * inv, o[1] * inv, o[2] * inv);
                cos[i] = z;
                td[i] = if COATED {
                    1.0 - fresnel_dielectric_f32(z, eta[i])
                } else {
                    1.0
                };
            }
            (out.g, out.dir, out.cos) = (g, dir, cos);
            (out.tl, out.td) = (tl, td);
            offsets(pk, &y, out);
        }
    }

    /// [`LaneShading::kernel`] for the rough pass: the GGX conductor
    /// f·cos = s·F(wi·h)·D(h)·G₁(wi, h)·G₁(wo, h)/(4 cos θi) (B14) toward
    /// the light sample, with the MIS weight against its visible-normal
    /// pdf D(h)·G₁(wi, h)/(4 cos θi) (B15; 0 where wi or wo sees the back
    /// of h), and the visible-normal sample m (B13), wo = 2(wi·m)m − wi,
    /// its weight F(wi·m)·G₁(wo, m) and pdf D(m)·G₁(wi, m)/(4 cos θi)
    /// (B16; GGX's G₁ is its own exact normaliser), all in the shading
    /// frame (t, b, n) of [`Frame`], as [`RoughConductor::eval`], `pdf`
    /// and `sample` compute them in f64.
    fn kernel_rough(&mut self, ll: &LaneLights) {
        let mis = ll.mis;
        let m = self.items.len().div_ceil(LANES);
        for (pk, out) in self.inputs[..m].iter().zip(&mut self.outputs[..m]) {
            let (p, [nx, ny, nz]) = (&f32_lanes(&pk.pd), &f32_lanes(&pk.nd));
            let [u1, u2] = &pk.ud;
            let (ft, fb, wis, alpha) = (&pk.ft, &pk.fb, &pk.wi, &pk.alpha);
            let (mut y, mut dir, mut g, mut cos) = (
                [[0.0; LANES]; 3],
                [[0.0; LANES]; 3],
                [0.0; LANES],
                [0.0; LANES],
            );
            let (mut fr, mut rw, mut rpdf) = ([[0.0; LANES]; 3], [[0.0; LANES]; 3], [0.0; LANES]);
            // (No array `map` in this loop: its closures are not inlined
            // there, and the loop would not vectorise.)
            for i in 0..LANES {
                let n = [nx[i], ny[i], nz[i]];
                let t = [ft[0][i], ft[1][i], ft[2][i]];
                let b = [fb[0][i], fb[1][i], fb[2][i]];
                let (wi, a) = ([wis[0][i], wis[1][i], wis[2][i]], alpha[i]);
                let quarter = 0.25 / wi[2];
                let ls = light_sample(pk, i, [p[0][i], p[1][i], p[2][i]], n);
                // Toward the light: wo in the frame, the half vector h.
                let e = [ls.d[0] * ls.inv_r, ls.d[1] * ls.inv_r, ls.d[2] * ls.inv_r];
                let wo = [dot3(t, e), dot3(b, e), ls.cos_x];
                let h = normalize_f32([wi[0] + wo[0], wi[1] + wo[1], wi[2] + wo[2]]);
                let (wih, woh) = (dot3(wi, h), dot3(wo, h));
                let (d_h, g1i) = (ggx_d_f32(h, a), ggx_g1_f32(wi, h, a));
                let value = d_h * g1i * ggx_g1_f32(wo, h, a) * quarter;
                let p_b = if (wih > 0.0) & (woh > 0.0) {
                    d_h * g1i * quarter
                } else {
                    0.0
                };
                let p_l = ls.p_l;
                let w = if mis {
                    p_l * p_l / p_l.mul_add(p_l, p_b * p_b)
                } else {
                    1.0
                };
                g[i] = if ls.ok { value * w / p_l } else { 0.0 };
                (y[0][i], y[1][i], y[2][i]) = (ls.y[0], ls.y[1], ls.y[2]);
                // The visible normal m and the mirror direction wo about it.
                let mm = ggx_sample_visible_f32(wi, a, [u1[i], u2[i]]);
                let wim = dot3(wi, mm);
                let wo = [
                    2.0 * wim * mm[0] - wi[0],
                    2.0 * wim * mm[1] - wi[1],
                    2.0 * wim * mm[2] - wi[2],
                ];
                let (d_m, g1m) = (ggx_d_f32(mm, a), ggx_g1_f32(wi, mm, a));
                let valid = (d_m * g1m > 0.0) & (wo[2] > 0.0) & (wim > 0.0);
                rpdf[i] = if valid { d_m * g1m * quarter } else { 0.0 };
                let g1o = if valid { ggx_g1_f32(wo, mm, a) } else { 0.0 };
                for c in 0..3 {
                    let (eta, k) = (pk.ceta[c][i], pk.ck[c][i]);
                    fr[c][i] = fresnel_conductor_f32(wih, eta, k);
                    rw[c][i] = fresnel_conductor_f32(wim, eta, k) * g1o;
                }
                // wo to the world: t·x + b·y + n·z.
                let o = normalize_f32([
                    t[0].mul_add(wo[0], b[0].mul_add(wo[1], n[0] * wo[2])),
                    t[1].mul_add(wo[0], b[1].mul_add(wo[1], n[1] * wo[2])),
                    t[2].mul_add(wo[0], b[2].mul_add(wo[1], n[2] * wo[2])),
                ]);
                (dir[0][i], dir[1][i], dir[2][i]) = (o[0], o[1], o[2]);
                cos[i] = wo[2];
            }
            (out.g, out.dir, out.cos) = (g, dir, cos);
            (out.tl, out.td) = ([1.0; LANES], [1.0; LANES]);
            (out.fr, out.rw, out.rpdf) = (fr, rw, rpdf);
            offsets(pk, &y, out);
        }
    }

    /// [`LaneShading::kernel`] for the delta pass, in `f64` (the
    /// directions of a delta BSDF need no `f32` shortcut, and the
    /// refraction near the critical angle keeps the scalar steps'
    /// precision): per lane cos θi = n·wi, glass's Fresnel R, cos θt and
    /// η_ti ([`fresnel_dielectric`], (B3); from inside, the index 1/η),
    /// the lobe u < R (always at a mirror lane, u = −1), the mirror
    /// direction 2(n·wi)n − wi or the refracted one
    /// −η_ti·wi + (η_ti cos θi + cos θt)·n (B5: [`crate::bsdf::fresnel::refract_z`]
    /// in the world), and the ray's origin offset to the side it leaves
    /// by ([`offset_point_parts`], as [`PathRay::from_vertex`]) with its
    /// threshold. Branch-free: both directions are computed and one kept.
    #[allow(clippy::needless_range_loop)] // i is the lane of every array
    fn kernel_delta(&mut self) {
        let m = self.items.len().div_ceil(LANES);
        for (pk, out) in self.inputs[..m].iter().zip(&mut self.outputs[..m]) {
            for i in 0..LANES {
                let p = DVec3::new(pk.pd[0][i], pk.pd[1][i], pk.pd[2][i]);
                let n = DVec3::new(pk.nd[0][i], pk.nd[1][i], pk.nd[2][i]);
                let wi = DVec3::new(pk.dwi[0][i], pk.dwi[1][i], pk.dwi[2][i]);
                let cos = n.dot(wi);
                let f = fresnel_dielectric(cos, pk.deta[i]);
                let refl = pk.dlobe[i] < f.r;
                let mirror = reflect(wi, n);
                let refracted = (f.eta_ti * cos + f.cos_t) * n - f.eta_ti * wi;
                let d = if refl { mirror } else { refracted };
                let o = offset_point_parts(p, unit_normal(n), d);
                let df = [d.x as f32, d.y as f32, d.z as f32];
                for c in 0..3 {
                    out.o[c][i] = o[c];
                    out.ddir[c][i] = d[c];
                    out.dir[c][i] = df[c];
                }
                out.drefl[i] = if refl { 1.0 } else { 0.0 };
                out.dpdf[i] = if refl { f.r } else { 1.0 - f.r };
                out.dw[i] = if refl { 1.0 } else { f.eta_ti * f.eta_ti };
                out.deps[i] = par_eps_parts(df);
            }
        }
    }
}

/// Lanes of `f64` rounded to `f32`.
#[inline(always)]
fn f32_lanes(a: &[[f64; LANES]; 3]) -> [L; 3] {
    a.map(|c| c.map(|x| x as f32))
}

/// a·b in `f32`.
#[inline(always)]
fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0].mul_add(b[0], a[1].mul_add(b[1], a[2] * b[2]))
}

/// Lane k of a 3-vector's lanes (written out: an array `map` closure here
/// is not always inlined).
#[inline(always)]
fn lane3(a: &[L; 3], k: usize) -> [f32; 3] {
    [a[0][k], a[1][k], a[2][k]]
}

/// Lane k of three channel lanes as a colour.
fn rgb_lane(a: &[L; 3], k: usize) -> Rgb {
    Rgb::new(a[0][k] as f64, a[1][k] as f64, a[2][k] as f64)
}

/// Lane i's next-event sample on its chosen light, from the vertex at p
/// with unit normal n.
struct LightSample {
    /// The point y = o + s·e₁ + t·e₂, uniform by area (the triangle's √u fold).
    y: [f32; 3],
    /// y − p and 1/|y − p|.
    d: [f32; 3],
    inv_r: f32,
    /// cos θₓ at the vertex, the solid-angle pdf p_L = pdf_A·r²/cos θ_y.
    cos_x: f32,
    p_l: f32,
    /// Whether the sample can count: both cosines positive and the light
    /// not the vertex's own surface.
    ok: bool,
}

/// The lanes' light sample ([`LightSample`]), branch-free.
#[inline(always)]
fn light_sample(pk: &PacketIn, i: usize, p: [f32; 3], n: [f32; 3]) -> LightSample {
    let ([ox, oy, oz], [ax, ay, az], [bx, by, bz]) = (&pk.lo, &pk.le1, &pk.le2);
    let [lx, ly, lz] = &pk.ln;
    let [ul1, ul2] = &pk.ul;
    let r = ul1[i].sqrt();
    let (s, t) = if pk.tri[i] > 0.5 {
        (r * (1.0 - ul2[i]), r * ul2[i])
    } else {
        (ul1[i], ul2[i])
    };
    let y = [
        ax[i].mul_add(s, bx[i].mul_add(t, ox[i])),
        ay[i].mul_add(s, by[i].mul_add(t, oy[i])),
        az[i].mul_add(s, bz[i].mul_add(t, oz[i])),
    ];
    let d = [y[0] - p[0], y[1] - p[1], y[2] - p[2]];
    let r2 = d[0].mul_add(d[0], d[1].mul_add(d[1], d[2] * d[2]));
    let inv_r = 1.0 / r2.sqrt();
    let cos_x = n[0].mul_add(d[0], n[1].mul_add(d[1], n[2] * d[2])) * inv_r;
    let cos_y = -lx[i].mul_add(d[0], ly[i].mul_add(d[1], lz[i] * d[2])) * inv_r;
    // `&`, not `&&`: no branch in the lanes.
    let ok = (cos_x > 0.0) & (cos_y > 0.0) & (pk.same[i] < 0.5);
    LightSample {
        y,
        d,
        inv_r,
        cos_x,
        p_l: pk.pdf_a[i] * r2 / cos_y,
        ok,
    }
}

/// The f64 part of the kernel, per lane as the scalar tracer computes it
/// (bit for bit): the vertex's front offset point o = offset_point(p, n, n)
/// (the light and the direction lie on its front side); the shadow ray
/// from o to the light point y offset towards the vertex, as
/// [`crate::accel::between_ray`] builds it; both rays' plane-test
/// thresholds ([`crate::accel::par_eps_parts`]).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // i is the lane of every array
fn offsets(pk: &PacketIn, y: &[L; 3], out: &mut PacketOut) {
    for i in 0..LANES {
        let p = DVec3::new(pk.pd[0][i], pk.pd[1][i], pk.pd[2][i]);
        let n = DVec3::new(pk.nd[0][i], pk.nd[1][i], pk.nd[2][i]);
        let o = offset_point_parts(p, unit_normal(n), n);
        let yd = DVec3::new(y[0][i] as f64, y[1][i] as f64, y[2][i] as f64);
        let ln = DVec3::new(pk.lno[0][i], pk.lno[1][i], pk.lno[2][i]);
        let q = offset_point_parts(yd, ln, p - yd);
        // segment_ray(o, q): the unit direction and the length.
        let d = [q[0] - o[0], q[1] - o[1], q[2] - o[2]];
        let len = length_parts(d);
        let sd = [d[0] / len, d[1] / len, d[2] / len];
        for c in 0..3 {
            out.o[c][i] = o[c];
            out.sd[c][i] = sd[c];
        }
        out.slen[i] = len;
        out.seps[i] = par_eps_parts(sd);
        out.deps[i] = par_eps_parts([out.dir[0][i], out.dir[1][i], out.dir[2][i]]);
    }
}

/// The cosine-sampled direction's throughput weight f·cos/(ρ·pdf): 1, or
/// a planted fault's (as in [`Tracer::sample_scatter`]).
fn cosine_weight(tracer: &Tracer, cos: f64) -> f64 {
    #[cfg(feature = "faults")]
    match tracer.cfg.fault {
        Some(super::Fault::WrongPdf) => return 2.0 * cos,
        Some(super::Fault::PdfMix(eps)) => return 1.0 - eps + eps * 2.0 * cos,
        _ => {}
    }
    let _ = (tracer, cos);
    1.0
}

#[cfg(test)]
mod tests;
