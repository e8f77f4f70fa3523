//! The wavefront renderer: the paths of a batch of pixels advanced side by
//! side, one bounce at a time, with each bounce's ray queries batched.
//!
//! A batch holds the `spp` samples of a few pixels of one row (about
//! [`BATCH_PATHS`] paths). Each step of [`Tracer::trace_path`]'s loop
//! ([`PathState`]) runs over every live path of the batch, and the ray
//! queries it needs go to structure-of-arrays `f32` batches
//! ([`crate::accel::RayBatch`]) answered together:
//!
//! 1. camera rays for every path, one batched closest-hit query;
//! 2. per bounce: each live path scatters (BSDF, next-event light samples
//!    with their shadow rays queued in [`Shadows`], roulette, the next
//!    direction queued in [`Extensions`]); the shadow rays of the whole
//!    batch are one any-hit query ([`crate::accel::Accel::occluded_many`]),
//!    after which each estimate adds β·Σ to its path's bin (as
//!    [`Tracer::trace_path`] does before its scattered ray's query); the
//!    scattered rays are one closest-hit query
//!    ([`crate::accel::Accel::closest_hits`]); each path takes what its ray
//!    found (emission and environment, MIS-weighted) and the survivors are
//!    compacted into the next bounce's list, so ended paths occupy no lanes;
//! 3. each pixel's samples are summed in sample order ([`PixelSums`]).
//!
//! The Flat backend answers a batched query ray-major: [`crate::accel::LANES`] rays in
//! the ymm lanes against one primitive at a time (the per-ray loop of the
//! scalar query puts 8 primitives in the lanes and reduces horizontally).
//!
//! Precision: the ray queries are `f32` with the robust offsets of
//! [`crate::accel::offset_point`], exactly as in the scalar tracer. The
//! diffuse, smooth-plastic and GGX rough-conductor vertices of a batch are
//! shaded over lanes in `f32` ([`super::lanes`]: light sampling, cosines,
//! pdfs, MIS weights, the coating's and the metal's Fresnel factors, the
//! cosine direction and the visible-normal sample), its mirror and glass
//! vertices over `f64` lanes (the reflected or refracted direction), where
//! the tracer's lights allow it (area lights only, one sample per vertex,
//! no environment: [`LaneLights::new`]); every other vertex (Beckmann
//! rough conductor, plastic under the uniform strategy, a non-glass
//! vertex seen from behind, or any vertex of a scene with point lights or
//! an environment) takes the scalar `f64` steps of [`Tracer::trace_path`]
//! ([`PathState`]). The live paths of each bounce are grouped by the
//! class of their surface's BSDF ([`live`], [`Wavefront::group_alive`]),
//! so that the branches of step 2a go one way for a run of paths. Per-pixel sums stay f64
//! power sums. Every sample draws from its own stream (seed, pixel,
//! sample), so the images do not depend on the batch or the thread count;
//! where no vertex goes through the lanes they equal
//! [`super::render::Integrator::Scalar`]'s bit for bit, and elsewhere they
//! agree with it in distribution (tests/trace.rs).

use super::lanes::{LaneBsdf, LaneLights, LaneShading};
use super::render::{Pixel, PixelRenderer, PixelSums};
use super::{add, PathRay, PathState, PathStats, Shadow};
use crate::accel::{between_ray, par_eps, Hit, RayBatch};
use crate::bsdf::Bsdf;
use crate::radiance::Rgb;
use crate::sampling::Pcg32;
use glam::Vec3A;

/// Paths per batch (rounded to whole pixels): enough to fill the lanes
/// after most paths have ended, few enough to stay in L1/L2.
pub const BATCH_PATHS: usize = 256;

/// One path of the batch.
#[derive(Clone)]
pub(super) struct Lane {
    pub(super) rng: Pcg32,
    pub(super) st: PathState,
}

/// This bounce's next-event estimates, each a path's vertex: their
/// samples' shadow rays, the samples, and per estimate the path, the
/// throughput and the bin its Σ is added to. Both lists are written in
/// the order the samples are drawn and read in that order, so resolving
/// them walks memory once and touches no lane.
#[derive(Default)]
pub(super) struct Shadows {
    rays: RayBatch,
    /// Per sample: its shadow ray's index in `rays` (`None`: nothing can
    /// block it) and its contribution.
    samples: Vec<(Option<u32>, Rgb)>,
    /// Per estimate: (path, β, bin, end of its samples in `samples`; they
    /// follow the previous estimate's).
    estimates: Vec<(usize, Rgb, usize, usize)>,
}

impl Shadows {
    fn clear(&mut self) {
        self.rays.clear();
        self.samples.clear();
        self.estimates.clear();
    }

