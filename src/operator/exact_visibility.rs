//! Exact visibility for polygonal occluders: the occluded area-weighted form
//! factor Gᵢⱼ = ∫_{Aᵢ} ∫_{Aⱼ} V cosθₓ cosθᵧ /(π r²) dy dx of DESIGN (2)
//! without shadow rays, so T carries no sampling noise.
//!
//! For a point x on the outer patch the inner integral is the unoccluded
//! point-to-polygon factor of the part of the inner patch Q that x sees.
//! A convex occluder S (not containing x in its plane) hides from x exactly
//! the points y of Q's plane with y in the cone from x over S and beyond S's
//! plane; that is the intersection of the half-spaces
//!   Hₖ: ((vₖ − x) × (vₖ₊₁ − x)) · (y − x) ≥ 0   (one per edge of S, oriented
//!        towards S's interior), and
//!   H_far: y on the far side of S's plane from x,
//! so the shadow on Q is convex and never needs a projection (no vertex goes
//! to infinity when S reaches x's height). The visible part is the convex
//! difference, kept as convex pieces:
//!   P \ (H₁ ∩ … ∩ Hₘ) = ⋃ₖ P ∩ H₁ ∩ … ∩ Hₖ₋₁ ∩ ¬Hₖ   (disjoint),
//! applied for every candidate occluder in turn, and F(x → visible Q) is
//! Lambert's contour formula summed over the pieces (the factor is an area
//! integral, hence additive over a partition).
//!
//! The outer integral reuses the cells and Gauss–Legendre rules of
//! [`super::form_factor`]. The integrand has kinks where x crosses a plane
//! through an occluder edge and a vertex or edge of Q (penumbra boundaries),
//! so cells are refined adaptively by a global error estimate: each cell
//! that some occluder leaves partly visible ([`classify`] of the cell
//! against Q) gets two rules of orders n and n + 1, |Iₙ₊₁ − Iₙ| is its error
//! estimate, and the cell with the largest estimate is split in four until
//! the estimates sum to the requested absolute tolerance. Cells that every
//! occluder leaves clear get the ordinary unoccluded quadrature, cells that
//! one occluder blocks entirely get 0. Features narrower than the nodes'
//! spacing would fool the estimate, so before it: the outer patch is cut
//! along occluders that stand on it (the integrand jumps there) and along
//! the footprints of occluder edges close to it, and cells closer to a
//! partial occluder than their size are split (to 1/32 of the patch), as
//! cells close to Q are in the unoccluded quadrature. Measured on the
//! Cornell box (182 patches): without the last rule, ceiling patches next
//! to the light (hung 0.01 below it) lost or gained up to 40% of single
//! factors. Everything is f64 and deterministic.

