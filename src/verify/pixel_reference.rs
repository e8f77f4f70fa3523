//! The operator's per-pixel reference, bounce by bounce (DESIGN "Checking
//! another renderer"): for each pixel of the scene's camera the box-filter
//! average of Lₖ over the pixel's footprint — what another renderer's image
//! of paths with exactly k scattering events converges to.
//!
//! Input: a diffuse scene with a camera and a [`PixelReferenceConfig`];
//! output: [`PixelReference`], per bounce an image and its error bound.
//!
//! - Footprint: a Fibonacci lattice of points per pixel (deterministic),
//!   each a camera ray to its visible point x on surface S
//!   (front sides only: a back face shows 0).
//! - Bounce 0: Le(x).
//! - Bounce 1: ρ(x) [Σ_E Le_E F_vis(x → E) + (1/π) Σ_l I_l cos θ / r² V],
//!   E the emitting surfaces as whole polygons, F_vis the closed-form
//!   point-to-polygon factor of the part of E that x sees past the
//!   occluders (exact for polygonal scenes, [`point_visible_factor`]), V
//!   of a point light the segment test.
//! - Bounce k ≥ 2: the final gather ρ(x) Σⱼ F_vis(x → j) L_{k−1, j} from the
//!   operator's bounce k − 1 on its patches j, evaluated at nodes (the
//!   patch centres) and interpolated bilinearly to x.
//!
//! Error bound (Richardson): the reference is computed at two levels, the
//! second with about 2.6× the footprint points (the Fibonacci number two
//! steps up) and 4× the patches (edges h/2). The footprint quadrature (at
//! silhouettes) converges like 1/points and the gather like the operator's
//! discretisation, observed order 0.76–1.0 in h on the Cornell box (e05),
//! so the error of the finer level is about |fine − coarse|/(2ᵖ − 1) ≈
//! |fine − coarse|. Where the gather jumps between nodes (a box standing
//! on the floor, the light hung under the ceiling) the interpolation error
//! is not first order: there the range of the four nodes around x bounds
//! it. The checker takes the sum of the two over each image tile as the
//! reference's tolerance there; whether it holds is measured
//! (README "Verify another renderer").

use crate::camera::{scene_accel, RayGen};
use crate::error::{Error, Result};
use crate::operator::exact_visibility::{point_visible_factor, MAX_OCCLUDERS};
use crate::operator::form_factor::Polygon;
use crate::operator::visibility::{candidates, occluders_of, Occluder};
use crate::operator::OperatorConfig;
use crate::patches::{Discretisation, PatchSet};
use crate::radiance::Rgb;
use crate::scene::{Scene, Shape};
use crate::solve::{SolveConfig, Solver};
use glam::DVec3;
use rayon::prelude::*;

/// How the reference is computed (recorded in the check's JSON).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PixelReferenceConfig {
    /// Bounces k = 0..=K.
    pub max_bounces: usize,
    /// Footprint points per pixel of the coarse level, a Fibonacci number
    /// ≥ 5 (a Fibonacci lattice); the fine level takes the Fibonacci number
    /// two steps up (13 → 34), typical 8–21.
    pub footprint: u32,
    /// Patches of the coarse level's operator (the fine level has 4×);
    /// the gather nodes are the patch centres.
    pub patches: usize,
    /// Shadow segments per partly visible pair of the operator's T.
    pub visibility_rays: usize,
    /// Seed of the operator's visibility sampling.
    pub seed: u64,
}

impl Default for PixelReferenceConfig {
    fn default() -> Self {
        PixelReferenceConfig {
            max_bounces: 5,
            footprint: 13,
            patches: 600,
            visibility_rays: 128,
            seed: 1,
        }
    }
}

/// One level of the reference.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ReferenceLevel {
    /// Footprint points per pixel.
    pub footprint: u32,
    /// Patches of the operator.
    pub patches: usize,
    /// Gather nodes over all surfaces.
    pub nodes: usize,
    /// Seconds spent.
    pub seconds: f64,
}

