//! Shading over lanes: the diffuse and smooth-plastic vertices of a
//! wavefront batch ([`super::wavefront`]) scatter in structure-of-arrays
//! `f32` loops that the compiler vectorises 8 lanes wide (AVX2), the rest
//! of the batch through the scalar `f64` steps of [`Tracer::trace_path`].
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
//! relative 1e-6 or so, not its expectation beyond that: the equivalence
//! with the scalar integrator is a statistical test (tests/trace.rs).
//!
//! Random numbers: every path keeps its own stream (seed, pixel, sample);
//! a lane vertex draws, in this order, the light choice and its point
//! (three `f32`) when it samples lights, plastic's lobe (one `f32`), the
//! direction (two `f32`), then the roulette's `f64` — so images do not
//! depend on the batch or the thread count.

use super::wavefront::{Extensions, Lane, Shadows};
use super::{DirectStrategy, PathRay, PathStats, Scatter, Tracer};
use crate::accel::{length_parts, offset_point_parts, par_eps_parts, unit_normal, LANES};
use crate::bsdf::fresnel::{fresnel_dielectric, fresnel_dielectric_f32};
use crate::bsdf::{Bsdf, Plastic};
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
    /// Some surface is plastic: the kernel computes the coating's
    /// transmissions (otherwise they are 1 and the lanes' η and pb stay 1).
    coated: bool,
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
        let f = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32];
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
            coated: tracer
                .scene
                .materials
                .iter()
                .any(|m| matches!(m.bsdf, Some(Bsdf::Plastic(_)))),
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
    /// The light point's and the direction's uniform numbers.
    ul: [L; 2],
    ud: [L; 2],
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
    ul: [[0.0; LANES]; 2],
    ud: [[0.0; LANES]; 2],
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
};

/// How a lane's vertex reflects (what [`LaneShading::push`] takes).
#[derive(Clone, Copy, Debug)]
pub(super) enum LaneBsdf {
    /// The diffuse reflector ρ/π.
    Diffuse(Rgb),
    /// Smooth plastic (docs/bsdf.md (B18)–(B20)) seen at cos θi > 0.
    Plastic { bsdf: Plastic, cos_i: f64 },
}

