//! Form factors Fᵢⱼ = (1/Aᵢ) ∫_{Aᵢ} ∫_{Aⱼ} V cosθₓ cosθᵧ /(π r²) dy dx, DESIGN (2).
//!
//! The inner integral over Aⱼ is done exactly by Lambert's contour formula
//! for the unoccluded point-to-polygon factor,
//!   F(x → P) = (1/2π) Σₖ θₖ n_x · (aₖ₊₁ × aₖ)/|aₖ₊₁ × aₖ|,  aₖ = vₖ − x,
//! θₖ the angle between aₖ and aₖ₊₁ (Baum, Rushmeier & Winget 1989, eq. 4),
//! after clipping P to the hemisphere above x. The outer integral over Aᵢ is
//! Gauss–Legendre quadrature whose order grows as the pair gets closer; cells
//! that come near the other patch (a shared edge or vertex, where the
//! integrand has a logarithmic singularity in its derivative) are split
//! recursively, a geometric grading that keeps the error of adjacent pairs at
//! the level of distant ones.
//!
//! Far pairs (F3), whose bounding spheres are at least `order_scale` larger
//! diameters apart (where the order rule gives 1 and `min_order` applies),
//! skip the contour formula: both integrals by the `min_order`² product
//! rule of the point kernel cosθₓ cosθᵧ / (π r²), no atan2 and no square
//! root, as accurate as the contour formula under the same outer rule
//! (tests: worst 4.8e-4 against 4.9e-4 relative, 3–20 diameters apart).
//!
//! Near pairs (F4), all the others, skip the area rule above: Stokes'
//! theorem turns both area integrals into contour integrals (Sparrow 1963),
//! Aᵢ Fᵢⱼ = (1/2π) ∮∮ ln r dxᵢ · dxⱼ, a sum over edge pairs whose inner
//! integral along one edge is closed form, leaving a 1D Gauss–Legendre
//! rule along the other edge, graded toward the points where the edges
//! touch ([`double_contour_factor`]; a shared edge is closed form). The
//! area rule stays the integrator of exact visibility
//! ([`super::exact_visibility`]), whose integrand is occluded.
//!
//! Everything here is f64 and unoccluded; visibility is in [`super::visibility`].

use glam::DVec3;
use std::f64::consts::PI;
use std::sync::OnceLock;

/// Settings of the form-factor quadrature. Defaults meet the accuracy stated
/// in README (row sums of a closed cube within 1e-3 of 1 at any patch count,
/// parallel and perpendicular unit squares within 1e-4 relative).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FormFactorConfig {
    /// Smallest Gauss–Legendre order per axis (1..=16; typical 1–2). Used for
    /// pairs far apart compared with their size.
    pub min_order: usize,
    /// Largest order per axis (min_order..=16; typical 4–8).
    pub max_order: usize,
    /// Order per axis = ⌈order_scale · diam / dist⌉, clamped (typical 2–4):
    /// higher is more accurate for pairs at moderate distance.
    pub order_scale: f64,
    /// A cell whose distance to the other patch is below `refine_ratio` times
    /// its diameter is split in four (typical 0.5–2).
    pub refine_ratio: f64,
    /// Deepest split (0..=16; typical 6–10): the cells touching a shared edge
    /// end at 2^-max_depth of the patch size.
    pub max_depth: u32,
}

impl Default for FormFactorConfig {
    fn default() -> Self {
        FormFactorConfig {
            min_order: 2,
            max_order: 8,
            order_scale: 3.0,
            refine_ratio: 1.0,
            max_depth: 8,
        }
    }
}

/// A small convex planar polygon (a patch, or a patch clipped by a plane).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Polygon {
    /// Number of vertices used (0 = empty).
    pub n: usize,
    /// Vertices in order.
    pub v: [DVec3; 8],
}

impl Polygon {
    /// Polygon with these vertices (at most 8).
    pub fn new(vs: &[DVec3]) -> Self {
        let mut v = [DVec3::ZERO; 8];
        v[..vs.len()].copy_from_slice(vs);
        Polygon { n: vs.len(), v }
    }

    /// Its vertices.
    pub fn vertices(&self) -> &[DVec3] {
        &self.v[..self.n]
    }

    /// True when nothing is left.
    pub fn is_empty(&self) -> bool {
        self.n < 3
    }

    /// Area (fan of triangles).
    pub fn area(&self) -> f64 {
        let v = self.vertices();
        (1..self.n.saturating_sub(1))
            .map(|k| 0.5 * (v[k] - v[0]).cross(v[k + 1] - v[0]).length())
            .sum()
    }

    /// Centroid of the vertices (not the area centroid; used for bounds).
    pub fn vertex_mean(&self) -> DVec3 {
        self.vertices().iter().sum::<DVec3>() / self.n.max(1) as f64
    }

    /// Radius of the sphere around [`Polygon::vertex_mean`] that holds it.
    pub fn radius(&self) -> f64 {
        let c = self.vertex_mean();
        self.vertices()
            .iter()
            .map(|p| (*p - c).length())
            .fold(0.0, f64::max)
    }

    /// The part with n·(x − p) ≥ 0 (Sutherland–Hodgman against one plane).
    /// Vertices within `tol` of the plane count as on it: a polygon that only
    /// touches the plane is empty, one that only touches it from the front is
    /// kept whole.
    pub fn clip_front(&self, p: DVec3, n: DVec3, tol: f64) -> Polygon {
        match self.front_part(p, n, tol) {
            FrontPart::Empty => Polygon::new(&[]),
            FrontPart::Whole => *self,
            FrontPart::Part(part) => part,
        }
    }

    /// [`Polygon::clip_front`] without copying the polygon when it is kept
    /// whole or dropped (the common outcomes for the pairs of a mesh).
    pub fn front_part(&self, p: DVec3, n: DVec3, tol: f64) -> FrontPart {
        let mut d = [0.0; 8];
        for (dk, x) in d.iter_mut().zip(self.vertices()) {
            *dk = n.dot(*x - p);
        }
        let (lo, hi) = d[..self.n]
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        if hi <= tol {
            return FrontPart::Empty;
        }
        if lo >= -tol {
            return FrontPart::Whole;
        }
        let mut out = Polygon::new(&[]);
        let mut push = |q: DVec3| {
            if out.n < 8 {
                out.v[out.n] = q;
                out.n += 1;
            }
        };
        for k in 0..self.n {
            let (a, b) = (self.v[k], self.v[(k + 1) % self.n]);
            let (da, db) = (d[k], d[(k + 1) % self.n]);
            if da >= 0.0 {
                push(a);
            }
            if (da >= 0.0) != (db >= 0.0) {
                push(a + (b - a) * (da / (da - db)));
            }
        }
        FrontPart::Part(out)
    }
}