/// The per-pixel reference: images per bounce at two levels.
#[derive(Clone, Debug)]
pub struct PixelReference {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// The finer level's Lₖ per pixel (row-major), k = 0..=K.
    pub bounces: Vec<Vec<Rgb>>,
    /// The coarser level's Lₖ (the error bound is their difference).
    pub coarse: Vec<Vec<Rgb>>,
    /// The finer level's footprint average of the interpolation range of
    /// the gather (k ≥ 2; zero for k = 0, 1): added to the bound.
    pub interp_range: Vec<Vec<Rgb>>,
    /// The two levels, coarse first.
    pub levels: Vec<ReferenceLevel>,
    /// The configuration.
    pub config: PixelReferenceConfig,
}

/// Refuses what the reference cannot represent: a non-diffuse material, an
/// environment, a scene without a camera, more candidate occluders than
/// the exact visibility takes.
pub fn check_reference_scene(scene: &Scene) -> Result<()> {
    crate::run::check_operator_scene(scene).map_err(|e| match e {
        Error::Scene {
            file,
            field,
            reason,
        } => Error::Scene {
            file,
            field,
            reason: format!("{reason}. The per-pixel reference of `crosscheck --images` is built from the patch operator, so it is for diffuse scenes only"),
        },
        e => e,
    })?;
    if scene.camera.is_none() {
        return Err(Error::Scene {
            file: scene.source.clone(),
            field: "camera".into(),
            reason: "the scene has no [camera]; the per-pixel reference needs one (the images to check are of its view)".into(),
        });
    }
    Ok(())
}

/// Computes the reference at its two levels.
pub fn pixel_reference(
    scene: &Scene,
    cfg: &PixelReferenceConfig,
    progress: bool,
) -> Result<PixelReference> {
    check_reference_scene(scene)?;
    let Some(n) = FIBONACCI
        .iter()
        .position(|&f| f == cfg.footprint)
        .filter(|&n| n + 2 < FIBONACCI.len())
    else {
        return Err(Error::config(
            "--footprint",
            format!(
                "{} is not one of the Fibonacci numbers {:?}",
                cfg.footprint,
                &FIBONACCI[..FIBONACCI.len() - 2]
            ),
        ));
    };
    if cfg.patches == 0 {
        return Err(Error::config("--patches", "must be at least 1"));
    }
    let cam = scene.camera.as_ref().expect("checked");
    let coarse = level(scene, cfg, n, cfg.patches, progress)?;
    let fine = level(scene, cfg, n + 2, 4 * cfg.patches, progress)?;
    Ok(PixelReference {
        width: cam.resolution[0],
        height: cam.resolution[1],
        bounces: fine.0,
        coarse: coarse.0,
        interp_range: fine.1,
        levels: vec![coarse.2, fine.2],
        config: *cfg,
    })
}

/// Footprint sizes: Fibonacci numbers, whose lattices are the best
/// two-dimensional rank-1 rules (their points do not line up with image
/// rows, so a horizontal silhouette does not fool the two-level estimate
/// as nested square grids do: measured on the Cornell light's edge).
pub const FIBONACCI: [u32; 12] = [3, 5, 8, 13, 21, 34, 55, 89, 144, 233, 377, 610];

/// Point i of the Fibonacci lattice of FIBONACCI[n] points in the unit square.
fn lattice(n: usize, i: usize) -> (f64, f64) {
    let (m, g) = (FIBONACCI[n] as f64, FIBONACCI[n - 1] as f64);
    let y = (i as f64 * g / m + 0.5 / m).fract();
    ((i as f64 + 0.5) / m, y)
}

/// What a footprint point sees: surface, its parameters (s, t), the point.
#[derive(Clone, Copy)]
struct Visible {
    surface: usize,
    s: f64,
    t: f64,
    x: DVec3,
}

/// The point of surface `shape` at parameters (s, t) (a quad: origin +
/// s u + t v; a triangle: a + s(b − a) + t(c − a)).
fn point_of(shape: &Shape, s: f64, t: f64) -> DVec3 {
    match *shape {
        Shape::Quad { origin, u, v } => origin + s * u + t * v,
        Shape::Triangle {
            vertices: [a, b, c],
        } => a + s * (b - a) + t * (c - a),
    }
}

