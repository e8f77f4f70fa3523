//! The hierarchical backend of K (Hanrahan, Salzman & Aupperle 1991;
//! docs/hierarchical.md): a quadtree per surface whose leaves are the
//! patches, and links between element pairs, refined until each link's
//! error estimate is below ε.
//!
//! Elements. A quad surface cut into nu × nv patches is an index rectangle;
//! an element is a sub-rectangle, split at the middle of each side that is
//! not shorter than half the other (so elements stay near square), down to
//! single patches. A triangle surface split `level` times at its edge
//! midpoints (as [`crate::patches`] does) has 4^d elements at depth d, in the
//! same child order, down to the patches. Every element is a convex
//! parallelogram or triangle, so the form-factor quadrature
//! ([`super::form_factor::area_form_factor`]) and the exact shaft test
//! ([`super::visibility::classify`]) apply to it unchanged.
//!
//! Links. Refinement starts from one link per pair of surfaces and, for a
//! link (p, q), estimates the transport error
//!
//!   e(p, q) = max(ρ_p F̂_{p←q} B̂_q, ρ_q F̂_{q←p} B̂_p)/B̄
//!             · ((d_p + d_q)/r · (1 + (tan θ_p + tan θ_q)/2)
//!                + [shaft partly occluded]),                             (H1)
//!
//! the BF-refinement of Hanrahan et al. with the radiance known before
//! the solve: F̂_{p←q} = A_q cos θ_p cos θ_q /(π r² + A_q) is the disc
//! estimate between centroids at distance r, d the elements' diameters;
//! the first factor of δ is the relative variation of the kernel
//! cos θ cos θ'/(π r²) across the pair to first order (moving a point by
//! d changes ln r by d/r and ln cos θ by d tan θ/r; tan θ capped at 10),
//! which grazing pairs need (the corner leaves of a coarse receiver
//! otherwise take its average of every far link), and a partly
//! occluded shaft can vary by the whole factor; ρ is the surface's largest
//! albedo channel, B̄ = (Σ Aᵢ Leᵢ / Σ Aᵢ)/(1 − ρ̄) the ambient radiance (ρ̄
//! the area-mean albedo) and B̂_q = Le_q + ρ_q B̄ the source's estimated
//! radiance, so e is the link's error relative to the ambient radiance and
//! emitters' links are refined B̂/B̄ times further. A link with e ≤ ε, or
//! between two leaves, is kept; otherwise the element of larger area (a
//! leaf cannot be split: the other one) is split and its children linked
//! to the other element. Pairs wholly behind one another's plane, or
//! whose shaft an occluder fills ([`super::visibility::ShaftClass::Blocked`]),
//! get no link; a pair where one element straddles the other's plane is
//! always split (its centroid cosines say nothing).
//!
//! A second pass adds what (H1) cannot know before the solve: the source's
//! radiance varies across it (a wall darkens towards the ceiling beside
//! the lamp). With L the total radiance of the first pass's links (Jacobi
//! from Le) and s_e half the spread of L − Le over the leaves of e, over B̄,
//!
//!   e_B(p, q) = max(ρ_p F̂_{p←q} s_q, ρ_q F̂_{q←p} s_p) ≤ ε           (H3)
//!
//! must hold too; the first pass's links that fail it are split (the
//! element with the larger term) and refined again by (H1) and (H3).
//!
//! Each kept link stores G = ∫_p ∫_q V k (the area-weighted factor, by the
//! dense path's quadrature and visibility), once per direction as
//! F_{p←q} = G/A_p and F_{q←p} = G/A_q in f32 (relative rounding 6·10⁻⁸, far
//! below the quadrature's 10⁻⁴), so reciprocity A_p F_{p←q} = A_q F_{q←p}
//! holds to that rounding.
//!
//! One application of T (K = R T):
//!
//!   pull   b_p = Σ_{c child of p} A_c b_c / A_p   (leaves: b_i = x_i)
//!   gather g_p = Σ_{links (p←q)} F_{p←q} b_q
//!   push   (T x)_i = Σ_{p ancestor of i, p = i included} g_p,           (H2)
//!
//! a linear map, so the Neumann series Σ Kᵏ Le keeps its bounce terms. The
//! leaf matrix it implies is T_ij = Σ_{links (p←q), i ∈ p, j ∈ q}
//! F_{p←q} A_j / A_q ([`HierarchicalOperator::leaf_row`]), which LU and the
//! Matrix Market export use.

use super::exact_visibility::{exact_area_form_factor, MAX_OCCLUDERS};
use super::form_factor::{area_form_factor, Polygon};
use super::transport::surface_pools;
use super::visibility::{occluder, occluders_of, shaft_test, visible_fraction, Occluder};
use super::OperatorConfig;
use crate::error::{Error, Result};
use crate::patches::{PatchSet, SurfaceGrid};
use crate::radiance::Rgb;
use crate::sampling::{Pcg32, RandomStream};
use crate::scene::{Scene, Shape};
use glam::DVec3;
use rayon::prelude::*;

/// Settings of the hierarchical operator, recorded with each run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HierarchicalConfig {
    /// ε of (H1): a link whose estimated transport error is at most ε is
    /// kept (typical 1e-5–1e-3; 0 links every pair of leaves: the dense T).
    pub eps: f64,
}

