//! Adaptive refinement of the patches (issue 11 item 3; docs/equations.md
//! "Adaptive refinement", (A1)–(A3)).
//!
//! Solve on the uniform mesh, estimate per patch how much of the
//! piecewise-constant solution's error it carries, split the worst patches
//! at their edge midpoints, rebuild T, solve again. The estimate of patch i
//! gathers the solution at the centroids x_ik of its four would-be children
//! (a trial split):
//!
//!   L(x) = Leᵢ + ρᵢ Σⱼ F_V(x → Pⱼ) Lⱼ                                  (A1)
//!   ηᵢ = Σₖ (Aᵢ/4) |L(x_ik) − L̄ᵢ|²,  L̄ᵢ = ¼ Σₖ L(x_ik)                   (A2)
//!   eᵢ = √(ηᵢ / Σⱼ Aⱼ|Lⱼ|²)                                            (A3)
//!
//! with F_V the exact visible point-to-patch form factor. ηᵢ is what the
//! split of i would add to the area-weighted L2 norm² of the solution's
//! variation, so Σ eᵢ² estimates the relative L2 error² against the mesh one
//! level finer. Children are cells of the nested family of uniform meshes
//! ([`crate::patches::CellAddress`]): every adaptive mesh is a sub-tree of a
//! uniform finer mesh, and a patch of the finer mesh lies in exactly one
//! adaptive patch.

use crate::error::{Error, Result};
use crate::operator::exact_visibility::{point_visible_factor, MAX_OCCLUDERS};
use crate::operator::form_factor::Polygon;
use crate::operator::visibility::{occluders_of, shaft_test, Occluder};
use crate::patches::{base_cells, build_refined, can_split, CellAddress, PatchSet, SurfaceGrid};
use crate::radiance::Rgb;
use crate::scene::Scene;
use glam::DVec3;
use rayon::prelude::*;

/// `solve --adapt TOL [--adapt-max-patches N] [--adapt-rounds R]
/// [--adapt-max-depth D]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AdaptConfig {
    /// Split a patch while its eᵢ (A3) is above this (0: split the worst
    /// until the patch budget is spent).
    pub tol: f64,
    /// The most patches (`None`: 4× the initial mesh's).
    pub max_patches: Option<usize>,
    /// Refinement steps (solves: one more).
    pub rounds: usize,
    /// The most splits below the initial mesh.
    pub max_depth: u8,
}

impl Default for AdaptConfig {
    fn default() -> Self {
        AdaptConfig {
            tol: 1e-3,
            max_patches: None,
            rounds: 3,
            max_depth: 4,
        }
    }
}

/// The checks `solve --adapt` makes before any work, each naming its flag.
pub fn check_config(cfg: &AdaptConfig) -> Result<()> {
    if !(cfg.tol.is_finite() && cfg.tol >= 0.0) {
        return Err(Error::config(
            "--adapt",
            format!(
                "{} is not a tolerance: give eᵢ's bound, a number ≥ 0 (e.g. 1e-3; 0 splits the worst patches until --adapt-max-patches)",
                cfg.tol
            ),
        ));
    }
    if cfg.rounds == 0 {
        return Err(Error::config(
            "--adapt-rounds",
            "must be at least 1 (one refinement step and its solve)",
        ));
    }
    if cfg.max_depth == 0 || cfg.max_depth > crate::patches::MAX_DEPTH {
        return Err(Error::config(
            "--adapt-max-depth",
            format!(
                "{} must be in 1..={} (splits below the initial mesh)",
                cfg.max_depth,
                crate::patches::MAX_DEPTH
            ),
        ));
    }
    if cfg.max_patches == Some(0) {
        return Err(Error::config("--adapt-max-patches", "must be at least 1"));
    }
    Ok(())
}