use super::form_factor::{
    cells_of, integrate_cell, polygon_contour_factor, polygon_distance, Cell, FormFactorConfig,
    Polygon,
};
use super::visibility::{classify, Occluder, ShaftClass};
use glam::DVec3;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Most candidate occluders one exact pair can take (they are tracked per
/// cell in a 64-bit mask); a larger `exact_max_occluders` is capped here.
pub const MAX_OCCLUDERS: usize = 64;
/// Deepest adaptive split of an outer cell (2⁻²⁰ of the patch size).
const MAX_DEPTH: u32 = 20;
/// Depth to which cells close to a partial occluder are split before any
/// error estimate (1/32 of the patch).
const OCCLUDER_DEPTH: u32 = 5;
/// Most cells refined for one pair: a bound on the work, never reached at
/// the default tolerance on the built-in scenes.
const MAX_SPLITS: usize = 20_000;

/// Occluded G = A_outer · F_outer,inner for two patches (polygons with unit
/// normals) against the candidate occluders `occ` (at most
/// [`MAX_OCCLUDERS`]), to about `tol_abs` absolute. Both patches are
/// clipped to each other's front half-space first, as in
/// [`super::form_factor::area_form_factor`].
pub fn exact_area_form_factor(
    occ: &[&Occluder],
    outer: &Polygon,
    n_outer: DVec3,
    inner: &Polygon,
    n_inner: DVec3,
    ff: &FormFactorConfig,
    tol_abs: f64,
) -> f64 {
    assert!(
        occ.len() <= MAX_OCCLUDERS,
        "at most {MAX_OCCLUDERS} occluders"
    );
    let scale =
        outer.radius() + inner.radius() + (outer.vertex_mean() - inner.vertex_mean()).length();
    let tol = 1e-12 * scale;
    let q = inner.clip_front(outer.v[0], n_outer, tol);
    if q.is_empty() {
        return 0.0;
    }
    let outer_c = outer.clip_front(inner.v[0], n_inner, tol);
    if outer_c.is_empty() {
        return 0.0;
    }
    let mut ctx = Ctx {
        occ,
        q,
        n_x: n_outer,
        ff,
        tol: 1e-12 * scale,
        scratch: Scratch::default(),
    };
    let all = if occ.len() == 64 {
        u64::MAX
    } else {
        (1u64 << occ.len()) - 1
    };
    let mut done = 0.0;
    let mut heap = BinaryHeap::new();
    let mut open_err = 0.0;
    let mut work: Vec<(Cell, u64, u32)> = Vec::new();
    for piece in smooth_pieces(occ, &outer_c, n_outer, tol) {
        if piece.len() <= 8 {
            work.extend(
                cells_of(&Polygon::new(&piece))
                    .into_iter()
                    .map(|c| (c, all, 0)),
            );
        } else {
            work.extend((1..piece.len() - 1).map(|k| {
                let c = Cell::Tri {
                    a: piece[0],
                    b: piece[k],
                    c: piece[k + 1],
                };
                (c, all, 0)
            }));
        }
    }
    let mut splits = 0;
    loop {
        while let Some((cell, mask, depth)) = work.pop() {
            match ctx.process(cell, mask, depth) {
                Outcome::Final(v) => done += v,
                Outcome::Split(mask) => {
                    for c in cell.children() {
                        work.push((c, mask, depth + 1));
                    }
                }
                Outcome::Open { value, err, mask } => {
                    if depth >= MAX_DEPTH {
                        done += value;
                    } else {
                        open_err += err;
                        heap.push(Open {
                            err,
                            value,
                            cell,
                            mask,
                            depth,
                        });
                    }
                }
            }
        }
        if open_err <= tol_abs || splits >= MAX_SPLITS {
            break;
        }
        let Some(worst) = heap.pop() else { break };
        open_err -= worst.err;
        splits += 1;
        for c in worst.cell.children() {
            work.push((c, worst.mask, worst.depth + 1));
        }
    }
    done + heap.iter().map(|o| o.value).sum::<f64>()
}

/// The outer polygon cut by the plane of every occluder that touches it,
/// and along the footprint of occluder edges close to it.
/// F(x → visible Q) jumps where x crosses an occluder standing on the outer
/// patch (a box on the floor: x on one side of a box face sees past it, x
/// on the other side does not), and a jump inside a cell would need cells
/// of the size of the tolerance; elsewhere it is continuous (only its
/// derivative has kinks), so these convex pieces leave the jumps on cell
/// boundaries.
fn smooth_pieces(occ: &[&Occluder], outer: &Polygon, n_outer: DVec3, tol: f64) -> Vec<Vec<DVec3>> {
    let mut pieces = vec![outer.vertices().to_vec()];
    let (mut inside, mut outside) = (Vec::new(), Vec::new());
    for o in occ {
        let d: Vec<f64> = outer
            .vertices()
            .iter()
            .map(|p| o.normal.dot(*p) - o.offset)
            .collect();
        let straddles = d.iter().any(|&x| x > tol) && d.iter().any(|&x| x < -tol);
        if !straddles || !meets(o, outer, n_outer, tol) {
            continue;
        }
        let h = Half {
            m: o.normal,
            c: o.offset,
        };
        cut(&mut pieces, h, tol, &mut inside, &mut outside);
    }
    // An occluder edge close to the outer plane (a light hung just below
    // the ceiling) makes F change within the edge's distance of its
    // footprint: a strip narrower than the Gauss–Legendre nodes' spacing
    // that the error estimate could miss. Cut along each such footprint.
    let diam = 2.0 * outer.radius();
    let p0 = outer.v[0];
    for o in occ {
        let v = o.poly.vertices();
        for k in 0..v.len() {
            let (a, b) = (v[k], v[(k + 1) % v.len()]);
            let near = n_outer.dot(a - p0).abs().max(n_outer.dot(b - p0).abs());
            let m = (b - a).cross(n_outer);
            if near > 0.5 * diam || m.length_squared() <= 1e-24 * (b - a).length_squared() {
                continue;
            }
            let m = m.normalize();
            let h = Half { m, c: m.dot(a) };
            cut(&mut pieces, h, tol, &mut inside, &mut outside);
        }
    }
    pieces
}

/// Replaces every piece that the plane of `h` crosses by its two parts.
fn cut(
    pieces: &mut Vec<Vec<DVec3>>,
    h: Half,
    tol: f64,
    inside: &mut Vec<DVec3>,
    outside: &mut Vec<DVec3>,
) {
    let mut next = Vec::with_capacity(pieces.len() * 2);
    for p in pieces.iter() {
        split(p, h, tol, inside, outside);
        for part in [&*inside, &*outside] {
            if !part.is_empty() {
                next.push(part.clone());
            }
        }
    }
    *pieces = next;
}

/// True when occluder `o` touches or crosses the polygon `outer` (normal
/// `n_outer`): both cut the line where their planes meet, in overlapping
/// chords.
fn meets(o: &Occluder, outer: &Polygon, n_outer: DVec3, tol: f64) -> bool {
    let dir = o.normal.cross(n_outer);
    if dir.length_squared() <= 1e-24 {
        return false; // parallel planes: a coplanar occluder is no candidate
    }
    let chord = |v: &[DVec3], n: DVec3, c: f64| -> Option<(f64, f64)> {
        let mut range: Option<(f64, f64)> = None;
        let mut add = |p: DVec3| {
            let t = dir.dot(p);
            range = Some(range.map_or((t, t), |(lo, hi)| (lo.min(t), hi.max(t))));
        };
        for k in 0..v.len() {
            let (a, b) = (v[k], v[(k + 1) % v.len()]);
            let (da, db) = (n.dot(a) - c, n.dot(b) - c);
            if da.abs() <= tol {
                add(a);
            }
            if (da > tol && db < -tol) || (da < -tol && db > tol) {
                add(a + (b - a) * (da / (da - db)));
            }
        }
        range
    };
    let c_outer = n_outer.dot(outer.v[0]);
    match (
        chord(outer.vertices(), o.normal, o.offset),
        chord(o.poly.vertices(), n_outer, c_outer),
    ) {
        (Some((a0, a1)), Some((b0, b1))) => {
            let slack = tol * dir.length();
            a1 >= b0 - slack && b1 >= a0 - slack
        }
        _ => false,
    }
}

/// What processing one cell gave.
enum Outcome {
    /// Its integral, final (clear or blocked cells).
    Final(f64),
    /// Split it unconditionally (close to Q), with these partial occluders.
    Split(u64),
    /// An estimate with an error estimate, refinable.
    Open { value: f64, err: f64, mask: u64 },
}

/// A refinable cell, ordered by its error estimate.
struct Open {
    err: f64,
    value: f64,
    cell: Cell,
    mask: u64,
    depth: u32,
}

impl PartialEq for Open {
    fn eq(&self, o: &Self) -> bool {
        self.err.total_cmp(&o.err) == Ordering::Equal
    }
}
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Open {
    fn cmp(&self, o: &Self) -> Ordering {
        self.err.total_cmp(&o.err)
    }
}

struct Ctx<'a> {
    occ: &'a [&'a Occluder],
    q: Polygon,
    n_x: DVec3,
    ff: &'a FormFactorConfig,
    tol: f64,
    scratch: Scratch,
}