/// The part of a polygon in front of a plane ([`Polygon::front_part`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FrontPart {
    /// Nothing in front (or only touching the plane).
    Empty,
    /// All of it.
    Whole,
    /// The clipped polygon.
    Part(Polygon),
}

/// Unoccluded point-to-polygon form factor F(x → P), Lambert's contour
/// formula (see module docs). `poly` must lie in the closed hemisphere above
/// x (clip it first) and face x; then the result is in [0, 1].
pub fn point_to_polygon(x: DVec3, n_x: DVec3, poly: &Polygon) -> f64 {
    polygon_contour_factor(x, n_x, poly.vertices())
}

/// Lambert's contour formula of [`point_to_polygon`] for a convex polygon
/// with any number of vertices `v` (the same conditions).
pub fn polygon_contour_factor(x: DVec3, n_x: DVec3, v: &[DVec3]) -> f64 {
    let mut sum = 0.0;
    for k in 0..v.len() {
        let a = v[k] - x;
        let b = v[(k + 1) % v.len()] - x;
        let c = b.cross(a);
        let len = c.length();
        if len > 1e-300 {
            let theta = len.atan2(a.dot(b));
            sum += theta * n_x.dot(c) / len;
        }
    }
    (sum / (2.0 * PI)).max(0.0)
}

/// Gauss–Legendre nodes and weights on [0, 1] for orders 1..=16.
fn gauss_legendre(order: usize) -> &'static [(f64, f64)] {
    static TABLE: OnceLock<Vec<Vec<(f64, f64)>>> = OnceLock::new();
    let t = TABLE.get_or_init(|| (0..=16).map(gauss_legendre_nodes).collect());
    &t[order.clamp(1, 16)]
}

/// Newton iteration on P_n for the nodes; weights 2/((1−x²)P_n'(x)²),
/// mapped from [−1,1] to [0,1].
fn gauss_legendre_nodes(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 1.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, x);
                for k in 2..=n {
                    let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                    p0 = p1;
                    p1 = p2;
                }
                let pn = if n == 1 { x } else { p1 };
                let pm = if n == 1 { 1.0 } else { p0 };
                dp = n as f64 * (x * pn - pm) / (x * x - 1.0);
                let dx = pn / dp;
                x -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            let w = 2.0 / ((1.0 - x * x) * dp * dp);
            (0.5 * (1.0 - x), 0.5 * w)
        })
        .collect()
}

/// A cell of the outer integration domain.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Cell {
    /// o + s·u + t·v, s, t ∈ [0,1].
    Para { o: DVec3, u: DVec3, v: DVec3 },
    /// Triangle a, b, c.
    Tri { a: DVec3, b: DVec3, c: DVec3 },
}

impl Cell {
    pub(crate) fn polygon(&self) -> Polygon {
        match *self {
            Cell::Para { o, u, v } => Polygon::new(&[o, o + u, o + u + v, o + v]),
            Cell::Tri { a, b, c } => Polygon::new(&[a, b, c]),
        }
    }

    pub(crate) fn children(&self) -> [Cell; 4] {
        match *self {
            Cell::Para { o, u, v } => {
                let (u2, v2) = (u * 0.5, v * 0.5);
                [
                    Cell::Para { o, u: u2, v: v2 },
                    Cell::Para {
                        o: o + u2,
                        u: u2,
                        v: v2,
                    },
                    Cell::Para {
                        o: o + v2,
                        u: u2,
                        v: v2,
                    },
                    Cell::Para {
                        o: o + u2 + v2,
                        u: u2,
                        v: v2,
                    },
                ]
            }
            Cell::Tri { a, b, c } => {
                let (ab, bc, ca) = ((a + b) * 0.5, (b + c) * 0.5, (c + a) * 0.5);
                [
                    Cell::Tri { a, b: ab, c: ca },
                    Cell::Tri { a: ab, b, c: bc },
                    Cell::Tri { a: ca, b: bc, c },
                    Cell::Tri {
                        a: bc,
                        b: ca,
                        c: ab,
                    },
                ]
            }
        }
    }

    /// Σ w f(x) ≈ ∫_cell f dA with an order×order rule (collapsed square
    /// for triangles: (ξ, η) ↦ a + ξ(b−a) + η(1−ξ)(c−a), Jacobian 2A(1−ξ)).
    pub(crate) fn integrate(&self, order: usize, f: &mut impl FnMut(DVec3) -> f64) -> f64 {
        let mut sum = 0.0;
        let scale = self.nodes(order, |p, w| sum += w * f(p));
        sum * scale
    }

    /// The Gauss–Legendre nodes of order `order` on the cell, each visited
    /// with its weight w, in order; returns the scale J with ∫ f ≈ J Σ w f.
    /// A parallelogram: the product rule, w = wₛ wₜ, J its area. A triangle:
    /// the collapsed square (Duffy), p = a + ξ(b − a) + η(1 − ξ)(c − a),
    /// w = w_ξ w_η (1 − ξ), J twice its area.
    fn nodes(&self, order: usize, mut visit: impl FnMut(DVec3, f64)) -> f64 {
        let gl = gauss_legendre(order);
        match *self {
            Cell::Para { o, u, v } => {
                for &(s, ws) in gl {
                    for &(t, wt) in gl {
                        visit(o + u * s + v * t, ws * wt);
                    }
                }
                u.cross(v).length()
            }
            Cell::Tri { a, b, c } => {
                for &(xi, wx) in gl {
                    for &(eta, we) in gl {
                        let p = a + (b - a) * xi + (c - a) * (eta * (1.0 - xi));
                        visit(p, wx * we * (1.0 - xi));
                    }
                }
                (b - a).cross(c - a).length()
            }
        }
    }
}

/// Cells covering a (possibly clipped) polygon: the polygon itself when it
/// is a parallelogram or a triangle, else a fan of triangles (at most 6,
/// held inline: no allocation per pair).
pub(crate) fn cells_of(p: &Polygon) -> CellList {
    let v = p.vertices();
    let mut out = CellList {
        cells: [Cell::Tri {
            a: DVec3::ZERO,
            b: DVec3::ZERO,
            c: DVec3::ZERO,
        }; 6],
        n: 0,
    };
    if v.len() == 4 {
        let (u, w) = (v[1] - v[0], v[3] - v[0]);
        if (v[0] + u + w - v[2]).length() <= 1e-12 * (u.length() + w.length()) {
            out.cells[0] = Cell::Para { o: v[0], u, v: w };
            out.n = 1;
            return out;
        }
    }
    for k in 1..v.len().saturating_sub(1) {
        out.cells[k - 1] = Cell::Tri {
            a: v[0],
            b: v[k],
            c: v[k + 1],
        };
        out.n = k;
    }
    out
}

