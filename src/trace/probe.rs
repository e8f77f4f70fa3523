//! The patch probe: for every patch i, the patch-averaged outgoing radiance
//! per bounce with its standard error — the quantity the operator computes.
//!
//! Each sample is an independent path from a uniform point on patch i (the
//! integrator then cosine-samples directions), so the standard error comes
//! from the samples' own moments (channel covariance, third moments) without batching; sample s of
//! patch i draws from the stream (seed, i, s), so the result does not depend
//! on the thread count.

use super::{PathStats, Tracer};
use crate::patches::PatchId;
use crate::radiance::Rgb;
use crate::sampling::{Pcg32, RandomStream};
use crate::stats::moments::{MomentSummary, Moments3};
use rayon::prelude::*;

/// Per-patch, per-bounce estimates.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ProbeResult {
    /// moments[i][k]: mean, channel covariance and third moments of one
    /// path's bounce-k contribution on patch i (what the verdict tests).
    #[serde(skip)]
    pub moments: Vec<Vec<MomentSummary>>,
    /// mean[i][k]: estimate of bounce k on patch i; k = K+1 is `rest`.
    pub mean: Vec<Vec<Rgb>>,
    /// Standard error of each mean.
    pub stderr: Vec<Vec<Rgb>>,
    /// nonzero[i][k]: samples of patch i with a non-zero bounce-k contribution
    /// (the z-test needs enough of them for its normal approximation).
    pub nonzero: Vec<Vec<u32>>,
    /// Samples per patch.
    pub samples: usize,
    /// Rays cast in total.
    pub rays: u64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Runs `samples` paths per patch.
pub fn probe_patches(tracer: &Tracer, samples: usize, progress: bool) -> ProbeResult {
    let start = std::time::Instant::now();
    let n = tracer.patches.len();
    let (moments, rays) = moments_per_item(
        tracer,
        n,
        samples,
        |i| i as u64,
        |i, rng, bins, stats| {
            let v = tracer.uniform_point_on_patch(PatchId(i as u32), rng);
            tracer.trace_from(v, rng, bins, stats);
        },
        progress,
        "patch probe",
    );
    ProbeResult::from_moments(moments, samples, rays, start.elapsed().as_secs_f64())
}

/// The Monte Carlo driver of every probe: for each item i of n, `samples`
/// independent paths, sample s drawing from the stream (seed, stream(i), s)
/// and traced by `path(i, rng, bins, stats)` into per-bounce bins
/// (K+2 of them, `rest` last). Returns, per item and bin, the moments of one
/// path's 3-channel contribution, and the rays cast; independent of the
/// thread count.
pub(crate) fn moments_per_item(
    tracer: &Tracer,
    n: usize,
    samples: usize,
    stream: impl Fn(usize) -> u64 + Sync,
    path: impl Fn(usize, &mut Pcg32, &mut [Rgb], &mut PathStats) + Sync,
    progress: bool,
    label: &str,
) -> (Vec<Vec<MomentSummary>>, u64) {
    let nb = tracer.cfg.max_bounces + 2;
    let seed = tracer.cfg.seed;
    let bar = crate::progress::progress_bar(progress, n as u64, label);
    let per_item: Vec<(Vec<MomentSummary>, u64)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut acc = vec![Moments3::default(); nb];
            let mut bins = vec![Rgb::ZERO; nb];
            let mut stats = PathStats::default();
            let item_stream = stream(i);
            for s in 0..samples {
                let mut rng = Pcg32::for_item(seed, item_stream, s as u64);
                bins.iter_mut().for_each(|b| *b = Rgb::ZERO);
                path(i, &mut rng, &mut bins, &mut stats);
                for (a, b) in acc.iter_mut().zip(&bins) {
                    a.push(*b);
                }
            }
            bar.inc(1);
            (acc.iter().map(Moments3::summary).collect(), stats.rays)
        })
        .collect();
    bar.finish_and_clear();
    let rays = per_item.iter().map(|p| p.1).sum();
    (per_item.into_iter().map(|p| p.0).collect(), rays)
}

impl ProbeResult {
    /// The result from its per-item, per-bounce moments.
    pub fn from_moments(
        moments: Vec<Vec<MomentSummary>>,
        samples: usize,
        rays: u64,
        seconds: f64,
    ) -> Self {
        let mean = moments
            .iter()
            .map(|m| m.iter().map(|s| s.mean).collect())
            .collect();
        let stderr = moments
            .iter()
            .map(|m| m.iter().map(MomentSummary::stderr).collect())
            .collect();
        let nonzero = moments
            .iter()
            .map(|m| m.iter().map(|s| s.nonzero as u32).collect())
            .collect();
        ProbeResult {
            moments,
            mean,
            stderr,
            nonzero,
            samples,
            rays,
            seconds,
        }
    }
}
