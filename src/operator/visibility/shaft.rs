//! The exact shaft tests of [`super`]'s module docs: which scene surfaces
//! can block a segment between two patches ([`candidates`], rules (a)–(d)),
//! and what each does to all of them ([`classify`]: proved clear, proved
//! blocking, or partial), first for tiles of patches ([`TileShafts`]) and
//! then per pair ([`shaft_test`]). Everything is exact f64 geometry on the
//! polygons: no segment is cast here.

use super::{occluder, Occluder};
use crate::operator::form_factor::Polygon;
use crate::scene::Scene;
use glam::DVec3;

fn side_range(points: &[DVec3], n: DVec3, c: f64) -> (f64, f64) {
    points.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
        let d = n.dot(*p) - c;
        (lo.min(d), hi.max(d))
    })
}

/// The exact shaft test of a pair: polygons a (on surface sa) and b (on sb),
/// candidate occluders ([`candidates`]) drawn from the smaller of the two
/// surfaces' pools, each classified ([`classify`]). `None` when one occluder
/// fills the shaft (V = 0); otherwise whether any leaves it partly occluded,
/// with exactly those partial occluders in `cands`.
#[allow(clippy::too_many_arguments)]
pub fn shaft_test(
    occ: &[Occluder],
    pool_a: &[u32],
    pool_b: &[u32],
    a: &[DVec3],
    sa: u32,
    b: &[DVec3],
    sb: u32,
    cands: &mut Vec<u32>,
) -> Option<bool> {
    let pool = if pool_a.len() <= pool_b.len() {
        pool_a
    } else {
        pool_b
    };
    if pool.is_empty() {
        cands.clear();
        return Some(false);
    }
    candidates(occ, pool, a, sa, b, sb, cands);
    let mut blocked = false;
    cands.retain(|&s| match classify(occluder(occ, s), a, b) {
        ShaftClass::Clear => false,
        ShaftClass::Blocked => {
            blocked = true;
            true
        }
        ShaftClass::Partial => true,
    });
    (!blocked).then_some(!cands.is_empty())
}

/// Patches of one surface grouped into tiles (4×4 cells of a quad's grid,
/// a level-2 sub-triangle of a triangle's, runs of 16 leaves of an adaptive
/// mesh), each held as a rectangle in its surface's plane that contains
/// its patches, and every pair of tiles classified once against the
/// occluders ([`classify`]). Since a tile's rectangle contains each of its
/// patches, the segments between two patches are among those between their
/// tiles' rectangles: an occluder that the tiles' shaft leaves clear leaves
/// the patches' clear, and one that blocks it blocks theirs. So a pair of
/// patches needs the per-pair tests of [`shaft_test`] only against the
/// tile pair's remaining occluders (`TileShafts::pair`), and none at all
/// when one occluder blocks the tiles — the pair's factor is then 0 and its
/// quadrature is skipped. The per-pair tests against the remaining
/// occluders are unchanged, so the pair's partial occluders — and T — are
/// what the per-pair tests alone give (rectangles are widened by 1e-9 of
/// their extent so that rounding cannot let a patch corner out).
pub struct TileShafts {
    /// Tile of each patch.
    tile_of: Vec<u32>,
    /// Number of tiles.
    tiles: usize,
    /// Per ordered tile pair (a·tiles + b): the occluders left to test,
    /// `lists[start..start + len]`, or `len == BLOCKED`.
    pairs: Vec<(u32, u32)>,
    lists: Vec<u32>,
}

/// One tile's pairs with the tiles after it: (start, len) per pair, and
/// the occluder lists they index.
type TileRow = (Vec<(u32, u32)>, Vec<u32>);

/// `TileShafts::pairs` length of a blocked tile pair.
const BLOCKED: u32 = u32::MAX;

/// Patches per side of a quad's tile.
const TILE_SIDE: u32 = 4;

/// Fewest patches per tile, on average, for which tiles are used.
const MIN_PER_TILE: usize = 4;

