//! Camera renders: a pinhole camera, box-filtered pixels, stratified
//! samples, one image per bounce k = 0..=K plus `rest` and the total.
//!
//! Sample s of pixel (x, y) draws from the stream (seed, pixel index, s),
//! and rows are rendered in parallel, so the images are bit-identical
//! whatever the thread count. The scalar and the wavefront integrator
//! ([`Integrator`]) have the same expectation; their images are the same
//! bit for bit where the wavefront shades no vertex over f32 lanes.

use super::{Mode, PathStats, Tracer, Vertex};
use crate::accel::Hit;
use crate::camera::{Image, RayGen};
use crate::radiance::{Rgb, CHANNELS};
use crate::sampling::{Pcg32, RandomStream};
use crate::scene::{Camera, SurfaceId};
use crate::stats::accum::{stderr_of_mean, PowerSums, Welford};
use glam::DVec3;
use rayon::prelude::*;

/// The images of one render.
#[derive(Clone, Debug)]
pub struct RenderResult {
    /// bounce[k] for k = 0..=K, then `rest` at index K+1.
    pub bounce: Vec<Image>,
    /// Sum of all bins.
    pub total: Image,
    /// Per-pixel standard error of the total (from the samples' variance).
    pub stderr_total: Image,
    /// Per-bin per-pixel standard error.
    pub stderr: Vec<Image>,
    /// Samples per pixel.
    pub spp: usize,
    /// Paths traced.
    pub paths: u64,
    /// Rays cast (camera, continuation and shadow).
    pub rays: u64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Per-bounce agreement of a discrete-mode render with the operator's
/// camera image, from paired differences (see [`render_paired`]).
#[derive(Clone, Debug, serde::Serialize)]
pub struct ImageCheck {
    /// Bounce k.
    pub k: usize,
    /// Pixels with a non-zero standard error of the difference.
    pub pixels: usize,
    /// Mean of z over those pixels (0 without bias).
    pub mean_z: f64,
    /// Mean of z² (1 with honest error bars).
    pub mean_z2: f64,
    /// Fraction of pixels with |z| > 3 (0.27% expected).
    pub frac_abs_z_above_3: f64,
}

/// Bytes per pixel a render with `bins` images (bounces 0..=K and rest)
/// holds at its peak: each row's results (mean and standard error per bin
/// as f32, the paired z per bin as f64 with an operator, totals, three Vec
/// headers), then the images (mean and standard error per bin, total and
/// its standard error), and one EXR being encoded.
pub fn render_bytes_per_pixel(bins: usize, with_operator: bool) -> u128 {
    let bins = bins as u128;
    let rows = 12 * bins + 12 * bins + if with_operator { 24 * bins } else { 0 } + 24 + 72;
    let images = 24 * bins + 24;
    rows + images + 15
}

/// Refuses, before anything is allocated, a `resolution` whose render does
/// not fit in 90% of `available` bytes (the budget of
/// [`crate::solve::check_memory`]); the message gives the largest
/// resolution of the same aspect that fits, and `field`, what to change.
pub fn check_render_memory(
    resolution: [u32; 2],
    bins: usize,
    with_operator: bool,
    available: u128,
    field: &str,
) -> crate::error::Result<()> {
    let [w, h] = resolution;
    let pixels = w as u128 * h as u128;
    let per_pixel = render_bytes_per_pixel(bins, with_operator);
    let budget = available / 10 * 9;
    if pixels * per_pixel <= budget {
        return Ok(());
    }
    let fit = budget / per_pixel;
    let scale = (fit as f64 / pixels as f64).sqrt();
    let (w2, h2) = (
        ((w as f64 * scale).floor() as u32).max(1),
        ((h as f64 * scale).floor() as u32).max(1),
    );
    let gib = |b: u128| b as f64 / (1u128 << 30) as f64;
    Err(crate::error::Error::refused(format!(
        "a {w}×{h} image with {bins} bins needs {:.1} GiB ({per_pixel} bytes per pixel), but only {:.1} GiB is available; at most {fit} pixels fit, e.g. {w2}×{h2} at the same aspect — lower {field} (or the bounces binned)",
        gib(pixels * per_pixel),
        gib(available),
    )))
}

/// How a render traces its paths: the same estimator, the speed differs.
/// The wavefront shades diffuse vertices over f32 lanes (`trace::lanes`),
/// so its images agree with the scalar one's in distribution, and bit for
/// bit where no vertex goes through the lanes (tests/trace.rs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Integrator {
    /// One path after another ([`Tracer::trace_path`]).
    Scalar,
    /// Batches of paths advanced bounce by bounce with batched ray queries
    /// and the diffuse shading over lanes (`trace::wavefront`); the default.
    Wavefront,
}