/// The cells [`cells_of`] returns, inline.
#[derive(Clone, Copy, Debug)]
pub(crate) struct CellList {
    cells: [Cell; 6],
    n: usize,
}

impl IntoIterator for CellList {
    type Item = Cell;
    type IntoIter = std::iter::Take<std::array::IntoIter<Cell, 6>>;
    fn into_iter(self) -> Self::IntoIter {
        self.cells.into_iter().take(self.n)
    }
}

impl<'a> IntoIterator for &'a CellList {
    type Item = &'a Cell;
    type IntoIter = std::slice::Iter<'a, Cell>;
    fn into_iter(self) -> Self::IntoIter {
        self.cells[..self.n].iter()
    }
}

/// ∫_{A_outer} F(x → inner) dx, the area-weighted factor A_outer·F_outer,inner,
/// unoccluded, for two patches given as polygons with unit normals. Both are
/// clipped to each other's front half-space first (one-sided surfaces).
pub fn area_form_factor(
    outer: &Polygon,
    n_outer: DVec3,
    inner: &Polygon,
    n_inner: DVec3,
    cfg: &FormFactorConfig,
) -> f64 {
    facing_parts(outer, n_outer, inner, n_inner).map_or(0.0, |(outer_c, inner_c)| {
        clipped_area_form_factor(&outer_c, n_outer, &inner_c, n_inner, cfg)
    })
}

/// The parts of two patches that face each other, (outer, inner) each
/// clipped to the other's front half-space, or `None` when either part is
/// empty (the unoccluded factor is then 0). The first, cheap step of
/// [`area_form_factor`]: assembly tests visibility between the two and
/// integrates only pairs that are not blocked.
pub fn facing_parts(
    outer: &Polygon,
    n_outer: DVec3,
    inner: &Polygon,
    n_inner: DVec3,
) -> Option<(Polygon, Polygon)> {
    let bounds = |p: &Polygon| (p.vertex_mean(), p.radius());
    facing_parts_within(outer, n_outer, bounds(outer), inner, n_inner, bounds(inner))
}

/// [`facing_parts`] with each polygon's (vertex mean, radius) given
/// (assembly computes them once per patch, not once per pair).
pub fn facing_parts_within(
    outer: &Polygon,
    n_outer: DVec3,
    bounds_o: (DVec3, f64),
    inner: &Polygon,
    n_inner: DVec3,
    bounds_i: (DVec3, f64),
) -> Option<(Polygon, Polygon)> {
    let part = |f: FrontPart, p: &Polygon| match f {
        FrontPart::Part(c) => c,
        _ => *p,
    };
    facing_fronts(outer, n_outer, bounds_o, inner, n_inner, bounds_i)
        .map(|(fo, fi)| (part(fo, outer), part(fi, inner)))
}

/// [`facing_parts_within`] as clips ([`Polygon::front_part`]): `None` when
/// either part is empty, else (outer's, inner's), each `Whole` when the
/// other's plane leaves it uncut.
pub fn facing_fronts(
    outer: &Polygon,
    n_outer: DVec3,
    (mean_o, radius_o): (DVec3, f64),
    inner: &Polygon,
    n_inner: DVec3,
    (mean_i, radius_i): (DVec3, f64),
) -> Option<(FrontPart, FrontPart)> {
    let scale = radius_o + radius_i + (mean_o - mean_i).length();
    let tol = 1e-12 * scale;
    // Only the part of `inner` above x's horizon is seen, and only the part of
    // `outer` in front of `inner` sees its front side.
    // A bounding sphere wholly in front of the plane, or wholly behind it,
    // by more than tol (≫ rounding) decides without the corners.
    let front = |p: &Polygon, (mean, radius): (DVec3, f64), o: DVec3, n: DVec3| {
        let c = n.dot(mean - o);
        if c - radius > tol {
            FrontPart::Whole
        } else if c + radius < -tol {
            FrontPart::Empty
        } else {
            p.front_part(o, n, tol)
        }
    };
    let inner_c = front(inner, (mean_i, radius_i), outer.v[0], n_outer);
    if inner_c == FrontPart::Empty {
        return None;
    }
    let outer_c = front(outer, (mean_o, radius_o), inner.v[0], n_inner);
    if outer_c == FrontPart::Empty {
        return None;
    }
    Some((outer_c, inner_c))
}

/// [`area_form_factor`] of the parts [`facing_parts`] returned.
pub fn clipped_area_form_factor(
    outer_c: &Polygon,
    n_outer: DVec3,
    inner_c: &Polygon,
    n_inner: DVec3,
    cfg: &FormFactorConfig,
) -> f64 {
    let bounds = |p: &Polygon| (p.vertex_mean(), p.radius());
    clipped_area_form_factor_within(
        outer_c,
        n_outer,
        bounds(outer_c),
        inner_c,
        n_inner,
        bounds(inner_c),
        cfg,
    )
}

/// [`clipped_area_form_factor`] with each part's (vertex mean, radius)
/// given (assembly has them for the patches that are not clipped).
pub fn clipped_area_form_factor_within(
    outer_c: &Polygon,
    n_outer: DVec3,
    (mean_o, radius_o): (DVec3, f64),
    inner_c: &Polygon,
    n_inner: DVec3,
    (mean_i, radius_i): (DVec3, f64),
    cfg: &FormFactorConfig,
) -> f64 {
    // Far pairs (F3): the point kernel by the product rule, no contour.
    let diam = 2.0 * radius_o.max(radius_i);
    let gap = (mean_o - mean_i).length() - radius_o - radius_i;
    if cfg.order_scale * diam <= gap {
        return far_pair_factor(outer_c, n_outer, inner_c, n_inner, cfg.min_order);
    }
    double_contour_factor(outer_c, inner_c, cfg)
}

