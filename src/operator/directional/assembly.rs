//! The construction of the directional operator, (D4)–(D7) of
//! docs/directional.md: cell kinds and tables, the exact pair totals, the
//! ray-cast bin split, mirror images and the proportional fit.

use super::operator::{Block, BlockR, Csr};
use super::{CellLayout, CellOperator, CellOwner, DirectionalConfig};
use crate::bsdf::{Bsdf, Frame};
use crate::error::{Error, Result};
use crate::operator::cells::{default_grid, Bins, BsdfTable, CellKind};
use crate::operator::form_factor::{area_form_factor, FormFactorConfig, Polygon};
use crate::operator::transport::TransportMatrix;
use crate::operator::visibility::{occluders_of, Occluder};
use crate::patches::PatchSet;
use crate::radiance::Rgb;
use crate::scene::Scene;
use glam::DVec3;
use rayon::prelude::*;
use std::f64::consts::PI;
/// A scene surface as an occluder with its box.
struct Occ {
    o: Occluder,
    lo: DVec3,
    hi: DVec3,
}

fn occs(scene: &Scene) -> Vec<Occ> {
    occluders_of(scene)
        .into_iter()
        .zip(&scene.surfaces)
        .map(|(o, s)| {
            let c = s.shape.corners();
            let lo = c.iter().copied().fold(DVec3::splat(f64::MAX), DVec3::min);
            let hi = c.iter().copied().fold(DVec3::splat(f64::MIN), DVec3::max);
            Occ { o, lo, hi }
        })
        .collect()
}

/// Surfaces other than `skip` whose box meets the box of `pts`.
fn near(occ: &[Occ], pts: &[DVec3], skip: &[u32]) -> Vec<u32> {
    let lo = pts.iter().copied().fold(DVec3::splat(f64::MAX), DVec3::min);
    let hi = pts.iter().copied().fold(DVec3::splat(f64::MIN), DVec3::max);
    let tol = 1e-9 * (hi - lo).length().max(1e-300);
    (0..occ.len() as u32)
        .filter(|s| !skip.contains(s))
        .filter(|&s| {
            let o = &occ[s as usize];
            !(o.lo.cmpgt(hi + tol).any() || o.hi.cmplt(lo - tol).any())
        })
        .collect()
}

fn blocked(occ: &[Occ], cands: &[u32], x: DVec3, y: DVec3) -> bool {
    cands.iter().any(|&s| occ[s as usize].o.blocks(x, y))
}

/// The polygon of a patch facing along `sign`·normal (reversed corners for
/// the back, so Lambert's contour formula sees it counter-clockwise).
fn oriented(vs: &[DVec3], back: bool) -> Polygon {
    let mut v = vs.to_vec();
    if back {
        v.reverse();
    }
    Polygon::new(&v)
}

fn reflect_point(p: DVec3, n: DVec3, off: f64) -> DVec3 {
    p - 2.0 * (n.dot(p) - off) * n
}

/// Midpoints of a q×q grid of the patch parameters (uniform by area).
fn points(p: &crate::patches::Patch, q: usize) -> Vec<DVec3> {
    (0..q * q)
        .map(|k| {
            p.point_at(
                ((k / q) as f64 + 0.5) / q as f64,
                ((k % q) as f64 + 0.5) / q as f64,
            )
        })
        .collect()
}