/// One round of refinement in the JSON's `adaptive.rounds`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdaptRound {
    /// Patches solved in this round.
    pub patches: usize,
    /// √(Σ eᵢ²): the estimated relative L2 error of the round's solution.
    pub estimate_total: f64,
    /// Σ eᵢ.
    pub estimate_sum: f64,
    /// max eᵢ.
    pub estimate_max: f64,
    /// Patches split after this round (0 in the last).
    pub split: usize,
    /// Seconds: T and the solve of this round.
    pub solve_seconds: f64,
    /// Seconds: the estimate (A1)–(A3).
    pub estimate_seconds: f64,
}

/// The JSON's `adaptive` block (docs/contract.md).
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdaptiveJson {
    /// The settings.
    pub config: AdaptConfig,
    /// The patch budget used (`max_patches` resolved).
    pub max_patches: usize,
    /// One entry per solve.
    pub rounds: Vec<AdaptRound>,
    /// Why refinement stopped: "tolerance", "max_patches", "max_depth" or
    /// "rounds".
    pub stopped: &'static str,
    /// Per patch of the final mesh: splits below the initial mesh.
    pub patch_depth: Vec<u8>,
    /// Per patch of the final mesh: eᵢ (A3) of the final solution.
    pub patch_estimate: Vec<f64>,
}

/// The initial, uniform mesh of `grids` as an adaptive mesh (every patch a
/// base cell): the same patches as `build_patches`, in the same order.
pub fn initial_mesh(scene: &Scene, grids: &[SurfaceGrid]) -> PatchSet {
    build_refined(scene, grids, base_cells(grids))
}

/// The mesh with the patches where `split[i]` replaced by their four
/// children, in place (so each surface's patches stay together).
pub fn split_patches(scene: &Scene, mesh: &PatchSet, split: &[bool]) -> PatchSet {
    let r = mesh.refinement.as_ref().expect("an adaptive mesh");
    let mut cells = Vec::with_capacity(mesh.len() + 3 * split.iter().filter(|&&s| s).count());
    for (c, &s) in r.cells.iter().zip(split) {
        if s {
            cells.extend(c.children(mesh.grids[c.surface as usize]));
        } else {
            cells.push(*c);
        }
    }
    build_refined(scene, &mesh.grids, cells)
}

/// The mesh with every patch split `levels` times: the uniform mesh
/// 4^levels times finer (bit-identical patches to `build_patches` of the
/// finer grids).
pub fn refine_uniformly(scene: &Scene, mesh: &PatchSet, levels: u32) -> PatchSet {
    let mut m = mesh.clone();
    for _ in 0..levels {
        m = split_patches(scene, &m, &vec![true; m.len()]);
    }
    m
}

/// The address of every patch of an adaptive mesh.
pub fn cells(mesh: &PatchSet) -> &[CellAddress] {
    &mesh.refinement.as_ref().expect("an adaptive mesh").cells
}