    /// A sample of the estimate being drawn: contribution `c`, counted
    /// when its shadow ray (origin, unit direction, length, the two
    /// surfaces it skips) is unblocked; `None`: nothing can block it.
    pub(super) fn push(&mut self, ray: Option<(Vec3A, Vec3A, f32, u32, u32)>, c: Rgb) {
        let ray = ray.map(|(o, d, len, a, b)| (o.to_array(), d.to_array(), len, par_eps(d), a, b));
        self.push_prepared(ray, c);
    }

    /// [`Shadows::push`] with the ray's origin, direction, length,
    /// threshold ([`par_eps`]) and skipped surfaces computed by the caller.
    #[allow(clippy::type_complexity)]
    #[inline]
    pub(super) fn push_prepared(
        &mut self,
        ray: Option<([f32; 3], [f32; 3], f32, f32, u32, u32)>,
        c: Rgb,
    ) {
        let q = ray.map(|(o, d, len, eps, a, b)| {
            self.rays.push_prepared(o, d, len, eps, a, b);
            (self.rays.len() - 1) as u32
        });
        self.samples.push((q, c));
    }

    /// Ends path `j`'s estimate (the samples pushed since the last one):
    /// β·Σ goes to `bin`.
    pub(super) fn end_estimate(&mut self, j: usize, beta: Rgb, bin: usize) {
        self.estimates.push((j, beta, bin, self.samples.len()));
    }
}

/// This bounce's scattered rays: the batch for the closest-hit query and,
/// per ray in the same order, its path and the ray as the path took it.
#[derive(Default)]
pub(super) struct Extensions {
    rays: RayBatch,
    paths: Vec<(usize, PathRay)>,
}

impl Extensions {
    fn clear(&mut self) {
        self.rays.clear();
        self.paths.clear();
    }

    /// Queues path `j`'s scattered ray.
    pub(super) fn push(&mut self, j: usize, r: PathRay, stats: &mut PathStats) {
        self.push_prepared(j, r, par_eps(r.d), stats);
    }

    /// [`Extensions::push`] with the direction's threshold ([`par_eps`])
    /// computed by the caller.
    #[inline]
    pub(super) fn push_prepared(&mut self, j: usize, r: PathRay, eps: f32, stats: &mut PathStats) {
        stats.rays += 1;
        let (o, d) = (r.o.to_array(), r.d.to_array());
        self.rays
            .push_prepared(o, d, f32::INFINITY, eps, r.exclude, u32::MAX);
        self.paths.push((j, r));
    }
}

/// Reused storage of one thread's batches.
pub(super) struct Wavefront<'a> {
    ctx: &'a PixelRenderer<'a>,
    bins: Vec<Rgb>,
    seen: Vec<Option<usize>>,
    /// One per path of the batch, overwritten in place batch after batch;
    /// only the paths in `alive` are live (the others hold stale state).
    lanes: Vec<Lane>,
    /// Each path's stream and camera ray between the camera rays' query
    /// and their first vertices.
    cam: Vec<(Pcg32, glam::DVec3, glam::DVec3)>,
    alive: Vec<usize>,
    /// The surviving paths of a bounce, one list per class (then
    /// concatenated into `alive`).
    buckets: [Vec<usize>; CLASSES],
    /// Per surface of the scene, its class; empty where all surfaces
    /// share one (nothing to group).
    class: Vec<u8>,
    hits: Vec<Option<Hit>>,
    /// This bounce's next-event samples and their shadow rays.
    shadows: Shadows,
    blocked: Vec<bool>,
    /// This bounce's scattered rays (and the camera rays before them).
    ext: Extensions,
    /// The lights in lane form (`None`: every vertex scalar).
    lane_lights: Option<LaneLights>,
    /// This bounce's diffuse vertices, shaded over lanes; its plastic
    /// and its rough-conductor vertices, each in a pass of their own.
    shading: LaneShading,
    plastic: LaneShading,
    rough: LaneShading,
    /// Its mirror and glass vertices, in a pass of their own (no light
    /// sample).
    delta: LaneShading,
}

impl<'a> Wavefront<'a> {
    pub(super) fn new(ctx: &'a PixelRenderer<'a>) -> Self {
        Wavefront {
            ctx,
            bins: Vec::new(),
            seen: Vec::new(),
            lanes: Vec::new(),
            cam: Vec::new(),
            alive: Vec::new(),
            buckets: Default::default(),
            class: surface_classes(ctx.tracer),
            hits: Vec::new(),
            shadows: Shadows::default(),
            blocked: Vec::new(),
            ext: Extensions::default(),
            lane_lights: LaneLights::new(ctx.tracer),
            shading: LaneShading::diffuse(),
            plastic: LaneShading::plastic(),
            rough: LaneShading::rough(),
            delta: LaneShading::delta(),
        }
    }

    /// Pixels per batch.
    pub(super) fn batch_pixels(&self) -> usize {
        (BATCH_PATHS / self.ctx.spp.max(1)).max(1)
    }