/// The kind of each patch and the tables, (D2); errors on an invalid
/// `--bins`.
fn kinds(
    scene: &Scene,
    patches: &PatchSet,
    cfg: &DirectionalConfig,
) -> Result<(Vec<CellKind>, Vec<BsdfTable>)> {
    let n_override = match cfg.bins {
        None => None,
        Some(m) => {
            let n = (m as f64).sqrt().round() as usize;
            if n * n != m || n == 0 || n > 16 {
                return Err(Error::config(
                    "--bins",
                    format!("{m} is not a square n² with 1 ≤ n ≤ 16 (the bins are an n×n grid of the concentric square): use e.g. 16, 25 or 64"),
                ));
            }
            Some(n)
        }
    };
    let mut table_of: Vec<Option<usize>> = vec![None; scene.materials.len()];
    let mut tables = Vec::new();
    let mut out = Vec::with_capacity(patches.len());
    for p in &patches.patches {
        let mid = scene.surfaces[p.surface.0 as usize].material;
        let m = &scene.materials[mid.0 as usize];
        let kind = match &m.bsdf {
            None => CellKind::Diffuse,
            Some(b) if b.is_diffuse() => CellKind::Diffuse,
            Some(Bsdf::Conductor(_)) => CellKind::Mirror,
            Some(b) => {
                let bins = Bins {
                    n: n_override.unwrap_or_else(|| default_grid(b)),
                    two_sided: matches!(b, Bsdf::Dielectric(_)),
                };
                let t = *table_of[mid.0 as usize].get_or_insert_with(|| {
                    tables.push(BsdfTable::new(b, bins, cfg.table_points));
                    tables.len() - 1
                });
                CellKind::Binned { table: t, bins }
            }
        };
        out.push(kind);
    }
    Ok((out, tables))
}

/// Accumulates the étendue split of one side combination of a pair.
#[derive(Default)]
struct Split {
    /// Σ G over point pairs with these sides (unoccluded, unwindowed).
    all: f64,
    /// Σ V G.
    vis: f64,
    /// (bin at a, bin at b, V G).
    bins: Vec<(u32, u32, f64)>,
}

impl Split {
    fn add(&mut self, a: u32, b: u32, g: f64) {
        match self.bins.iter_mut().find(|e| e.0 == a && e.1 == b) {
            Some(e) => e.2 += g,
            None => self.bins.push((a, b, g)),
        }
    }
}

fn side_ok(kind: CellKind, front: bool) -> bool {
    front || matches!(kind, CellKind::Binned { bins, .. } if bins.two_sided)
}

/// Local bin of patch cell kind for local direction l (0 for diffuse).
fn local_bin(kind: CellKind, l: DVec3) -> Option<u32> {
    match kind {
        CellKind::Diffuse => (l.z > 0.0).then_some(0),
        CellKind::Binned { bins, .. } => bins.bin_of(l).map(|b| b as u32),
        CellKind::Mirror => None,
    }
}