impl Ctx<'_> {
    fn process(&mut self, cell: Cell, parent: u64, depth: u32) -> Outcome {
        let poly = cell.polygon();
        // Which occluders still matter for this cell (exact shaft test).
        let mut mask = 0u64;
        let mut bits = parent;
        while bits != 0 {
            let b = bits.trailing_zeros();
            bits &= bits - 1;
            match classify(self.occ[b as usize], poly.vertices(), self.q.vertices()) {
                ShaftClass::Clear => {}
                ShaftClass::Blocked => return Outcome::Final(0.0),
                ShaftClass::Partial => mask |= 1 << b,
            }
        }
        let (q, n_x) = (self.q, self.n_x);
        if mask == 0 {
            let mut f = |x: DVec3| polygon_contour_factor(x, n_x, q.vertices());
            return Outcome::Final(integrate_cell(cell, &q, self.ff, depth, &mut f));
        }
        // The same distance rule as the unoccluded quadrature: cells close to
        // Q (a shared edge or vertex) are split before any estimate.
        let diam = 2.0 * poly.radius();
        let gap = (poly.vertex_mean() - q.vertex_mean()).length() - poly.radius() - q.radius();
        let dist = if gap > self.ff.refine_ratio * diam {
            gap
        } else {
            polygon_distance(&poly, &q)
        };
        // The same for the occluders that stay partial: near one (a light
        // hung 0.01 below the ceiling, a box standing on the floor) the
        // visible part of Q changes on the scale of the distance to it, a
        // strip the nodes of a large cell would miss.
        // Split down to OCCLUDER_DEPTH (cells of 1/32 of the patch); the
        // error estimate refines on from there.
        let mut bits = if depth < OCCLUDER_DEPTH { mask } else { 0 };
        while bits != 0 {
            let b = bits.trailing_zeros();
            bits &= bits - 1;
            let o = self.occ[b as usize];
            let gap = (poly.vertex_mean() - o.poly.vertex_mean()).length()
                - poly.radius()
                - o.poly.radius();
            if gap < self.ff.refine_ratio * diam
                && polygon_distance(&poly, &o.poly) < self.ff.refine_ratio * diam
            {
                return Outcome::Split(mask);
            }
        }
        let close = dist < self.ff.refine_ratio * diam;
        if close && depth < self.ff.max_depth {
            return Outcome::Split(mask);
        }
        let order = if dist <= 0.0 {
            self.ff.max_order
        } else {
            ((self.ff.order_scale * diam / dist).ceil() as usize)
                .clamp(self.ff.min_order, self.ff.max_order)
        }
        .min(15);
        let mut f =
            |x: DVec3| visible_factor(self.occ, mask, &q, x, n_x, self.tol, &mut self.scratch);
        if close {
            // The deepest cells at a shared edge: one rule, as unoccluded
            // (their error is that of the unoccluded quadrature there).
            return Outcome::Final(cell.integrate(order, &mut f));
        }
        let lo = cell.integrate(order, &mut f);
        let hi = cell.integrate(order + 1, &mut f);
        Outcome::Open {
            value: hi,
            err: (hi - lo).abs(),
            mask,
        }
    }
}