    /// Renders pixels `xs` of row y.
    pub(super) fn pixels(
        &mut self,
        xs: std::ops::Range<usize>,
        y: usize,
        stats: &mut PathStats,
    ) -> Vec<Pixel> {
        let ctx = self.ctx;
        let (spp, nb) = (ctx.spp, ctx.nb);
        let n = xs.len() * spp;
        self.bins.clear();
        self.bins.resize(n * nb, Rgb::ZERO);
        self.seen.clear();
        self.seen.resize(n, None);
        self.camera(xs.clone(), y, stats);
        while !self.alive.is_empty() {
            self.scatter(stats);
            self.resolve_shadows();
            self.arrive();
        }
        xs.enumerate()
            .map(|(i, _)| {
                let mut sums = PixelSums::new(ctx);
                for j in i * spp..(i + 1) * spp {
                    sums.push(&self.bins[j * nb..(j + 1) * nb], self.seen[j]);
                }
                sums.finish()
            })
            .collect()
    }

    /// Step 1: camera rays of every path, their first vertices, bounce 0.
    fn camera(&mut self, xs: std::ops::Range<usize>, y: usize, stats: &mut PathStats) {
        let (ctx, spp, nb) = (self.ctx, self.ctx.spp, self.ctx.nb);
        let tracer = ctx.tracer;
        let rays = &mut self.ext.rays;
        rays.clear();
        self.alive.clear();
        self.cam.clear();
        for x in xs.clone() {
            for s in 0..spp {
                let mut rng = ctx.stream(x, y, s);
                let (o, d) = ctx.camera_ray(x, y, s, &mut rng);
                stats.rays += 1;
                rays.push(
                    o.as_vec3a(),
                    d.as_vec3a(),
                    f32::INFINITY,
                    u32::MAX,
                    u32::MAX,
                );
                self.cam.push((rng, o, d));
            }
        }
        tracer.accel.closest_hits(rays, &mut self.hits);
        for (j, (mut rng, o, d)) in self.cam.drain(..).enumerate() {
            let bins = &mut self.bins[j * nb..(j + 1) * nb];
            let Some((v, patch)) = ctx.first_vertex(o, d, self.hits[j].as_ref(), &mut rng, bins)
            else {
                continue;
            };
            self.seen[j] = Some(patch);
            live(
                &mut self.alive,
                &mut self.buckets,
                &self.class,
                j,
                v.surface.0,
            );
            let lane = Lane {
                rng,
                st: tracer.path_start(v, Some(-d), bins),
            };
            match self.lanes.get_mut(j) {
                Some(slot) => *slot = lane,
                None => {
                    // Stale slots below j (paths that found nothing) are
                    // filled with this lane; they are never read.
                    let fill = j + 1 - self.lanes.len();
                    self.lanes.extend(std::iter::repeat_n(lane, fill));
                }
            }
        }
        self.group_alive();
    }

    /// The buckets of [`live`], class after class, into `alive`.
    fn group_alive(&mut self) {
        for b in &mut self.buckets {
            self.alive.extend_from_slice(b);
            b.clear();
        }
    }

    /// Step 2a: every live path scatters; shadow rays and scattered rays
    /// are queued. Diffuse vertices go to the lanes (when the lights
    /// allow), the others through the scalar steps.
    fn scatter(&mut self, stats: &mut PathStats) {
        let tracer = self.ctx.tracer;
        self.shadows.clear();
        self.ext.clear();
        self.shading.clear();
        self.plastic.clear();
        self.rough.clear();
        self.delta.clear();
        for &j in &self.alive {
            let lane = &mut self.lanes[j];
            let Some(m) = tracer.path_material(&mut lane.st, stats) else {
                continue;
            };
            if let Some(ll) = &self.lane_lights {
                if let Some(bsdf) = LaneBsdf::of(m, &lane.st, ll) {
                    let pass = match bsdf {
                        LaneBsdf::Plastic { .. } => &mut self.plastic,
                        LaneBsdf::Rough { .. } => &mut self.rough,
                        LaneBsdf::Mirror { .. } | LaneBsdf::Glass(_) => {
                            self.delta.push_delta(j, bsdf, lane);
                            continue;
                        }
                        _ => &mut self.shading,
                    };
                    pass.push(tracer, ll, j, bsdf, lane);
                    continue;
                }
            }
            let sc = tracer.scatter_at(&lane.st, m);
            if tracer.samples_lights(&sc) {
                let shadows = &mut self.shadows;
                tracer.sample_direct(&lane.st.v, &sc, &mut lane.rng, stats, |q, c| {
                    shadows.push(shadow_ray(&q), c);
                });
                shadows.end_estimate(j, lane.st.beta, lane.st.bin);
            }
            if let Some(ray) = tracer.path_extend(&mut lane.st, &sc, &mut lane.rng) {
                self.ext.push(j, ray, stats);
            }
        }
        if let Some(ll) = &self.lane_lights {
            let passes = [
                &mut self.shading,
                &mut self.plastic,
                &mut self.rough,
                &mut self.delta,
            ];
            for pass in passes {
                if !pass.is_empty() {
                    pass.shade(
                        tracer,
                        ll,
                        &mut self.lanes,
                        stats,
                        &mut self.shadows,
                        &mut self.ext,
                    );
                }
            }
        }
    }

