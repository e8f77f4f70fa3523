//! The patch probe: for every patch i, the patch-averaged outgoing radiance
//! per bounce with its standard error — the quantity the operator computes.
//!
//! Each sample is an independent path from a uniform point on patch i (the
//! integrator then cosine-samples directions), so the standard error comes
//! from the samples' own variance (Welford) without batching; sample s of
//! patch i draws from the stream (seed, i, s), so the result does not depend
//! on the thread count.

use super::{PathStats, Tracer};
use crate::patches::PatchId;
use crate::sampling::Pcg32;
use rayon::prelude::*;

/// Per-patch, per-bounce estimates.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ProbeResult {
    /// mean[i][k]: estimate of bounce k on patch i; k = K+1 is `rest`.
    pub mean: Vec<Vec<[f64; 3]>>,
    /// Standard error of each mean.
    pub stderr: Vec<Vec<[f64; 3]>>,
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
    let nb = tracer.cfg.max_bounces + 2;
    let bar = crate::operator::transport::progress_bar(progress, n as u64, "patch probe");
    // Per patch: means, standard errors, contributing samples, rays.
    type PatchStats = (Vec<[f64; 3]>, Vec<[f64; 3]>, Vec<u32>, u64);
    let per_patch: Vec<PatchStats> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut mean = vec![[0.0f64; 3]; nb];
            let mut m2 = vec![[0.0f64; 3]; nb];
            let mut nonzero = vec![0u32; nb];
            let mut bins = vec![[0.0f64; 3]; nb];
            let mut stats = PathStats::default();
            for s in 0..samples {
                let mut rng = Pcg32::for_item(tracer.cfg.seed, i as u64, s as u64);
                bins.iter_mut().for_each(|b| *b = [0.0; 3]);
                let v = tracer.uniform_point_on_patch(PatchId(i as u32), &mut rng);
                tracer.trace_from(v, &mut rng, &mut bins, &mut stats);
                // Welford update of every bin.
                let count = (s + 1) as f64;
                for k in 0..nb {
                    if bins[k] != [0.0; 3] {
                        nonzero[k] += 1;
                    }
                    for c in 0..3 {
                        let d = bins[k][c] - mean[k][c];
                        mean[k][c] += d / count;
                        m2[k][c] += d * (bins[k][c] - mean[k][c]);
                    }
                }
            }
            let se = m2
                .iter()
                .map(|v| {
                    v.map(|x| {
                        if samples > 1 {
                            (x / ((samples - 1) as f64) / samples as f64).sqrt()
                        } else {
                            f64::INFINITY
                        }
                    })
                })
                .collect();
            bar.inc(1);
            (mean, se, nonzero, stats.rays)
        })
        .collect();
    bar.finish_and_clear();
    let rays = per_patch.iter().map(|p| p.3).sum();
    let mut mean = Vec::with_capacity(n);
    let mut stderr = Vec::with_capacity(n);
    let mut nonzero = Vec::with_capacity(n);
    for (m, s, z, _) in per_patch {
        mean.push(m);
        stderr.push(s);
        nonzero.push(z);
    }
    ProbeResult {
        mean,
        stderr,
        nonzero,
        samples,
        rays,
        seconds: start.elapsed().as_secs_f64(),
    }
}