/// ηᵢ of (A2) for every patch, from the per-patch total radiance `l`.
/// Deterministic (no sampling): the same at any thread count.
pub fn estimate(scene: &Scene, mesh: &PatchSet, l: &[Rgb]) -> Vec<f64> {
    let occ = occluders_of(scene);
    let pools = crate::operator::transport::surface_pools(scene, &occ);
    let polys: Vec<Polygon> = mesh
        .patches
        .iter()
        .map(|p| Polygon::new(p.vertices()))
        .collect();
    (0..mesh.len())
        .into_par_iter()
        .map(|i| {
            let p = &mesh.patches[i];
            if p.albedo.iter().all(|&x| x == 0.0) {
                return 0.0; // (A1) is Leᵢ, constant on the patch
            }
            // The centroids of the four children of the trial split.
            let xs = sub_centroids(p.vertices());
            let mut g = [Rgb::ZERO; 4];
            let mut cands = Vec::new();
            for (j, q) in mesh.patches.iter().enumerate() {
                if q.surface == p.surface || l[j].is_black() {
                    continue;
                }
                // Each in front of the other's plane, or no transport.
                let front = |a: &[DVec3], n: DVec3, o: DVec3| a.iter().any(|v| n.dot(*v - o) > 0.0);
                if !front(q.vertices(), p.normal, p.corners[0])
                    || !front(p.vertices(), q.normal, q.corners[0])
                {
                    continue;
                }
                let (sa, sb) = (p.surface.0, q.surface.0);
                let shaft = shaft_test(
                    &occ,
                    &pools[sa as usize],
                    &pools[sb as usize],
                    p.vertices(),
                    sa,
                    q.vertices(),
                    sb,
                    &mut cands,
                );
                let Some(partial) = shaft else {
                    continue; // one occluder fills the shaft: V = 0 at every x
                };
                let os: Vec<&Occluder> = if partial {
                    cands.iter().map(|&s| &occ[s as usize]).collect()
                } else {
                    Vec::new()
                };
                for (k, x) in xs.iter().enumerate() {
                    let f = visible_factor(&os, &polys[j], q, *x, p.normal);
                    g[k] += l[j] * f;
                }
            }
            // (A2): only ρᵢ Σ F_V L varies (Leᵢ is constant on the patch).
            let g: Vec<Rgb> = g.iter().map(|v| *v * p.albedo).collect();
            let mean = (g[0] + g[1] + g[2] + g[3]) * 0.25;
            g.iter()
                .map(|v| {
                    let d = *v - mean;
                    0.25 * p.area * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
                })
                .sum()
        })
        .collect()
}

/// eᵢ of (A3) from ηᵢ and the solution: √(ηᵢ/‖L‖²), ‖L‖² = Σ Aⱼ|Lⱼ|².
pub fn relative(mesh: &PatchSet, eta: &[f64], l: &[Rgb]) -> Vec<f64> {
    let areas: Vec<f64> = mesh.patches.iter().map(|p| p.area).collect();
    let norm2 = crate::stats::norms::area_norm(&areas, l).powi(2);
    eta.iter()
        .map(|e| if norm2 > 0.0 { (e / norm2).sqrt() } else { 0.0 })
        .collect()
}

/// F_V(x → P) with the partial occluders `os`: exact
/// ([`point_visible_factor`]) up to [`MAX_OCCLUDERS`], past that the
/// unoccluded factor times the fraction of 8 × 8 segments from x to the
/// patch's stratum centres that no occluder blocks (deterministic).
fn visible_factor(
    os: &[&Occluder],
    poly: &Polygon,
    q: &crate::patches::Patch,
    x: DVec3,
    n_x: DVec3,
) -> f64 {
    if os.len() <= MAX_OCCLUDERS {
        return point_visible_factor(os, poly, q.normal, x, n_x);
    }
    let f = point_visible_factor(&[], poly, q.normal, x, n_x);
    if f == 0.0 {
        return 0.0;
    }
    const M: usize = 8;
    let mut seen = 0usize;
    for a in 0..M {
        for b in 0..M {
            let y = q.point_at((a as f64 + 0.5) / M as f64, (b as f64 + 0.5) / M as f64);
            if !os.iter().any(|o| o.blocks(x, y)) {
                seen += 1;
            }
        }
    }
    f * seen as f64 / (M * M) as f64
}

/// Centroids of the four children of the midpoint split of a
/// parallelogram or triangle (the trial split of (A2)).
fn sub_centroids(v: &[DVec3]) -> Vec<DVec3> {
    let mean = |p: &[DVec3]| p.iter().copied().sum::<DVec3>() / p.len() as f64;
    if v.len() == 4 {
        let c = mean(v);
        (0..4)
            .map(|k| {
                let a = v[k];
                let b = (v[k] + v[(k + 1) % 4]) * 0.5;
                let d = (v[k] + v[(k + 3) % 4]) * 0.5;
                mean(&[a, b, c, d])
            })
            .collect()
    } else {
        let [a, b, c] = [v[0], v[1], v[2]];
        let (ab, bc, ca) = ((a + b) * 0.5, (b + c) * 0.5, (c + a) * 0.5);
        [[a, ab, ca], [ab, b, bc], [ca, bc, c], [bc, ca, ab]]
            .iter()
            .map(|t| mean(t))
            .collect()
    }
}