    /// Step 2b: the batch's shadow rays; each estimate sums its unblocked
    /// samples in the order they were drawn and adds β·Σ to its path's bin.
    fn resolve_shadows(&mut self) {
        let nb = self.ctx.nb;
        let Shadows {
            rays,
            samples,
            estimates,
        } = &self.shadows;
        self.ctx.tracer.accel.occluded_many(rays, &mut self.blocked);
        let mut first = 0;
        for &(j, beta, bin, end) in estimates {
            let mut sum = Rgb::ZERO;
            for &(q, c) in &samples[first..end] {
                if q.is_none_or(|i| !self.blocked[i as usize]) {
                    sum += c;
                }
            }
            first = end;
            add(&mut self.bins[j * nb..(j + 1) * nb], bin, beta * sum);
        }
    }

    /// Step 2c: the batch's scattered rays; each path takes what its ray
    /// found, and the survivors form the next bounce's list.
    fn arrive(&mut self) {
        let (tracer, nb) = (self.ctx.tracer, self.ctx.nb);
        tracer.accel.closest_hits(&self.ext.rays, &mut self.hits);
        self.alive.clear();
        for (&(j, ref ray), hit) in self.ext.paths.iter().zip(&self.hits) {
            let lane = &mut self.lanes[j];
            let bins = &mut self.bins[j * nb..(j + 1) * nb];
            if tracer.path_arrive(&mut lane.st, ray, hit.as_ref(), &mut lane.rng, bins) {
                let surface = lane.st.v.surface.0;
                live(&mut self.alive, &mut self.buckets, &self.class, j, surface);
            }
        }
        self.group_alive();
    }
}

/// Path `j`, standing on `surface`, lives on to the next bounce: into its
/// class's bucket (`class`: [`surface_classes`]), or straight into `alive`
/// where the scene has one class. [`Wavefront::group_alive`] then lines
/// the buckets up, so that step 2a takes each class's branches in one
/// run, where a batch in path order would switch between them at random,
/// path after path (a mispredicted branch each time). Each path keeps its
/// own stream and bins, so the order changes no result.
#[inline]
fn live(
    alive: &mut Vec<usize>,
    buckets: &mut [Vec<usize>; CLASSES],
    class: &[u8],
    j: usize,
    surface: u32,
) {
    match class.get(surface as usize) {
        Some(&c) => buckets[c as usize].push(j),
        None => alive.push(j),
    }
}

/// How many [`surface_class`]es there are.
const CLASSES: usize = 5;

/// Each surface's [`surface_class`], or nothing where the scene has only one.
fn surface_classes(tracer: &super::Tracer) -> Vec<u8> {
    let scene = tracer.scene;
    let class: Vec<u8> = (scene.surfaces.iter())
        .map(|s| surface_class(scene.materials[s.material.0 as usize].bsdf.as_ref()))
        .collect();
    if class.iter().all(|&c| c == class[0]) {
        Vec::new()
    } else {
        class
    }
}

/// The class of a surface's BSDF for [`Wavefront::group_alive`]: diffuse,
/// plastic, rough conductor, smooth conductor, glass (one per lane pass
/// and kernel branch; the light's emission does not matter, only how the
/// vertex scatters).
fn surface_class(bsdf: Option<&Bsdf>) -> u8 {
    match bsdf {
        None | Some(Bsdf::Diffuse(_)) => 0,
        Some(Bsdf::Plastic(_)) => 1,
        Some(Bsdf::RoughConductor(_)) => 2,
        Some(Bsdf::Conductor(_)) => 3,
        Some(Bsdf::Dielectric(_)) => 4,
    }
}

/// The shadow ray of a next-event sample as [`Shadows::push`] takes it, or
/// `None` where the segment is empty (nothing can block it, as in
/// [`crate::accel::Accel::occluded_between`]).
fn shadow_ray(q: &Shadow) -> Option<(Vec3A, Vec3A, f32, u32, u32)> {
    Some(match *q {
        Shadow::Between {
            p,
            n_p,
            id_p,
            q,
            n_q,
            id_q,
        } => {
            let (o, dir, len) = between_ray(p, n_p, q, n_q)?;
            (o, dir, len, id_p, id_q)
        }
        Shadow::Ray { o, dir, t_max, id } => (o, dir, t_max, id, u32::MAX),
    })
}