/// The default ε: at 10,000 Cornell leaves it keeps every bounce 1..5
/// within 1% (area-weighted relative L2) of the dense operator
/// (docs/hierarchical.md, tests/hierarchical.rs).
pub const DEFAULT_EPS: f64 = 2e-4;

impl Default for HierarchicalConfig {
    fn default() -> Self {
        HierarchicalConfig { eps: DEFAULT_EPS }
    }
}

/// Counts of one hierarchical build, in the JSON of `solve`.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct HierarchicalStats {
    /// ε used.
    pub eps: f64,
    /// Elements (leaves and their ancestors).
    pub elements: usize,
    /// Leaves (the patches).
    pub leaves: usize,
    /// Links (unordered element pairs; each is stored in both directions).
    pub links: usize,
    /// Links between two leaves.
    pub leaf_links: usize,
    /// Links whose shaft was partly occluded (visibility sampled).
    pub links_sampled: usize,
    /// Element pairs examined by the refinement.
    pub pairs_examined: usize,
    /// Bytes of the elements and the links.
    pub bytes: usize,
    /// Seconds: refinement and link factors.
    pub seconds: f64,
}

/// No parent / not a leaf.
const NONE: u32 = u32::MAX;

/// One element of a surface's quadtree.
#[derive(Clone, Debug)]
struct Element {
    poly: Polygon,
    normal: DVec3,
    centroid: DVec3,
    area: f64,
    diameter: f64,
    surface: u32,
    emits: bool,
    parent: u32,
    /// First child (children are consecutive) and their number (0: leaf).
    first_child: u32,
    n_children: u8,
    /// The patch of a leaf, else NONE.
    patch: u32,
}

/// K = R T with T as (H2).
#[derive(Clone, Debug)]
pub struct HierarchicalOperator {
    elements: Vec<Element>,
    /// The leaf element of each patch.
    leaf_of: Vec<u32>,
    /// Links by receiver: those of element p are `start[p]..start[p+1]`.
    start: Vec<usize>,
    /// Source element of each link.
    source: Vec<u32>,
    /// F_{p←q} of each link.
    factor: Vec<f32>,
    /// Albedo per patch.
    rho: Vec<Rgb>,
    /// The build's counts.
    pub stats: HierarchicalStats,
}

/// Bytes an element takes, for the memory guard.
pub const ELEMENT_BYTES: usize = std::mem::size_of::<Element>() + 3 * 24 + 8;
/// Bytes a link takes (both directions, plus the build's list).
pub const LINK_BYTES: usize = 2 * (4 + 4) + 24;

/// What the refinement does with one element pair.
enum Step {
    Drop,
    Link(u32, u32, bool),
    Split([(u32, u32); 4], usize),
}

/// Builds the hierarchical operator; refuses when the links would not fit
/// in `memory_budget` bytes.
///
/// Two passes: the links of (H1), a solve on them (Jacobi from Le), then
/// (H3) on that solution — a link whose source (or, reversed, receiver)
/// element's radiance spreads is split further — with the links that pass
/// kept as they are.
pub fn assemble_hierarchical(
    scene: &Scene,
    patches: &PatchSet,
    cfg: &OperatorConfig,
    hcfg: &HierarchicalConfig,
    memory_budget: u128,
    progress: bool,
) -> Result<HierarchicalOperator> {
    if !(hcfg.eps.is_finite() && hcfg.eps >= 0.0) {
        return Err(Error::config(
            "--eps",
            format!(
                "{} is not a non-negative number (typical 1e-5–1e-3)",
                hcfg.eps
            ),
        ));
    }
    let start_time = std::time::Instant::now();
    let elements = build_elements(scene, patches);
    let occ = occluders_of(scene);
    let pools = surface_pools(scene, &occ);
    let n = patches.len();
    let (weight, ambient) = source_weights(scene, patches);
    let mut ctx = Refiner {
        el: &elements,
        occ: &occ,
        pools: &pools,
        cfg,
        eps: hcfg.eps,
        exact_max: if n <= cfg.visibility.exact_max_patches {
            cfg.visibility.exact_max_occluders.min(MAX_OCCLUDERS)
        } else {
            0
        },
        rho: surface_albedos(scene, patches),
        weight,
        spread: Vec::new(),
    };
    let roots: Vec<u32> = (0..elements.len() as u32)
        .filter(|&e| elements[e as usize].parent == NONE)
        .collect();
    let mut frontier: Vec<(u32, u32)> = Vec::new();
    for (a, &ra) in roots.iter().enumerate() {
        for &rb in &roots[a + 1..] {
            frontier.push((ra, rb));
        }
    }
    let fixed = elements.len() as u128 * ELEMENT_BYTES as u128;
    let max_links = (memory_budget.saturating_sub(fixed) / LINK_BYTES as u128) as usize;
    let refuse = || {
        Error::refused(format!(
            "the hierarchical operator of {n} patches at --eps {} needs more than {} links ({:.1} GiB), more than the memory available; give a larger --eps or fewer --patches",
            hcfg.eps,
            max_links,
            (max_links as f64 * LINK_BYTES as f64) / (1u64 << 30) as f64
        ))
    };
    let bar = crate::progress::progress_bar(progress, 0, "hierarchical links");
    let mut examined = 0usize;
    let kept = ctx
        .refine(frontier, Vec::new(), max_links, &mut examined, &bar)
        .ok_or_else(refuse)?;
    let g = ctx.factors(&kept, &bar);
    let rho: Vec<Rgb> = patches.patches.iter().map(|p| p.albedo).collect();
    let mut op = HierarchicalOperator::from_links(elements.clone(), n, &kept, &g, rho.clone());
    if hcfg.eps > 0.0 && ambient > 0.0 {
        // (H3) on the first pass's solution.
        let le: Vec<Rgb> = patches.patches.iter().map(|p| p.emission).collect();
        ctx.spread = op.radiance_spread(&le, ambient);
        let mut keep = Vec::with_capacity(kept.len());
        let mut keep_g = Vec::with_capacity(kept.len());
        let mut again = Vec::new();
        for (&link, &gv) in kept.iter().zip(&g) {
            match ctx.spread_split(link.0, link.1) {
                Some((c, k)) => again.extend_from_slice(&c[..k]),
                None => {
                    keep.push(link);
                    keep_g.push(gv);
                }
            }
        }
        if !again.is_empty() {
            let budget = max_links.saturating_sub(keep.len());
            let more = ctx
                .refine(again, Vec::new(), budget, &mut examined, &bar)
                .ok_or_else(refuse)?;
            let more_g = ctx.factors(&more, &bar);
            keep.extend(more);
            keep_g.extend(more_g);
            drop(op);
            op = HierarchicalOperator::from_links(elements, n, &keep, &keep_g, rho);
        }
    }
    bar.finish_and_clear();
    op.stats.eps = hcfg.eps;
    op.stats.pairs_examined = examined;
    op.stats.seconds = start_time.elapsed().as_secs_f64();
    Ok(op)
}