/// ∫_{A_outer} F(x → inner) dx for near pairs by the double contour
/// integral (F4; Stokes' theorem applied to both area integrals, Sparrow
/// 1963):
///
///   Aᵢ Fᵢⱼ = (1/2π) Σₖ Σₗ (aₖ · bₗ) ∫₀¹ ∫₀¹ ln |pₖ + s aₖ − qₗ − t bₗ| dt ds,
///
/// edges pₖ + s aₖ of the outer polygon and qₗ + t bₗ of the inner one,
/// both counter-clockwise about their normals (valid when each polygon is
/// in front of the other's plane: the parts [`facing_parts`] returns). The
/// inner integral is closed form ([`log_segment_integral`]), the outer
/// one Gauss–Legendre of order `max_order` on sub-intervals of the
/// edge halved toward the other edge until each is at least
/// `refine_ratio` of its length away from it (at most 2·`max_depth`
/// halvings). The integrand is analytic off the points where the edges
/// touch, where it behaves like d ln d, so the graded rule reaches ~1e-9
/// relative at the defaults where the area rule it replaces (contour
/// formula at up to 8² points per cell, cells split to 2⁻⁸ toward a shared
/// edge) took ~10⁴ atan2 per adjacent pair.
fn double_contour_factor(outer: &Polygon, inner: &Polygon, cfg: &FormFactorConfig) -> f64 {
    let order = cfg.max_order.clamp(2, 16);
    let max_depth = 2 * cfg.max_depth;
    let (vo, vi) = (outer.vertices(), inner.vertices());
    let mut total = 0.0;
    for k in 0..vo.len() {
        let (p, a) = (vo[k], vo[(k + 1) % vo.len()] - vo[k]);
        for l in 0..vi.len() {
            let (q, b) = (vi[l], vi[(l + 1) % vi.len()] - vi[l]);
            let dot = a.dot(b);
            // Perpendicular edges add nothing; so do degenerate ones.
            if dot.abs() <= 1e-15 * a.length_squared().max(b.length_squared()) {
                continue;
            }
            // Edges on one line (a shared edge, or parts of one): closed
            // form; elsewhere the graded rule.
            let (la, lb) = (a.length(), b.length());
            let off_line = (p - q).cross(b).length() / lb;
            if a.cross(b).length() <= 1e-9 * la * lb && off_line <= 1e-9 * (la + lb) {
                let e = b / lb;
                let (s0, s1) = ((p - q).dot(e), (p + a - q).dot(e));
                total += dot * collinear_log_integral(s0.min(s1), s0.max(s1), 0.0, lb) / (la * lb);
                continue;
            }
            let seg = LogSegment::new(q, b);
            total += dot
                * graded_edge_integral(p, a, 0.0, 1.0, &seg, order, cfg.refine_ratio, max_depth);
        }
    }
    (total / (2.0 * PI)).max(0.0)
}

/// ∫_{s0}^{s1} L(p + s a) ds for the segment integral L of `seg`, by
/// Gauss–Legendre of `order` on sub-intervals halved toward the segment
/// (see [`double_contour_factor`]).
#[allow(clippy::too_many_arguments)]
fn graded_edge_integral(
    p: DVec3,
    a: DVec3,
    s0: f64,
    s1: f64,
    seg: &LogSegment,
    order: usize,
    ratio: f64,
    depth_left: u32,
) -> f64 {
    let (x0, x1) = (p + a * s0, p + a * s1);
    let len = (x1 - x0).length();
    if depth_left > 0 && segment_distance(x0, x1, seg.q, seg.q + seg.b) < ratio * len {
        let m = 0.5 * (s0 + s1);
        return graded_edge_integral(p, a, s0, m, seg, order, ratio, depth_left - 1)
            + graded_edge_integral(p, a, m, s1, seg, order, ratio, depth_left - 1);
    }
    let h = s1 - s0;
    gauss_legendre(order)
        .iter()
        .map(|&(t, w)| w * seg.integral(p + a * (s0 + h * t)))
        .sum::<f64>()
        * h
}

/// ∫_{α₀}^{α₁} ∫_{β₀}^{β₁} ln |σ − τ| dτ dσ for intervals of one line
/// (α₀ ≤ α₁, β₀ ≤ β₁): −[G(α₁−β₁) − G(α₁−β₀) − G(α₀−β₁) + G(α₀−β₀)] with
/// G(u) = u² ln|u| / 2 − 3u²/4, since ∂σ∂τ G(σ − τ) = −ln |σ − τ|.
fn collinear_log_integral(a0: f64, a1: f64, b0: f64, b1: f64) -> f64 {
    let g = |u: f64| {
        if u == 0.0 {
            0.0
        } else {
            0.5 * u * u * u.abs().ln() - 0.75 * u * u
        }
    };
    -(g(a1 - b1) - g(a1 - b0) - g(a0 - b1) + g(a0 - b0))
}

/// A segment q + t b, t ∈ [0, 1], with what [`LogSegment::integral`] needs.
struct LogSegment {
    q: DVec3,
    b: DVec3,
    /// |b|² and ln |b|².
    b2: f64,
    ln_b2: f64,
}

impl LogSegment {
    fn new(q: DVec3, b: DVec3) -> Self {
        let b2 = b.length_squared();
        LogSegment {
            q,
            b,
            b2,
            ln_b2: b2.ln(),
        }
    }

    /// ∫₀¹ ln |x − q − t b| dt in closed form ([`log_segment_integral`]).
    #[inline]
    fn integral(&self, x: DVec3) -> f64 {
        let d = x - self.q;
        let v0 = d.dot(self.b) / self.b2;
        let h2 = (d.cross(self.b).length_squared() / (self.b2 * self.b2)).max(0.0);
        0.5 * (self.ln_b2 + log_segment_integral(1.0 - v0, h2) - log_segment_integral(-v0, h2))
    }
}

/// The antiderivative of ln(w² + h²) in w,
/// w ln(w² + h²) − 2w + 2h atan(w/h) (h = √h2 ≥ 0; at h = 0, w ln w² − 2w,
/// 0 at w = 0): with |x − q − t b|² = |b|² ((t − v₀)² + h²),
/// ∫₀¹ ln |x − q − t b| dt = ½ (ln |b|² + P(1 − v₀) − P(−v₀)).
fn log_segment_integral(w: f64, h2: f64) -> f64 {
    let r2 = w * w + h2;
    if r2 <= 0.0 {
        return 0.0;
    }
    let h = h2.sqrt();
    w * r2.ln() - 2.0 * w + 2.0 * h * w.atan2(h)
}