/// Reused buffers: convex pieces as a flat vertex list with (start, len).
#[derive(Default)]
struct Scratch {
    cur: Vec<DVec3>,
    cur_idx: Vec<(usize, usize)>,
    next: Vec<DVec3>,
    next_idx: Vec<(usize, usize)>,
    rest: Vec<DVec3>,
    inside: Vec<DVec3>,
    outside: Vec<DVec3>,
}

/// A half-space m · y ≥ c (m a unit vector).
#[derive(Clone, Copy)]
struct Half {
    m: DVec3,
    c: f64,
}

/// Half-spaces whose intersection is the shadow of `o` seen from x (module
/// docs), or None when x lies in o's plane (no segment from x crosses o's
/// interior).
fn shadow(o: &Occluder, x: DVec3, tol: f64, out: &mut [Half; 5]) -> Option<usize> {
    let h = o.normal.dot(x) - o.offset;
    if h.abs() <= tol {
        return None;
    }
    let s = h.signum();
    // Far side of o's plane: s (n·y − offset) ≤ 0.
    out[0] = Half {
        m: -s * o.normal,
        c: -s * o.offset,
    };
    let v = o.poly.vertices();
    let centre = o.poly.vertex_mean();
    for k in 0..v.len() {
        let m = (v[k] - x).cross(v[(k + 1) % v.len()] - x);
        let m = m.normalize_or_zero();
        let m = if m.dot(centre - x) < 0.0 { -m } else { m };
        out[k + 1] = Half { m, c: m.dot(x) };
    }
    Some(v.len() + 1)
}