impl HierarchicalOperator {
    /// The operator of the kept links (p, q, partial) with G = `g`.
    fn from_links(
        elements: Vec<Element>,
        n: usize,
        kept: &[(u32, u32, bool)],
        g: &[f64],
        rho: Vec<Rgb>,
    ) -> Self {
        // Both directions of each link, by receiver: F_{p←q} = G/A_p.
        let m = elements.len();
        let mut count = vec![0usize; m + 1];
        for (&(p, q, _), &gv) in kept.iter().zip(g) {
            if gv > 0.0 {
                count[p as usize] += 1;
                count[q as usize] += 1;
            }
        }
        let mut start = vec![0usize; m + 1];
        for e in 0..m {
            start[e + 1] = start[e] + count[e];
        }
        let total = start[m];
        let mut fill = start.clone();
        let mut source = vec![0u32; total];
        let mut factor = vec![0f32; total];
        let (mut leaf_links, mut sampled, mut links) = (0, 0, 0);
        for (&(p, q, partial), &gv) in kept.iter().zip(g) {
            if gv <= 0.0 {
                continue;
            }
            links += 1;
            leaf_links += usize::from(
                elements[p as usize].patch != NONE && elements[q as usize].patch != NONE,
            );
            sampled += usize::from(partial);
            for (r, s) in [(p, q), (q, p)] {
                let k = fill[r as usize];
                source[k] = s;
                factor[k] = (gv / elements[r as usize].area) as f32;
                fill[r as usize] += 1;
            }
        }
        let mut leaf_of = vec![NONE; n];
        for (e, el) in elements.iter().enumerate() {
            if el.patch != NONE {
                leaf_of[el.patch as usize] = e as u32;
            }
        }
        let bytes = m * ELEMENT_BYTES + total * 8 + start.len() * 8;
        let stats = HierarchicalStats {
            elements: m,
            leaves: n,
            links,
            leaf_links,
            links_sampled: sampled,
            bytes,
            ..Default::default()
        };
        HierarchicalOperator {
            elements,
            leaf_of,
            start,
            source,
            factor,
            rho,
            stats,
        }
    }

    /// s_e of (H3) per element: half the spread (max − min, largest
    /// channel) of the total radiance L = Σ Kᵏ Le over its leaves, over the
    /// ambient radiance B̄. L by Jacobi sweeps from Le until the update is
    /// below 10⁻⁴ of ‖L‖∞ (at most 200).
    fn radiance_spread(&self, le: &[Rgb], ambient: f64) -> Vec<f64> {
        let n = self.len();
        let (mut x, mut y) = (le.to_vec(), vec![Rgb::ZERO; n]);
        let max = |v: Rgb| v.iter().copied().fold(0.0, f64::max);
        for _ in 0..200 {
            self.apply(&x, &mut y);
            let mut change: f64 = 0.0;
            let mut size: f64 = 0.0;
            for i in 0..n {
                let v = le[i] + y[i];
                change = change.max(max((v - x[i]).map(f64::abs)));
                size = size.max(max(v));
                x[i] = v;
            }
            if change <= 1e-4 * size {
                break;
            }
        }
        let m = self.elements.len();
        let (mut lo, mut hi) = (vec![f64::INFINITY; m], vec![f64::NEG_INFINITY; m]);
        for (i, &e) in self.leaf_of.iter().enumerate() {
            // Reflected radiance: Le is constant on a surface.
            let v = max(x[i] - le[i]);
            lo[e as usize] = v;
            hi[e as usize] = v;
        }
        for e in (0..m).rev() {
            let p = self.elements[e].parent;
            if p != NONE {
                lo[p as usize] = lo[p as usize].min(lo[e]);
                hi[p as usize] = hi[p as usize].max(hi[e]);
            }
        }
        (0..m)
            .map(|e| 0.5 * (hi[e] - lo[e]).max(0.0) / ambient)
            .collect()
    }
}

