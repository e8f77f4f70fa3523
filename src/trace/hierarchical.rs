//! The hierarchical discrete chain (docs/hierarchical.md "The hierarchical
//! discrete chain", (H4)–(H8)): a walk on leaves whose bounce-k expectation
//! is exactly (Kᵏ Le)ᵢ for the hierarchical operator's K — links at several
//! levels, not the dense Fᵢⱼ — so `crosscheck --operator hierarchical
//! --mode discrete` tests the matrix that was built.
//!
//! From leaf i: an element p ⊇ i is chosen with probability
//! πᵢ(p) ∝ √m_p (m_p the link mass of p, [`HierarchicalOperator::link_mass`])
//! and weight 1/πᵢ(p) (H5); from a uniform point of p a direction by the
//! tracer's own `sample_scatter` (cosine, planted faults included) and the
//! closest hit, leaf l. The step is kept only where the link that covers
//! (i, l) lives at p — a link (p←q) with q ⊇ l — and then moves to a leaf j
//! of q chosen by area (a uniform point of q); otherwise the path is
//! absorbed. So E[weight · 1{j}] = Σ_{links (p←q), p ⊇ i} F_{p→q} A_j/A_q,
//! (H2)'s T_ij with the geometry's exact F_{p→q} in place of the stored
//! F_{p←q} (H6). Emission enters where the path lands, Le_j at bounce k
//! (the dense chain's rule), and by light sampling from the same point of
//! p (H8): a light point y counts only where the covering link of
//! (i, leaf of y) lives at p, so both estimate the same links and the
//! tracer's strategies (mis, light, cosine, uniform-hemisphere) and MIS
//! weights carry over unchanged. Point lights (their E₁ is per leaf, not
//! per link) and `all_lights` are refused.

use super::{add, power_heuristic, DirectStrategy, Mode, PathStats, Scatter, Tracer, Vertex};
use crate::error::{Error, Result};
use crate::operator::hierarchical::{HierarchicalOperator, LinkIndex};
use crate::patches::PatchId;
use crate::radiance::Rgb;
use crate::sampling::{pdf_cosine_hemisphere, Pcg32, RandomStream};
use crate::trace::probe::{moments_per_item, ProbeResult};
use std::f64::consts::PI;

/// The chain over the leaves of one hierarchical operator.
pub struct HierarchicalChain<'a> {
    tracer: &'a Tracer<'a>,
    h: &'a HierarchicalOperator,
    index: LinkIndex,
    /// Per leaf: its elements p with link mass, the cumulative πᵢ(p) and
    /// the weight 1/πᵢ(p) of (H5).
    levels: Vec<Vec<(u32, f64, f64)>>,
}

impl<'a> HierarchicalChain<'a> {
    /// The chain of `h` traced with `tracer`; refuses the continuous mode and
    /// light sampling, naming the setting and the fix.
    pub fn new(tracer: &'a Tracer<'a>, h: &'a HierarchicalOperator) -> Result<Self> {
        check_trace_config(&tracer.cfg)?;
        if !tracer.scene.point_lights.is_empty() {
            return Err(Error::Scene {
                file: tracer.scene.source.clone(),
                field: "point_light".into(),
                reason: "the hierarchical chain has no estimate of point lights (their first-bounce source is per leaf, not per link); use an emitting quad, or --operator dense".into(),
            });
        }
        let levels = (0..h.len())
            .map(|i| {
                let with_mass: Vec<(u32, f64)> = h
                    .ancestors(i)
                    .map(|p| (p, h.link_mass(p)))
                    .filter(|&(_, m)| m > 0.0)
                    .collect();
                let total: f64 = with_mass.iter().map(|&(_, m)| m.sqrt()).sum();
                let mut acc = 0.0;
                with_mass
                    .iter()
                    .map(|&(p, m)| {
                        let pi = m.sqrt() / total;
                        acc += pi;
                        (p, acc, 1.0 / pi)
                    })
                    .collect()
            })
            .collect();
        Ok(HierarchicalChain {
            tracer,
            h,
            index: h.link_index(),
            levels,
        })
    }

    /// `samples` paths from every leaf: per-leaf, per-bounce moments, as
    /// [`super::probe::probe_patches`] gives for the dense chain (sample s
    /// of leaf i draws from the stream (seed, i, s)).
    pub fn probe(&self, samples: usize, progress: bool) -> ProbeResult {
        let start = std::time::Instant::now();
        let (moments, rays) = moments_per_item(
            self.tracer,
            self.h.len(),
            samples,
            |i| i as u64,
            |i, rng, bins, stats| self.trace_from(i, rng, bins, stats),
            progress,
            "hierarchical chain",
        );
        ProbeResult::from_moments(moments, samples, rays, start.elapsed().as_secs_f64())
    }

    /// Element p ⊇ leaf i by (H5) and its weight 1/πᵢ(p).
    fn level(&self, i: usize, u: f64) -> Option<(u32, f64)> {
        let lv = &self.levels[i];
        let k = lv.iter().position(|&(_, cum, _)| u < cum);
        let (p, _, w) = lv[k.unwrap_or(lv.len().checked_sub(1)?)];
        Some((p, w))
    }

