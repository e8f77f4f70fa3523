//! The Monte Carlo path tracer (DESIGN "The path tracer"), with every
//! contribution binned by its number of scattering events k.
//!
//! Input: the scene, its patches and a [`TraceConfig`]; output: per-bounce
//! radiance estimates L₀, L₁, …, L_K and `rest` (paths of more than K
//! bounces) whose sum is the ordinary estimate. Direct light by sampling
//! the lights (a light surface chosen with probability ∝ its power, a point
//! on it uniformly by area), indirect light by cosine-sampling the diffuse
//! BRDF, multiple importance sampling (power heuristic) between the two,
//! Russian roulette with continuation probability q and weight 1/q.
//!
//! Two modes share the one integrator: `Continuous` is the ordinary tracer;
//! `Discrete` moves every hit point to a uniform random point of the patch
//! it hit (same patch, same normal), which makes the path a Markov chain on
//! patches with transition probabilities Fᵢⱼ, so E[bounce-k estimate on
//! patch i] = (Kᵏ Le)ᵢ exactly, DESIGN (6). Starting points: [`probe`] (a
//! uniform point on a patch, the patch-averaged quantity the operator
//! computes) and [`render`] (a pinhole camera).

pub mod cells;
pub mod hierarchical;
mod lanes;
pub mod lights;
pub mod probe;
pub mod render;
mod wavefront;

use crate::accel::{offset_point, Accel};
use crate::bsdf::{Bsdf, Frame};
use crate::patches::{PatchId, PatchSet};
use crate::radiance::Rgb;
use crate::sampling::{
    pdf_cosine_hemisphere, sample_cosine_hemisphere, sample_uniform_hemisphere, Pcg32, RandomStream,
};
use crate::scene::{Scene, SurfaceId};
use glam::DVec3;
use lights::LightSampler;

/// Which tracer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The ordinary path tracer.
    Continuous,
    /// Hit points moved to uniform points of their patch (the discrete chain).
    Discrete,
}

impl Mode {
    /// Its command-line label (as serialised).
    pub fn label(self) -> &'static str {
        match self {
            Mode::Continuous => "continuous",
            Mode::Discrete => "discrete",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

impl std::str::FromStr for Mode {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "continuous" => Ok(Mode::Continuous),
            "discrete" => Ok(Mode::Discrete),
            _ => Err(crate::Error::config(
                "--mode",
                format!("unknown mode `{s}`; choose continuous or discrete"),
            )),
        }
    }
}

/// How direct light is estimated at each vertex.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DirectStrategy {
    /// Uniform hemisphere directions only (emission found by hitting it).
    UniformHemisphere,
    /// Cosine (BRDF) directions only.
    Cosine,
    /// Light sampling only (emission hit by BRDF rays is not counted for k ≥ 1).
    Light,
    /// Light and BRDF sampling combined with the power heuristic.
    Mis,
}

impl DirectStrategy {
    /// All strategies with their command-line labels (as serialised).
    pub const ALL: [(DirectStrategy, &'static str); 4] = [
        (DirectStrategy::Mis, "mis"),
        (DirectStrategy::Light, "light"),
        (DirectStrategy::Cosine, "cosine"),
        (DirectStrategy::UniformHemisphere, "uniform-hemisphere"),
    ];

    /// Its command-line label.
    pub fn label(self) -> &'static str {
        DirectStrategy::ALL
            .iter()
            .find(|(s, _)| *s == self)
            .map_or("?", |p| p.1)
    }
}

impl std::fmt::Display for DirectStrategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

impl std::str::FromStr for DirectStrategy {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        DirectStrategy::ALL
            .iter()
            .find(|(_, l)| *l == s)
            .map(|p| p.0)
            .ok_or_else(|| {
                crate::Error::config(
                    "--strategy",
                    format!(
                        "unknown strategy `{s}`; choose mis, light, cosine or uniform-hemisphere"
                    ),
                )
            })
    }
}