/// ρ_s of (H1): each surface's largest albedo channel.
fn surface_albedos(scene: &Scene, patches: &PatchSet) -> Vec<f64> {
    (0..scene.surfaces.len())
        .map(|s| {
            let r = patches.of_surface(crate::scene::SurfaceId(s as u32));
            patches.patches[r.start]
                .albedo
                .iter()
                .copied()
                .fold(0.0, f64::max)
        })
        .collect()
}

/// B̂_s/B̄ of (H1): B̄ = (Σ Aᵢ Leᵢ / Σ Aᵢ)/(1 − ρ̄), the ambient radiance of
/// a closed scene with the area-mean albedo ρ̄ (largest channels), and
/// B̂_s = Le_s + ρ_s B̄. A scene without emitters weighs every surface by
/// its albedo.
fn source_weights(scene: &Scene, patches: &PatchSet) -> (Vec<f64>, f64) {
    let max = |x: Rgb| x.iter().copied().fold(0.0, f64::max);
    let area: f64 = patches.patches.iter().map(|p| p.area).sum();
    let power: f64 = patches
        .patches
        .iter()
        .map(|p| p.area * max(p.emission))
        .sum();
    let rho_mean = patches
        .patches
        .iter()
        .map(|p| p.area * max(p.albedo))
        .sum::<f64>()
        / area;
    let ambient = power / area / (1.0 - rho_mean.min(0.99));
    let w = (0..scene.surfaces.len())
        .map(|s| {
            let p = &patches.patches[patches.of_surface(crate::scene::SurfaceId(s as u32)).start];
            if ambient > 0.0 {
                max(p.emission) / ambient + max(p.albedo)
            } else {
                max(p.albedo)
            }
        })
        .collect();
    (w, ambient)
}

/// The elements of every surface, parents before children.
fn build_elements(scene: &Scene, patches: &PatchSet) -> Vec<Element> {
    let mut out = Vec::with_capacity(patches.len() * 4 / 3 + scene.surfaces.len());
    for (s, grid) in patches.grids.iter().enumerate() {
        let emits = patches.patches[patches.of_surface(crate::scene::SurfaceId(s as u32)).start]
            .emission
            .iter()
            .any(|&x| x > 0.0);
        let root = out.len() as u32;
        match (*grid, scene.surfaces[s].shape) {
            (SurfaceGrid::Quad { first, nu, nv }, Shape::Quad { u, v, .. }) => {
                let q = QuadGrid {
                    first,
                    nu,
                    du: u.length() / nu as f64,
                    dv: v.length() / nv as f64,
                };
                out.push(q.element(patches, s as u32, emits, [0, nu, 0, nv], NONE));
                let mut stack = vec![(root, [0, nu, 0, nv])];
                while let Some((e, r)) = stack.pop() {
                    let kids = q.split(r);
                    if kids.is_empty() {
                        continue;
                    }
                    let fc = out.len() as u32;
                    for &k in &kids {
                        stack.push((out.len() as u32, k));
                        out.push(q.element(patches, s as u32, emits, k, e));
                    }
                    out[e as usize].first_child = fc;
                    out[e as usize].n_children = kids.len() as u8;
                }
            }
            (SurfaceGrid::Triangle { first, level }, Shape::Triangle { vertices }) => {
                let normal = patches.patches[first as usize].normal;
                let leaf = |d: u32, idx: u32| if d == level { first + idx } else { NONE };
                out.push(element(
                    &vertices,
                    normal,
                    s as u32,
                    emits,
                    NONE,
                    leaf(0, 0),
                ));
                // (element, corners, depth, index among the depth's 4^d)
                let mut stack = vec![(root, vertices, 0u32, 0u32)];
                while let Some((e, t, d, idx)) = stack.pop() {
                    if d == level {
                        continue;
                    }
                    let [a, b, c] = t;
                    let (ab, bc, ca) = ((a + b) * 0.5, (b + c) * 0.5, (c + a) * 0.5);
                    let fc = out.len() as u32;
                    // The child order of crate::patches' split_triangle.
                    for (k, ch) in [[a, ab, ca], [ab, b, bc], [ca, bc, c], [bc, ca, ab]]
                        .into_iter()
                        .enumerate()
                    {
                        let ci = idx * 4 + k as u32;
                        stack.push((out.len() as u32, ch, d + 1, ci));
                        out.push(element(&ch, normal, s as u32, emits, e, leaf(d + 1, ci)));
                    }
                    out[e as usize].first_child = fc;
                    out[e as usize].n_children = 4;
                }
            }
            _ => unreachable!("plan_patches makes one grid per surface of the same kind"),
        }
    }
    out
}

fn element(
    c: &[DVec3],
    normal: DVec3,
    surface: u32,
    emits: bool,
    parent: u32,
    patch: u32,
) -> Element {
    let poly = Polygon::new(c);
    let centroid = c.iter().sum::<DVec3>() / c.len() as f64;
    let mut diameter: f64 = 0.0;
    for a in c {
        for b in c {
            diameter = diameter.max((*a - *b).length());
        }
    }
    Element {
        poly,
        normal,
        centroid,
        area: poly.area(),
        diameter,
        surface,
        emits,
        parent,
        first_child: NONE,
        n_children: 0,
        patch,
    }
}

