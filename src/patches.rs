//! Stage 2: discretisation of surfaces into patches.
//!
//! Input: a [`Scene`] and a [`Discretisation`]; output: a [`PatchSet`], the
//! patches i = 1..N of docs/equations.md with area Aᵢ, centroid, normal nᵢ, albedo ρᵢ
//! and emission Leᵢ. Quads become u×v grids of parallelograms; triangles are
//! split at edge midpoints `level` times (4^level patches). The grid of each
//! surface is kept, so a point on a surface maps to its patch in O(1)
//! ([`PatchSet::locate`]) — how a ray hit becomes a patch index.

use crate::error::{Error, Result};
use crate::radiance::Rgb;
use crate::scene::{Scene, Shape, SurfaceId};
use glam::DVec3;

/// Index of a patch in [`PatchSet::patches`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PatchId(pub u32);

/// How finely to cut the surfaces.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Discretisation {
    /// About this many patches in total (patch edge h = √(A_total/N), adjusted).
    Count(usize),
    /// Largest edge length of a patch, in scene units.
    Size(f64),
}

/// A planar convex patch: a parallelogram (4 corners) or a triangle (3).
#[derive(Clone, Debug, PartialEq)]
pub struct Patch {
    /// The surface it was cut from.
    pub surface: SurfaceId,
    /// Corners in order, front side by the right-hand rule; `corners[3]` is
    /// unused for triangles.
    pub corners: [DVec3; 4],
    /// 3 or 4.
    pub n_corners: u8,
    /// Area Aᵢ.
    pub area: f64,
    /// Centroid.
    pub centroid: DVec3,
    /// Unit front normal nᵢ.
    pub normal: DVec3,
    /// Albedo ρᵢ (linear RGB).
    pub albedo: Rgb,
    /// Emitted radiance Leᵢ (linear RGB).
    pub emission: Rgb,
}

impl Patch {
    /// The corners actually used.
    pub fn vertices(&self) -> &[DVec3] {
        &self.corners[..self.n_corners as usize]
    }

    /// Point at parameters (s, t) ∈ [0,1]²: a parallelogram's s·u + t·v, or a
    /// triangle's uniform-by-area warp (√s folding), so uniform (s, t) gives a
    /// uniform point on the patch.
    pub fn point_at(&self, s: f64, t: f64) -> DVec3 {
        crate::sampling::sample_uniform_polygon(self.vertices(), s, t)
    }

    /// Length of the longest edge.
    pub fn diameter(&self) -> f64 {
        let v = self.vertices();
        let mut d: f64 = 0.0;
        for a in v {
            for b in v {
                d = d.max((*a - *b).length());
            }
        }
        d
    }
}

/// How one surface was cut: enough to find the patch under a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SurfaceGrid {
    /// A quad cut into nu × nv parallelograms; patch (iu, iv) is
    /// `first + iu + nu·iv`.
    Quad {
        /// First patch of the surface.
        first: u32,
        /// Cells along u.
        nu: u32,
        /// Cells along v.
        nv: u32,
    },
    /// A triangle split at edge midpoints `level` times (4^level patches,
    /// ordered by their base-4 child digits, most significant first).
    Triangle {
        /// First patch of the surface.
        first: u32,
        /// Number of midpoint splits.
        level: u32,
    },
}

impl SurfaceGrid {
    /// Number of patches of this surface.
    pub fn count(&self) -> usize {
        match *self {
            SurfaceGrid::Quad { nu, nv, .. } => nu as usize * nv as usize,
            SurfaceGrid::Triangle { level, .. } => 4usize.pow(level),
        }
    }
}

/// All patches of a scene, with the grid of each surface.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchSet {
    /// The patches, surface by surface.
    pub patches: Vec<Patch>,
    /// One grid per surface, indexed by [`SurfaceId`]. With a
    /// [`refinement`](Self::refinement) these are the base grids that the
    /// adaptive leaves refine (their `first` counts base cells, not patches).
    pub grids: Vec<SurfaceGrid>,
    /// `None`: the uniform mesh of `grids`. `Some`: an adaptive mesh, each
    /// patch a cell of the nested family of uniform meshes that refine
    /// `grids` by midpoint splits ([`Refinement`], src/adaptive.rs).
    pub refinement: Option<Box<Refinement>>,
}