impl TileShafts {
    /// Tiles of `patches` and their pairs' occluders, from the occluders
    /// `occ` of the scene's surfaces and their candidate pools (`pools[s]`:
    /// the surfaces with a corner strictly in front of s, ascending).
    /// `None` when the tiles would hold fewer than `MIN_PER_TILE` patches
    /// on average (a mesh of many small surfaces, one tile each): there the
    /// tile pairs would cost as much as the patch pairs they stand for.
    pub fn new(
        scene: &Scene,
        patches: &crate::patches::PatchSet,
        occ: &[Occluder],
        pools: &[Vec<u32>],
    ) -> Option<Self> {
        use crate::patches::SurfaceGrid;
        use rayon::prelude::*;
        let mut tile_of = vec![0u32; patches.len()];
        let mut surface_of_tile = Vec::new();
        for (s, grid) in patches.grids.iter().enumerate() {
            let range = patches.of_surface(crate::scene::SurfaceId(s as u32));
            let base = surface_of_tile.len() as u32;
            let local: Box<dyn Fn(usize) -> u32> = match (*grid, &patches.refinement) {
                (SurfaceGrid::Quad { nu, .. }, None) => {
                    let tu = nu.div_ceil(TILE_SIDE);
                    Box::new(move |k| {
                        let (iu, iv) = (k as u32 % nu, k as u32 / nu);
                        iu / TILE_SIDE + tu * (iv / TILE_SIDE)
                    })
                }
                _ => Box::new(|k| (k / 16) as u32),
            };
            let mut count = 0;
            for (k, i) in range.enumerate() {
                let t = local(k);
                tile_of[i] = base + t;
                count = count.max(t + 1);
            }
            surface_of_tile.resize(surface_of_tile.len() + count as usize, s as u32);
        }
        let tiles = surface_of_tile.len();
        if tiles * MIN_PER_TILE > patches.len() {
            return None;
        }
        let rects = tile_rects(scene, patches, &tile_of, &surface_of_tile, occ);
        // Upper triangle of tile pairs in parallel, one list per tile row.
        let rows: Vec<TileRow> = (0..tiles)
            .into_par_iter()
            .map(|ta| {
                let (mut row, mut list) = (Vec::with_capacity(tiles - ta), Vec::new());
                for tb in ta..tiles {
                    let start = list.len() as u32;
                    let (sa, sb) = (surface_of_tile[ta], surface_of_tile[tb]);
                    let blocked = tile_occluders(
                        occ,
                        &pools[sa as usize],
                        &pools[sb as usize],
                        (&rects[ta], sa),
                        (&rects[tb], sb),
                        &mut list,
                    );
                    if blocked {
                        list.truncate(start as usize);
                        row.push((start, BLOCKED));
                    } else {
                        row.push((start, list.len() as u32 - start));
                    }
                }
                (row, list)
            })
            .collect();
        let mut pairs = vec![(0u32, BLOCKED); tiles * tiles];
        let mut lists = Vec::new();
        for (ta, (row, list)) in rows.into_iter().enumerate() {
            let offset = lists.len() as u32;
            lists.extend_from_slice(&list);
            for (k, (start, len)) in row.into_iter().enumerate() {
                let tb = ta + k;
                let e = (start + offset, len);
                pairs[ta * tiles + tb] = e;
                pairs[tb * tiles + ta] = e;
            }
        }
        Some(TileShafts {
            tile_of,
            tiles,
            pairs,
            lists,
        })
    }

    /// The occluders left to test between patches i and j (ascending), or
    /// `None` when one occluder blocks their tiles' shaft (V = 0).
    #[inline]
    pub fn pair(&self, i: usize, j: usize) -> Option<&[u32]> {
        let (a, b) = (self.tile_of[i] as usize, self.tile_of[j] as usize);
        let (start, len) = self.pairs[a * self.tiles + b];
        (len != BLOCKED).then(|| &self.lists[start as usize..(start + len) as usize])
    }
}