/// A quad surface's patch grid.
struct QuadGrid {
    first: u32,
    nu: u32,
    du: f64,
    dv: f64,
}

impl QuadGrid {
    /// The element over patches [u0, u1) × [v0, v1).
    fn element(&self, ps: &PatchSet, s: u32, emits: bool, r: [u32; 4], parent: u32) -> Element {
        let [u0, u1, v0, v1] = r;
        let p = |iu: u32, iv: u32| &ps.patches[(self.first + iu + self.nu * iv) as usize];
        let c = [
            p(u0, v0).corners[0],
            p(u1 - 1, v0).corners[1],
            p(u1 - 1, v1 - 1).corners[2],
            p(u0, v1 - 1).corners[3],
        ];
        let leaf = if u1 - u0 == 1 && v1 - v0 == 1 {
            self.first + u0 + self.nu * v0
        } else {
            NONE
        };
        let mut e = element(&c, p(u0, v0).normal, s, emits, parent, leaf);
        if leaf != NONE {
            // The patch's own area, bit for bit.
            e.area = p(u0, v0).area;
        }
        e
    }

    /// Children of [u0, u1) × [v0, v1): halves of each side at least half
    /// as long as the other (none for a single patch).
    fn split(&self, r: [u32; 4]) -> Vec<[u32; 4]> {
        let [u0, u1, v0, v1] = r;
        let (lu, lv) = ((u1 - u0) as f64 * self.du, (v1 - v0) as f64 * self.dv);
        let mut su = u1 - u0 > 1 && lu >= 0.5 * lv;
        let sv = v1 - v0 > 1 && (lv >= 0.5 * lu || !su);
        if !su && !sv && u1 - u0 > 1 {
            su = true;
        }
        let us: Vec<(u32, u32)> = if su {
            let m = (u0 + u1) / 2;
            vec![(u0, m), (m, u1)]
        } else {
            vec![(u0, u1)]
        };
        let vs: Vec<(u32, u32)> = if sv {
            let m = (v0 + v1) / 2;
            vec![(v0, m), (m, v1)]
        } else {
            vec![(v0, v1)]
        };
        if us.len() * vs.len() == 1 {
            return Vec::new();
        }
        let mut out = Vec::with_capacity(4);
        for &(a, b) in &vs {
            for &(c, d) in &us {
                out.push([c, d, a, b]);
            }
        }
        out
    }
}

/// What the refinement of links reads.
struct Refiner<'a> {
    el: &'a [Element],
    occ: &'a [Occluder],
    pools: &'a [Vec<u32>],
    cfg: &'a OperatorConfig,
    eps: f64,
    exact_max: usize,
    /// Per surface: ρ_s and B̂_s/B̄ of (H1).
    rho: Vec<f64>,
    weight: Vec<f64>,
    /// Per element: s_e of (H3) (empty in the first pass).
    spread: Vec<f64>,
}