/// Renders the camera's view with `spp` samples per pixel (stratified on a
/// √spp × √spp grid when spp is a square, else independent uniform), with
/// the wavefront integrator.
pub fn render(tracer: &Tracer, cam: &Camera, spp: usize, progress: bool) -> RenderResult {
    render_with(tracer, cam, spp, Integrator::Wavefront, progress)
}

/// [`render`] with a chosen integrator.
pub fn render_with(
    tracer: &Tracer,
    cam: &Camera,
    spp: usize,
    integrator: Integrator,
    progress: bool,
) -> RenderResult {
    render_impl(tracer, cam, spp, None, integrator, progress).0
}

/// A render that also checks itself against the operator's terms
/// `op[k][patch]`: each sample's bounce-k value minus the operator's value
/// of the patch its camera ray hit. In discrete mode the expectation of that
/// difference is exactly 0 for every sample, so per pixel
/// z = mean(d)/stderr(d) needs no reference image and no filter model.
pub fn render_paired(
    tracer: &Tracer,
    cam: &Camera,
    spp: usize,
    op: &[Vec<Rgb>],
    progress: bool,
) -> (RenderResult, Vec<ImageCheck>) {
    render_impl(tracer, cam, spp, Some(op), Integrator::Wavefront, progress)
}

/// Fewest contributing samples for a pixel of the camera check to enter its
/// z-statistics: with fewer the mean of the paired differences is far from
/// normal (the camera check is reported, not part of the verdict).
pub const MIN_EVENTS: u32 = 200;

fn render_impl(
    tracer: &Tracer,
    cam: &Camera,
    spp: usize,
    op: Option<&[Vec<Rgb>]>,
    integrator: Integrator,
    progress: bool,
) -> (RenderResult, Vec<ImageCheck>) {
    let start = std::time::Instant::now();
    let (w, h) = (cam.resolution[0] as usize, cam.resolution[1] as usize);
    let nb = tracer.cfg.max_bounces + 2;
    let root = (spp as f64).sqrt().round() as usize;
    let ctx = PixelRenderer {
        tracer,
        gen: RayGen::new(cam),
        width: w,
        spp,
        root,
        stratified: root * root == spp,
        nb,
        op: op.map(|o| &o[..o.len().min(nb - 1)]),
    };
    let bar = crate::progress::progress_bar(progress, h as u64, "render");
    // One wavefront's buffers per rayon job, reused row after row (each
    // batch clears what it reads, so the rows do not depend on which job
    // renders them).
    let rows: Vec<(Vec<Pixel>, u64)> = (0..h)
        .into_par_iter()
        .map_init(
            || {
                (integrator == Integrator::Wavefront)
                    .then(|| super::wavefront::Wavefront::new(&ctx))
            },
            |wf, y| {
                let mut stats = PathStats::default();
                // `wf` is Some exactly with the wavefront integrator.
                let row = match wf {
                    None => {
                        let mut bins = vec![Rgb::ZERO; nb];
                        (0..w)
                            .map(|x| ctx.pixel(x, y, &mut bins, &mut stats))
                            .collect()
                    }
                    Some(wf) => {
                        let step = wf.batch_pixels();
                        let mut row = Vec::with_capacity(w);
                        for x0 in (0..w).step_by(step) {
                            row.extend(wf.pixels(x0..(x0 + step).min(w), y, &mut stats));
                        }
                        row
                    }
                };
                bar.inc(1);
                (row, stats.rays)
            },
        )
        .collect();
    bar.finish_and_clear();
    let mut bounce = vec![Image::new(w as u32, h as u32); nb];
    let mut stderr = vec![Image::new(w as u32, h as u32); nb];
    let mut total = Image::new(w as u32, h as u32);
    let mut stderr_total = Image::new(w as u32, h as u32);
    let mut rays = 0;
    for (y, (row, r)) in rows.iter().enumerate() {
        rays += r;
        for (x, px) in row.iter().enumerate() {
            for k in 0..nb {
                bounce[k].data[y * w + x] = px.mean[k];
                stderr[k].data[y * w + x] = px.stderr[k];
            }
            total.data[y * w + x] = px.total;
            stderr_total.data[y * w + x] = px.stderr_total;
        }
    }
    let n_op = ctx.op.map_or(0, |o| o.len());
    let checks = image_checks(rows.iter().flat_map(|r| &r.0), n_op);
    let result = RenderResult {
        bounce,
        total,
        stderr_total,
        stderr,
        spp,
        paths: (w * h * spp) as u64,
        rays,
        seconds: start.elapsed().as_secs_f64(),
    };
    (result, checks)
}