/// Deliberate faults, for tests that prove the cross-check catches them.
/// Only compiled with the `faults` feature; never in a default build.
#[cfg(feature = "faults")]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// Cosine-sampled directions weighted as if uniform (wrong pdf).
    WrongPdf,
    /// Russian roulette that forgets the 1/q reweighting.
    RouletteNoReweight,
    /// Light chosen ∝ power but its contribution not divided by that probability.
    LightChoiceNoPdf,
    /// The wrong (uniform) pdf mixed in with weight ε: the cosine direction's
    /// weight is (1 − ε)·1 + ε·2cos θ, a bias of 1 + ε/3 per bounce.
    PdfMix(f64),
    /// Russian roulette forgets 1/q at this scattering event only.
    RouletteNoReweightAt(usize),
}

/// Tracer settings, recorded with every run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TraceConfig {
    /// Continuous or discrete chain.
    pub mode: Mode,
    /// Bounces binned separately, k = 0..=max_bounces; longer paths go to `rest`.
    pub max_bounces: usize,
    /// Direct-light strategy.
    pub strategy: DirectStrategy,
    /// Light samples per vertex; with `all_lights`, per light.
    pub light_samples: usize,
    /// Loop over every light (M samples each) instead of choosing one ∝ power.
    pub all_lights: bool,
    /// Russian roulette starts after this many scattering events (typical 3–5).
    pub rr_depth: usize,
    /// Lower bound of the continuation probability (0..1; typical 0.05).
    pub rr_min_q: f64,
    /// Hard path-length cap (a bias of at most ρ^cap of the rest; typical 1000).
    pub max_depth: usize,
    /// Master seed.
    pub seed: u64,
    /// A planted fault (tests only).
    #[cfg(feature = "faults")]
    #[serde(skip)]
    pub fault: Option<Fault>,
}

impl Default for TraceConfig {
    fn default() -> Self {
        TraceConfig {
            mode: Mode::Continuous,
            max_bounces: 8,
            strategy: DirectStrategy::Mis,
            light_samples: 1,
            all_lights: false,
            rr_depth: 3,
            rr_min_q: 0.05,
            max_depth: 1000,
            seed: 1,
            #[cfg(feature = "faults")]
            fault: None,
        }
    }
}

/// The scene as the tracer sees it.
pub struct Tracer<'a> {
    /// The scene.
    pub scene: &'a Scene,
    /// Its patches (emission and albedo per patch; the discrete mode's cells).
    pub patches: &'a PatchSet,
    /// Ray queries.
    pub accel: Accel,
    /// Light selection and sampling.
    pub lights: LightSampler,
    /// Settings.
    pub cfg: TraceConfig,
    /// Each patch's normal, albedo and emission (a copy of those fields of
    /// `patches`) and whether its material is diffuse: 80 bytes a patch
    /// where a [`crate::patches::Patch`] is ~200, so the lookups of every
    /// path vertex stay within one or two cache lines.
    shading: Vec<PatchShading>,
}

/// What a path vertex reads of its patch (see [`Tracer`]'s `shading`).
#[derive(Clone, Copy, Debug)]
struct PatchShading {
    normal: DVec3,
    albedo: Rgb,
    emission: Rgb,
    /// The surface's material has no BSDF (ρ/π, [`crate::scene::Material::is_diffuse`]).
    diffuse: bool,
}

/// A point on a surface where the path is.
#[derive(Clone, Copy, Debug)]
pub struct Vertex {
    /// Position.
    pub p: DVec3,
    /// Unit front normal.
    pub n: DVec3,
    /// Surface.
    pub surface: SurfaceId,
    /// Patch.
    pub patch: PatchId,
}

/// Counts of one path (for rays/s).
#[derive(Clone, Copy, Debug, Default)]
pub struct PathStats {
    /// Rays cast (closest hit and shadow).
    pub rays: u64,
    /// Scattering events.
    pub vertices: u64,
}