impl Refiner<'_> {
    /// Candidate occluders of the shaft between p and q with their exact
    /// test: None when one fills it, else whether any leaves it partial
    /// (`cands` then holds the partial ones).
    fn shaft(&self, p: &Element, q: &Element, cands: &mut Vec<u32>) -> Option<bool> {
        let (pa, pb) = (
            &self.pools[p.surface as usize],
            &self.pools[q.surface as usize],
        );
        let (a, b) = (p.poly.vertices(), q.poly.vertices());
        shaft_test(self.occ, pa, pb, a, p.surface, b, q.surface, cands)
    }

    /// Refines `frontier` level by level (in parallel, in a fixed order):
    /// the links kept, or None past `max_links`.
    fn refine(
        &self,
        mut frontier: Vec<(u32, u32)>,
        mut kept: Vec<(u32, u32, bool)>,
        max_links: usize,
        examined: &mut usize,
        bar: &indicatif::ProgressBar,
    ) -> Option<Vec<(u32, u32, bool)>> {
        while !frontier.is_empty() {
            *examined += frontier.len();
            let steps: Vec<Step> = frontier
                .par_iter()
                .map_init(Vec::new, |cands, &(p, q)| self.judge(p, q, cands))
                .collect();
            let mut next = Vec::new();
            for s in steps {
                match s {
                    Step::Drop => {}
                    Step::Link(p, q, partial) => kept.push((p, q, partial)),
                    Step::Split(children, k) => next.extend_from_slice(&children[..k]),
                }
            }
            if kept.len() > max_links {
                return None;
            }
            bar.set_message(format!("{} links", kept.len()));
            frontier = next;
        }
        Some(kept)
    }

    /// G of each kept link, in parallel.
    fn factors(&self, kept: &[(u32, u32, bool)], bar: &indicatif::ProgressBar) -> Vec<f64> {
        bar.set_length(kept.len() as u64);
        bar.set_position(0);
        kept.par_iter()
            .map_init(Vec::new, |cands, &(p, q, partial)| {
                let g = self.link_g(p, q, partial, cands);
                bar.inc(1);
                g
            })
            .collect()
    }

    /// (ρ_p F̂_{p←q}, ρ_q F̂_{q←p}, δ) of (H1).
    fn estimate(&self, ep: &Element, eq: &Element) -> (f64, f64, f64) {
        let d = eq.centroid - ep.centroid;
        let r2 = d.length_squared();
        let r = r2.sqrt();
        let cp = (ep.normal.dot(d) / r).max(0.0);
        let cq = (-eq.normal.dot(d) / r).max(0.0);
        let k = cp * cq / std::f64::consts::PI;
        let (sp, sq) = (ep.surface as usize, eq.surface as usize);
        let disc = |a: f64| k * a / (r2 + a / std::f64::consts::PI);
        // tan θ, capped at 10 (84°), for the grazing term of δ.
        let tan = |c: f64| (1.0 - c * c).max(0.0).sqrt() / c.max(0.0995);
        let delta = (ep.diameter + eq.diameter) / r * (1.0 + 0.5 * (tan(cp) + tan(cq)));
        (
            self.rho[sp] * disc(eq.area),
            self.rho[sq] * disc(ep.area),
            delta,
        )
    }

    /// (H3): e_B = max(ρ_p F̂_{p←q} s_q, ρ_q F̂_{q←p} s_p), s the radiance
    /// spread of [`HierarchicalOperator::radiance_spread`]; zero in the
    /// first pass.
    fn spread_error(&self, p: u32, q: u32, fp: f64, fq: f64) -> (f64, f64) {
        if self.spread.is_empty() {
            return (0.0, 0.0);
        }
        (fp * self.spread[q as usize], fq * self.spread[p as usize])
    }

    /// The children pairs of (p, q) with `p` split (else `q`).
    fn split(&self, p: u32, q: u32, split_p: bool) -> Step {
        let s = &self.el[if split_p { p } else { q } as usize];
        let mut out = [(0, 0); 4];
        for (k, o) in out.iter_mut().enumerate().take(s.n_children as usize) {
            let c = s.first_child + k as u32;
            *o = if split_p { (c, q) } else { (p, c) };
        }
        Step::Split(out, s.n_children as usize)
    }

    /// A kept link of the first pass that (H3) splits: its children pairs.
    fn spread_split(&self, p: u32, q: u32) -> Option<([(u32, u32); 4], usize)> {
        let (ep, eq) = (&self.el[p as usize], &self.el[q as usize]);
        if ep.n_children == 0 && eq.n_children == 0 {
            return None;
        }
        let (fp, fq, _) = self.estimate(ep, eq);
        let (bq, bp) = self.spread_error(p, q, fp, fq);
        if bq.max(bp) <= self.eps {
            return None;
        }
        // Split the element whose spread dominates (a leaf has none).
        let split_p = eq.n_children == 0 || (ep.n_children > 0 && bp >= bq);
        match self.split(p, q, split_p) {
            Step::Split(c, k) => Some((c, k)),
            _ => None,
        }
    }

    /// One step of the refinement of the pair (p, q), by (H1) and, in the
    /// second pass, (H3).
    fn judge(&self, p: u32, q: u32, cands: &mut Vec<u32>) -> Step {
        let (ep, eq) = (&self.el[p as usize], &self.el[q as usize]);
        let scale = ep.diameter + eq.diameter + (ep.centroid - eq.centroid).length();
        let tol = 1e-9 * scale;
        let side = |e: &Element, of: &Element| {
            e.poly
                .vertices()
                .iter()
                .fold((f64::MAX, f64::MIN), |(lo, hi), x| {
                    let d = of.normal.dot(*x - of.centroid);
                    (lo.min(d), hi.max(d))
                })
        };
        let (q_lo, q_hi) = side(eq, ep);
        let (p_lo, p_hi) = side(ep, eq);
        if q_hi <= tol || p_hi <= tol {
            return Step::Drop;
        }
        let Some(partial) = self.shaft(ep, eq, cands) else {
            return Step::Drop;
        };
        let leaves = ep.n_children == 0 && eq.n_children == 0;
        if leaves {
            return Step::Link(p, q, partial);
        }
        let straddles = q_lo < -tol || p_lo < -tol;
        if !straddles {
            let (fp, fq, kernel) = self.estimate(ep, eq);
            let (sp, sq) = (ep.surface as usize, eq.surface as usize);
            let f = (fp * self.weight[sq]).max(fq * self.weight[sp]);
            let delta = kernel + f64::from(u8::from(partial));
            let (bq, bp) = self.spread_error(p, q, fp, fq);
            if f * delta <= self.eps && bq.max(bp) <= self.eps {
                return Step::Link(p, q, partial);
            }
        }
        // Split the larger element (a leaf cannot be: the other).
        let split_p = eq.n_children == 0 || (ep.n_children > 0 && ep.area >= eq.area);
        self.split(p, q, split_p)
    }

    /// G = ∫_p ∫_q V k of a kept link, as the dense path integrates a patch
    /// pair (transport.rs): the unoccluded quadrature over the smaller
    /// element times the visible fraction of a partly occluded shaft.
    fn link_g(&self, p: u32, q: u32, partial: bool, cands: &mut Vec<u32>) -> f64 {
        let (ep, eq) = (&self.el[p as usize], &self.el[q as usize]);
        // Leaf pairs are keyed by their patches, as the dense path keys a
        // pair (smaller index first: its stream, its integration order), so
        // ε = 0 reproduces the dense T; other pairs by their elements.
        let leaves = ep.patch != NONE && eq.patch != NONE;
        let key = |e: u32, el: &Element| if leaves { el.patch } else { e };
        let ((ka, ea), (kb, eb)) = if key(p, ep) <= key(q, eq) {
            ((key(p, ep), ep), (key(q, eq), eq))
        } else {
            ((key(q, eq), eq), (key(p, ep), ep))
        };
        let (o, i) = if ea.area <= eb.area {
            (ea, eb)
        } else {
            (eb, ea)
        };
        let ff = &self.cfg.form_factors;
        let g = area_form_factor(&o.poly, o.normal, &i.poly, i.normal, ff);
        if g <= 0.0 || !partial {
            return g.max(0.0);
        }
        if self.shaft(ea, eb, cands).is_none() {
            return 0.0;
        }
        if cands.len() <= self.exact_max {
            let os: Vec<_> = cands.iter().map(|&s| occluder(self.occ, s)).collect();
            let tol = self.cfg.visibility.exact_tolerance * g;
            return exact_area_form_factor(&os, &o.poly, o.normal, &i.poly, i.normal, ff, tol);
        }
        let salt = if leaves { 0 } else { 0x6869_6572_6172_6368 };
        let mut rng = Pcg32::for_item(self.cfg.seed ^ salt, ka as u64, kb as u64);
        let rays = if ep.emits || eq.emits {
            self.cfg.visibility.rays * self.cfg.visibility.emitter_boost.max(1)
        } else {
            self.cfg.visibility.rays
        };
        g * link_visibility(self.occ, cands, ea, eb, rays, &mut rng)
    }
}