/// Grids for every surface, without making the patches: the patch count is
/// known (and checked against memory) before anything large is allocated.
pub fn plan_patches(scene: &Scene, disc: Discretisation) -> Result<Vec<SurfaceGrid>> {
    let grids_for = |h: f64| -> Vec<(u32, u32, u32)> {
        scene
            .surfaces
            .iter()
            .map(|s| match s.shape {
                Shape::Quad { u, v, .. } => (0, cells(u.length(), h), cells(v.length(), h)),
                Shape::Triangle { .. } => {
                    let e = s.shape.max_edge();
                    let level = if e <= h {
                        0
                    } else {
                        (e / h).log2().ceil().min(15.0) as u32
                    };
                    (1, level, 0)
                }
            })
            .collect()
    };
    let total = |g: &[(u32, u32, u32)]| -> usize {
        g.iter()
            .map(|&(k, a, b)| {
                if k == 0 {
                    a as usize * b as usize
                } else {
                    4usize.pow(a)
                }
            })
            .sum()
    };
    let raw = match disc {
        Discretisation::Size(h) => {
            if !(h.is_finite() && h > 0.0) {
                return Err(Error::config(
                    "--patch-size",
                    format!("{h} is not a positive length"),
                ));
            }
            grids_for(h)
        }
        Discretisation::Count(n) => {
            if n == 0 {
                return Err(Error::config("--patches", "must be at least 1"));
            }
            // Bisection on the edge length h for the count closest to n.
            let area = scene.total_area();
            let (mut lo, mut hi) = (1e-9 * area.sqrt(), 4.0 * area.sqrt() + 1.0);
            for _ in 0..100 {
                let mid = (lo * hi).sqrt();
                if total(&grids_for(mid)) > n {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let (a, b) = (grids_for(lo), grids_for(hi));
            if total(&a).abs_diff(n) < total(&b).abs_diff(n) {
                a
            } else {
                b
            }
        }
    };
    let mut first = 0u64;
    let mut grids = Vec::with_capacity(raw.len());
    for (k, a, b) in raw {
        let g = if k == 0 {
            SurfaceGrid::Quad {
                first: first as u32,
                nu: a,
                nv: b,
            }
        } else {
            SurfaceGrid::Triangle {
                first: first as u32,
                level: a,
            }
        };
        first += g.count() as u64;
        if first > u32::MAX as u64 / 2 {
            let most = u32::MAX / 2;
            return Err(match disc {
                Discretisation::Size(h) => Error::config(
                    "--patch-size",
                    format!(
                        "{h:e} would cut the scene (total area {:.3e}) into more than {most} patches (about area/h² ≈ {:.1e}); give a larger --patch-size, or --patches N",
                        scene.total_area(),
                        scene.total_area() / (h * h)
                    ),
                ),
                Discretisation::Count(_) => Error::config(
                    "--patches",
                    format!("the discretisation would make more than {most} patches; ask for fewer"),
                ),
            });
        }
        grids.push(g);
    }
    Ok(grids)
}

fn cells(len: f64, h: f64) -> u32 {
    (len / h).round().clamp(1.0, 1e6) as u32
}

/// Total patches of a plan.
pub fn planned_count(grids: &[SurfaceGrid]) -> usize {
    grids.iter().map(SurfaceGrid::count).sum()
}

/// Cuts every surface by its grid.
pub fn build_patches(scene: &Scene, grids: &[SurfaceGrid]) -> PatchSet {
    let mut patches = Vec::with_capacity(planned_count(grids));
    for (k, (surf, grid)) in scene.surfaces.iter().zip(grids).enumerate() {
        let sid = SurfaceId(k as u32);
        let mat = scene.material_of(sid);
        let normal = surf
            .shape
            .try_normal()
            .expect("validated scene has no degenerate shapes");
        let mut push = |corners: &[DVec3]| {
            patches.push(make_patch(sid, corners, normal, mat.albedo, mat.emission))
        };
        match (*grid, surf.shape) {
            (SurfaceGrid::Quad { nu, nv, .. }, Shape::Quad { origin, u, v }) => {
                let (du, dv) = (u / nu as f64, v / nv as f64);
                for iv in 0..nv {
                    for iu in 0..nu {
                        let o = origin + u * (iu as f64 / nu as f64) + v * (iv as f64 / nv as f64);
                        push(&[o, o + du, o + du + dv, o + dv]);
                    }
                }
            }
            (SurfaceGrid::Triangle { level, .. }, Shape::Triangle { vertices }) => {
                split_triangle(vertices, level, &mut |t| push(&t));
            }
            _ => unreachable!("plan_patches makes one grid per surface of the same kind"),
        }
    }
    PatchSet {
        patches,
        grids: grids.to_vec(),
        refinement: None,
    }
}

/// One patch from its corners (4: a parallelogram, 3: a triangle) on
/// surface `sid`: area, centroid and the surface's normal and material.
fn make_patch(
    sid: SurfaceId,
    corners: &[DVec3],
    normal: DVec3,
    albedo: Rgb,
    emission: Rgb,
) -> Patch {
    let mut c = [DVec3::ZERO; 4];
    c[..corners.len()].copy_from_slice(corners);
    let (area, centroid) = if corners.len() == 4 {
        (
            (c[1] - c[0]).cross(c[3] - c[0]).length(),
            (c[0] + c[1] + c[2] + c[3]) / 4.0,
        )
    } else {
        (
            0.5 * (c[1] - c[0]).cross(c[2] - c[0]).length(),
            (c[0] + c[1] + c[2]) / 3.0,
        )
    };
    Patch {
        surface: sid,
        corners: c,
        n_corners: corners.len() as u8,
        area,
        centroid,
        normal,
        albedo,
        emission,
    }
}

/// Midpoint subdivision in child order 0 = (a, ab, ca), 1 = (ab, b, bc),
/// 2 = (ca, bc, c), 3 = (bc, ca, ab) — the order [`PatchSet::locate`] inverts.
fn split_triangle(t: [DVec3; 3], level: u32, out: &mut impl FnMut([DVec3; 3])) {
    if level == 0 {
        out(t);
        return;
    }
    let [a, b, c] = t;
    let (ab, bc, ca) = ((a + b) * 0.5, (b + c) * 0.5, (c + a) * 0.5);
    for child in [[a, ab, ca], [ab, b, bc], [ca, bc, c], [bc, ca, ab]] {
        split_triangle(child, level - 1, out);
    }
}

impl PatchSet {
    /// Number of patches N.
    pub fn len(&self) -> usize {
        self.patches.len()
    }

    /// True when there are no patches.
    pub fn is_empty(&self) -> bool {
        self.patches.is_empty()
    }

    /// The patch of `surface` under its parameters (s, t): for a quad,
    /// s·u + t·v with s, t ∈ [0,1]; for a triangle a + s(b−a) + t(c−a).
    #[inline]
    pub fn locate(&self, surface: SurfaceId, s: f64, t: f64) -> PatchId {
        if let Some(r) = &self.refinement {
            return r.locate(&self.grids, surface, s, t);
        }
        match self.grids[surface.0 as usize] {
            SurfaceGrid::Quad { first, nu, nv } => {
                let (iu, iv) = quad_cell(nu, nv, s, t);
                PatchId(first + iu + nu * iv)
            }
            SurfaceGrid::Triangle { first, level } => PatchId(first + triangle_index(s, t, level)),
        }
    }

    /// Patches of one surface, as a range of ids.
    pub fn of_surface(&self, surface: SurfaceId) -> std::ops::Range<usize> {
        if let Some(r) = &self.refinement {
            let (a, b) = r.ranges[surface.0 as usize];
            return a as usize..b as usize;
        }
        let g = self.grids[surface.0 as usize];
        let first = match g {
            SurfaceGrid::Quad { first, .. } | SurfaceGrid::Triangle { first, .. } => first as usize,
        };
        first..first + g.count()
    }
}

/// The cell (iu, iv) of an nu × nv grid under parameters (s, t) ∈ [0,1]².
#[inline]
fn quad_cell(nu: u32, nv: u32, s: f64, t: f64) -> (u32, u32) {
    let iu = ((s * nu as f64) as i64).clamp(0, nu as i64 - 1) as u32;
    let iv = ((t * nv as f64) as i64).clamp(0, nv as i64 - 1) as u32;
    (iu, iv)
}

/// The sub-triangle under (s, t) after `level` midpoint splits: its base-4
/// child digits of [`split_triangle`], most significant first.
fn triangle_index(s: f64, t: f64, level: u32) -> u32 {
    let (mut s, mut t) = (s, t);
    let mut index = 0u32;
    for _ in 0..level {
        let digit = if s >= 0.5 {
            (s, t) = (2.0 * s - 1.0, 2.0 * t);
            1
        } else if t >= 0.5 {
            (s, t) = (2.0 * s, 2.0 * t - 1.0);
            2
        } else if s + t <= 0.5 {
            (s, t) = (2.0 * s, 2.0 * t);
            0
        } else {
            (s, t) = (1.0 - 2.0 * s, 1.0 - 2.0 * t);
            3
        };
        index = index * 4 + digit;
    }
    index
}

/// Where a patch lies in the nested family of uniform meshes that refine a
/// plan's grids by midpoint splits: `depth` splits below the base grid of
/// `surface`. A quad surface with base grid nu × nv is, at depth d, the
/// uniform grid (nu·2ᵈ) × (nv·2ᵈ), and the cell is (a, b) = (iu, iv) in it;
/// a triangle surface split `level` times is, at depth d, split level + d
/// times, and `a` is the sub-triangle's index there (base-4 child digits,
/// [`split_triangle`]'s order), `b` = 0. So a cell's geometry is exactly the
/// uniform finer mesh's patch (the same arithmetic, bit for bit), and an
/// adaptive mesh is a sub-tree of a uniform finer mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CellAddress {
    /// The surface.
    pub surface: u32,
    /// Splits below the base grid.
    pub depth: u8,
    /// Quad: iu at this depth; triangle: the sub-triangle index.
    pub a: u32,
    /// Quad: iv at this depth; triangle: 0.
    pub b: u32,
}

/// The most splits below a base grid: a quad grid's nu·2ᵈ must stay a u32
/// index, a triangle's level + d at most 15 (4¹⁵ sub-triangles).
pub const MAX_DEPTH: u8 = 12;

impl CellAddress {
    /// The four children of one midpoint split of a cell of `grid`: quads
    /// (2a + x, 2b + y) for x, y ∈ {0, 1}; triangles the digits 0..3
    /// appended.
    pub fn children(self, grid: SurfaceGrid) -> [CellAddress; 4] {
        let c = |a, b| CellAddress {
            surface: self.surface,
            depth: self.depth + 1,
            a,
            b,
        };
        match grid {
            SurfaceGrid::Quad { .. } => {
                [(0, 0), (1, 0), (0, 1), (1, 1)].map(|(x, y)| c(2 * self.a + x, 2 * self.b + y))
            }
            SurfaceGrid::Triangle { .. } => [0u32, 1, 2, 3].map(|k| c(self.a * 4 + k, 0)),
        }
    }

    /// The ancestor at `depth` (≤ self.depth).
    pub fn ancestor(self, depth: u8, grid: SurfaceGrid) -> CellAddress {
        let k = (self.depth - depth) as u32;
        let (a, b) = match grid {
            SurfaceGrid::Quad { .. } => (self.a >> k, self.b >> k),
            SurfaceGrid::Triangle { .. } => (self.a >> (2 * k), 0),
        };
        CellAddress {
            surface: self.surface,
            depth,
            a,
            b,
        }
    }
}

/// An adaptive mesh: per patch its [`CellAddress`], and the index that
/// inverts it for [`PatchSet::locate`].
#[derive(Clone, Debug, PartialEq)]
pub struct Refinement {
    /// The address of each patch.
    pub cells: Vec<CellAddress>,
    /// Address → patch.
    index: std::collections::HashMap<CellAddress, u32>,
    /// Per surface its patches, first..end.
    ranges: Vec<(u32, u32)>,
    /// The deepest cell.
    max_depth: u8,
}

impl Refinement {
    /// The leaf under (s, t): the one depth at which the cell under the
    /// point is a patch (the leaves partition every surface, and the cell
    /// under a point at depth d − 1 is the parent of the one at d, since
    /// floor(2x) >> 1 = floor(x) and the triangle digits are a prefix).
    fn locate(&self, grids: &[SurfaceGrid], surface: SurfaceId, s: f64, t: f64) -> PatchId {
        let grid = grids[surface.0 as usize];
        let deepest = self.cell_at(grid, surface.0, s, t, self.max_depth);
        for d in 0..=self.max_depth {
            if let Some(&id) = self.index.get(&deepest.ancestor(d, grid)) {
                return PatchId(id);
            }
        }
        // Unreachable for a mesh made by `build_refined` (its leaves cover
        // every surface); the surface's first patch keeps lookups total.
        PatchId(self.ranges[surface.0 as usize].0)
    }

    /// The cell of `grid` at `depth` under (s, t).
    fn cell_at(&self, grid: SurfaceGrid, surface: u32, s: f64, t: f64, depth: u8) -> CellAddress {
        let (a, b) = match grid {
            SurfaceGrid::Quad { nu, nv, .. } => quad_cell(nu << depth, nv << depth, s, t),
            SurfaceGrid::Triangle { level, .. } => (triangle_index(s, t, level + depth as u32), 0),
        };
        CellAddress {
            surface,
            depth,
            a,
            b,
        }
    }
}

/// Whether a cell of `grid` may be split once more (see [`MAX_DEPTH`]).
pub fn can_split(cell: CellAddress, grid: SurfaceGrid) -> bool {
    cell.depth < MAX_DEPTH
        && match grid {
            SurfaceGrid::Quad { nu, nv, .. } => {
                ((nu.max(nv) as u64) << (cell.depth + 1)) < (1u64 << 31)
            }
            SurfaceGrid::Triangle { level, .. } => level + (cell.depth as u32) < 15,
        }
}

/// The base cells of a plan (depth 0, in the uniform mesh's patch order):
/// the adaptive mesh before any split.
pub fn base_cells(grids: &[SurfaceGrid]) -> Vec<CellAddress> {
    let mut out = Vec::with_capacity(planned_count(grids));
    for (k, g) in grids.iter().enumerate() {
        let surface = k as u32;
        match *g {
            SurfaceGrid::Quad { nu, nv, .. } => {
                for iv in 0..nv {
                    for iu in 0..nu {
                        out.push(CellAddress {
                            surface,
                            depth: 0,
                            a: iu,
                            b: iv,
                        });
                    }
                }
            }
            SurfaceGrid::Triangle { level, .. } => {
                for a in 0..4u32.pow(level) {
                    out.push(CellAddress {
                        surface,
                        depth: 0,
                        a,
                        b: 0,
                    });
                }
            }
        }
    }
    out
}

/// The patches of the cells `cells` (grouped by surface in ascending
/// order, together covering each surface once: what [`base_cells`] and
/// splits of its cells in place make) of `grids`' nested family: an
/// adaptive [`PatchSet`].
pub fn build_refined(scene: &Scene, grids: &[SurfaceGrid], cells: Vec<CellAddress>) -> PatchSet {
    let mut patches = Vec::with_capacity(cells.len());
    let mut ranges = vec![(0u32, 0u32); grids.len()];
    let mut index = std::collections::HashMap::with_capacity(cells.len());
    let mut max_depth = 0;
    for (id, c) in cells.iter().enumerate() {
        let k = c.surface as usize;
        let sid = SurfaceId(c.surface);
        let mat = scene.material_of(sid);
        let surf = &scene.surfaces[k];
        let normal = surf
            .shape
            .try_normal()
            .expect("validated scene has no degenerate shapes");
        let corners = cell_corners(surf.shape, grids[k], *c);
        patches.push(make_patch(sid, &corners, normal, mat.albedo, mat.emission));
        if ranges[k].1 == 0 {
            ranges[k] = (id as u32, id as u32 + 1);
        } else {
            ranges[k].1 = id as u32 + 1;
        }
        index.insert(*c, id as u32);
        max_depth = max_depth.max(c.depth);
    }
    PatchSet {
        patches,
        grids: grids.to_vec(),
        refinement: Some(Box::new(Refinement {
            cells,
            index,
            ranges,
            max_depth,
        })),
    }
}

/// The corners of a cell: a quad's with [`build_patches`]' arithmetic on
/// the grid (nu·2ᵈ) × (nv·2ᵈ), a triangle's by [`split_triangle`]'s
/// midpoints along its digits, so both are the uniform finer mesh's, bit
/// for bit.
pub fn cell_corners(shape: Shape, grid: SurfaceGrid, c: CellAddress) -> Vec<DVec3> {
    match (grid, shape) {
        (SurfaceGrid::Quad { nu, nv, .. }, Shape::Quad { origin, u, v }) => {
            let (nu, nv) = (nu << c.depth, nv << c.depth);
            let (du, dv) = (u / nu as f64, v / nv as f64);
            let o = origin + u * (c.a as f64 / nu as f64) + v * (c.b as f64 / nv as f64);
            vec![o, o + du, o + du + dv, o + dv]
        }
        (SurfaceGrid::Triangle { level, .. }, Shape::Triangle { vertices }) => {
            let levels = level + c.depth as u32;
            let mut t = vertices;
            for k in (0..levels).rev() {
                let [a, b, cc] = t;
                let (ab, bc, ca) = ((a + b) * 0.5, (b + cc) * 0.5, (cc + a) * 0.5);
                t = match (c.a >> (2 * k)) & 3 {
                    0 => [a, ab, ca],
                    1 => [ab, b, bc],
                    2 => [ca, bc, cc],
                    _ => [bc, ca, ab],
                };
            }
            t.to_vec()
        }
        _ => unreachable!("plan_patches makes one grid per surface of the same kind"),
    }
}

/// Plans and builds in one step (no memory check; see [`plan_patches`]).
pub fn discretise(scene: &Scene, disc: Discretisation) -> Result<PatchSet> {
    let grids = plan_patches(scene, disc)?;
    Ok(build_patches(scene, &grids))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::builtin;

    #[test]
    fn count_is_close_to_the_request_and_areas_add_up() {
        let s = builtin::cornell();
        for n in [50, 200, 1000, 4000] {
            let p = discretise(&s, Discretisation::Count(n)).unwrap();
            let rel = (p.len() as f64 - n as f64).abs() / n as f64;
            assert!(rel < 0.25, "asked {n}, got {}", p.len());
            let a: f64 = p.patches.iter().map(|q| q.area).sum();
            assert!((a - s.total_area()).abs() < 1e-9 * a);
        }
    }

    #[test]
    fn locate_inverts_the_triangle_split() {
        let mut s = builtin::plates([0.5; 3], Rgb::ONE);
        s.surfaces[0].shape = Shape::Triangle {
            vertices: [DVec3::ZERO, DVec3::X * 2.0, DVec3::Y * 2.0],
        };
        let p = discretise(&s, Discretisation::Size(0.3)).unwrap();
        let SurfaceGrid::Triangle { level, .. } = p.grids[0] else {
            panic!()
        };
        assert!(level >= 3);
        // The centroid of every sub-triangle must locate to that patch.
        for k in p.of_surface(SurfaceId(0)) {
            let c = p.patches[k].centroid;
            let (s_, t_) = (c.x / 2.0, c.y / 2.0);
            assert_eq!(p.locate(SurfaceId(0), s_, t_), PatchId(k as u32));
        }
    }

    #[test]
    fn locate_finds_quad_cells() {
        let s = builtin::plates([0.5; 3], Rgb::ONE);
        let p = discretise(&s, Discretisation::Size(0.25)).unwrap();
        for k in p.of_surface(SurfaceId(1)) {
            let q = &p.patches[k];
            let SurfaceGrid::Quad { first, nu, nv } = p.grids[1] else {
                panic!()
            };
            let local = k as u32 - first;
            let (s_, t_) = (
                ((local % nu) as f64 + 0.5) / nu as f64,
                ((local / nu) as f64 + 0.5) / nv as f64,
            );
            assert_eq!(p.locate(SurfaceId(1), s_, t_), PatchId(k as u32));
            assert!((q.area - 1.0 / 16.0).abs() < 1e-12);
        }
    }
}