/// Builds the directional operator, (D4)–(D7).
#[allow(clippy::needless_range_loop)]
pub fn assemble_cells(
    scene: &Scene,
    patches: &PatchSet,
    dense: &TransportMatrix,
    op_cfg: &crate::operator::OperatorConfig,
) -> Result<CellOperator> {
    let start = std::time::Instant::now();
    let cfg = &op_cfg.directional;
    let n = patches.len();
    let (kind, tables) = kinds(scene, patches, cfg)?;
    let frame: Vec<Frame> = patches
        .patches
        .iter()
        .map(|p| Frame::from_normal(p.normal))
        .collect();
    let occ = occs(scene);
    let ff: FormFactorConfig = op_cfg.form_factors;
    let q = cfg.points.max(1);
    let pts: Vec<Vec<DVec3>> = patches.patches.iter().map(|p| points(p, q)).collect();
    let verts = |p: usize| patches.patches[p].vertices();

    // Mirror surfaces, refused where two see each other (no mirror→mirror cells).
    let mirrors: Vec<u32> = (0..scene.surfaces.len() as u32)
        .filter(|&s| {
            let m = scene.surfaces[s as usize].material;
            matches!(scene.materials[m.0 as usize].bsdf, Some(Bsdf::Conductor(_)))
        })
        .collect();
    for (k, &a) in mirrors.iter().enumerate() {
        for &b in &mirrors[k + 1..] {
            let (oa, ob) = (&occ[a as usize].o, &occ[b as usize].o);
            let sees =
                |o: &Occluder, c: &[DVec3]| c.iter().any(|p| o.normal.dot(*p) - o.offset > 1e-9);
            if sees(oa, &scene.surfaces[b as usize].shape.corners())
                && sees(ob, &scene.surfaces[a as usize].shape.corners())
            {
                return Err(Error::Scene {
                    file: scene.source.clone(),
                    field: format!("surface `{}`", scene.surfaces[b as usize].name),
                    reason: format!(
                        "mirrors `{}` and `{}` face each other: the directional operator has no mirror-to-mirror cells yet; make one of them rough (\"roughconductor\")",
                        scene.surfaces[a as usize].name, scene.surfaces[b as usize].name
                    ),
                });
            }
        }
    }
    let is_mirror = |p: usize| matches!(kind[p], CellKind::Mirror);

    // Cells: patch cells in patch order, then mirror cells.
    let mut owner = Vec::new();
    let mut first = vec![0u32; n];
    let mut mu = Vec::new();
    for p in 0..n {
        first[p] = owner.len() as u32;
        let a = patches.patches[p].area;
        match kind[p] {
            CellKind::Diffuse => {
                owner.push(CellOwner::Patch {
                    patch: p as u32,
                    bin: 0,
                });
                mu.push(PI * a);
            }
            CellKind::Binned { bins, .. } => {
                for b in 0..bins.count() {
                    owner.push(CellOwner::Patch {
                        patch: p as u32,
                        bin: b as u32,
                    });
                    mu.push(PI * a / bins.per_side() as f64);
                }
            }
            CellKind::Mirror => {}
        }
    }
    let n_patch_cells = owner.len();
    let mut mirror_cell = vec![vec![None; n]; mirrors.len()];
    for (k, &s) in mirrors.iter().enumerate() {
        let o = &occ[s as usize].o;
        for p in 0..n {
            if !is_mirror(p) && o.normal.dot(patches.patches[p].centroid) - o.offset > 0.0 {
                mirror_cell[k][p] = Some(owner.len() as u32);
                owner.push(CellOwner::Mirror {
                    surface: s,
                    target: p as u32,
                });
                mu.push(0.0);
            }
        }
    }
    let nc = owner.len();
    let cell = |p: usize, b: u32| first[p] + b;

    // (D4) Diffuse–diffuse pairs: the dense entries themselves.
    let mut sym: Vec<(u32, u32, f64)> = Vec::new();
    for p in 0..n {
        if !matches!(kind[p], CellKind::Diffuse) {
            continue;
        }
        for j in p + 1..n {
            let g = PI * patches.patches[p].area * dense.get(p, j);
            if matches!(kind[j], CellKind::Diffuse) && g > 0.0 {
                sym.push((cell(p, 0), cell(j, 0), g));
            }
        }
    }
    // (D6) Pairs with a binned side: rays cast from each binned patch, q²
    // points × r² directions ∝ cos per bin, each carrying μ_bin / (q² r²)
    // to the (patch, side, bin) it lands in (robust where patches nearly
    // touch, where a point-pair quadrature puts every pair in the grazing
    // bins). Both casts of a binned–binned pair are averaged.
    let accel = crate::camera::scene_accel(scene);
    let r = cfg.rays.max(1);
    let cast: Vec<Vec<(u32, u32, f64)>> = (0..n)
        .into_par_iter()
        .map(|p| {
            let CellKind::Binned { bins, .. } = kind[p] else {
                return Vec::new();
            };
            let pp = &patches.patches[p];
            let w = PI * pp.area / bins.per_side() as f64 / (pts[p].len() * r * r) as f64;
            let mut acc: std::collections::BTreeMap<(u32, u32), f64> =
                std::collections::BTreeMap::new();
            for x in &pts[p] {
                for a in 0..bins.count() {
                    for k in 0..r * r {
                        let (u, v) = (
                            ((k / r) as f64 + 0.5) / r as f64,
                            ((k % r) as f64 + 0.5) / r as f64,
                        );
                        let d = frame[p].to_world(bins.direction(a, u, v));
                        let o = crate::accel::offset_point(*x, pp.normal, d);
                        let Some(hit) =
                            accel.closest_hit(o, d.as_vec3a(), f32::INFINITY, pp.surface.0)
                        else {
                            continue;
                        };
                        let j = patches
                            .locate(
                                crate::scene::SurfaceId(hit.id),
                                hit.s as f64,
                                hit.t_param as f64,
                            )
                            .0 as usize;
                        if is_mirror(j) {
                            continue;
                        }
                        let Some(b) = local_bin(kind[j], frame[j].to_local(-d)) else {
                            continue;
                        };
                        *acc.entry((cell(p, a as u32), cell(j, b))).or_insert(0.0) += w;
                    }
                }
            }
            acc.into_iter().map(|((a, b), v)| (a, b, v)).collect()
        })
        .collect();
    let owner_patch = |c: u32| match owner[c as usize] {
        CellOwner::Patch { patch, .. } => patch as usize,
        CellOwner::Mirror { .. } => usize::MAX,
    };
    let binned = |p: usize| matches!(kind[p], CellKind::Binned { .. });
    let side_back = |c: u32| match owner[c as usize] {
        CellOwner::Patch { patch, bin } => match kind[patch as usize] {
            CellKind::Binned { bins, .. } => bin as usize >= bins.per_side(),
            _ => false,
        },
        CellOwner::Mirror { .. } => false,
    };
    let mut pairs: std::collections::BTreeMap<(u32, u32), f64> = std::collections::BTreeMap::new();
    for (a, b, v) in cast.into_iter().flatten() {
        // Both ends binned: the two casts' mean (an entry one cast missed
        // counts as 0 there).
        let half = if binned(owner_patch(a)) && binned(owner_patch(b)) {
            0.5
        } else {
            1.0
        };
        *pairs.entry((a.min(b), a.max(b))).or_insert(0.0) += v * half;
    }
    type BlockKey = (usize, bool, usize, bool);
    let mut blocks: std::collections::BTreeMap<BlockKey, Vec<(u32, u32, f64)>> =
        std::collections::BTreeMap::new();
    for ((a, b), v) in pairs {
        let (a, b) = if owner_patch(a) <= owner_patch(b) {
            (a, b)
        } else {
            (b, a)
        };
        blocks
            .entry((owner_patch(a), side_back(a), owner_patch(b), side_back(b)))
            .or_default()
            .push((a, b, v));
    }
    // Front-to-front blocks to the dense (exact) total; a positive exchange
    // no ray found goes to the centroids' bins.
    for p in 0..n {
        for j in p + 1..n {
            if is_mirror(p) || is_mirror(j) || !(binned(p) || binned(j)) {
                continue;
            }
            let g = PI * patches.patches[p].area * dense.get(p, j);
            match blocks.get_mut(&(p, false, j, false)) {
                Some(es) => {
                    let t: f64 = es.iter().map(|e| e.2).sum();
                    let f = if t > 0.0 { g / t } else { 0.0 };
                    es.iter_mut().for_each(|e| e.2 *= f);
                }
                None if g > 0.0 => {
                    let d = (patches.patches[j].centroid - patches.patches[p].centroid)
                        .normalize_or_zero();
                    if let (Some(a), Some(b)) = (
                        local_bin(kind[p], frame[p].to_local(d)),
                        local_bin(kind[j], frame[j].to_local(-d)),
                    ) {
                        blocks.insert((p, false, j, false), vec![(cell(p, a), cell(j, b), g)]);
                    }
                }
                None => {}
            }
        }
    }
    let mut block_list: Vec<_> = blocks.into_iter().collect();
    block_list.sort_by_key(|b| b.0);
    for (_, mut es) in block_list {
        es.sort_by_key(|e| (e.0, e.1));
        sym.extend(es.into_iter().filter(|e| e.2 > 0.0));
    }
    // The one-sided entries (c, mirror cell, E) of (D5).
    let mut one_sided: Vec<(u32, u32, f64)> = Vec::new();

    // (D5) Patch q ↔ mirror surface: E[(q, a')][(s→q)], and the averaged
    // Fresnel reflectance of each mirror cell.
    let mut fresnel = vec![Rgb::ZERO; nc];
    let mut fresnel_w = vec![0.0; nc];
    for (k, &s) in mirrors.iter().enumerate() {
        let Some(Bsdf::Conductor(cond)) =
            scene.materials[scene.surfaces[s as usize].material.0 as usize].bsdf
        else {
            continue;
        };
        let mpatches: Vec<usize> = patches.of_surface(crate::scene::SurfaceId(s)).collect();
        // (target patch, its entries, Σ G·Fresnel, Σ G)
        type MirrorRow = (usize, Vec<(u32, f64)>, Rgb, f64);
        let rows: Vec<MirrorRow> = (0..n)
            .into_par_iter()
            .filter(|&qp| mirror_cell[k][qp].is_some())
            .map(|qp| {
                let mut row = Vec::new();
                let (mut fr, mut fw) = (Rgb::ZERO, 0.0);
                for &m in &mpatches {
                    let g_dense = PI * patches.patches[qp].area * dense.get(qp, m);
                    let sq = patches.patches[qp].surface.0;
                    let pv: Vec<DVec3> = verts(qp).iter().chain(verts(m)).copied().collect();
                    let cands = near(&occ, &pv, &[sq, s]);
                    let mut splits: [Split; 2] = Default::default();
                    for x in &pts[qp] {
                        for z in &pts[m] {
                            let d = *z - *x;
                            let r2 = d.length_squared();
                            let r = r2.sqrt();
                            let lq = frame[qp].to_local(d / r);
                            let cm = -patches.patches[m].normal.dot(d / r);
                            let fq = lq.z > 0.0;
                            if cm <= 0.0 || lq.z == 0.0 || !side_ok(kind[qp], fq) {
                                continue;
                            }
                            let g = lq.z.abs() * cm / r2;
                            fr += cond.reflectance(cm) * g;
                            fw += g;
                            let sp = &mut splits[!fq as usize];
                            sp.all += g;
                            if blocked(&occ, &cands, *x, *z) {
                                continue;
                            }
                            sp.vis += g;
                            if let Some(b) = local_bin(kind[qp], lq) {
                                sp.add(b, 0, g);
                            }
                        }
                    }
                    for (side, sp) in splits.iter().enumerate() {
                        let back = side == 1;
                        let total = if !back {
                            g_dense
                        } else if sp.vis > 0.0 {
                            PI * area_form_factor(
                                &oriented(verts(qp), true),
                                -patches.patches[qp].normal,
                                &Polygon::new(verts(m)),
                                patches.patches[m].normal,
                                &ff,
                            ) * (sp.vis / sp.all)
                        } else {
                            0.0
                        };
                        if total <= 0.0 {
                            continue;
                        }
                        if sp.vis > 0.0 {
                            for &(a, _, g) in &sp.bins {
                                row.push((a, total * g / sp.vis));
                            }
                        } else if let Some(a) = local_bin(
                            kind[qp],
                            frame[qp].to_local(
                                (patches.patches[m].centroid - patches.patches[qp].centroid)
                                    .normalize_or_zero(),
                            ),
                        ) {
                            row.push((a, total));
                        }
                    }
                }
                (qp, row, fr, fw)
            })
            .collect();
        for (qp, row, fr, fw) in rows {
            let mc = mirror_cell[k][qp].expect("a mirror cell") as usize;
            for (a, v) in row {
                one_sided.push((cell(qp, a), mc as u32, v));
            }
            fresnel[mc] = fr;
            fresnel_w[mc] = fw;
        }
    }

    // (D7) Iterative proportional fitting of each binned (patch, side):
    // its bins' rows to μ × closure, every block (the entries with one
    // partner patch side, or one mirror cell) back to its exact total, so
    // no other patch's row changes and symmetry is kept.
    let ns = sym.len();
    let mut val: Vec<f64> = sym
        .iter()
        .map(|e| e.2)
        .chain(one_sided.iter().map(|e| e.2))
        .collect();
    let ends = |k: usize| -> (usize, usize) {
        if k < ns {
            (sym[k].0 as usize, sym[k].1 as usize)
        } else {
            (one_sided[k - ns].0 as usize, one_sided[k - ns].1 as usize)
        }
    };
    let side_of = |c: usize| -> (u32, u32) {
        match owner[c] {
            CellOwner::Patch { patch, bin } => match kind[patch as usize] {
                CellKind::Binned { bins, .. } => (patch, (bin as usize >= bins.per_side()) as u32),
                _ => (patch, 0),
            },
            CellOwner::Mirror { .. } => (u32::MAX, c as u32),
        }
    };
    let mut touch: Vec<Vec<u32>> = vec![Vec::new(); nc];
    for k in 0..val.len() {
        let (a, b) = ends(k);
        touch[a].push(k as u32);
        if k < ns {
            touch[b].push(k as u32);
        }
    }
    let mut groups: Vec<std::ops::Range<usize>> = Vec::new();
    for p in 0..n {
        if let CellKind::Binned { bins, .. } = kind[p] {
            let m = bins.per_side();
            for side in 0..bins.count() / m {
                let f = first[p] as usize + side * m;
                groups.push(f..f + m);
            }
        }
    }
    let other = |k: usize, c: usize| {
        let (a, b) = ends(k);
        if a == c {
            b
        } else {
            a
        }
    };
    // Per group: the rows' targets and the blocks' exact totals.
    type Fit = (Vec<f64>, std::collections::BTreeMap<(u32, u32), f64>);
    let fit: Vec<Fit> = groups
        .iter()
        .map(|g| {
            let mut blocks = std::collections::BTreeMap::new();
            let mut tot = 0.0;
            for c in g.clone() {
                for &k in &touch[c] {
                    *blocks.entry(side_of(other(k as usize, c))).or_insert(0.0) += val[k as usize];
                    tot += val[k as usize];
                }
            }
            let meas: f64 = g.clone().map(|c| mu[c]).sum();
            (g.clone().map(|c| mu[c] * tot / meas).collect(), blocks)
        })
        .collect();
    for _round in 0..8 {
        for (g, (target, exact)) in groups.iter().zip(&fit) {
            for _ in 0..25 {
                for (c, t) in g.clone().zip(target) {
                    let r: f64 = touch[c].iter().map(|&k| val[k as usize]).sum();
                    if r > 0.0 {
                        let f = t / r;
                        touch[c].iter().for_each(|&k| val[k as usize] *= f);
                    }
                }
                let mut now: std::collections::BTreeMap<(u32, u32), f64> =
                    std::collections::BTreeMap::new();
                for c in g.clone() {
                    for &k in &touch[c] {
                        *now.entry(side_of(other(k as usize, c))).or_insert(0.0) += val[k as usize];
                    }
                }
                for c in g.clone() {
                    for &k in &touch[c] {
                        let key = side_of(other(k as usize, c));
                        let b = now[&key];
                        if b > 0.0 {
                            val[k as usize] *= exact[&key] / b;
                        }
                    }
                }
            }
        }
    }
    let mut e_rows: Vec<Vec<(u32, f64)>> = vec![Vec::new(); nc];
    for (k, &v) in val.iter().enumerate() {
        let (a, b) = ends(k);
        e_rows[a].push((b as u32, v));
        if k < ns {
            e_rows[b].push((a as u32, v));
        } else {
            mu[b] += v;
        }
    }

    // (D5) Mirror image pairs: E[(s→q)][(j, b)] through mirror s.
    for (k, &s) in mirrors.iter().enumerate() {
        let so = &occ[s as usize].o;
        let (mn, moff) = (so.normal, so.offset);
        let mverts = scene.surfaces[s as usize].shape.corners();
        let targets: Vec<usize> = (0..n).filter(|&p| mirror_cell[k][p].is_some()).collect();
        let rows: Vec<Vec<(u32, u32, f64)>> = targets
            .par_iter()
            .enumerate()
            .map(|(ti, &qp)| {
                let mut out = Vec::new();
                for &j in &targets[ti..] {
                    let img: Vec<DVec3> = verts(j)
                        .iter()
                        .map(|v| reflect_point(*v, mn, moff))
                        .collect();
                    // Corner-pair crossings of the mirror plane: all inside → clear window.
                    let mut crossings = Vec::new();
                    for a in verts(qp) {
                        for b in &img {
                            let (da, db) = (mn.dot(*a) - moff, mn.dot(*b) - moff);
                            if da > 0.0 && db < 0.0 {
                                crossings.push(*a + (*b - *a) * (da / (da - db)));
                            }
                        }
                    }
                    if crossings.is_empty() {
                        continue;
                    }
                    let inside = |p: DVec3| so.blocks(p + mn * 1e-6, p - mn * 1e-6);
                    let outside_edge = (0..mverts.len()).any(|e| {
                        let (a, b) = (mverts[e], mverts[(e + 1) % mverts.len()]);
                        let m = mn.cross(b - a);
                        crossings.iter().all(|p| m.dot(*p - a) < 0.0)
                    });
                    if outside_edge {
                        continue;
                    }
                    let window_clear = crossings.len() == verts(qp).len() * img.len()
                        && crossings.iter().all(|p| inside(*p));
                    let (sq, sj) = (patches.patches[qp].surface.0, patches.patches[j].surface.0);
                    let c1: Vec<DVec3> = verts(qp).iter().chain(&mverts).copied().collect();
                    let c2: Vec<DVec3> = verts(j).iter().chain(&mverts).copied().collect();
                    let cand1 = near(&occ, &c1, &[sq, s]);
                    let cand2 = near(&occ, &c2, &[sj, s]);
                    let mut splits: [Split; 4] = Default::default();
                    for x in &pts[qp] {
                        for y in &pts[j] {
                            let yi = reflect_point(*y, mn, moff);
                            let d = yi - *x;
                            let r2 = d.length_squared();
                            let (dx, dy) = (mn.dot(*x) - moff, mn.dot(yi) - moff);
                            if r2 <= 0.0 || !(dx > 0.0 && dy < 0.0) {
                                continue;
                            }
                            let r = r2.sqrt();
                            let z = *x + d * (dx / (dx - dy));
                            let lq = frame[qp].to_local(d / r);
                            let dz = z - *y;
                            let lj = frame[j].to_local(dz / dz.length());
                            let (fq, fj) = (lq.z > 0.0, lj.z > 0.0);
                            if !side_ok(kind[qp], fq)
                                || !side_ok(kind[j], fj)
                                || lq.z == 0.0
                                || lj.z == 0.0
                            {
                                continue;
                            }
                            let g = lq.z.abs() * lj.z.abs() / r2;
                            let sp = &mut splits[(!fq as usize) * 2 + (!fj as usize)];
                            sp.all += g;
                            if !so.blocks(*x, yi)
                                || blocked(&occ, &cand1, *x, z)
                                || blocked(&occ, &cand2, z, *y)
                            {
                                continue;
                            }
                            sp.vis += g;
                            if let (Some(bq), Some(bj)) =
                                (local_bin(kind[qp], lq), local_bin(kind[j], lj))
                            {
                                sp.add(bq, bj, g);
                            }
                        }
                    }
                    for (combo, sp) in splits.iter().enumerate() {
                        if sp.vis <= 0.0 {
                            continue;
                        }
                        let (bq, bj) = (combo / 2 == 1, combo % 2 == 1);
                        let nq = if bq {
                            -patches.patches[qp].normal
                        } else {
                            patches.patches[qp].normal
                        };
                        let nj_real = if bj {
                            -patches.patches[j].normal
                        } else {
                            patches.patches[j].normal
                        };
                        let nj_img = nj_real - 2.0 * nj_real.dot(mn) * mn;
                        // The image is mirror-reversed: reverse its corners
                        // (once more for a back side).
                        let mut iv = img.clone();
                        if !bj {
                            iv.reverse();
                        }
                        let closed = PI
                            * area_form_factor(
                                &oriented(verts(qp), bq),
                                nq,
                                &Polygon::new(&iv),
                                nj_img,
                                &ff,
                            );
                        let total = if window_clear && sp.vis == sp.all {
                            closed
                        } else {
                            closed * (sp.vis / sp.all)
                        };
                        if total <= 0.0 {
                            continue;
                        }
                        for &(a, b, g) in &sp.bins {
                            let v = total * g / sp.vis;
                            out.push((mirror_cell[k][qp].expect("target"), cell(j, b), v));
                            if j != qp {
                                out.push((mirror_cell[k][j].expect("target"), cell(qp, a), v));
                            }
                        }
                    }
                }
                out
            })
            .collect();
        for (a, b, v) in rows.into_iter().flatten() {
            e_rows[a as usize].push((b, v));
        }
    }

    // A mirror cell cannot pass on more étendue than it receives: where the
    // image rows' visible fractions (q² points) over-count against the
    // dense, exact q↔mirror visibility in μ, the row is scaled to μ (D5).
    for m in n_patch_cells..nc {
        let s: f64 = e_rows[m].iter().map(|e| e.1).sum();
        if s > mu[m] && s > 0.0 {
            let f = mu[m] / s;
            e_rows[m].iter_mut().for_each(|e| e.1 *= f);
        }
    }

    // R blocks and T = E / μ (row-wise).
    let mut blocks = Vec::new();
    for p in 0..n {
        let f = first[p] as usize;
        match kind[p] {
            CellKind::Diffuse => {
                let m = scene.material_of(patches.patches[p].surface);
                let rho = match &m.bsdf {
                    Some(Bsdf::Diffuse(d)) => d.reflectance,
                    _ => patches.patches[p].albedo,
                };
                blocks.push(Block {
                    start: f,
                    len: 1,
                    r: BlockR::Diag(rho),
                })
            }
            CellKind::Binned { table, bins } => blocks.push(Block {
                start: f,
                len: bins.count(),
                r: BlockR::Table(table),
            }),
            CellKind::Mirror => {}
        }
    }
    for c in n_patch_cells..nc {
        let r = if fresnel_w[c] > 0.0 {
            fresnel[c] * (1.0 / fresnel_w[c])
        } else {
            Rgb::ZERO
        };
        blocks.push(Block {
            start: c,
            len: 1,
            r: BlockR::Diag(r),
        });
    }
    let mut block_of = vec![0u32; nc];
    for (bi, b) in blocks.iter().enumerate() {
        for c in b.start..b.start + b.len {
            block_of[c] = bi as u32;
        }
    }
    let rows: Vec<Vec<(u32, f64)>> = e_rows
        .into_iter()
        .enumerate()
        .map(|(c, r)| {
            let m = mu[c];
            if m > 0.0 {
                r.into_iter().map(|(j, v)| (j, v / m)).collect()
            } else {
                Vec::new()
            }
        })
        .collect();
    let t = Csr::from_rows(rows);
    let tt = t.transpose(nc);
    Ok(CellOperator {
        layout: CellLayout {
            owner,
            kind,
            first,
            frame,
            tables,
            mirror_cell,
            mirrors,
            mu,
        },
        t,
        tt,
        blocks,
        block_of,
        seconds: start.elapsed().as_secs_f64(),
    })
}