/// Candidate occluders (as references) between a surface and a polygon;
/// `Err` above [`MAX_OCCLUDERS`].
fn candidate_refs<'a>(
    scene: &Scene,
    occ: &'a [Occluder],
    pool: &[u32],
    sa: usize,
    b: &[DVec3],
    sb: usize,
) -> Result<Vec<&'a Occluder>> {
    let a = scene.surfaces[sa].shape.corners();
    let mut out = Vec::new();
    candidates(occ, pool, &a, sa as u32, b, sb as u32, &mut out);
    if out.len() > MAX_OCCLUDERS {
        return Err(Error::refused(format!(
            "{}: {} candidate occluders between surfaces `{}` and `{}`; the exact visibility of the per-pixel reference takes at most {MAX_OCCLUDERS}: split the scene's surfaces less finely",
            scene.source,
            out.len(),
            scene.surfaces[sa].name,
            scene.surfaces[sb].name
        )));
    }
    Ok(out.iter().map(|&s| &occ[s as usize]).collect())
}

/// One level: per bounce the pixel images, per bounce the interpolation
/// ranges, its description.
type Level = (Vec<Vec<Rgb>>, Vec<Vec<Rgb>>, ReferenceLevel);

/// Per surface its node grid and, per node, the gathered terms k = 2..=K.
type Gathered = (Vec<NodeGrid>, Vec<Vec<Vec<Rgb>>>);