/// Each tile's rectangle in its surface's plane (frame: the surface's first
/// edge and the normal × it), widened by 1e-9 of its extent plus its
/// distance from the origin (rounding of the patches' corners).
fn tile_rects(
    scene: &Scene,
    patches: &crate::patches::PatchSet,
    tile_of: &[u32],
    surface_of_tile: &[u32],
    occ: &[Occluder],
) -> Vec<[DVec3; 4]> {
    let frames: Vec<(DVec3, DVec3, DVec3)> = scene
        .surfaces
        .iter()
        .zip(occ)
        .map(|(s, o)| {
            let c = s.shape.corners();
            let e1 = (c[1] - c[0]).normalize();
            (c[0], e1, o.normal.cross(e1))
        })
        .collect();
    let mut lo = vec![[f64::MAX; 2]; surface_of_tile.len()];
    let mut hi = vec![[f64::MIN; 2]; surface_of_tile.len()];
    for (p, &t) in patches.patches.iter().zip(tile_of) {
        let (o, e1, e2) = frames[p.surface.0 as usize];
        for v in p.vertices() {
            let (s, u) = ((*v - o).dot(e1), (*v - o).dot(e2));
            let t = t as usize;
            lo[t] = [lo[t][0].min(s), lo[t][1].min(u)];
            hi[t] = [hi[t][0].max(s), hi[t][1].max(u)];
        }
    }
    surface_of_tile
        .iter()
        .enumerate()
        .map(|(t, &s)| {
            let (o, e1, e2) = frames[s as usize];
            let extent = (hi[t][0] - lo[t][0]).max(hi[t][1] - lo[t][1]).max(0.0);
            let m = 1e-9 * (extent + o.length() + hi[t][0].abs().max(hi[t][1].abs()));
            let (s0, s1) = (lo[t][0] - m, hi[t][0] + m);
            let (u0, u1) = (lo[t][1] - m, hi[t][1] + m);
            let at = |s: f64, u: f64| o + e1 * s + e2 * u;
            [at(s0, u0), at(s1, u0), at(s1, u1), at(s0, u1)]
        })
        .collect()
}

/// The occluders that two tiles' rectangles (on surfaces sa, sb) leave
/// partly visible, appended to `out` in ascending order; true when one
/// blocks them all. Candidates are the surfaces in both pools (one with no
/// corner in front of either plane cannot cut a segment between them)
/// other than sa and sb, whose bounding box meets the tiles'.
fn tile_occluders(
    occ: &[Occluder],
    pool_a: &[u32],
    pool_b: &[u32],
    a: (&[DVec3; 4], u32),
    b: (&[DVec3; 4], u32),
    out: &mut Vec<u32>,
) -> bool {
    let lo =
        a.0.iter()
            .chain(b.0)
            .copied()
            .fold(DVec3::splat(f64::MAX), DVec3::min);
    let hi =
        a.0.iter()
            .chain(b.0)
            .copied()
            .fold(DVec3::splat(f64::MIN), DVec3::max);
    let tol = 1e-9 * (hi - lo).length().max(1e-300);
    let (short, long) = if pool_a.len() <= pool_b.len() {
        (pool_a, pool_b)
    } else {
        (pool_b, pool_a)
    };
    for &s in short {
        if s == a.1 || s == b.1 || long.binary_search(&s).is_err() {
            continue;
        }
        let o = &occ[s as usize];
        if o.lo.cmpgt(hi + tol).any() || o.hi.cmplt(lo - tol).any() {
            continue;
        }
        match classify(o, a.0, b.0) {
            ShaftClass::Clear => {}
            ShaftClass::Blocked => return true,
            ShaftClass::Partial => out.push(s),
        }
    }
    false
}