/// A path between its ray queries (the state [`Tracer::trace_path`]'s
/// loop carries from one step to the next).
#[derive(Clone, Copy, Debug)]
struct PathState {
    /// Where the path is.
    v: Vertex,
    /// Unit direction back along the path (toward the camera).
    wi: DVec3,
    /// Throughput.
    beta: Rgb,
    /// Scattering events so far.
    depth: usize,
    /// The bin of the current event (depth, or `rest` beyond K).
    bin: usize,
    /// Index of the `rest` bin (K + 1).
    rest: usize,
}

/// A scattered ray: from the offset point of a vertex ([`offset_point`])
/// along `dir`, skipping the vertex's own surface, with the pdf it was
/// sampled with (solid angle) and whether a delta lobe chose it.
#[derive(Clone, Copy, Debug)]
struct PathRay {
    o: glam::Vec3A,
    d: glam::Vec3A,
    dir: DVec3,
    exclude: u32,
    pdf: f64,
    delta: bool,
}

impl PathRay {
    fn from_vertex(v: &Vertex, dir: DVec3) -> PathRay {
        PathRay {
            o: offset_point(v.p, v.n, dir),
            d: dir.as_vec3a(),
            dir,
            exclude: v.surface.0,
            pdf: 0.0,
            delta: false,
        }
    }
}

/// The shadow ray of one next-event sample: its contribution counts only
/// when nothing blocks it.
#[derive(Clone, Copy, Debug)]
enum Shadow {
    /// Between two surface points ([`Accel::occluded_between`]).
    Between {
        p: DVec3,
        n_p: DVec3,
        id_p: u32,
        q: DVec3,
        n_q: DVec3,
        id_q: u32,
    },
    /// From an offset origin along `dir` up to `t_max`, skipping surface
    /// `id` ([`Accel::occluded`]).
    Ray {
        o: glam::Vec3A,
        dir: glam::Vec3A,
        t_max: f32,
        id: u32,
    },
}

fn power_heuristic(a: f64, b: f64) -> f64 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 == 0.0 {
        0.0
    } else {
        a2 / (a2 + b2)
    }
}

fn add(bins: &mut [Rgb], k: usize, v: Rgb) {
    let k = k.min(bins.len() - 1);
    bins[k] += v;
}

/// How a vertex scatters: the diffuse reflector (ρ/π, cosine sampling —
/// the operator's material) or a BSDF in its local frame with the incoming
/// direction `wi` (docs/bsdf.md (B1)).
#[derive(Clone, Copy, Debug)]
enum Scatter<'a> {
    Diffuse(Rgb),
    /// (The BSDF is borrowed from the scene: a pointer per vertex, not a
    /// copy of the enum.)
    Bsdf {
        bsdf: &'a Bsdf,
        frame: Frame,
        wi: DVec3,
    },
}

/// The material at a path's vertex ([`Tracer::path_material`]): the
/// diffuse albedo or the BSDF, borrowed.
#[derive(Clone, Copy, Debug)]
enum VertexMaterial<'a> {
    Diffuse(&'a Rgb),
    Bsdf(&'a Bsdf),
}

impl Scatter<'_> {
    /// Whether light sampling can contribute: some lobe is not a delta.
    fn has_smooth_part(&self) -> bool {
        match self {
            Scatter::Diffuse(_) => true,
            Scatter::Bsdf { bsdf, .. } => !matches!(bsdf, Bsdf::Conductor(_) | Bsdf::Dielectric(_)),
        }
    }

    /// f(wi, wo)·cos θo toward the unit world direction `wo` (non-delta
    /// part) of a BSDF vertex; the diffuse vertex keeps its closed forms
    /// ((ρ/π) cos θ, written where it is used, bit-identical to before).
    fn f_cos(&self, wo: DVec3) -> Rgb {
        match self {
            Scatter::Diffuse(_) => unreachable!("diffuse light sampling uses (ρ/π) cos θ inline"),
            Scatter::Bsdf { bsdf, frame, wi } => bsdf.eval(*wi, frame.to_local(wo)),
        }
    }

    /// Solid-angle density with which the vertex samples the world
    /// direction `wo` (`cos` = cos θo, used by the diffuse cosine pdf).
    fn pdf(&self, wo: DVec3, cos: f64) -> f64 {
        match self {
            Scatter::Diffuse(_) => pdf_cosine_hemisphere(cos),
            Scatter::Bsdf { bsdf, frame, wi } => bsdf.pdf(*wi, frame.to_local(wo)),
        }
    }
}