/// One level (see [`Level`]).
fn level(
    scene: &Scene,
    cfg: &PixelReferenceConfig,
    fib: usize,
    n_patches: usize,
    progress: bool,
) -> Result<Level> {
    let started = std::time::Instant::now();
    let cam = scene.camera.as_ref().expect("checked");
    let (w, h) = (cam.resolution[0] as usize, cam.resolution[1] as usize);
    let nk = cfg.max_bounces + 1;
    let occ = occluders_of(scene);
    let pool: Vec<u32> = (0..scene.surfaces.len() as u32).collect();
    let normals: Vec<DVec3> = scene
        .surfaces
        .iter()
        .map(|s| s.shape.try_normal().expect("validated scene"))
        .collect();
    let albedo = |s: usize| scene.material_of(crate::scene::SurfaceId(s as u32)).albedo;
    let emission = |s: usize| {
        scene
            .material_of(crate::scene::SurfaceId(s as u32))
            .emission
    };

    // Visible points of every footprint point, pixel by pixel
    let accel = scene_accel(scene);
    let gen = RayGen::new(cam);
    let m2 = FIBONACCI[fib] as usize;
    let visible: Vec<Option<Visible>> = (0..w * h * m2)
        .into_par_iter()
        .map(|q| {
            let (pix, sub) = (q / m2, q % m2);
            let (fx, fy) = lattice(fib, sub);
            let x = (pix % w) as f64 + fx;
            let y = (pix / w) as f64 + fy;
            let (o, d) = gen.ray(x, y);
            let hit = accel.closest_hit(o.as_vec3a(), d.as_vec3a(), f32::INFINITY, u32::MAX)?;
            if !hit.front {
                return None;
            }
            let surface = hit.id as usize;
            let (s, t) = (hit.s as f64, hit.t_param as f64);
            Some(Visible {
                surface,
                s,
                t,
                x: point_of(&scene.surfaces[surface].shape, s, t),
            })
        })
        .collect();

    // Bounce 1 sources: emitting surfaces with their candidate occluders
    // per receiving surface
    let emitters: Vec<usize> = (0..scene.surfaces.len())
        .filter(|&s| !emission(s).is_black())
        .collect();
    let mut emitter_occ: Vec<Vec<Vec<&Occluder>>> = Vec::new();
    for sa in 0..scene.surfaces.len() {
        let mut per = Vec::new();
        for &e in &emitters {
            per.push(candidate_refs(
                scene,
                &occ,
                &pool,
                sa,
                &scene.surfaces[e].shape.corners(),
                e,
            )?);
        }
        emitter_occ.push(per);
    }
    let emitter_polys: Vec<Polygon> = emitters
        .iter()
        .map(|&e| Polygon::new(&scene.surfaces[e].shape.corners()))
        .collect();
    let direct = |v: &Visible| -> Rgb {
        let n = normals[v.surface];
        let mut e = Rgb::ZERO;
        for (j, &es) in emitters.iter().enumerate() {
            if es == v.surface {
                continue;
            }
            let f = point_visible_factor(
                &emitter_occ[v.surface][j],
                &emitter_polys[j],
                normals[es],
                v.x,
                n,
            );
            e += emission(es) * f;
        }
        for l in &scene.point_lights {
            let d = l.position - v.x;
            let cos = n.dot(d);
            if cos <= 0.0 {
                continue;
            }
            let r2 = d.length_squared();
            let blocked = occ
                .iter()
                .enumerate()
                .any(|(k, o)| k != v.surface && o.blocks(v.x, l.position));
            if !blocked {
                e += l.intensity * (cos / r2.sqrt() / r2 / std::f64::consts::PI);
            }
        }
        albedo(v.surface).zip_map(e, |a, b| a * b)
    };

    // The operator's bounces k − 1 = 1..K−1 on its patches
    let (patches, nodes, node_values) = if cfg.max_bounces >= 2 {
        let mut op_cfg = OperatorConfig {
            seed: cfg.seed,
            ..Default::default()
        };
        op_cfg.visibility.rays = cfg.visibility_rays;
        let prep = crate::run::prepare(
            scene,
            Discretisation::Count(n_patches),
            &op_cfg,
            Solver::Neumann,
            progress,
        )?;
        let solve_cfg = SolveConfig {
            solver: Solver::Neumann,
            bounces: cfg.max_bounces - 1,
            tol: 0.0,
            max_iterations: cfg.max_bounces,
            ..Default::default()
        };
        let (report, _) = crate::run::solve_prepared(scene, &prep, &solve_cfg, &op_cfg)?;
        let (nodes, values) = gather_nodes(
            scene,
            &prep.patches,
            &report.bounces,
            cfg,
            &occ,
            &pool,
            &normals,
        )?;
        (prep.patches.len(), nodes, values)
    } else {
        (0, Vec::new(), Vec::new())
    };

    // Pixels: the footprint average of each bounce
    let mut out = vec![vec![Rgb::ZERO; w * h]; 2 * nk];
    let per_pixel: Vec<Vec<Rgb>> = (0..w * h)
        .into_par_iter()
        .map(|pix| {
            let mut acc = vec![Rgb::ZERO; 2 * nk];
            for v in visible[pix * m2..(pix + 1) * m2].iter().flatten() {
                acc[0] += emission(v.surface);
                if nk > 1 {
                    acc[1] += direct(v);
                }
                if nk > 2 {
                    let g = &nodes[v.surface];
                    for k in 2..nk {
                        let (val, range) = g.interpolate(&node_values[v.surface], k - 2, v.s, v.t);
                        acc[k] += val;
                        acc[nk + k] += range;
                    }
                }
            }
            acc.iter().map(|a| *a / m2 as f64).collect()
        })
        .collect();
    for (pix, acc) in per_pixel.iter().enumerate() {
        for k in 0..2 * nk {
            out[k][pix] = acc[k];
        }
    }
    let interp = out.split_off(nk);
    let n_nodes = nodes.iter().map(|g| g.nu * g.nv).sum();
    Ok((
        out,
        interp,
        ReferenceLevel {
            footprint: m2 as u32,
            patches,
            nodes: n_nodes,
            seconds: started.elapsed().as_secs_f64(),
        },
    ))
}

/// Relative node difference above which interpolation is treated as across
/// a jump of the gather ([`NodeGrid::interpolate`]).
const JUMP: f64 = 0.5;

/// The gather grid of one surface: nu × nv nodes at cell centres of its
/// parameter square.
#[derive(Clone, Copy, Debug)]
struct NodeGrid {
    nu: usize,
    nv: usize,
}