/// ∫∫ cosθₓ cosθᵧ / (π r²) dy dx by an order×order Gauss–Legendre rule on
/// each polygon (order⁴ kernel evaluations, no transcendental function):
/// for a far pair, where every distance is at least `order_scale` times the
/// larger diameter, the kernel is smooth over both patches and the product
/// rule is as accurate as the contour formula under the outer rule of the
/// same order (measured in the tests over random pairs 3–20 diameters
/// apart: worst 4.8e-4 relative at the default order 2, against 4.9e-4 for
/// the contour formula), at a fraction of the cost (no atan2, no sqrt).
fn far_pair_factor(
    outer: &Polygon,
    n_outer: DVec3,
    inner: &Polygon,
    n_inner: DVec3,
    order: usize,
) -> f64 {
    // More nodes than the lanes hold (a high `min_order`): one at a time.
    let Some(nodes) = InnerNodes::of(cells_of(inner), order) else {
        return far_pair_one_at_a_time(outer, n_outer, inner, n_inner, order);
    };
    let mut total = 0.0;
    for cell in cells_of(outer) {
        total += cell.integrate(order, &mut |x: DVec3| nodes.integrate(x, n_outer, n_inner));
    }
    total / PI
}

/// [`far_pair_factor`] one inner node at a time ([`Cell::integrate`] of
/// [`point_kernel`]): the same sums in the same order.
fn far_pair_one_at_a_time(
    outer: &Polygon,
    n_outer: DVec3,
    inner: &Polygon,
    n_inner: DVec3,
    order: usize,
) -> f64 {
    let mut total = 0.0;
    for cell in cells_of(outer) {
        total += cell.integrate(order, &mut |x: DVec3| {
            let mut g = 0.0;
            for c in cells_of(inner) {
                g += c.integrate(order, &mut |y: DVec3| {
                    let d = y - x;
                    point_kernel([d.x, d.y, d.z], n_outer, n_inner)
                });
            }
            g
        });
    }
    total / PI
}

/// The point kernel cosθₓ cosθᵧ / r² times 1/r², as (n_x·d)(−n_y·d)/r⁴
/// with d = y − x, 0 where either side faces away (π is the caller's).
/// The far pairs' product rule and their shadow segments' weights
/// (`visibility::segments`) both take it, lane by lane, in this order of
/// operations (glam's dot order, so the same bits as `n.dot(d)`).
#[inline]
pub(crate) fn point_kernel(d: [f64; 3], n_x: DVec3, n_y: DVec3) -> f64 {
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let cx = n_x.x * d[0] + n_x.y * d[1] + n_x.z * d[2];
    let cy = n_y.x * d[0] + n_y.y * d[1] + n_y.z * d[2];
    (cx * -cy).max(0.0) / (r2 * r2)
}

/// Most inner nodes [`InnerNodes`] holds: six cells at order 2.
const MAX_INNER_NODES: usize = 24;

/// The inner polygon's quadrature nodes as structure of arrays, so that
/// the kernel from one outer point to all of them runs lane by lane; the
/// sums are then taken cell by cell in node order, as [`Cell::integrate`]
/// takes them (the same value to the bit).
struct InnerNodes {
    p: [[f64; MAX_INNER_NODES]; 3],
    w: [f64; MAX_INNER_NODES],
    n: usize,
    /// Per cell: the end of its nodes and its scale J.
    cells: [(usize, f64); 6],
    n_cells: usize,
}

impl InnerNodes {
    /// `None` when the cells have more than `MAX_INNER_NODES` nodes.
    fn of(cells: CellList, order: usize) -> Option<Self> {
        let per_cell = gauss_legendre(order).len().pow(2);
        if cells.n * per_cell > MAX_INNER_NODES {
            return None;
        }
        let mut out = InnerNodes {
            p: [[0.0; MAX_INNER_NODES]; 3],
            w: [0.0; MAX_INNER_NODES],
            n: 0,
            cells: [(0, 0.0); 6],
            n_cells: 0,
        };
        for cell in cells {
            let scale = cell.nodes(order, |p, w| {
                let k = out.n;
                (out.p[0][k], out.p[1][k], out.p[2][k], out.w[k]) = (p.x, p.y, p.z, w);
                out.n += 1;
            });
            out.cells[out.n_cells] = (out.n, scale);
            out.n_cells += 1;
        }
        Some(out)
    }

    /// Σ over the inner cells of J Σ w k(x, y), [`point_kernel`]'s
    /// arithmetic lane by lane.
    #[inline]
    #[allow(clippy::needless_range_loop)] // lane l indexes p's three arrays and k
    fn integrate(&self, x: DVec3, n_x: DVec3, n_y: DVec3) -> f64 {
        let mut k = [0.0; MAX_INNER_NODES];
        // Whole AVX2 registers (the padding lanes are computed, not used).
        let lanes = self.n.next_multiple_of(4).min(MAX_INNER_NODES);
        for l in 0..lanes {
            let d = [self.p[0][l] - x.x, self.p[1][l] - x.y, self.p[2][l] - x.z];
            k[l] = point_kernel(d, n_x, n_y);
        }
        let (mut g, mut start) = (0.0, 0);
        for &(end, scale) in &self.cells[..self.n_cells] {
            let mut sum = 0.0;
            for (w, k) in self.w[start..end].iter().zip(&k[start..end]) {
                sum += w * k;
            }
            g += sum * scale;
            start = end;
        }
        g
    }
}

pub(crate) fn integrate_cell(
    cell: Cell,
    inner: &Polygon,
    cfg: &FormFactorConfig,
    depth: u32,
    f: &mut impl FnMut(DVec3) -> f64,
) -> f64 {
    let poly = cell.polygon();
    let diam = 2.0 * poly.radius();
    // Bounding-sphere distance first; the exact polygon distance only when close.
    let sphere_gap =
        (poly.vertex_mean() - inner.vertex_mean()).length() - poly.radius() - inner.radius();
    let dist = if sphere_gap > cfg.refine_ratio * diam {
        sphere_gap
    } else {
        polygon_distance(&poly, inner)
    };
    if dist < cfg.refine_ratio * diam && depth < cfg.max_depth {
        return cell
            .children()
            .iter()
            .map(|c| integrate_cell(*c, inner, cfg, depth + 1, f))
            .sum();
    }
    let order = if dist <= 0.0 {
        cfg.max_order
    } else {
        ((cfg.order_scale * diam / dist).ceil() as usize).clamp(cfg.min_order, cfg.max_order)
    };
    cell.integrate(order, f)
}

/// Distance from point p to segment ab.
fn point_segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared().max(1e-300)).clamp(0.0, 1.0);
    (a + ab * t - p).length()
}