impl<'a> Tracer<'a> {
    /// A tracer over a scene and its patches.
    pub fn new(scene: &'a Scene, patches: &'a PatchSet, cfg: TraceConfig) -> Self {
        let shading = patches
            .patches
            .iter()
            .map(|p| PatchShading {
                normal: p.normal,
                albedo: p.albedo,
                emission: p.emission,
                diffuse: scene.material_of(p.surface).is_diffuse(),
            })
            .collect();
        Tracer {
            scene,
            patches,
            accel: crate::camera::scene_accel(scene),
            lights: LightSampler::new(scene),
            cfg,
            shading,
        }
    }

    /// Uniform point on a patch.
    pub fn uniform_point_on_patch(&self, patch: PatchId, rng: &mut Pcg32) -> Vertex {
        let p = &self.patches.patches[patch.0 as usize];
        Vertex {
            p: p.point_at(rng.next_f64(), rng.next_f64()),
            n: p.normal,
            surface: p.surface,
            patch,
        }
    }

    /// Closest front-or-back hit along a ray from a vertex.
    fn intersect(&self, from: &Vertex, dir: DVec3) -> Option<(Vertex, bool, DVec3)> {
        let ray = PathRay::from_vertex(from, dir);
        let hit = self
            .accel
            .closest_hit(ray.o, ray.d, f32::INFINITY, ray.exclude)?;
        Some(self.vertex_at(&ray, &hit))
    }

    /// The vertex a hit of `ray` found: (vertex, front side, the hit point
    /// along the offset ray).
    #[inline]
    fn vertex_at(&self, ray: &PathRay, hit: &crate::accel::Hit) -> (Vertex, bool, DVec3) {
        let surface = SurfaceId(hit.id);
        let patch = self
            .patches
            .locate(surface, hit.s as f64, hit.t_param as f64);
        let p = ray.o.as_dvec3() + ray.dir * hit.t as f64;
        let n = self.patch_normal(patch);
        (
            Vertex {
                p,
                n,
                surface,
                patch,
            },
            hit.front,
            p,
        )
    }

    /// Follows one path from `start` and adds its contributions to `bins`:
    /// the emission of `start` to bin 0, and everything found after k
    /// scattering events to bin k (0..=max_bounces, then `rest`:
    /// bins.len() = K + 2). The path draws its random numbers from `rng`
    /// and counts its rays and vertices in `stats`; `bins` is added to,
    /// not cleared.
    pub fn trace_from(
        &self,
        start: Vertex,
        rng: &mut Pcg32,
        bins: &mut [Rgb],
        stats: &mut PathStats,
    ) {
        self.trace_path(start, None, rng, bins, stats)
    }

    /// [`Tracer::trace_from`] with the direction the path arrived from:
    /// `wi` points from `start` back toward the camera (needed where the
    /// material is not diffuse; `None` from a patch, where only diffuse
    /// materials have a patch-averaged outgoing radiance).
    ///
    /// The loop is the path's steps ([`PathState`]) with each ray query
    /// answered at once; the wavefront renderer (`wavefront`) runs the same
    /// steps with the queries of many paths batched.
    pub fn trace_path(
        &self,
        start: Vertex,
        wi: Option<DVec3>,
        rng: &mut Pcg32,
        bins: &mut [Rgb],
        stats: &mut PathStats,
    ) {
        let mut st = self.path_start(start, wi, bins);
        while let Some(scatter) = self.path_vertex(&mut st, stats) {
            if self.samples_lights(&scatter) {
                let mut sum = Rgb::ZERO;
                self.sample_direct(&st.v, &scatter, rng, stats, |q, c| {
                    if !self.shadowed(&q) {
                        sum += c;
                    }
                });
                add(bins, st.bin, st.beta * sum);
            }
            let Some(ray) = self.path_extend(&mut st, &scatter, rng) else {
                break;
            };
            stats.rays += 1;
            let hit = self
                .accel
                .closest_hit(ray.o, ray.d, f32::INFINITY, ray.exclude);
            if !self.path_arrive(&mut st, &ray, hit.as_ref(), rng, bins) {
                break;
            }
        }
    }