impl NodeGrid {
    /// Bilinear interpolation at (s, t) of term `k` of `values` (node-major:
    /// values[node][k]); constant beyond the outer node centres.
    /// Also returns, where the four nodes differ by more than [`JUMP`] of
    /// the largest, their range (max − min per channel): the value between
    /// them lies in it unless it has an extremum there, so the range bounds
    /// the interpolation's error where the gather jumps (a light hung under
    /// the ceiling, a box on the floor), which Richardson's difference does
    /// not see; elsewhere 0.
    fn interpolate(&self, values: &[Vec<Rgb>], k: usize, s: f64, t: f64) -> (Rgb, Rgb) {
        let coord = |p: f64, n: usize| {
            let f = (p * n as f64 - 0.5).clamp(0.0, (n - 1) as f64);
            let i = (f.floor() as usize).min(n.saturating_sub(2));
            (i, f - i as f64)
        };
        let (i, fu) = coord(s, self.nu);
        let (j, fv) = coord(t, self.nv);
        let at = |i: usize, j: usize| values[j.min(self.nv - 1) * self.nu + i.min(self.nu - 1)][k];
        let c = [at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)];
        let lo = c.iter().fold(c[0], |a, b| a.zip_map(*b, f64::min));
        let hi = c.iter().fold(c[0], |a, b| a.zip_map(*b, f64::max));
        let v = c[0] * ((1.0 - fu) * (1.0 - fv))
            + c[1] * (fu * (1.0 - fv))
            + c[2] * ((1.0 - fu) * fv)
            + c[3] * (fu * fv);
        // A jump, not a gradient: the nodes differ by more than half the
        // largest (a smooth gradient over one node spacing is far smaller,
        // and Richardson's difference covers it).
        let range = hi.zip_map(lo, |h, l| if h - l > JUMP * h { h - l } else { 0.0 });
        (v, range)
    }
}

/// Final gather at the nodes of every surface: values[surface][node][k − 2]
/// = ρ Σⱼ F_vis(node → patch j) L_{k−1, j} for k = 2..=K.
#[allow(clippy::too_many_arguments)]
fn gather_nodes(
    scene: &Scene,
    patches: &PatchSet,
    terms: &[Vec<Rgb>],
    cfg: &PixelReferenceConfig,
    occ: &[Occluder],
    pool: &[u32],
    normals: &[DVec3],
) -> Result<Gathered> {
    let n_terms = cfg.max_bounces - 1; // k = 2..=K from L_1..L_{K−1}
    let polys: Vec<Polygon> = patches
        .patches
        .iter()
        .map(|p| Polygon::new(p.vertices()))
        .collect();
    let mut grids = Vec::new();
    let mut values = Vec::new();
    for (sa, surf) in scene.surfaces.iter().enumerate() {
        // Nodes at the patch centres of a quad's grid; a triangle's
        // patches are a quadtree of triangles, so its nodes are the cell
        // centres of a square grid of as many cells over its (s, t)
        // parameters (those with s + t > 1 lie in its plane, outside it,
        // and only serve the interpolation near the long edge).
        let grid = match patches.grids[sa] {
            crate::patches::SurfaceGrid::Quad { nu, nv, .. } => NodeGrid {
                nu: nu as usize,
                nv: nv as usize,
            },
            crate::patches::SurfaceGrid::Triangle { level, .. } => NodeGrid {
                nu: 1 << level,
                nv: 1 << level,
            },
        };
        // Candidate occluders per target patch, for any point of surface sa
        let mut cands: Vec<Vec<&Occluder>> = Vec::with_capacity(patches.len());
        for p in &patches.patches {
            let sb = p.surface.0 as usize;
            if sb == sa {
                cands.push(Vec::new());
                continue;
            }
            cands.push(candidate_refs(scene, occ, pool, sa, p.vertices(), sb)?);
        }
        let rho = scene.materials[surf.material.0 as usize].albedo;
        let n_x = normals[sa];
        let node_vals: Vec<Vec<Rgb>> = (0..grid.nu * grid.nv)
            .into_par_iter()
            .map(|q| {
                let s = ((q % grid.nu) as f64 + 0.5) / grid.nu as f64;
                let t = ((q / grid.nu) as f64 + 0.5) / grid.nv as f64;
                let x = point_of(&surf.shape, s, t);
                let mut acc = vec![Rgb::ZERO; n_terms];
                for (j, p) in patches.patches.iter().enumerate() {
                    let sb = p.surface.0 as usize;
                    if sb == sa {
                        continue;
                    }
                    let f = point_visible_factor(&cands[j], &polys[j], normals[sb], x, n_x);
                    if f == 0.0 {
                        continue;
                    }
                    for (kk, a) in acc.iter_mut().enumerate() {
                        *a += terms[kk + 1][j] * f;
                    }
                }
                acc.iter().map(|a| rho.zip_map(*a, |r, v| r * v)).collect()
            })
            .collect();
        grids.push(grid);
        values.push(node_vals);
    }
    Ok((grids, values))
}