    /// One path from leaf i into `bins` (bin k: found after k steps; the
    /// last bin: longer paths), as [`Tracer::trace_from`] bins the dense
    /// chain.
    pub fn trace_from(&self, i: usize, rng: &mut Pcg32, bins: &mut [Rgb], stats: &mut PathStats) {
        let (tracer, cfg) = (self.tracer, &self.tracer.cfg);
        let patches = &tracer.patches.patches;
        let rest = bins.len() - 1;
        add(bins, 0, patches[i].emission);
        let (mut leaf, mut beta, mut depth) = (i, Rgb::ONE, 0usize);
        loop {
            depth += 1;
            stats.vertices += 1;
            let bin = if depth <= cfg.max_bounces {
                depth
            } else {
                rest
            };
            let rho = patches[leaf].albedo;
            if rho.is_black() {
                break;
            }
            // (H5): the level p, then a uniform point of p (a leaf of p by
            // area, a uniform point of that leaf).
            let Some((p, w)) = self.level(leaf, rng.next_f64()) else {
                break;
            };
            let from = self.h.leaf_by_area(p, rng.next_f64());
            let v = tracer.uniform_point_on_patch(PatchId(from as u32), rng);
            // (H8): light sampling from the same point.
            if matches!(cfg.strategy, DirectStrategy::Light | DirectStrategy::Mis) {
                let direct = self.sample_direct(p, &v, rho, rng, stats);
                add(bins, bin, beta * direct * w);
            }
            if !tracer.roulette(depth, &mut beta, rng) || depth >= cfg.max_depth {
                break;
            }
            let scatter = Scatter::Diffuse(rho);
            let Some((dir, pdf, _)) = tracer.sample_scatter(&v, &scatter, &mut beta, rng) else {
                break;
            };
            stats.rays += 1;
            let Some((hit, front, actual)) = tracer.intersect(&v, dir) else {
                break;
            };
            if !front && tracer.absorbs_at_back(hit.surface) {
                break;
            }
            // (H6): kept only where the covering link of (leaf, hit) is at p.
            let Some(q) = self.h.covering_source(&self.index, p, hit.patch.0 as usize) else {
                break;
            };
            beta *= w;
            // A uniform point of q: the leaf it falls in.
            leaf = self.h.leaf_by_area(q, rng.next_f64());
            let le = patches[leaf].emission;
            if front && !le.is_black() {
                // MIS against (H8)'s light sample of the same point.
                let m = match cfg.strategy {
                    DirectStrategy::Light => 0.0,
                    DirectStrategy::Mis => {
                        let p_light =
                            tracer
                                .lights
                                .pdf_solid_angle(v.p, actual, hit.n, hit.surface, false);
                        power_heuristic(pdf, p_light * cfg.light_samples.max(1) as f64)
                    }
                    _ => 1.0,
                };
                if m > 0.0 {
                    add(bins, bin, beta * le * m);
                }
            }
        }
    }
}

impl HierarchicalChain<'_> {
    /// (H8): the light-sampling estimate at x, a uniform point of element
    /// p, of ρ ∫ Le V cos θ cos θ'/(π r²) dA_y over the light points y whose
    /// leaf's covering link with the path's leaf lives at p (the others are
    /// 0), MIS-weighted against cosine sampling under `mis`: the dense
    /// tracer's estimate with the link's indicator.
    fn sample_direct(
        &self,
        p: u32,
        x: &Vertex,
        rho: Rgb,
        rng: &mut Pcg32,
        stats: &mut PathStats,
    ) -> Rgb {
        let (tracer, cfg) = (self.tracer, &self.tracer.cfg);
        let m = cfg.light_samples.max(1);
        let mut sum = Rgb::ZERO;
        for _ in 0..m {
            let Some(ls) = tracer.lights.sample(usize::MAX, rng) else {
                continue;
            };
            if ls.delta || ls.surface == x.surface {
                continue;
            }
            let d = ls.p - x.p;
            let r2 = d.length_squared();
            let dir = d / r2.sqrt();
            let (cos_x, cos_y) = (x.n.dot(dir), -ls.n.dot(dir));
            if cos_x <= 0.0 || cos_y <= 0.0 {
                continue;
            }
            let l = tracer.patches.locate(ls.surface, ls.s, ls.t);
            if self
                .h
                .covering_source(&self.index, p, l.0 as usize)
                .is_none()
            {
                continue;
            }
            stats.rays += 1;
            if tracer
                .accel
                .occluded_between(x.p, x.n, x.surface.0, ls.p, ls.n, ls.surface.0)
            {
                continue;
            }
            let le = tracer.scene.material_of(ls.surface).emission;
            let pdf_sa = ls.pdf_area * r2 / cos_y;
            let w = if cfg.strategy == DirectStrategy::Mis {
                power_heuristic(pdf_sa * m as f64, pdf_cosine_hemisphere(cos_x))
            } else {
                1.0
            };
            sum += rho * le * (cos_x / PI / pdf_sa * w / m as f64);
        }
        sum
    }
}

/// The tracer settings the hierarchical chain supports: the discrete mode,
/// one light chosen ∝ power per sample (not `all_lights`).
pub fn check_trace_config(cfg: &super::TraceConfig) -> Result<()> {
    if cfg.mode != Mode::Discrete {
        return Err(Error::config(
            "--mode",
            "the hierarchical operator is checked by its discrete chain only: the continuous tracer's bounces k ≥ 1 differ from the hierarchical K by the link approximation itself, not by a bug; use --mode discrete",
        ));
    }
    if cfg.all_lights {
        return Err(Error::config(
            "--all-lights",
            "the hierarchical chain samples one light chosen by power per light sample; drop --all-lights (or raise --light-samples)",
        ));
    }
    Ok(())
}