/// Which patches to split after a round: those with eᵢ > tol that may be
/// split again (depth below `max_depth` and [`can_split`]), worst first, at
/// most `allowance` / 3 of them (a split adds 3 patches). Returns the mask
/// and how many patches exceeded the tolerance but were at the depth limit.
pub fn choose_splits(
    mesh: &PatchSet,
    e: &[f64],
    tol: f64,
    max_depth: u8,
    allowance: usize,
) -> (Vec<bool>, usize) {
    let c = cells(mesh);
    let mut over: Vec<usize> = (0..mesh.len()).filter(|&i| e[i] > tol).collect();
    let before = over.len();
    over.retain(|&i| c[i].depth < max_depth && can_split(c[i], mesh.grids[c[i].surface as usize]));
    let at_limit = before - over.len();
    // Worst first; ties by index, so the choice is deterministic.
    over.sort_by(|&a, &b| e[b].total_cmp(&e[a]).then(a.cmp(&b)));
    over.truncate(allowance / 3);
    let mut mask = vec![false; mesh.len()];
    for i in over {
        mask[i] = true;
    }
    (mask, at_limit)
}

/// The refinement loop of `solve --adapt`: `solve_mesh` builds and solves a
/// mesh (returning the prepared operator, its report and the per-patch
/// total radiance); each round estimates (A3), splits, and solves again
/// until no patch exceeds the tolerance, the budget or the depth limit is
/// reached, or `cfg.rounds` steps are done. One progress line per round on
/// stderr when `progress`.
pub fn refine<T>(
    scene: &Scene,
    grids: &[SurfaceGrid],
    cfg: &AdaptConfig,
    progress: bool,
    mut solve_mesh: impl FnMut(PatchSet) -> Result<(T, Vec<Rgb>, PatchSet)>,
) -> Result<(T, AdaptiveJson)> {
    check_config(cfg)?;
    let mut mesh = initial_mesh(scene, grids);
    let max_patches = cfg.max_patches.unwrap_or(4 * mesh.len()).max(mesh.len());
    let mut rounds = Vec::new();
    let mut step = 0;
    loop {
        let t0 = std::time::Instant::now();
        let (solved, l, m) = solve_mesh(mesh)?;
        mesh = m;
        let solve_seconds = t0.elapsed().as_secs_f64();
        let t1 = std::time::Instant::now();
        let e = relative(&mesh, &estimate(scene, &mesh, &l), &l);
        let estimate_seconds = t1.elapsed().as_secs_f64();
        let n = mesh.len();
        let left = cfg.rounds - step;
        // Spread what is left of the budget over the steps left.
        let allowance = if left == 0 {
            0
        } else {
            (max_patches - n).div_ceil(left)
        };
        let (mask, at_limit) = choose_splits(&mesh, &e, cfg.tol, cfg.max_depth, allowance);
        let split = mask.iter().filter(|&&s| s).count();
        let total = e.iter().map(|x| x * x).sum::<f64>().sqrt();
        let emax = e.iter().copied().fold(0.0, f64::max);
        if progress {
            eprintln!(
                "adapt round {}: {n} patches, estimate {total:.3e} (max {emax:.3e}, tol {:e}){}",
                step,
                cfg.tol,
                if split > 0 {
                    format!(", splitting {split}")
                } else {
                    String::new()
                }
            );
        }
        rounds.push(AdaptRound {
            patches: n,
            estimate_total: total,
            estimate_sum: e.iter().sum(),
            estimate_max: emax,
            split,
            solve_seconds,
            estimate_seconds,
        });
        let over = e.iter().filter(|&&x| x > cfg.tol).count();
        let stopped = if over == 0 {
            Some("tolerance")
        } else if left == 0 {
            Some("rounds")
        } else if split == 0 && at_limit == over {
            Some("max_depth")
        } else if split == 0 {
            Some("max_patches")
        } else {
            None
        };
        if let Some(stopped) = stopped {
            let json = AdaptiveJson {
                config: *cfg,
                max_patches,
                rounds,
                stopped,
                patch_depth: cells(&mesh).iter().map(|c| c.depth).collect(),
                patch_estimate: e,
            };
            return Ok((solved, json));
        }
        mesh = split_patches(scene, &mesh, &mask);
        step += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::patches::{build_patches, plan_patches, Discretisation, PatchId};
    use crate::scene::{builtin, Shape, SurfaceId};

    /// The plates scene with its first surface a triangle: quads and
    /// triangles together.
    fn mixed() -> Scene {
        let mut s = builtin::plates([0.5; 3], Rgb::ONE);
        s.surfaces[0].shape = Shape::Triangle {
            vertices: [DVec3::ZERO, DVec3::X * 2.0, DVec3::Y * 2.0],
        };
        s
    }

    #[test]
    fn children_tile_the_parent_and_nest() {
        let s = mixed();
        let grids = plan_patches(&s, Discretisation::Count(12)).unwrap();
        let base = initial_mesh(&s, &grids);
        let fine = refine_uniformly(&s, &base, 1);
        assert_eq!(fine.len(), 4 * base.len());
        for (k, c) in cells(&base).iter().enumerate() {
            let g = base.grids[c.surface as usize];
            let kids = c.children(g);
            let area: f64 = kids
                .iter()
                .map(|kc| {
                    let i = cells(&fine).iter().position(|x| x == kc).unwrap();
                    assert_eq!(kc.ancestor(c.depth, g), *c, "child's parent");
                    // The child's centroid lies in the parent (plane and area).
                    let ch = &fine.patches[i];
                    assert_eq!(ch.surface, base.patches[k].surface);
                    ch.area
                })
                .sum();
            // Four equal children by midpoint splits: exact to rounding.
            let a = base.patches[k].area;
            assert!((area - a).abs() <= 1e-14 * a, "{area} vs {a}");
        }
    }

    #[test]
    fn a_full_split_is_the_uniform_finer_mesh_bit_for_bit() {
        let s = mixed();
        let grids = plan_patches(&s, Discretisation::Count(12)).unwrap();
        let base = initial_mesh(&s, &grids);
        // Depth 0 is build_patches itself, in its order.
        assert_eq!(base.patches, build_patches(&s, &grids).patches);
        // The grids twice as fine (quads nu·2 × nv·2, triangles one level more).
        let finer: Vec<SurfaceGrid> = {
            let mut first = 0u32;
            grids
                .iter()
                .map(|g| {
                    let f = match *g {
                        SurfaceGrid::Quad { nu, nv, .. } => SurfaceGrid::Quad {
                            first,
                            nu: 2 * nu,
                            nv: 2 * nv,
                        },
                        SurfaceGrid::Triangle { level, .. } => SurfaceGrid::Triangle {
                            first,
                            level: level + 1,
                        },
                    };
                    first += f.count() as u32;
                    f
                })
                .collect()
        };
        let uniform = build_patches(&s, &finer);
        let adaptive = refine_uniformly(&s, &base, 1);
        // Same patches (the adaptive order is parent by parent): every
        // adaptive patch is the uniform patch under its centroid, exactly.
        for p in &adaptive.patches {
            let sid = p.surface;
            let shape = s.surfaces[sid.0 as usize].shape;
            let (ss, tt) = params(shape, p.centroid);
            let PatchId(u) = uniform.locate(sid, ss, tt);
            assert_eq!(*p, uniform.patches[u as usize]);
        }
    }

    /// (s, t) of a point on a surface (quad: origin + s u + t v; triangle:
    /// a + s(b − a) + t(c − a)).
    fn params(shape: Shape, x: DVec3) -> (f64, f64) {
        let (o, u, v) = match shape {
            Shape::Quad { origin, u, v } => (origin, u, v),
            Shape::Triangle {
                vertices: [a, b, c],
            } => (a, b - a, c - a),
        };
        // Solve x − o = s u + t v by the Gram system.
        let d = x - o;
        let (uu, uv, vv) = (u.dot(u), u.dot(v), v.dot(v));
        let det = uu * vv - uv * uv;
        (
            (d.dot(u) * vv - d.dot(v) * uv) / det,
            (d.dot(v) * uu - d.dot(u) * uv) / det,
        )
    }

    #[test]
    fn locate_finds_every_leaf_of_an_adaptive_mesh() {
        let s = mixed();
        let grids = plan_patches(&s, Discretisation::Count(12)).unwrap();
        let mut mesh = initial_mesh(&s, &grids);
        // Split every other patch, then every third: leaves at depths 0..2.
        for stride in [2, 3] {
            let mask: Vec<bool> = (0..mesh.len()).map(|i| i % stride == 0).collect();
            mesh = split_patches(&s, &mesh, &mask);
        }
        assert_eq!(cells(&mesh).iter().map(|c| c.depth).max(), Some(2));
        for (k, p) in mesh.patches.iter().enumerate() {
            let shape = s.surfaces[p.surface.0 as usize].shape;
            let (ss, tt) = params(shape, p.centroid);
            assert_eq!(mesh.locate(p.surface, ss, tt), PatchId(k as u32));
            assert!(mesh.of_surface(p.surface).contains(&k));
        }
        // Each surface's patches still cover it.
        for sid in 0..s.surfaces.len() {
            let a: f64 = mesh
                .of_surface(SurfaceId(sid as u32))
                .map(|i| mesh.patches[i].area)
                .sum();
            let want = s.surfaces[sid].shape.area();
            assert!((a - want).abs() < 1e-12 * want);
        }
    }

    #[test]
    fn the_estimate_is_zero_for_a_constant_solution_in_a_closed_box() {
        // In the furnace every point sees the closed box whole, so
        // Σⱼ F(x → Pⱼ) = 1 at every x and a constant L gathers the same
        // everywhere: ηᵢ = 0 up to the contour formula's rounding (a sum of
        // ~N atan2 terms; measured 1.4e-17).
        let s = builtin::furnace([0.5; 3], Rgb::ONE);
        let grids = plan_patches(&s, Discretisation::Count(96)).unwrap();
        let mesh = initial_mesh(&s, &grids);
        let l = vec![Rgb::splat(2.0); mesh.len()];
        let e = relative(&mesh, &estimate(&s, &mesh, &l), &l);
        let max = e.iter().copied().fold(0.0, f64::max);
        assert!(max < 1e-9, "largest eᵢ {max:e}");
    }

    #[test]
    fn the_estimate_is_largest_at_the_shadow_edges_of_the_boxes() {
        // Cornell box at ~300 patches, solved: the floor patches that a box
        // stands on or shadows vary most. Measured: worst floor eᵢ 4.4e-3,
        // median 4.3e-4 (10.3×); asserted > 5× (no sampling in the
        // estimate, T seeded: the margin is for changes of the quadrature,
        // not noise), and the worst floor patch lies within two patch
        // sizes of a box's corner.
        let s = builtin::cornell();
        let grids = plan_patches(&s, Discretisation::Count(300)).unwrap();
        let mesh = initial_mesh(&s, &grids);
        let cfg = crate::operator::OperatorConfig::default();
        let prep =
            crate::run::prepare_patches(&s, mesh, 0.0, &cfg, crate::solve::Solver::Neumann, false)
                .unwrap();
        let r = crate::solve::solve(
            &prep.op,
            &prep.le,
            &prep.spectral_radius,
            &crate::solve::SolveConfig::default(),
        )
        .unwrap();
        let mesh = &prep.patches;
        let e = relative(mesh, &estimate(&s, mesh, &r.total), &r.total);
        let floor = s.surfaces.iter().position(|x| x.name == "floor").unwrap();
        let ids: Vec<usize> = mesh.of_surface(SurfaceId(floor as u32)).collect();
        let mut fe: Vec<f64> = ids.iter().map(|&i| e[i]).collect();
        fe.sort_by(f64::total_cmp);
        let (median, worst) = (fe[fe.len() / 2], fe[fe.len() - 1]);
        assert!(worst > 5.0 * median, "worst {worst:e}, median {median:e}");
        let i = ids
            .iter()
            .copied()
            .max_by(|&a, &b| e[a].total_cmp(&e[b]))
            .unwrap();
        let c = mesh.patches[i].centroid;
        let h = mesh.patches[i].diameter();
        let near_box = s
            .surfaces
            .iter()
            .filter(|x| x.name.contains("box"))
            .any(|b| {
                b.shape
                    .corners()
                    .iter()
                    .any(|v| (v.x - c.x).abs().max((v.z - c.z).abs()) < 2.0 * h)
            });
        assert!(near_box, "worst floor patch at {c} is not beside a box");
    }

    #[test]
    fn bad_settings_are_refused_naming_the_flag() {
        let ok = AdaptConfig::default();
        for tol in [f64::NAN, -1e-3, f64::INFINITY] {
            let e = check_config(&AdaptConfig { tol, ..ok })
                .unwrap_err()
                .to_string();
            assert!(e.contains("--adapt"), "{e}");
        }
        let e = check_config(&AdaptConfig { rounds: 0, ..ok })
            .unwrap_err()
            .to_string();
        assert!(e.contains("--adapt-rounds"), "{e}");
        let e = check_config(&AdaptConfig { max_depth: 0, ..ok })
            .unwrap_err()
            .to_string();
        assert!(e.contains("--adapt-max-depth"), "{e}");
        let e = check_config(&AdaptConfig {
            max_patches: Some(0),
            ..ok
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("--adapt-max-patches"), "{e}");
        assert!(check_config(&AdaptConfig { tol: 0.0, ..ok }).is_ok());
    }

    #[test]
    fn refinement_runs_on_triangles_and_respects_the_budget() {
        // A scene with a triangle surface: adaptive solve from ~12 patches
        // with a budget of 40, two steps.
        let s = mixed();
        let grids = plan_patches(&s, Discretisation::Count(12)).unwrap();
        let n0 = initial_mesh(&s, &grids).len();
        let a = AdaptConfig {
            tol: 0.0,
            max_patches: Some(40),
            rounds: 2,
            max_depth: 3,
        };
        let cfg = crate::operator::OperatorConfig::default();
        let (mesh, json) = refine(&s, &grids, &a, false, |m| {
            let p = crate::run::prepare_patches(&s, m, 0.0, &cfg, crate::solve::Solver::Lu, false)?;
            let r = crate::solve::solve(
                &p.op,
                &p.le,
                &p.spectral_radius,
                &crate::solve::SolveConfig::default(),
            )?;
            Ok((p.patches.clone(), r.total, p.patches))
        })
        .unwrap();
        let n = mesh.len();
        assert!(n > n0 && n <= 40, "{n0} → {n}");
        assert_eq!(json.rounds.len(), 3);
        assert_eq!(json.rounds[0].patches, n0);
        assert_eq!(json.patch_depth.len(), n);
        // The triangle was split too, and its leaves still tile it.
        let tri: Vec<usize> = mesh.of_surface(SurfaceId(0)).collect();
        assert!(tri.iter().any(|&i| json.patch_depth[i] > 0));
        let a: f64 = tri.iter().map(|&i| mesh.patches[i].area).sum();
        assert!((a - 2.0).abs() < 1e-12);
    }
}