/// Splits a convex polygon by m · y = c into its parts with m · y − c ≥ 0
/// (`inside`) and ≤ 0 (`outside`), Sutherland–Hodgman; signed distances
/// within `tol` count as on the plane.
fn split(poly: &[DVec3], h: Half, tol: f64, inside: &mut Vec<DVec3>, outside: &mut Vec<DVec3>) {
    inside.clear();
    outside.clear();
    let d = |p: DVec3| {
        let d = h.m.dot(p) - h.c;
        if d.abs() <= tol {
            0.0
        } else {
            d
        }
    };
    let n = poly.len();
    let mut da = d(poly[n - 1]);
    let mut a = poly[n - 1];
    for &b in poly {
        let db = d(b);
        if (da > 0.0 && db < 0.0) || (da < 0.0 && db > 0.0) {
            let p = a + (b - a) * (da / (da - db));
            inside.push(p);
            outside.push(p);
        }
        if db >= 0.0 {
            inside.push(b);
        }
        if db <= 0.0 {
            outside.push(b);
        }
        a = b;
        da = db;
    }
    if inside.len() < 3 {
        inside.clear();
    }
    if outside.len() < 3 {
        outside.clear();
    }
}

/// F(x → the part of Q that x sees past the occluders in `mask`): Q minus
/// each occluder's shadow as convex pieces, Lambert's contour formula summed
/// over them.
fn visible_factor(
    occ: &[&Occluder],
    mask: u64,
    q: &Polygon,
    x: DVec3,
    n_x: DVec3,
    tol: f64,
    s: &mut Scratch,
) -> f64 {
    s.cur.clear();
    s.cur_idx.clear();
    s.cur.extend_from_slice(q.vertices());
    s.cur_idx.push((0, q.n));
    let mut halves = [Half {
        m: DVec3::ZERO,
        c: 0.0,
    }; 5];
    let mut bits = mask;
    while bits != 0 && !s.cur_idx.is_empty() {
        let b = bits.trailing_zeros();
        bits &= bits - 1;
        let Some(nh) = shadow(occ[b as usize], x, tol, &mut halves) else {
            continue;
        };
        let halves = &halves[..nh];
        s.next.clear();
        s.next_idx.clear();
        for &(start, len) in &s.cur_idx {
            let piece = &s.cur[start..start + len];
            // Disjoint from the shadow (outside one half-space): kept whole.
            let disjoint = halves
                .iter()
                .any(|h| piece.iter().all(|p| h.m.dot(*p) - h.c <= tol));
            if disjoint {
                let at = s.next.len();
                s.next.extend_from_slice(piece);
                s.next_idx.push((at, len));
                continue;
            }
            // P \ (H₁ ∩ … ∩ Hₘ) = ⋃ₖ P ∩ H₁ … Hₖ₋₁ ∩ ¬Hₖ.
            s.rest.clear();
            s.rest.extend_from_slice(piece);
            for h in halves {
                split(&s.rest, *h, tol, &mut s.inside, &mut s.outside);
                if !s.outside.is_empty() {
                    let at = s.next.len();
                    s.next.extend_from_slice(&s.outside);
                    s.next_idx.push((at, s.outside.len()));
                }
                std::mem::swap(&mut s.rest, &mut s.inside);
                if s.rest.is_empty() {
                    break;
                }
            }
            // What is left of P is in the shadow: dropped.
        }
        std::mem::swap(&mut s.cur, &mut s.next);
        std::mem::swap(&mut s.cur_idx, &mut s.next_idx);
    }
    s.cur_idx
        .iter()
        .map(|&(start, len)| polygon_contour_factor(x, n_x, &s.cur[start..start + len]))
        .sum()
}