/// One pixel's result: per bin and for the total, mean and standard error
/// per channel (f32, as the images store them), and the paired z per bounce
/// and channel against the operator (NaN where untested).
pub(super) struct Pixel {
    mean: Vec<[f32; 3]>,
    stderr: Vec<[f32; 3]>,
    total: [f32; 3],
    stderr_total: [f32; 3],
    z: Vec<[f64; 3]>,
}

/// Mean z, mean z² and the share of |z| > 3 per bounce over the pixels and
/// channels that were tested.
fn image_checks<'a>(pixels: impl Iterator<Item = &'a Pixel>, n_op: usize) -> Vec<ImageCheck> {
    let mut acc = vec![(0usize, 0.0f64, 0.0f64, 0usize); n_op];
    for px in pixels {
        for (a, zk) in acc.iter_mut().zip(&px.z) {
            for &z in zk.iter().filter(|z| z.is_finite()) {
                a.0 += 1;
                a.1 += z;
                a.2 += z * z;
                if z.abs() > 3.0 {
                    a.3 += 1;
                }
            }
        }
    }
    acc.iter()
        .enumerate()
        .map(|(k, a)| ImageCheck {
            k,
            pixels: a.0,
            mean_z: a.1 / a.0.max(1) as f64,
            mean_z2: a.2 / a.0.max(1) as f64,
            frac_abs_z_above_3: a.3 as f64 / a.0.max(1) as f64,
        })
        .collect()
}

/// What rendering one pixel needs.
pub(super) struct PixelRenderer<'a> {
    pub(super) tracer: &'a Tracer<'a>,
    gen: RayGen,
    /// Image width in pixels.
    pub(super) width: usize,
    pub(super) spp: usize,
    root: usize,
    stratified: bool,
    pub(super) nb: usize,
    /// The operator's terms op[k][patch] for the paired check.
    op: Option<&'a [Vec<Rgb>]>,
}

/// One pixel's sums over its samples, in sample order: the power sums of
/// every bin and of the total, and the paired differences against the
/// operator.
pub(super) struct PixelSums<'a> {
    ctx: &'a PixelRenderer<'a>,
    /// Sums and sums of squares of the bins and the total (PowerSums: f64
    /// keeps the cancellation harmless at these magnitudes), Welford for
    /// the paired differences, and the samples that contributed to each.
    sums: Vec<[PowerSums; 3]>,
    tot_sums: [PowerSums; 3],
    diff: Vec<[Welford; 3]>,
    events: Vec<u32>,
}

impl<'a> PixelSums<'a> {
    pub(super) fn new(ctx: &'a PixelRenderer<'a>) -> Self {
        let n_op = ctx.op.map_or(0, |o| o.len());
        PixelSums {
            ctx,
            sums: vec![[PowerSums::default(); 3]; ctx.nb],
            tot_sums: [PowerSums::default(); 3],
            diff: vec![[Welford::new(); 3]; n_op],
            events: vec![0u32; n_op],
        }
    }