impl LaneBsdf {
    /// The lane form of a vertex's scattering, or `None` where it takes
    /// the scalar steps: the diffuse reflector, and plastic seen from its
    /// front (its diffuse lobe is cosine-sampled, so not under the uniform
    /// strategy, whose lanes sample the hemisphere uniformly).
    pub(super) fn of(sc: &Scatter, ll: &LaneLights) -> Option<LaneBsdf> {
        match *sc {
            Scatter::Diffuse(rho) => Some(LaneBsdf::Diffuse(rho)),
            Scatter::Bsdf {
                bsdf: Bsdf::Plastic(bsdf),
                wi,
                ..
            } if wi.z > 0.0 && !ll.uniform => Some(LaneBsdf::Plastic { bsdf, cos_i: wi.z }),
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
}

/// One queued lane: its path in the batch, the factor its next-event
/// sample and its diffuse direction carry (ρ, or plastic's
/// ρ'(1 − Fi)/η² of (B18)), its light's index and its lobe.
#[derive(Clone, Copy, Debug)]
struct Item {
    path: u32,
    light: u32,
    pre: Rgb,
    lobe: Lobe,
}

/// The packets of one pass, reused between bounces: lane i is lane
/// `i % LANES` of packet `i / LANES`.
#[derive(Default)]
pub(super) struct LaneShading {
    items: Vec<Item>,
    inputs: Vec<PacketIn>,
    outputs: Vec<PacketOut>,
}

impl LaneShading {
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
        bsdf: LaneBsdf,
        lane: &mut Lane,
    ) {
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
        let rng = &mut lane.rng;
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
                if ll.coated {
                    (pk.eta[k], pk.pb[k]) = (1.0, 1.0);
                }
                (rho, Lobe::Diffuse)
            }
            LaneBsdf::Plastic { bsdf: p, cos_i } => {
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
        for (i, it) in self.items.iter().enumerate() {
            let (out, k, j) = (&self.outputs[i / LANES], i % LANES, it.path as usize);
            let lane = &mut lanes[j];
            let surface = lane.st.v.surface.0;
            let o = out.o.map(|a| a[k]);
            if ll.sample_lights {
                // f·cos/p_L·w = pre·(1 − F(cos θₓ))·g (the factor is 1 where diffuse).
                let g = out.g[k] * out.tl[k];
                if g > 0.0 {
                    stats.rays += 1;
                    let light = &ll.lights[it.light as usize];
                    let len = out.slen[k];
                    let ray = (len > 0.0 && len.is_finite()).then(|| {
                        let d = out.sd.map(|a| a[k]);
                        (o, d, len, out.seps[k], surface, light.surface)
                    });
                    shadows.push_prepared(ray, it.pre * light.le * g as f64);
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
                    let mut ray = PathRay::from_vertex(&lane.st.v, 2.0 * wi.dot(n) * n - wi);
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
            };
            lane.st.beta *= weight;
            let [dx, dy, dz] = out.dir.map(|a| a[k]);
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
    /// The f32 kernel over the packets (branch-free; each inner loop over
    /// [`LANES`] is one ymm instruction per operation).
    fn kernel(&mut self, ll: &LaneLights) {
        if ll.coated {
            self.kernel_with::<true>(ll)
        } else {
            self.kernel_with::<false>(ll)
        }
    }

    /// [`LaneShading::kernel`] with the coating's Fresnel factors
    /// (`COATED`) or without (every lane diffuse: they are 1).
    fn kernel_with<const COATED: bool>(&mut self, ll: &LaneLights) {
        let (mis, uniform) = (ll.mis, ll.uniform);
        let m = self.items.len().div_ceil(LANES);
        for (pk, out) in self.inputs[..m].iter().zip(&mut self.outputs[..m]) {
            let f32s = |a: &[[f64; LANES]; 3]| a.map(|c| c.map(|x| x as f32));
            let ([px, py, pz], [nx, ny, nz]) = (&f32s(&pk.pd), &f32s(&pk.nd));
            let [ox, oy, oz] = &pk.lo;
            let [ax, ay, az] = &pk.le1;
            let [bx, by, bz] = &pk.le2;
            let [lx, ly, lz] = &pk.ln;
            let [ul1, ul2] = &pk.ul;
            let [u1, u2] = &pk.ud;
            let (tri, same, pdf_a) = (&pk.tri, &pk.same, &pk.pdf_a);
            let (eta, pb) = (&pk.eta, &pk.pb);
            let (mut y, mut dir, mut g, mut cos) = (
                [[0.0; LANES]; 3],
                [[0.0; LANES]; 3],
                [0.0; LANES],
                [0.0; LANES],
            );
            let (mut tl, mut td) = ([0.0; LANES], [0.0; LANES]);
            for i in 0..LANES {
                // The light point, uniform by area.
                let r = ul1[i].sqrt();
                let (s, t) = if tri[i] > 0.5 {
                    (r * (1.0 - ul2[i]), r * ul2[i])
                } else {
                    (ul1[i], ul2[i])
                };
                let yl = [
                    ax[i].mul_add(s, bx[i].mul_add(t, ox[i])),
                    ay[i].mul_add(s, by[i].mul_add(t, oy[i])),
                    az[i].mul_add(s, bz[i].mul_add(t, oz[i])),
                ];
                let d = [yl[0] - px[i], yl[1] - py[i], yl[2] - pz[i]];
                let r2 = d[0].mul_add(d[0], d[1].mul_add(d[1], d[2] * d[2]));
                let inv_r = 1.0 / r2.sqrt();
                let cos_x = nx[i].mul_add(d[0], ny[i].mul_add(d[1], nz[i] * d[2])) * inv_r;
                let cos_y = -lx[i].mul_add(d[0], ly[i].mul_add(d[1], lz[i] * d[2])) * inv_r;
                // p_L = pdf_A r²/cos θ_y, the BSDF's pdf p_B = (1 − P_spec) cos θₓ/π
                // (pb = 1 where diffuse), w = p_L²/(p_L² + p_B²); g carries cos θₓ/π.
                let p_l = pdf_a[i] * r2 / cos_y;
                let p_b = cos_x * FRAC_1_PI;
                let p_bsdf = pb[i] * p_b;
                let w = if mis {
                    p_l * p_l / p_l.mul_add(p_l, p_bsdf * p_bsdf)
                } else {
                    1.0
                };
                // The coating's transmission toward the light (B18).
                tl[i] = if COATED {
                    1.0 - fresnel_dielectric_f32(cos_x, eta[i])
                } else {
                    1.0
                };
                // `&`, not `&&`: no branch in the lanes.
                let ok = (cos_x > 0.0) & (cos_y > 0.0) & (same[i] < 0.5);
                g[i] = if ok { p_b * w / p_l } else { 0.0 };
                (y[0][i], y[1][i], y[2][i]) = (yl[0], yl[1], yl[2]);
                // The scattered direction: cosine (r = √u₁, z = √(1−u₁)) or
                // uniform (z = u₁, r = √(1−z²)).
                let (r, z) = if uniform {
                    ((1.0 - u1[i] * u1[i]).max(0.0).sqrt(), u1[i])
                } else {
                    (u1[i].sqrt(), (1.0 - u1[i]).max(0.0).sqrt())
                };
                let o = hemisphere_dir_f32([nx[i], ny[i], nz[i]], r, z, u2[i]);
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
mod tests {
    use super::*;
    use crate::accel::{between_ray, offset_point, par_eps};
    use crate::sampling::Pcg32;

    /// The rays the lanes build equal the scalar tracer's bit for bit: the
    /// origin is `offset_point(p, n, n)`, the shadow ray is
    /// `between_ray(p, n, y, n_y)` and the thresholds are `par_eps` — on
    /// vertices from 10⁻³ to 10³ in size (the offset's ulp changes with
    /// the magnitude), normals that are not unit (the normalising branch),
    /// axis-aligned unit normals (the skipped one) and light points that
    /// are f32 (as the kernel's are), on the vertex's front side.
    #[test]
    #[allow(clippy::needless_range_loop)] // k is the lane of every array
    fn lane_rays_are_the_scalar_rays_bit_for_bit() {
        let mut rng = Pcg32::for_item(11, 2, 3);
        let mut u = || rng.next_f64() - 0.5;
        let mut checked = 0;
        for trial in 0..200 {
            let scale = 10f64.powi(trial % 7 - 3);
            let (mut pk, mut y, mut out) = (EMPTY_IN, [[0.0f32; LANES]; 3], EMPTY_OUT);
            let mut cases = Vec::new();
            for k in 0..LANES {
                let p = DVec3::new(u(), u(), u()) * 4.0 * scale;
                let n = if k % 3 == 0 {
                    DVec3::Y
                } else {
                    DVec3::new(u(), u(), u()) * 3.0
                };
                let n_y = DVec3::new(u(), u(), u()) * 2.0;
                // A light point on n's side, rounded to f32.
                let side = DVec3::new(u(), u(), u()) + unit_normal(n);
                let yv = (p + side * scale).as_vec3a();
                let dir = DVec3::new(u(), u(), u()).normalize_or_zero().as_vec3a();
                for c in 0..3 {
                    (pk.pd[c][k], pk.nd[c][k], pk.lno[c][k]) = (p[c], n[c], unit_normal(n_y)[c]);
                    y[c][k] = yv[c];
                    out.dir[c][k] = dir[c];
                }
                cases.push((p, n, yv.as_dvec3(), n_y, dir));
            }
            offsets(&pk, &y, &mut out);
            for (k, &(p, n, yv, n_y, dir)) in cases.iter().enumerate() {
                let o = out.o.map(|a| a[k]);
                assert_eq!(o, offset_point(p, n, n).to_array(), "origin, lane {k}");
                let sd = out.sd.map(|a| a[k]);
                if (yv - p).dot(n) <= 0.0 {
                    continue; // not on the front side after rounding: never a lane's sample
                }
                let (o2, d2, len2) = between_ray(p, n, yv, n_y).expect("a non-empty segment");
                assert_eq!(o, o2.to_array(), "shadow origin, lane {k}");
                assert_eq!(sd, d2.to_array(), "shadow direction, lane {k}");
                assert_eq!(out.slen[k].to_bits(), len2.to_bits(), "length, lane {k}");
                assert_eq!(out.seps[k].to_bits(), par_eps(d2).to_bits(), "lane {k}");
                assert_eq!(out.deps[k].to_bits(), par_eps(dir).to_bits(), "lane {k}");
                checked += 1;
            }
        }
        assert!(checked > 1000, "only {checked} lanes checked");
    }
}