/// Surfaces (from `pool`) that might block a segment between polygons a and
/// b lying on surfaces sa and sb (see module docs for the tests).
pub fn candidates(
    occ: &[Occluder],
    pool: &[u32],
    a: &[DVec3],
    sa: u32,
    b: &[DVec3],
    sb: u32,
    out: &mut Vec<u32>,
) {
    out.clear();
    let mut pts_ = [DVec3::ZERO; 16];
    for (q, p) in pts_.iter_mut().zip(a.iter().chain(b)) {
        *q = *p;
    }
    let pts = &pts_[..(a.len() + b.len()).min(16)];
    let lo = pts.iter().copied().fold(DVec3::splat(f64::MAX), DVec3::min);
    let hi = pts.iter().copied().fold(DVec3::splat(f64::MIN), DVec3::max);
    let scale = (hi - lo).length().max(1e-300);
    let tol = 1e-9 * scale;
    let (oa, ob) = (&occ[sa as usize], &occ[sb as usize]);
    for &s in pool {
        if s == sa || s == sb {
            continue;
        }
        let o = &occ[s as usize];
        // (d) bounding boxes
        if o.lo.cmpgt(hi + tol).any() || o.hi.cmplt(lo - tol).any() {
            continue;
        }
        // (b) a and b on one side of S's plane
        let (l, h) = side_range(pts, o.normal, o.offset);
        if l >= -tol || h <= tol {
            continue;
        }
        // (c) S behind a's or b's plane
        let sv = o.poly.vertices();
        if side_range(sv, oa.normal, oa.offset).1 <= tol
            || side_range(sv, ob.normal, ob.offset).1 <= tol
        {
            continue;
        }
        out.push(s);
    }
}

/// What one occluder does to the segments between two patches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShaftClass {
    /// Blocks none of them (proved).
    Clear,
    /// Blocks all of them (proved).
    Blocked,
    /// May block some: sample.
    Partial,
}

/// Exact shaft test of one occluder against the segments between convex
/// patches a and b. When a and b lie strictly on opposite sides of the
/// occluder's plane, every segment crosses that plane inside the convex hull
/// of the crossings of the corner-to-corner segments (the hull of a ∪ b cut
/// by the plane); so the occluder blocks all segments when that hull lies in
/// the (convex) occluder, and none when one of the occluder's edges separates
/// it. When a or b straddles the plane, only segments from a⁺ to b⁻ or from
/// a⁻ to b⁺ cross it (a⁺, a⁻ the parts of a on either side, cut along the
/// plane), and the same hull argument holds for each of the two: the
/// occluder is clear when an edge separates each non-empty one's crossings
/// (it cannot block every segment: some stay on one side). Otherwise (the
/// hull and the occluder overlap partly) the answer is
/// [`ShaftClass::Partial`].
pub fn classify(o: &Occluder, a: &[DVec3], b: &[DVec3]) -> ShaftClass {
    let side = |p: &DVec3| o.normal.dot(*p) - o.offset;
    let (mut da_, mut db_) = ([0.0; 8], [0.0; 8]);
    for (d, p) in da_.iter_mut().zip(a).chain(db_.iter_mut().zip(b)) {
        *d = side(p);
    }
    let (da, db) = (&da_[..a.len()], &db_[..b.len()]);
    // Both in one closed half-space of the occluder's plane: no segment
    // crosses it.
    let all = |f: &dyn Fn(f64) -> bool| da.iter().chain(db).all(|&x| f(x));
    if all(&|x| x >= 0.0) || all(&|x| x <= 0.0) {
        return ShaftClass::Clear;
    }
    let strictly = |d: &[f64], pos: bool| d.iter().all(|&x| if pos { x > 0.0 } else { x < 0.0 });
    let opposite =
        (strictly(da, true) && strictly(db, false)) || (strictly(da, false) && strictly(db, true));
    if opposite {
        let mut crossings = [DVec3::ZERO; 64]; // up to 8 × 8 corners (clipped polygons)
        let mut n = 0;
        for (x, dx) in a.iter().zip(da) {
            for (y, dy) in b.iter().zip(db) {
                crossings[n] = *x + (*y - *x) * (dx / (dx - dy));
                n += 1;
            }
        }
        return crossing_class(o, &crossings[..n]);
    }
    // a or b straddles the plane (or touches it): the two half-shafts.
    let on_plane = o.normal * o.offset;
    let halves = |p: &[DVec3]| {
        let poly = Polygon::new(p);
        (
            poly.clip_front(on_plane, o.normal, 0.0),
            poly.clip_front(on_plane, -o.normal, 0.0),
        )
    };
    let ((a_pos, a_neg), (b_pos, b_neg)) = (halves(a), halves(b));
    for (x_half, y_half) in [(&a_pos, &b_neg), (&a_neg, &b_pos)] {
        if x_half.n == 0 || y_half.n == 0 {
            continue;
        }
        let mut crossings = [DVec3::ZERO; 128];
        let mut n = 0;
        for x in x_half.vertices() {
            for y in y_half.vertices() {
                let (dx, dy) = (side(x), side(y));
                if dx == dy {
                    // Both on the plane (dx = dy = 0 on these halves): the
                    // segment lies in it and crosses nothing; its ends are
                    // crossings of their other segments.
                    crossings[n] = *x;
                    crossings[n + 1] = *y;
                    n += 2;
                } else {
                    crossings[n] = *x + (*y - *x) * (dx / (dx - dy));
                    n += 1;
                }
            }
        }
        if crossing_class(o, &crossings[..n]) != ShaftClass::Clear {
            return ShaftClass::Partial;
        }
    }
    ShaftClass::Clear
}