    /// A path at its first vertex: the emission of `start` to bin 0.
    fn path_start(&self, start: Vertex, wi: Option<DVec3>, bins: &mut [Rgb]) -> PathState {
        add(bins, 0, self.shading[start.patch.0 as usize].emission);
        PathState {
            v: start,
            wi: wi.unwrap_or(start.n),
            beta: Rgb::ONE,
            depth: 0,
            bin: 0,
            rest: bins.len() - 1,
        }
    }

    /// Scattering event depth+1 at the path's vertex (specular events count
    /// too): how it scatters, or `None` where the path ends (a black
    /// diffuse surface).
    #[inline]
    fn path_vertex(&self, st: &mut PathState, stats: &mut PathStats) -> Option<Scatter<'_>> {
        let m = self.path_material(st, stats)?;
        Some(self.scatter_at(st, m))
    }

    /// [`Tracer::path_vertex`]'s bookkeeping (depth, bin, count) and the
    /// vertex's material, before any frame is built: the wavefront's lanes
    /// take it from here (two words, which come back in registers, where
    /// a [`Scatter`] comes back through memory).
    #[inline]
    fn path_material(
        &self,
        st: &mut PathState,
        stats: &mut PathStats,
    ) -> Option<VertexMaterial<'_>> {
        st.depth += 1;
        stats.vertices += 1;
        st.bin = if st.depth <= self.cfg.max_bounces {
            st.depth
        } else {
            st.rest
        };
        let v = &st.v;
        let sh = &self.shading[v.patch.0 as usize];
        if sh.diffuse {
            return (!sh.albedo.is_black()).then_some(VertexMaterial::Diffuse(&sh.albedo));
        }
        match &self.scene.material_of(v.surface).bsdf {
            None => unreachable!("a diffuse surface's patches are marked diffuse"),
            Some(bsdf) => Some(VertexMaterial::Bsdf(bsdf)),
        }
    }

    /// The scattering of material `m` at the path's vertex: a BSDF in the
    /// frame of the vertex's normal, with the incoming direction in it.
    #[inline]
    fn scatter_at<'m>(&self, st: &PathState, m: VertexMaterial<'m>) -> Scatter<'m> {
        match m {
            VertexMaterial::Diffuse(rho) => Scatter::Diffuse(*rho),
            VertexMaterial::Bsdf(bsdf) => {
                let frame = Frame::from_normal(st.v.n);
                Scatter::Bsdf {
                    bsdf,
                    frame,
                    wi: frame.to_local(st.wi),
                }
            }
        }
    }

    /// Whether the vertex estimates direct light by light sampling (not at
    /// a purely specular vertex).
    fn samples_lights(&self, scatter: &Scatter) -> bool {
        matches!(
            self.cfg.strategy,
            DirectStrategy::Light | DirectStrategy::Mis
        ) && scatter.has_smooth_part()
    }

    /// Russian roulette, the depth cap and the next direction: the ray to
    /// trace, or `None` where the path ends.
    fn path_extend(&self, st: &mut PathState, sc: &Scatter, rng: &mut Pcg32) -> Option<PathRay> {
        if !self.roulette(st.depth, &mut st.beta, rng) || st.depth >= self.cfg.max_depth {
            return None;
        }
        // Sample a direction: throughput f·cos/pdf.
        let (dir, pdf, delta) = self.sample_scatter(&st.v, sc, &mut st.beta, rng)?;
        let mut ray = PathRay::from_vertex(&st.v, dir);
        (ray.pdf, ray.delta) = (pdf, delta);
        Some(ray)
    }

    /// What the scattered `ray` found (`hit`): the environment's or an
    /// emitter's radiance, MIS-weighted, to the path's bin, and the path
    /// moved to the hit; false where the path ends.
    #[inline]
    fn path_arrive(
        &self,
        st: &mut PathState,
        ray: &PathRay,
        hit: Option<&crate::accel::Hit>,
        rng: &mut Pcg32,
        bins: &mut [Rgb],
    ) -> bool {
        let cfg = &self.cfg;
        let (dir, pdf, delta) = (ray.dir, ray.pdf, ray.delta);
        let Some(hit) = hit else {
            // The ray leaves the scene: the environment's radiance,
            // MIS-weighted against its light sample (bounce `depth`).
            if let Some(env) = &self.scene.environment {
                let w = match cfg.strategy {
                    _ if delta => 1.0,
                    DirectStrategy::Light => 0.0,
                    DirectStrategy::Mis => power_heuristic(pdf, env.pdf(dir)),
                    _ => 1.0,
                };
                if w > 0.0 {
                    add(bins, st.bin, st.beta * env.eval(dir) * w);
                }
            }
            return false;
        };
        let (hit, front, actual) = self.vertex_at(ray, hit);
        if !front && self.absorbs_at_back(hit.surface) {
            // One-sided surfaces: light reaching a back face is absorbed,
            // and a back face emits nothing (only glass is entered).
            return false;
        }
        // Emission found by the scattered ray: bounce `depth`.
        let le = self.shading[hit.patch.0 as usize].emission;
        if front && !le.is_black() {
            let w = match cfg.strategy {
                _ if delta => 1.0, // light sampling cannot find a delta direction
                DirectStrategy::Light => 0.0,
                DirectStrategy::Mis => {
                    let p_light = self.lights.pdf_solid_angle(
                        st.v.p,
                        actual,
                        hit.n,
                        hit.surface,
                        cfg.all_lights,
                    );
                    power_heuristic(pdf, p_light * cfg.light_samples as f64)
                }
                _ => 1.0,
            };
            if w > 0.0 {
                add(bins, st.bin, st.beta * le * w);
            }
        }
        st.wi = -dir;
        st.v = match cfg.mode {
            Mode::Continuous => hit,
            Mode::Discrete => self.uniform_point_on_patch(hit.patch, rng),
        };
        true
    }

    /// Whether a next-event estimate's shadow ray is blocked.
    fn shadowed(&self, q: &Shadow) -> bool {
        match *q {
            Shadow::Between {
                p,
                n_p,
                id_p,
                q,
                n_q,
                id_q,
            } => self.accel.occluded_between(p, n_p, id_p, q, n_q, id_q),
            Shadow::Ray { o, dir, t_max, id } => self.accel.occluded(o, dir, t_max, id, u32::MAX),
        }
    }

    /// Russian roulette at scattering event `depth`: false when the path
    /// ends; otherwise β ← β/q (from `rr_depth` on).
    fn roulette(&self, depth: usize, beta: &mut Rgb, rng: &mut Pcg32) -> bool {
        let cfg = &self.cfg;
        if depth >= cfg.rr_depth {
            let q = beta.max_channel().clamp(0.0, 1.0).max(cfg.rr_min_q);
            if rng.next_f64() >= q {
                return false;
            }
            #[cfg(feature = "faults")]
            let q = match cfg.fault {
                Some(Fault::RouletteNoReweight) => 1.0,
                Some(Fault::RouletteNoReweightAt(d)) if d == depth => 1.0,
                _ => q,
            };
            *beta /= q;
        }
        true
    }

    /// The unit normal of a patch (from the tracer's compact copy).
    #[inline]
    pub(super) fn patch_normal(&self, patch: PatchId) -> DVec3 {
        self.shading[patch.0 as usize].normal
    }

    /// Whether a ray reaching the back of surface `s` ends there: surfaces
    /// are one-sided (black behind) except where a BSDF handles both sides
    /// (glass is entered; the others return no scattering from behind).
    pub fn absorbs_at_back(&self, s: SurfaceId) -> bool {
        self.scene.material_of(s).is_diffuse()
    }

    /// The next direction at v and the throughput update β ← β·f·cos/pdf:
    /// (direction, its solid-angle pdf, whether a delta lobe chose it), or
    /// `None` when the path ends (the BSDF sampled no direction).
    fn sample_scatter(
        &self,
        v: &Vertex,
        scatter: &Scatter,
        beta: &mut Rgb,
        rng: &mut Pcg32,
    ) -> Option<(DVec3, f64, bool)> {
        let cfg = &self.cfg;
        let rho = match scatter {
            Scatter::Diffuse(rho) => *rho,
            Scatter::Bsdf { bsdf, frame, wi } => {
                // BSDF importance sampling (docs/bsdf.md); delta lobes directly.
                let u_lobe = rng.next_f64();
                let s = bsdf.sample(*wi, u_lobe, [rng.next_f64(), rng.next_f64()])?;
                *beta *= s.weight;
                return Some((frame.to_world(s.wo), s.pdf, s.delta));
            }
        };
        let (u1, u2) = (rng.next_f64(), rng.next_f64());
        let (dir, weight, pdf) = match cfg.strategy {
            DirectStrategy::UniformHemisphere => {
                let d = sample_uniform_hemisphere(v.n, u1, u2);
                let cos = d.dot(v.n);
                (d, 2.0 * cos, 1.0 / (2.0 * std::f64::consts::PI))
            }
            _ => {
                let d = sample_cosine_hemisphere(v.n, u1, u2);
                let pdf = pdf_cosine_hemisphere(d.dot(v.n));
                #[cfg(feature = "faults")]
                match cfg.fault {
                    // cos/π density mistaken for 1/(2π): weight 2 cos.
                    Some(Fault::WrongPdf) => (d, 2.0 * d.dot(v.n), pdf),
                    Some(Fault::PdfMix(eps)) => (d, 1.0 - eps + eps * 2.0 * d.dot(v.n), pdf),
                    _ => (d, 1.0, pdf),
                }
                #[cfg(not(feature = "faults"))]
                (d, 1.0, pdf)
            }
        };
        *beta *= rho * weight;
        Some((dir, pdf, false))
    }

    /// Next-event estimate at v of (ρ/π) ∫ Le V cos cos'/r² dA over the
    /// lights, MIS-weighted against cosine sampling when the strategy is Mis:
    /// each sample's shadow ray and its contribution (to count where the
    /// ray is unblocked) go to `emit`, in the order they are drawn.
    fn sample_direct(
        &self,
        v: &Vertex,
        sc: &Scatter,
        rng: &mut Pcg32,
        stats: &mut PathStats,
        mut emit: impl FnMut(Shadow, Rgb),
    ) {
        let cfg = &self.cfg;
        let m = cfg.light_samples.max(1);
        // One light chosen ∝ power (usize::MAX), or every light in turn.
        let n_lights = if cfg.all_lights { self.lights.len() } else { 1 };
        for l in 0..n_lights {
            let which = if cfg.all_lights { l } else { usize::MAX };
            for _ in 0..m {
                let Some(ls) = self.lights.sample(which, rng) else {
                    continue;
                };
                if ls.delta {
                    // Point light: (ρ/π) I cos θ / r², no MIS (BRDF rays never hit it).
                    let d = ls.p - v.p;
                    let r2 = d.length_squared();
                    let r = r2.sqrt();
                    if r2 == 0.0 || v.n.dot(d) <= 0.0 {
                        continue;
                    }
                    let cos_x = v.n.dot(d) / r;
                    stats.rays += 1;
                    let o = offset_point(v.p, v.n, d);
                    let to = ls.p.as_vec3a() - o;
                    let len = to.length();
                    #[allow(unused_mut)]
                    let mut choice = ls.pdf_area;
                    #[cfg(feature = "faults")]
                    if cfg.fault == Some(Fault::LightChoiceNoPdf) {
                        choice = 1.0;
                    }
                    let c = match sc {
                        Scatter::Diffuse(rho) => {
                            let g = cos_x / (std::f64::consts::PI * r2) / choice / m as f64;
                            *rho * ls.intensity * g
                        }
                        _ => sc.f_cos(d / r) * ls.intensity * (1.0 / (r2 * choice * m as f64)),
                    };
                    let q = Shadow::Ray {
                        o,
                        dir: to / len,
                        t_max: len,
                        id: v.surface.0,
                    };
                    emit(q, c);
                    continue;
                }
                if ls.surface == v.surface {
                    continue; // a planar surface cannot light itself
                }
                let d = ls.p - v.p;
                let r2 = d.length_squared();
                let dir = d / r2.sqrt();
                let cos_x = v.n.dot(dir);
                let cos_y = -ls.n.dot(dir);
                if cos_x <= 0.0 || cos_y <= 0.0 {
                    continue;
                }
                stats.rays += 1;
                // Emission is constant over a surface (its material's).
                let le = self.scene.material_of(ls.surface).emission;
                // pdf of the light point per unit area, with the choice probability.
                #[allow(unused_mut)]
                let mut pdf_area = ls.pdf_area;
                #[cfg(feature = "faults")]
                if cfg.fault == Some(Fault::LightChoiceNoPdf) {
                    pdf_area = ls.pdf_area_given_light;
                }
                let pdf_sa = pdf_area * r2 / cos_y;
                let w = if cfg.strategy == DirectStrategy::Mis {
                    power_heuristic(pdf_sa * m as f64, sc.pdf(dir, cos_x))
                } else {
                    1.0
                };
                let c = match sc {
                    Scatter::Diffuse(rho) => {
                        let g = cos_x / std::f64::consts::PI / pdf_sa * w / m as f64;
                        *rho * le * g
                    }
                    _ => sc.f_cos(dir) * le * (w / (pdf_sa * m as f64)),
                };
                let q = Shadow::Between {
                    p: v.p,
                    n_p: v.n,
                    id_p: v.surface.0,
                    q: ls.p,
                    n_q: ls.n,
                    id_q: ls.surface.0,
                };
                emit(q, c);
            }
        }
        if let Some(env) = &self.scene.environment {
            self.sample_environment(env, v, sc, rng, stats, emit);
        }
    }

    /// Next-event estimate at v of (ρ/π) ∫ L_env(ω) V(v, ω) cos θ dω: one
    /// direction from the environment's importance sampler, a shadow ray to
    /// infinity (to `emit` with its contribution), MIS-weighted against
    /// cosine sampling when the strategy is Mis (docs/environment.md
    /// (E5)–(E7)).
    fn sample_environment(
        &self,
        env: &crate::environment::Environment,
        v: &Vertex,
        sc: &Scatter,
        rng: &mut Pcg32,
        stats: &mut PathStats,
        mut emit: impl FnMut(Shadow, Rgb),
    ) {
        let s = env.sample([rng.next_f64(), rng.next_f64()]);
        let cos = v.n.dot(s.dir);
        if cos <= 0.0 || s.pdf <= 0.0 {
            return;
        }
        stats.rays += 1;
        let w = if self.cfg.strategy == DirectStrategy::Mis {
            power_heuristic(s.pdf, sc.pdf(s.dir, cos))
        } else {
            1.0
        };
        let c = match sc {
            Scatter::Diffuse(rho) => *rho * s.radiance * (cos / std::f64::consts::PI / s.pdf * w),
            _ => sc.f_cos(s.dir) * s.radiance * (w / s.pdf),
        };
        let q = Shadow::Ray {
            o: offset_point(v.p, v.n, s.dir),
            dir: s.dir.as_vec3a(),
            t_max: f32::INFINITY,
            id: v.surface.0,
        };
        emit(q, c);
    }
}
