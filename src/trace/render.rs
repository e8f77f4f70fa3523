//! Camera renders: a pinhole camera, box-filtered pixels, stratified
//! samples, one image per bounce k = 0..=K plus `rest` and the total.
//!
//! Pixel (x, y) draws all its samples from the stream (seed, pixel index),
//! and rows are rendered in parallel, so the images are bit-identical
//! whatever the thread count.

use super::{Mode, PathStats, Tracer};
use crate::camera::{Image, RayGen};
use crate::radiance::{Rgb, CHANNELS};
use crate::sampling::{Pcg32, RandomStream};
use crate::scene::{Camera, SurfaceId};
use crate::stats::accum::{stderr_of_mean, PowerSums, Welford};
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

/// Renders the camera's view with `spp` samples per pixel (stratified on a
/// √spp × √spp grid when spp is a square, else independent uniform).
pub fn render(tracer: &Tracer, cam: &Camera, spp: usize, progress: bool) -> RenderResult {
    render_impl(tracer, cam, spp, None, progress).0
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
    render_impl(tracer, cam, spp, Some(op), progress)
}

fn render_impl(
    tracer: &Tracer,
    cam: &Camera,
    spp: usize,
    op: Option<&[Vec<Rgb>]>,
    progress: bool,
) -> (RenderResult, Vec<ImageCheck>) {
    let start = std::time::Instant::now();
    let (w, h) = (cam.resolution[0] as usize, cam.resolution[1] as usize);
    let nb = tracer.cfg.max_bounces + 2;
    let gen = RayGen::new(cam);
    let root = (spp as f64).sqrt().round() as usize;
    let stratified = root * root == spp;
    let bar = crate::progress::progress_bar(progress, h as u64, "render");
    let n_op = op.map_or(0, |o| o.len().min(nb - 1));
    // Per row: per pixel, per bin mean and standard error, the same of the
    // total, rays, and the paired z-scores against the operator.
    type Row = (
        Vec<[f32; 3]>,
        Vec<[f32; 3]>,
        Vec<[f32; 3]>,
        Vec<[f32; 3]>,
        u64,
        Vec<f64>,
    );
    let rows: Vec<Row> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut means = vec![[0.0f32; 3]; w * nb];
            let mut ses = vec![[0.0f32; 3]; w * nb];
            let mut tot = vec![[0.0f32; 3]; w];
            let mut tot_se = vec![[0.0f32; 3]; w];
            let mut stats = PathStats::default();
            let mut bins = vec![Rgb::ZERO; nb];
            // z per pixel and bounce (channel 0..3 flattened), NaN when untestable.
            let mut zs = vec![f64::NAN; w * n_op * 3];
            for x in 0..w {
                // Paired differences (Welford), their contributing samples,
                // and the sums and squares of every bin and of the total.
                let mut diff = vec![[Welford::new(); 3]; n_op];
                let mut events = vec![0u32; n_op];
                let mut rng = Pcg32::for_item(tracer.cfg.seed, (y * w + x) as u64, 0x5eed);
                let mut sums = vec![[PowerSums::default(); 3]; nb];
                let mut tot_sums = [PowerSums::default(); 3];
                for s in 0..spp {
                    let (jx, jy) = if stratified {
                        (
                            ((s % root) as f64 + rng.next_f64()) / root as f64,
                            ((s / root) as f64 + rng.next_f64()) / root as f64,
                        )
                    } else {
                        (rng.next_f64(), rng.next_f64())
                    };
                    let (o, d) = gen.ray(x as f64 + jx, y as f64 + jy);
                    bins.iter_mut().for_each(|b| *b = Rgb::ZERO);
                    stats.rays += 1;
                    let mut seen: Option<usize> = None;
                    if let Some(hit) = tracer.accel.closest_hit(
                        o.as_vec3a(),
                        d.as_vec3a(),
                        f32::INFINITY,
                        u32::MAX,
                    ) {
                        if hit.front {
                            let surface = SurfaceId(hit.id);
                            let patch =
                                tracer
                                    .patches
                                    .locate(surface, hit.s as f64, hit.t_param as f64);
                            seen = Some(patch.0 as usize);
                            let v = match tracer.cfg.mode {
                                Mode::Continuous => super::Vertex {
                                    p: o + d * hit.t as f64,
                                    n: tracer.patches.patches[patch.0 as usize].normal,
                                    surface,
                                    patch,
                                },
                                Mode::Discrete => tracer.uniform_point_on_patch(patch, &mut rng),
                            };
                            tracer.trace_from(v, &mut rng, &mut bins, &mut stats);
                        }
                    }
                    // Sums and sums of squares of the bins and the total
                    // (PowerSums: f64 keeps the cancellation harmless at
                    // these magnitudes), Welford for the paired differences.
                    let mut t = Rgb::ZERO;
                    for k in 0..nb {
                        for c in 0..CHANNELS {
                            sums[k][c].push(bins[k][c]);
                            t[c] += bins[k][c];
                        }
                    }
                    for c in 0..CHANNELS {
                        tot_sums[c].push(t[c]);
                    }
                    if let Some(op) = op {
                        for k in 0..n_op {
                            if !bins[k].is_black() {
                                events[k] += 1;
                            }
                            let o = seen.map_or(Rgb::ZERO, |p| op[k][p]);
                            for c in 0..CHANNELS {
                                diff[k][c].push(bins[k][c] - o[c]);
                            }
                        }
                    }
                }
                for k in 0..n_op {
                    for c in 0..CHANNELS {
                        let se = diff[k][c].stderr();
                        // Too few contributing samples: the mean is far from
                        // normal (see crate::verify::MIN_EVENTS); untested.
                        if se > 0.0 && events[k] >= crate::verify::MIN_EVENTS {
                            zs[(x * n_op + k) * 3 + c] = diff[k][c].mean() / se;
                        }
                    }
                }
                // Sums → (mean, standard error) per channel, as f32.
                let n = spp as u64;
                let moments = |p: &[PowerSums; 3]| -> ([f32; 3], [f32; 3]) {
                    let m = p.map(|q| q.moments(n));
                    (
                        m.map(|(mean, _)| mean as f32),
                        m.map(|(_, m2)| stderr_of_mean(m2, n) as f32),
                    )
                };
                for k in 0..nb {
                    (means[x * nb + k], ses[x * nb + k]) = moments(&sums[k]);
                }
                (tot[x], tot_se[x]) = moments(&tot_sums);
            }
            bar.inc(1);
            (means, ses, tot, tot_se, stats.rays, zs)
        })
        .collect();
    bar.finish_and_clear();
    let mut bounce = vec![Image::new(w as u32, h as u32); nb];
    let mut stderr = vec![Image::new(w as u32, h as u32); nb];
    let mut total = Image::new(w as u32, h as u32);
    let mut stderr_total = Image::new(w as u32, h as u32);
    let mut rays = 0;
    // Paired z statistics per bounce (over pixels and channels).
    let mut acc = vec![(0usize, 0.0f64, 0.0f64, 0usize); n_op];
    for (y, (means, ses, tot, tot_se, r, zs)) in rows.into_iter().enumerate() {
        rays += r;
        for (idx, z) in zs.iter().enumerate() {
            if z.is_finite() {
                let k = (idx / 3) % n_op.max(1);
                let a = &mut acc[k];
                a.0 += 1;
                a.1 += z;
                a.2 += z * z;
                if z.abs() > 3.0 {
                    a.3 += 1;
                }
            }
        }
        for x in 0..w {
            for k in 0..nb {
                bounce[k].data[y * w + x] = means[x * nb + k];
                stderr[k].data[y * w + x] = ses[x * nb + k];
            }
            total.data[y * w + x] = tot[x];
            stderr_total.data[y * w + x] = tot_se[x];
        }
    }
    let checks = acc
        .iter()
        .enumerate()
        .map(|(k, a)| ImageCheck {
            k,
            pixels: a.0,
            mean_z: a.1 / a.0.max(1) as f64,
            mean_z2: a.2 / a.0.max(1) as f64,
            frac_abs_z_above_3: a.3 as f64 / a.0.max(1) as f64,
        })
        .collect();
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