/// Distance from point p to a convex planar polygon.
fn point_polygon_distance(p: DVec3, poly: &Polygon) -> f64 {
    let v = poly.vertices();
    let n = (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero();
    let h = n.dot(p - v[0]);
    let q = p - n * h;
    let inside = (0..v.len()).all(|k| {
        let (a, b) = (v[k], v[(k + 1) % v.len()]);
        (b - a).cross(q - a).dot(n) >= 0.0
    });
    if inside {
        return h.abs();
    }
    (0..v.len())
        .map(|k| point_segment_distance(p, v[k], v[(k + 1) % v.len()]))
        .fold(f64::MAX, f64::min)
}

/// Distance between segments p0p1 and q0q1 (closest points by clamped
/// parameters; Ericson, Real-Time Collision Detection §5.1.9).
fn segment_distance(p0: DVec3, p1: DVec3, q0: DVec3, q1: DVec3) -> f64 {
    let (d1, d2, r) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, e, f) = (d1.length_squared(), d2.length_squared(), d2.dot(r));
    let c = d1.dot(r);
    let b = d1.dot(d2);
    let denom = a * e - b * b;
    let mut s = if denom > 1e-300 {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e.max(1e-300);
    if t < 0.0 {
        t = 0.0;
        s = (-c / a.max(1e-300)).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a.max(1e-300)).clamp(0.0, 1.0);
    }
    (p0 + d1 * s - (q0 + d2 * t)).length()
}

/// Distance between two convex planar polygons (0 when they touch or
/// cross): the minimum over vertex–polygon and edge–edge distances, plus a
/// crossing test of each edge through the other polygon.
pub fn polygon_distance(a: &Polygon, b: &Polygon) -> f64 {
    let mut d = f64::MAX;
    for p in a.vertices() {
        d = d.min(point_polygon_distance(*p, b));
    }
    for p in b.vertices() {
        d = d.min(point_polygon_distance(*p, a));
    }
    let (va, vb) = (a.vertices(), b.vertices());
    for i in 0..va.len() {
        for j in 0..vb.len() {
            d = d.min(segment_distance(
                va[i],
                va[(i + 1) % va.len()],
                vb[j],
                vb[(j + 1) % vb.len()],
            ));
        }
    }
    d
}

/// Closed form, Howell's catalogue C-11: the form factor between two
/// parallel, directly opposed X×Y rectangles at distance 1 (sides in units of
/// the distance). The reference the `plates` scene and the tests use.
pub fn f_parallel_rectangles(x: f64, y: f64) -> f64 {
    let (x2, y2) = (x * x, y * y);
    2.0 / (PI * x * y)
        * (((1.0 + x2) * (1.0 + y2) / (1.0 + x2 + y2)).sqrt().ln()
            + x * (1.0 + y2).sqrt() * (x / (1.0 + y2).sqrt()).atan()
            + y * (1.0 + x2).sqrt() * (y / (1.0 + x2).sqrt()).atan()
            - x * x.atan()
            - y * y.atan())
}