/// Exact point-to-polygon factor past occluders: F(x → the part of the
/// front of `q` (unit normal `n_q`) that x, with unit normal `n_x`, sees
/// past `occ`) = (1/π) ∫ V cos θₓ cos θᵧ / r² dy. `q` is clipped to x's
/// hemisphere first; 0 when x is behind `q` (only fronts radiate). At most
/// [`MAX_OCCLUDERS`] occluders. The per-pixel reference of
/// `crosscheck --images` calls it at each visible point (bounce 1: the
/// emitters; k ≥ 2: the final gather from the patches).
pub fn point_visible_factor(
    occ: &[&Occluder],
    q: &Polygon,
    n_q: DVec3,
    x: DVec3,
    n_x: DVec3,
) -> f64 {
    assert!(
        occ.len() <= MAX_OCCLUDERS,
        "at most {MAX_OCCLUDERS} occluders"
    );
    let scale = q.radius() + (q.vertex_mean() - x).length();
    let tol = 1e-12 * scale;
    if n_q.dot(x - q.v[0]) <= tol {
        return 0.0;
    }
    let q = q.clip_front(x, n_x, tol);
    if q.is_empty() {
        return 0.0;
    }
    let all = if occ.len() == 64 {
        u64::MAX
    } else {
        (1u64 << occ.len()) - 1
    };
    visible_factor(occ, all, &q, x, n_x, tol, &mut Scratch::default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operator::form_factor::{area_form_factor, point_to_polygon};
    use crate::operator::visibility::occluders_of;
    use crate::scene::{builtin, MaterialId, Shape, Surface};

    #[test]
    fn split_partitions_a_square() {
        let sq = [DVec3::ZERO, DVec3::X, DVec3::X + DVec3::Y, DVec3::Y];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let h = Half {
            m: DVec3::X,
            c: 0.25,
        };
        split(&sq, h, 1e-14, &mut a, &mut b);
        let area = |v: &[DVec3]| Polygon::new(v).area();
        assert!((area(&a) - 0.75).abs() < 1e-15 && (area(&b) - 0.25).abs() < 1e-15);
    }

    #[test]
    fn no_occluder_is_the_unoccluded_factor_and_a_full_blocker_zero() {
        let mut s = builtin::plates([0.5; 3], [1.0; 3]);
        s.surfaces.push(Surface {
            name: "blocker".into(),
            shape: Shape::Quad {
                origin: DVec3::new(-1.0, -1.0, 0.5),
                u: DVec3::Y * 3.0,
                v: DVec3::X * 3.0,
            },
            material: MaterialId(0),
        });
        let occ = occluders_of(&s);
        let (a, b) = (
            Polygon::new(&s.surfaces[0].shape.corners()),
            Polygon::new(&s.surfaces[1].shape.corners()),
        );
        let x = DVec3::new(0.3, 0.4, 0.0);
        let mut sc = Scratch::default();
        let f0 = visible_factor(&[&occ[2]], 0, &b, x, DVec3::Z, 1e-12, &mut sc);
        assert!((f0 - point_to_polygon(x, DVec3::Z, &b)).abs() < 1e-15);
        let f1 = visible_factor(&[&occ[2]], 1, &b, x, DVec3::Z, 1e-12, &mut sc);
        assert_eq!(f1, 0.0);
        let cfg = FormFactorConfig::default();
        let g = exact_area_form_factor(&[], &a, DVec3::Z, &b, -DVec3::Z, &cfg, 1e-9);
        // With no occluder every cell is clear: the area rule of the
        // unoccluded quadrature, to rounding; and the double contour
        // (F4, what `area_form_factor` uses for this near pair) within the
        // area rule's accuracy (3.7e-6 relative here, README).
        let mut f = |x: DVec3| point_to_polygon(x, DVec3::Z, &b);
        let g_area: f64 = cells_of(&a)
            .into_iter()
            .map(|c| integrate_cell(c, &b, &cfg, 0, &mut f))
            .sum();
        assert!((g - g_area).abs() < 1e-15, "{g} vs {g_area}");
        let g0 = area_form_factor(&a, DVec3::Z, &b, -DVec3::Z, &cfg);
        assert!((g / g0 - 1.0).abs() < 1e-5, "{g} vs {g0}");
    }
}