/// The kernel-weighted visible fraction of a link's shaft: the one call
/// into the visibility sampling ([`visible_fraction`]).
fn link_visibility(
    occ: &[Occluder],
    cands: &[u32],
    a: &Element,
    b: &Element,
    rays: usize,
    rng: &mut Pcg32,
) -> f64 {
    let (a, b) = ((a.poly.vertices(), a.normal), (b.poly.vertices(), b.normal));
    visible_fraction(occ, cands, a, b, rays, rng).0
}

impl HierarchicalOperator {
    /// N, the leaves.
    pub fn len(&self) -> usize {
        self.leaf_of.len()
    }

    /// True without leaves.
    pub fn is_empty(&self) -> bool {
        self.leaf_of.is_empty()
    }

    /// Albedo of leaf i.
    pub fn albedo(&self, i: usize) -> Rgb {
        self.rho[i]
    }

    /// The albedos.
    pub fn albedos(&self) -> &[Rgb] {
        &self.rho
    }

    /// y = T x by (H2): pull, gather over the links, push.
    pub fn apply_t(&self, x: &[Rgb], y: &mut [Rgb]) {
        let m = self.elements.len();
        let mut b = vec![Rgb::ZERO; m];
        for (i, &e) in self.leaf_of.iter().enumerate() {
            b[e as usize] = x[i];
        }
        // Pull: children come after their parent, so a reverse sweep sees
        // every child before its parent.
        for e in (0..m).rev() {
            let el = &self.elements[e];
            if el.n_children > 0 {
                let mut s = Rgb::ZERO;
                for c in el.first_child..el.first_child + el.n_children as u32 {
                    s += self.elements[c as usize].area * b[c as usize];
                }
                b[e] = s * (1.0 / el.area);
            }
        }
        // Gather.
        let mut g = vec![Rgb::ZERO; m];
        g.par_iter_mut().enumerate().for_each(|(p, gp)| {
            let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
            for k in self.start[p]..self.start[p + 1] {
                let f = self.factor[k] as f64;
                let bq = &b[self.source[k] as usize];
                s0 += f * bq[0];
                s1 += f * bq[1];
                s2 += f * bq[2];
            }
            *gp = Rgb::new(s0, s1, s2);
        });
        // Push: parents before children.
        for e in 0..m {
            let parent = self.elements[e].parent;
            if parent != NONE {
                let gp = g[parent as usize];
                g[e] += gp;
            }
        }
        for (i, &e) in self.leaf_of.iter().enumerate() {
            y[i] = g[e as usize];
        }
    }

    /// y = K x = R (T x).
    pub fn apply(&self, x: &[Rgb], y: &mut [Rgb]) {
        self.apply_t(x, y);
        for (yi, r) in y.iter_mut().zip(&self.rho) {
            *yi *= *r;
        }
    }

    /// Row sums of T: T applied to ones.
    pub fn row_sums(&self) -> Vec<f64> {
        let mut y = vec![Rgb::ZERO; self.len()];
        self.apply_t(&vec![Rgb::ONE; self.len()], &mut y);
        y.iter().map(|v| v[0]).collect()
    }

    /// Multiplies every link factor by `factor` (planted faults).
    pub fn scale(&mut self, factor: f64) {
        self.factor
            .iter_mut()
            .for_each(|f| *f = (*f as f64 * factor) as f32);
    }

    /// Row i of the leaf matrix (H2) implies: T_ij = Σ over the links
    /// (p←q) with i under p and j under q of F_{p←q} A_j / A_q.
    pub fn leaf_row(&self, i: usize) -> Vec<f64> {
        let mut row = vec![0.0; self.len()];
        let mut p = self.leaf_of[i];
        let mut stack = Vec::new();
        while p != NONE {
            for k in self.start[p as usize]..self.start[p as usize + 1] {
                let q = self.source[k];
                let w = self.factor[k] as f64 / self.elements[q as usize].area;
                stack.push(q);
                while let Some(e) = stack.pop() {
                    let el = &self.elements[e as usize];
                    if el.patch != NONE {
                        row[el.patch as usize] += w * el.area;
                    }
                    for c in el.first_child..el.first_child.saturating_add(el.n_children as u32) {
                        stack.push(c);
                    }
                }
            }
            p = self.elements[p as usize].parent;
        }
        row
    }
}