/// Where the crossings (points of the occluder's plane) lie against the
/// occluder: Clear when one edge has them all outside, Blocked when all
/// are inside, Partial otherwise.
fn crossing_class(o: &Occluder, pts: &[DVec3]) -> ShaftClass {
    let n_edges = o.poly.n;
    let mut all_inside = true;
    for (m, c) in &o.edges[..n_edges] {
        let mut any_inside = false;
        for p in pts {
            if m.dot(*p) >= *c {
                any_inside = true;
            } else {
                all_inside = false;
            }
        }
        if !any_inside {
            return ShaftClass::Clear;
        }
    }
    if all_inside {
        ShaftClass::Blocked
    } else {
        ShaftClass::Partial
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operator::visibility::*;
    use crate::sampling::Pcg32;
    use crate::scene::builtin;

    #[test]
    fn tile_shafts_agree_with_the_per_pair_tests() {
        // Every pair of the Cornell box at ~600 patches: the shaft test
        // against the occluders its tiles leave gives what it gives against
        // the surfaces' pools (the tiles drop only occluders the per-pair
        // test drops, and block only pairs it blocks), with the same
        // partial occluders; and the tiles do block and drop some.
        use crate::patches::{discretise, Discretisation};
        let scene = builtin::cornell();
        let patches = discretise(&scene, Discretisation::Count(600)).unwrap();
        let occ = occluders_of(&scene);
        let pools = crate::operator::transport::surface_pools(&scene, &occ);
        let tiles = TileShafts::new(&scene, &patches, &occ, &pools).expect("4×4 tiles");
        let (mut c1, mut c2) = (Vec::new(), Vec::new());
        let (mut blocked, mut dropped) = (0, 0);
        let n = patches.len();
        for i in 0..n {
            for j in i + 1..n {
                let (pi, pj) = (&patches.patches[i], &patches.patches[j]);
                let (sa, sb) = (pi.surface.0, pj.surface.0);
                let (a, b) = (pi.vertices(), pj.vertices());
                let (pa, pb) = (&pools[sa as usize], &pools[sb as usize]);
                let per_pair = shaft_test(&occ, pa, pb, a, sa, b, sb, &mut c1);
                let tiled = tiles
                    .pair(i, j)
                    .and_then(|l| shaft_test(&occ, l, l, a, sa, b, sb, &mut c2));
                assert_eq!(per_pair, tiled, "pair {i}, {j}");
                if per_pair == Some(true) {
                    assert_eq!(c1, c2, "pair {i}, {j}");
                }
                match tiles.pair(i, j) {
                    None => blocked += 1,
                    Some(l) => dropped += (l.len() < pa.len().min(pb.len())) as usize,
                }
            }
        }
        assert!(
            blocked > 0 && dropped > 0,
            "{blocked} blocked, {dropped} dropped"
        );
    }

    #[test]
    fn a_straddling_patch_is_clear_of_an_occluder_beside_its_shaft() {
        // The occluder: a unit square in the plane x = 0 (y, z ∈ [0, 1]).
        // Patch a straddles that plane (x ∈ [−1, 1]) at z = −1, b lies at
        // z = 2, both at y ∈ [5, 6]: every segment crosses x = 0 at
        // y ∈ [5, 6], beside the occluder, so the half-shafts prove it
        // clear (before them: partial, and 4096 segments to learn V = 1).
        // Moved to y ∈ [0.2, 0.8], the shaft meets it: partial.
        let mut s = builtin::plates([0.5; 3], [1.0; 3]);
        s.surfaces.truncate(0);
        s.surfaces.push(crate::scene::Surface {
            name: "occluder".into(),
            shape: crate::scene::Shape::Quad {
                origin: DVec3::ZERO,
                u: DVec3::Y,
                v: DVec3::Z,
            },
            material: crate::scene::MaterialId(0),
        });
        let occ = occluders_of(&s);
        let quad = |x0: f64, x1: f64, y0: f64, y1: f64, z: f64| {
            vec![
                DVec3::new(x0, y0, z),
                DVec3::new(x1, y0, z),
                DVec3::new(x1, y1, z),
                DVec3::new(x0, y1, z),
            ]
        };
        let (a, b) = (
            quad(-1.0, 1.0, 5.0, 6.0, -1.0),
            quad(-0.5, 0.7, 5.0, 6.0, 2.0),
        );
        assert_eq!(classify(&occ[0], &a, &b), ShaftClass::Clear);
        let mut rng = Pcg32::new(3, 4);
        let f = sample_fraction(&occ, &[0], (&a, DVec3::Z), (&b, -DVec3::Z), 4096, &mut rng);
        assert_eq!(f.value, 1.0);
        let (a, b) = (
            quad(-1.0, 1.0, 0.2, 0.8, -1.0),
            quad(-0.5, 0.7, 0.2, 0.8, 2.0),
        );
        assert_eq!(classify(&occ[0], &a, &b), ShaftClass::Partial);
        let f = sample_fraction(&occ, &[0], (&a, DVec3::Z), (&b, -DVec3::Z), 4096, &mut rng);
        assert!(f.value > 0.0 && f.value < 1.0, "{}", f.value);
    }

    #[test]
    fn furnace_walls_have_no_candidate_occluders() {
        let s = builtin::furnace([0.5; 3], [1.0; 3]);
        let occ = occluders_of(&s);
        let pool: Vec<u32> = (0..6).collect();
        let mut out = Vec::new();
        for a in 0..6u32 {
            for b in 0..6u32 {
                let (ca, cb) = (
                    s.surfaces[a as usize].shape.corners(),
                    s.surfaces[b as usize].shape.corners(),
                );
                candidates(&occ, &pool, &ca, a, &cb, b, &mut out);
                assert!(out.is_empty(), "walls {a},{b}: {out:?}");
            }
        }
    }

    #[test]
    fn a_plate_between_two_plates_blocks_everything() {
        let mut s = builtin::plates([0.5; 3], [1.0; 3]);
        // A large blocker at z = 0.5 facing down.
        s.surfaces.push(crate::scene::Surface {
            name: "blocker".into(),
            shape: crate::scene::Shape::Quad {
                origin: DVec3::new(-1.0, -1.0, 0.5),
                u: DVec3::Y * 3.0,
                v: DVec3::X * 3.0,
            },
            material: crate::scene::MaterialId(0),
        });
        let occ = occluders_of(&s);
        let (a, b) = (s.surfaces[0].shape.corners(), s.surfaces[1].shape.corners());
        let mut c = Vec::new();
        candidates(&occ, &[0, 1, 2], &a, 0, &b, 1, &mut c);
        assert_eq!(c, vec![2]);
        let mut rng = Pcg32::new(1, 2);
        let (v, _) = visible_fraction(&occ, &c, (&a, DVec3::Z), (&b, -DVec3::Z), 64, &mut rng);
        assert_eq!(v, 0.0);
    }
}