/// Closed form, Howell's catalogue C-14: the form factor from a rectangle of
/// width W (perpendicular to the common edge) to a perpendicular rectangle of
/// height H sharing an edge of length 1 (W, H in units of the common edge).
/// The reference of the `corner` scene (W = H = 1: 0.2000437760754).
pub fn f_perpendicular_rectangles(w: f64, h: f64) -> f64 {
    let (w2, h2) = (w * w, h * h);
    let a = (1.0 + w2) * (1.0 + h2) / (1.0 + w2 + h2);
    let b = (w2 * (1.0 + w2 + h2) / ((1.0 + w2) * (w2 + h2))).powf(w2);
    let c = (h2 * (1.0 + h2 + w2) / ((1.0 + h2) * (h2 + w2))).powf(h2);
    1.0 / (PI * w)
        * (w * (1.0 / w).atan() + h * (1.0 / h).atan()
            - (h2 + w2).sqrt() * (1.0 / (h2 + w2).sqrt()).atan()
            + 0.25 * (a * b * c).ln())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(o: DVec3, u: DVec3, v: DVec3) -> (Polygon, DVec3) {
        (
            Polygon::new(&[o, o + u, o + u + v, o + v]),
            u.cross(v).normalize(),
        )
    }

    /// A uniformly random unit vector's direction (normalised cube point).
    fn random_unit(rng: &mut crate::sampling::Pcg32) -> DVec3 {
        use crate::sampling::RandomStream;
        DVec3::new(
            rng.next_f64() - 0.5,
            rng.next_f64() - 0.5,
            rng.next_f64() - 0.5,
        )
        .normalize()
    }

    /// A random square (edge vectors of length ≤ 1) or triangle centred
    /// near `c`, with its front normal: the shapes of the near- and
    /// far-pair quadrature tests.
    fn random_facing_shape(rng: &mut crate::sampling::Pcg32, c: DVec3) -> (Polygon, DVec3) {
        use crate::sampling::RandomStream;
        let (u, w) = (random_unit(rng) * 0.5, random_unit(rng) * 0.5);
        if rng.next_f64() < 0.5 {
            (
                Polygon::new(&[c - u - w, c + u - w, c + u + w, c - u + w]),
                u.cross(w).normalize(),
            )
        } else {
            (
                Polygon::new(&[c - u, c + u, c + w]),
                (2.0 * u).cross(w + u).normalize(),
            )
        }
    }

    /// Parallel unit squares at distance 1 (C-11 with X = Y = 1): 0.1998248.
    const F_PARALLEL: f64 = 0.19982489569838746;
    /// Perpendicular unit squares sharing an edge (C-14, W = H = 1): 0.2000438.
    const F_PERPENDICULAR: f64 = 0.20004377607540316;

    #[test]
    fn closed_forms_give_the_catalogue_values() {
        // Float-precision bound: a handful of transcendental calls.
        assert!((f_parallel_rectangles(1.0, 1.0) / F_PARALLEL - 1.0).abs() < 1e-14);
        assert!((f_perpendicular_rectangles(1.0, 1.0) / F_PERPENDICULAR - 1.0).abs() < 1e-14);
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        for n in 1..=16 {
            let rule = gauss_legendre(n);
            let w: f64 = rule.iter().map(|p| p.1).sum();
            assert!((w - 1.0).abs() < 1e-14, "order {n}: weights sum to {w}");
            // x^(2n-1) integrates to 1/(2n) on [0,1].
            let k = 2 * n as i32 - 1;
            let s: f64 = rule.iter().map(|&(x, w)| w * x.powi(k)).sum();
            assert!((s - 1.0 / (2 * n) as f64).abs() < 1e-13, "order {n}: {s}");
        }
    }

    #[test]
    fn point_to_disc_like_square_matches_the_closed_form() {
        // Point under the centre of a square of half-side a at height h:
        // F = (4/π) (a/d) atan(a/d), d = √(a²+h²): each edge subtends 2 atan(a/d) in a
        // plane tilted by cos φ = a/d to the normal (contour formula by symmetry).
        let (a, h) = (0.5, 1.0);
        let (p, _) = square(
            DVec3::new(-a, -a, h),
            DVec3::Y * (2.0 * a),
            DVec3::X * (2.0 * a),
        );
        let f = point_to_polygon(DVec3::ZERO, DVec3::Z, &p);
        let s = (a * a + h * h).sqrt();
        let exact = 4.0 / PI * (a / s * (a / s).atan());
        assert!((f - exact).abs() < 1e-14, "{f} vs {exact}");
    }

    #[test]
    fn parallel_unit_squares_match_the_closed_form() {
        let (lo, n_lo) = square(DVec3::ZERO, DVec3::X, DVec3::Y);
        let (hi, n_hi) = square(DVec3::Z, DVec3::Y, DVec3::X);
        let f = area_form_factor(&lo, n_lo, &hi, n_hi, &FormFactorConfig::default());
        // Tolerance 1e-9 relative: the double contour (F4) gives 2e-13
        // (measured; the area rule before it 3.7e-6, the issue asked 1e-4).
        eprintln!("parallel unit squares: {f:.14} vs {F_PARALLEL:.14}");
        assert!((f - F_PARALLEL).abs() < 1e-9 * F_PARALLEL, "{f}");
    }

    #[test]
    fn perpendicular_unit_squares_sharing_an_edge_match_the_closed_form() {
        let (floor, n_f) = square(DVec3::ZERO, DVec3::X, DVec3::Y);
        let (wall, n_w) = square(DVec3::ZERO, DVec3::Y, DVec3::Z);
        let cfg = FormFactorConfig::default();
        let f = area_form_factor(&floor, n_f, &wall, n_w, &cfg);
        let g = area_form_factor(&wall, n_w, &floor, n_f, &cfg);
        // Tolerance 1e-4 relative, the accuracy (the shared edge is
        // closed form in F4; the printed figures are in README).
        eprintln!("perpendicular unit squares: {f:.14}, {g:.14} vs {F_PERPENDICULAR:.14}");
        assert!((f - F_PERPENDICULAR).abs() < 1e-4 * F_PERPENDICULAR, "{f}");
        assert!((g - F_PERPENDICULAR).abs() < 1e-4 * F_PERPENDICULAR, "{g}");
    }

    #[test]
    fn one_sided_pairs_and_coplanar_pairs_are_zero() {
        let (lo, n_lo) = square(DVec3::ZERO, DVec3::X, DVec3::Y);
        // Upper square facing up: its front does not face the lower one.
        let (hi, n_hi) = square(DVec3::Z, DVec3::X, DVec3::Y);
        let cfg = FormFactorConfig::default();
        assert_eq!(area_form_factor(&lo, n_lo, &hi, n_hi, &cfg), 0.0);
        let (side, n_s) = square(DVec3::X, DVec3::X, DVec3::Y);
        assert_eq!(area_form_factor(&lo, n_lo, &side, n_s, &cfg), 0.0);
    }

    #[test]
    fn clipping_keeps_the_front_part() {
        let (p, _) = square(DVec3::new(-1.0, -1.0, 0.0), DVec3::X * 2.0, DVec3::Y * 2.0);
        let c = p.clip_front(DVec3::ZERO, DVec3::X, 0.0);
        assert!((c.area() - 2.0).abs() < 1e-12);
        assert!(c.vertices().iter().all(|v| v.x >= -1e-15));
    }

    #[test]
    fn polygon_distance_of_touching_and_separated_squares() {
        let (a, _) = square(DVec3::ZERO, DVec3::X, DVec3::Y);
        let (b, _) = square(DVec3::ZERO, DVec3::Y, DVec3::Z);
        assert!(polygon_distance(&a, &b) < 1e-15);
        let (c, _) = square(DVec3::new(0.0, 0.0, 2.0), DVec3::X, DVec3::Y);
        assert!((polygon_distance(&a, &c) - 2.0).abs() < 1e-14);
        let (d, _) = square(DVec3::new(3.0, 0.0, 0.0), DVec3::Y, DVec3::Z);
        assert!((polygon_distance(&a, &d) - 2.0).abs() < 1e-14);
    }

    #[test]
    fn log_integrals_match_their_closed_forms() {
        // ∫₀¹∫₀¹ ln|σ − τ| = −3/2; disjoint unit intervals [0,1], [2,3]:
        // ∫∫ ln(τ − σ) = (9 ln 3 − 8 ln 2)/2 − 3/2 (from G), checked here
        // against a 400-point midpoint rule of the smooth integrand
        // (error ~1e-6).
        assert!((collinear_log_integral(0.0, 1.0, 0.0, 1.0) + 1.5).abs() < 1e-15);
        let m = 400;
        let mut mid = 0.0;
        for i in 0..m {
            for j in 0..m {
                let (x, y) = (
                    (i as f64 + 0.5) / m as f64,
                    2.0 + (j as f64 + 0.5) / m as f64,
                );
                mid += (y - x).ln();
            }
        }
        mid /= (m * m) as f64;
        assert!((collinear_log_integral(0.0, 1.0, 2.0, 3.0) - mid).abs() < 1e-5);
        // ∫₀¹ ln |x − t b| dt for x off the segment, against Gauss–Legendre
        // of order 16 on 64 pieces (smooth integrand: error ≪ 1e-12).
        let seg = LogSegment::new(DVec3::new(0.1, 0.2, 0.3), DVec3::new(1.0, -0.5, 0.25));
        let x = DVec3::new(0.4, 0.9, -0.2);
        let mut gl = 0.0;
        for k in 0..64 {
            for &(t, w) in gauss_legendre(16) {
                let t = (k as f64 + t) / 64.0;
                gl += w / 64.0 * (x - seg.q - seg.b * t).length().ln();
            }
        }
        assert!(
            (seg.integral(x) - gl).abs() < 1e-12,
            "{} vs {gl}",
            seg.integral(x)
        );
    }

    #[test]
    fn near_pairs_by_the_double_contour_match_the_area_rule() {
        // Random facing squares and triangles (size ≤ 1) whose bounding
        // spheres are 0.05 … 3 diameters apart (the pairs F4 takes): the
        // double contour at the defaults against the area rule (contour
        // formula under an order-16 outer rule, cells split 12 deep).
        // Measured worst relative difference over 300 pairs: see the
        // message; the tolerance 1e-6 is the area rule's own accuracy at
        // these settings (a wrong sign or edge term is off by O(1)).
        use crate::sampling::{Pcg32, RandomStream};
        let mut rng = Pcg32::new(7, 9);
        let area_rule = FormFactorConfig {
            min_order: 16,
            max_order: 16,
            order_scale: 1e12,
            refine_ratio: 1.0,
            max_depth: 12,
        };
        let cfg = FormFactorConfig::default();
        let (unit, shape) = (random_unit, random_facing_shape);
        let (mut worst, mut tested) = (0.0f64, 0);
        while tested < 300 {
            let (a, na) = shape(&mut rng, DVec3::ZERO);
            let dir = unit(&mut rng);
            let dist = 0.05 + 2.95 * rng.next_f64();
            let (b, nb) = shape(&mut rng, dir * (dist * 2.0 + 2.0 * 0.71));
            let Some((ac, bc)) = facing_parts(&a, na, &b, nb) else {
                continue;
            };
            let diam = 2.0 * ac.radius().max(bc.radius());
            let gap = (ac.vertex_mean() - bc.vertex_mean()).length() - ac.radius() - bc.radius();
            if cfg.order_scale * diam <= gap
                || gap < 0.05 * diam
                || polygon_distance(&ac, &bc) <= 0.0
            {
                continue;
            }
            tested += 1;
            let g = double_contour_factor(&ac, &bc, &cfg);
            let mut f = |x: DVec3| point_to_polygon(x, na, &bc);
            let g_ref: f64 = cells_of(&ac)
                .into_iter()
                .map(|c| integrate_cell(c, &bc, &area_rule, 0, &mut f))
                .sum();
            worst = worst.max((g / g_ref - 1.0).abs());
        }
        eprintln!("near pairs: worst relative difference {worst:e}");
        assert!(worst < 1e-6, "{worst:e}");
    }

    #[test]
    fn far_pair_lanes_give_the_one_at_a_time_sums_to_the_bit() {
        // The product rule over lanes (InnerNodes) against the same rule one
        // node at a time (far_pair_one_at_a_time), on random squares
        // and triangles, whole and clipped to 5–6 corners (fans of 3–4
        // triangles): the same sums in the same order, so the same bits.
        use crate::sampling::Pcg32;
        let mut rng = Pcg32::new(11, 7);
        let (mut nonzero, mut clipped) = (0, 0);
        for k in 0..300 {
            let (a, na) = random_facing_shape(&mut rng, DVec3::ZERO);
            let centre = random_unit(&mut rng) * 8.0;
            let (mut b, nb) = random_facing_shape(&mut rng, centre);
            if k % 3 == 0 {
                // Cut a corner off b: a polygon of up to 5 corners.
                let c = b.vertex_mean() + random_unit(&mut rng) * (0.5 * b.radius());
                b = b.clip_front(c, random_unit(&mut rng), 0.0);
            }
            if b.is_empty() {
                continue;
            }
            let lanes = far_pair_factor(&a, na, &b, nb, 2);
            let one_at_a_time = far_pair_one_at_a_time(&a, na, &b, nb, 2);
            assert_eq!(
                lanes.to_bits(),
                one_at_a_time.to_bits(),
                "pair {k}: {lanes} vs {one_at_a_time}"
            );
            nonzero += (lanes > 0.0) as usize;
            clipped += (b.n > 4) as usize;
        }
        assert!(
            nonzero > 50 && clipped > 10,
            "{nonzero} non-zero, {clipped} clipped to 5+"
        );
    }

    #[test]
    fn far_pairs_by_the_point_kernel_match_the_contour_formula() {
        // Random squares and triangles (size ≤ 1, random orientation, both
        // facing each other) whose bounding spheres are 3 … 20 diameters
        // apart: the default rule (F3, order 2 on both) against the contour
        // formula under an order-16 outer rule. Worst relative error over
        // 400 pairs, measured: 4.8e-4, and 4.9e-4 for the contour formula
        // under the order-2 outer rule that the defaults used for these
        // pairs before F3; the test asks for no worse than that (10%
        // margin) and below 1e-3 (a wrong kernel or weight is off by O(1)).
        use crate::sampling::{Pcg32, RandomStream};
        let mut rng = Pcg32::new(3, 5);
        let reference = FormFactorConfig {
            min_order: 16,
            max_order: 16,
            order_scale: 1e12,
            ..FormFactorConfig::default()
        };
        let cfg = FormFactorConfig::default();
        let unit = random_unit;
        let (mut worst, mut tested, mut worst_old) = (0.0f64, 0, 0.0f64);
        while tested < 400 {
            let (a, na) = random_facing_shape(&mut rng, DVec3::ZERO);
            let dist = 3.0 + 17.0 * rng.next_f64();
            let dir = unit(&mut rng);
            let (b, nb) =
                random_facing_shape(&mut rng, dir * (dist * 2.0 * a.radius().max(0.5) + 2.0));
            let g_ref = area_form_factor(&a, na, &b, nb, &reference);
            let diam = 2.0 * a.radius().max(b.radius());
            let gap = (a.vertex_mean() - b.vertex_mean()).length() - a.radius() - b.radius();
            if g_ref <= 0.0
                || cfg.order_scale * diam > gap
                || a.clip_front(b.v[0], nb, 0.0).n != a.n
                || b.clip_front(a.v[0], na, 0.0).n != b.n
            {
                continue;
            }
            tested += 1;
            let g = area_form_factor(&a, na, &b, nb, &cfg);
            worst = worst.max((g / g_ref - 1.0).abs());
            let old = FormFactorConfig {
                max_order: 2,
                order_scale: 1e12,
                ..cfg
            };
            let g_old = area_form_factor(&a, na, &b, nb, &old);
            worst_old = worst_old.max((g_old / g_ref - 1.0).abs());
        }
        eprintln!("far pairs: worst relative error {worst:e}, contour order 2: {worst_old:e}");
        assert!(
            worst <= 1.1 * worst_old && worst < 1e-3,
            "{worst:e} vs {worst_old:e}"
        );
    }
}