/// The links of each receiver with their sources sorted, for the covering
/// link of a (receiver element, landing leaf) pair by binary search (the
/// hierarchical discrete chain, docs/hierarchical.md (H4)–(H8)).
#[derive(Clone, Debug)]
pub struct LinkIndex {
    start: Vec<usize>,
    source: Vec<u32>,
}

impl LinkIndex {
    /// Whether (p←q) is a link.
    pub fn has(&self, p: u32, q: u32) -> bool {
        self.source[self.start[p as usize]..self.start[p as usize + 1]]
            .binary_search(&q)
            .is_ok()
    }
}

/// Lookups of the hierarchical discrete chain (src/trace/hierarchical.rs):
/// the elements above a leaf, the link that covers a pair of leaves, and a
/// uniform point of an element (as the leaf it falls in).
impl HierarchicalOperator {
    /// The elements that contain leaf i, the leaf's own element first, then
    /// its parent, …, up to its surface's root (the p ⊇ i of (H2)).
    pub fn ancestors(&self, i: usize) -> impl Iterator<Item = u32> + '_ {
        let mut e = self.leaf_of[i];
        std::iter::from_fn(move || {
            let out = (e != NONE).then_some(e)?;
            e = self.elements[e as usize].parent;
            Some(out)
        })
    }

    /// Area of element e.
    pub fn element_area(&self, e: u32) -> f64 {
        self.elements[e as usize].area
    }

    /// The patch of element e when it is a leaf.
    pub fn element_patch(&self, e: u32) -> Option<usize> {
        let p = self.elements[e as usize].patch;
        (p != NONE).then_some(p as usize)
    }

    /// The links received by element p: (source q, F_{p←q}).
    pub fn links_of(&self, p: u32) -> impl Iterator<Item = (u32, f64)> + '_ {
        let r = self.start[p as usize]..self.start[p as usize + 1];
        r.map(|k| (self.source[k], self.factor[k] as f64))
    }

    /// m_p = Σ_{links (p←q)} F_{p←q}: the part of every row sum of T that
    /// the links of p carry ((H2): Σ_{j ⊂ q} A_j/A_q = 1).
    pub fn link_mass(&self, p: u32) -> f64 {
        self.links_of(p).map(|(_, f)| f).sum()
    }

    /// The index of the links by receiver with sorted sources.
    pub fn link_index(&self) -> LinkIndex {
        let mut source = self.source.clone();
        for p in 0..self.elements.len() {
            source[self.start[p]..self.start[p + 1]].sort_unstable();
        }
        LinkIndex {
            start: self.start.clone(),
            source,
        }
    }

    /// The element q ⊇ leaf l with a link (p←q), if there is one. The
    /// refinement splits one side of a candidate at a time, starting from
    /// one candidate per pair of surfaces, so the links with p ⊇ i and
    /// q ⊇ l cover each pair of leaves (i, l) at most once (tested): when p
    /// ⊇ i has such a q, (p, q) is the covering link of (i, l).
    pub fn covering_source(&self, index: &LinkIndex, p: u32, l: usize) -> Option<u32> {
        self.ancestors(l).find(|&q| index.has(p, q))
    }

    /// The covering link (p, q) of leaves (i, l): the link with p ⊇ i and
    /// q ⊇ l, or None where none is (the pair is behind a plane, blocked,
    /// or on one surface). The first found; [`Self::covering_count`] counts
    /// them all.
    pub fn covering_link(&self, index: &LinkIndex, i: usize, l: usize) -> Option<(u32, u32)> {
        self.ancestors(i)
            .find_map(|p| self.covering_source(index, p, l).map(|q| (p, q)))
    }

    /// How many links (p←q) have p ⊇ i and q ⊇ l (0 or 1 in a well-formed
    /// hierarchy).
    pub fn covering_count(&self, index: &LinkIndex, i: usize, l: usize) -> usize {
        self.ancestors(i)
            .map(|p| self.ancestors(l).filter(|&q| index.has(p, q)).count())
            .sum()
    }

    /// The leaf (patch) in which a uniform point of element e falls, from
    /// one uniform u ∈ [0, 1): down the children, child c with probability
    /// A_c/Σ A_children (u rescaled at each level), so leaf j is chosen with
    /// probability A_j/A_e to the rounding of the areas. A uniform point of
    /// that leaf is then a uniform point of e.
    pub fn leaf_by_area(&self, e: u32, u: f64) -> usize {
        let (mut e, mut u) = (e, u);
        loop {
            let el = &self.elements[e as usize];
            if el.n_children == 0 {
                return el.patch as usize;
            }
            let kids = el.first_child..el.first_child + el.n_children as u32;
            let total: f64 = kids.clone().map(|c| self.elements[c as usize].area).sum();
            // The child whose share of [0, 1) holds u (the last one where
            // rounding leaves u past the sum), and u rescaled within it.
            let mut acc = 0.0;
            let mut next = (kids.end - 1, 1.0 - f64::EPSILON);
            for c in kids {
                let w = self.elements[c as usize].area / total;
                if u < acc + w {
                    next = (c, ((u - acc) / w).clamp(0.0, 1.0 - f64::EPSILON));
                    break;
                }
                acc += w;
            }
            (e, u) = next;
        }
    }
}