    /// Adds one sample: its bins and the patch its camera ray saw.
    pub(super) fn push(&mut self, bins: &[Rgb], seen: Option<usize>) {
        push_power_sums(&mut self.sums, &mut self.tot_sums, bins);
        if let Some(op) = self.ctx.op {
            for k in 0..self.diff.len() {
                if !bins[k].is_black() {
                    self.events[k] += 1;
                }
                let o = seen.map_or(Rgb::ZERO, |p| op[k][p]);
                for c in 0..CHANNELS {
                    self.diff[k][c].push(bins[k][c] - o[c]);
                }
            }
        }
    }

    /// The pixel's means, standard errors and paired z.
    pub(super) fn finish(self) -> Pixel {
        let z = (0..self.diff.len())
            .map(|k| {
                std::array::from_fn(|c| {
                    let se = self.diff[k][c].stderr();
                    if se > 0.0 && self.events[k] >= MIN_EVENTS {
                        self.diff[k][c].mean() / se
                    } else {
                        f64::NAN
                    }
                })
            })
            .collect();
        // Sums → (mean, standard error) per channel, as f32.
        let n = self.ctx.spp as u64;
        let moments = |p: &[PowerSums; 3]| -> ([f32; 3], [f32; 3]) {
            let m = p.map(|q| q.moments(n));
            (
                m.map(|(mean, _)| mean as f32),
                m.map(|(_, m2)| stderr_of_mean(m2, n) as f32),
            )
        };
        let (mean, stderr) = self.sums.iter().map(moments).unzip();
        let (total, stderr_total) = moments(&self.tot_sums);
        Pixel {
            mean,
            stderr,
            total,
            stderr_total,
            z,
        }
    }
}

/// Adds one sample's bins to the per-bin power sums and their total to
/// `tot`. Every bin is added, black or not, without a branch: a black bin
/// adds exactly +0 to Σx, Σx² and the total (s + (±0) = s for every s the
/// sums can hold: they start at +0 and round to nearest, so they are never
/// −0), so the sums are the same bits as with black bins skipped, and the
/// loop has no unpredictable branch (most of a path's K + 2 bins are black,
/// at random).
fn push_power_sums(sums: &mut [[PowerSums; 3]], tot: &mut [PowerSums; 3], bins: &[Rgb]) {
    let mut t = Rgb::ZERO;
    for (sk, b) in sums.iter_mut().zip(bins.iter()) {
        for c in 0..CHANNELS {
            sk[c].push(b[c]);
        }
        t += *b;
    }
    for c in 0..CHANNELS {
        tot[c].push(t[c]);
    }
}

impl PixelRenderer<'_> {
    /// The random stream of sample s of pixel (x, y): (seed, pixel index,
    /// sample), so that a sample's numbers do not depend on which samples
    /// are traced before it (the wavefront traces them side by side).
    pub(super) fn stream(&self, x: usize, y: usize, s: usize) -> Pcg32 {
        let pixel = (y * self.width + x) as u64;
        Pcg32::for_item(self.tracer.cfg.seed, pixel, 0x5eed_0000_0000 | s as u64)
    }

    /// All samples of pixel (x, y), one path after another.
    fn pixel(&self, x: usize, y: usize, bins: &mut [Rgb], stats: &mut PathStats) -> Pixel {
        let mut sums = PixelSums::new(self);
        for s in 0..self.spp {
            bins.iter_mut().for_each(|b| *b = Rgb::ZERO);
            let mut rng = self.stream(x, y, s);
            let seen = self.sample(x, y, s, &mut rng, bins, stats);
            sums.push(bins, seen);
        }
        sums.finish()
    }

    /// The camera ray of sample s of pixel (x, y): jittered in the pixel,
    /// stratified on the √spp grid when spp is a square.
    pub(super) fn camera_ray(
        &self,
        x: usize,
        y: usize,
        s: usize,
        rng: &mut Pcg32,
    ) -> (DVec3, DVec3) {
        let root = self.root;
        let (jx, jy) = if self.stratified {
            (
                ((s % root) as f64 + rng.next_f64()) / root as f64,
                ((s / root) as f64 + rng.next_f64()) / root as f64,
            )
        } else {
            (rng.next_f64(), rng.next_f64())
        };
        self.gen.ray(x as f64 + jx, y as f64 + jy)
    }

    /// What the camera ray (o, d) found (`hit`): the path's first vertex
    /// and the patch it lies on, or `None` (the environment seen directly,
    /// bounce 0, added to `bins`; or a one-sided back face, black).
    pub(super) fn first_vertex(
        &self,
        o: DVec3,
        d: DVec3,
        hit: Option<&Hit>,
        rng: &mut Pcg32,
        bins: &mut [Rgb],
    ) -> Option<(Vertex, usize)> {
        let tracer = self.tracer;
        let Some(hit) = hit else {
            // The environment seen directly is bounce 0.
            if let Some(env) = &tracer.scene.environment {
                bins[0] += env.eval(d);
            }
            return None;
        };
        let surface = SurfaceId(hit.id);
        if !hit.front && tracer.absorbs_at_back(surface) {
            return None; // one-sided: a back face is black (glass is entered)
        }
        let patch = tracer
            .patches
            .locate(surface, hit.s as f64, hit.t_param as f64);
        let v = match tracer.cfg.mode {
            Mode::Continuous => Vertex {
                p: o + d * hit.t as f64,
                n: tracer.patch_normal(patch),
                surface,
                patch,
            },
            Mode::Discrete => tracer.uniform_point_on_patch(patch, rng),
        };
        Some((v, patch.0 as usize))
    }

    /// Sample s of pixel (x, y): the camera ray and the path from its first
    /// hit, added to `bins`; returns the patch the camera ray saw.
    fn sample(
        &self,
        x: usize,
        y: usize,
        s: usize,
        rng: &mut Pcg32,
        bins: &mut [Rgb],
        stats: &mut PathStats,
    ) -> Option<usize> {
        let (o, d) = self.camera_ray(x, y, s, rng);
        stats.rays += 1;
        let hit =
            self.tracer
                .accel
                .closest_hit(o.as_vec3a(), d.as_vec3a(), f32::INFINITY, u32::MAX);
        let (v, patch) = self.first_vertex(o, d, hit.as_ref(), rng, bins)?;
        self.tracer.trace_path(v, Some(-d), rng, bins, stats);
        Some(patch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The branch-free sums equal, bit for bit, the sums with black bins
    /// (all channels ±0) skipped, on samples mixing black bins, −0
    /// channels and values of very different magnitudes.
    #[test]
    fn power_sums_with_black_bins_added_are_the_skipped_sums() {
        let mut rng = Pcg32::for_item(3, 1, 4);
        let nb = 10;
        let (mut a, mut at) = (
            vec![[PowerSums::default(); 3]; nb],
            [PowerSums::default(); 3],
        );
        let (mut b, mut bt) = (a.clone(), at);
        let mut blacks = 0;
        for _ in 0..5000 {
            let bins: Vec<Rgb> = (0..nb)
                .map(|_| match rng.below(4) {
                    0 => Rgb([0.0; 3]),
                    1 => Rgb([-0.0, 0.0, -0.0]),
                    2 => Rgb([rng.next_f64() * 1e-12, -0.0, rng.next_f64() * 30.0]),
                    _ => Rgb([rng.next_f64(), rng.next_f64() * 1e6, rng.next_f64()]),
                })
                .collect();
            push_power_sums(&mut a, &mut at, &bins);
            // The reference: black bins skipped.
            let mut t = Rgb::ZERO;
            for (sk, bin) in b.iter_mut().zip(&bins) {
                if bin.is_black() {
                    blacks += 1;
                    continue;
                }
                for c in 0..CHANNELS {
                    sk[c].push(bin[c]);
                }
                t += *bin;
            }
            for c in 0..CHANNELS {
                bt[c].push(t[c]);
            }
        }
        assert!(blacks > 10_000, "the samples hold black bins ({blacks})");
        let bits = |p: &PowerSums| (p.sum.to_bits(), p.sum_sq.to_bits());
        for (x, y) in a
            .iter()
            .flatten()
            .chain(&at)
            .zip(b.iter().flatten().chain(&bt))
        {
            assert_eq!(bits(x), bits(y));
        }
    }
}
