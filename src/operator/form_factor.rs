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
        let mut d = [0.0; 8];
        for (dk, x) in d.iter_mut().zip(self.vertices()) {
            *dk = n.dot(*x - p);
        }
        let (lo, hi) = d[..self.n]
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        if hi <= tol {
            return Polygon::new(&[]);
        }
        if lo >= -tol {
            return *self;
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
        out
    }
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
        let gl = gauss_legendre(order);
        let mut sum = 0.0;
        match *self {
            Cell::Para { o, u, v } => {
                let area = u.cross(v).length();
                for &(s, ws) in gl {
                    for &(t, wt) in gl {
                        sum += ws * wt * f(o + u * s + v * t);
                    }
                }
                sum * area
            }
            Cell::Tri { a, b, c } => {
                let area2 = (b - a).cross(c - a).length();
                for &(xi, wx) in gl {
                    for &(eta, we) in gl {
                        let p = a + (b - a) * xi + (c - a) * (eta * (1.0 - xi));
                        sum += wx * we * (1.0 - xi) * f(p);
                    }
                }
                sum * area2
            }
        }
    }
}

/// Cells covering a (possibly clipped) polygon: the polygon itself when it
/// is a parallelogram or a triangle, else a fan of triangles.
pub(crate) fn cells_of(p: &Polygon) -> Vec<Cell> {
    let v = p.vertices();
    if v.len() == 3 {
        return vec![Cell::Tri {
            a: v[0],
            b: v[1],
            c: v[2],
        }];
    }
    if v.len() == 4 {
        let (u, w) = (v[1] - v[0], v[3] - v[0]);
        if (v[0] + u + w - v[2]).length() <= 1e-12 * (u.length() + w.length()) {
            return vec![Cell::Para { o: v[0], u, v: w }];
        }
    }
    (1..v.len() - 1)
        .map(|k| Cell::Tri {
            a: v[0],
            b: v[k],
            c: v[k + 1],
        })
        .collect()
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
    let scale =
        outer.radius() + inner.radius() + (outer.vertex_mean() - inner.vertex_mean()).length();
    let tol = 1e-12 * scale;
    // Only the part of `inner` above x's horizon is seen, and only the part of
    // `outer` in front of `inner` sees its front side.
    let inner_c = inner.clip_front(outer.v[0], n_outer, tol);
    if inner_c.is_empty() {
        return 0.0;
    }
    let outer_c = outer.clip_front(inner.v[0], n_inner, tol);
    if outer_c.is_empty() {
        return 0.0;
    }
    // Far pairs (F3): the point kernel by the product rule, no contour.
    let diam = 2.0 * outer_c.radius().max(inner_c.radius());
    let gap = (outer_c.vertex_mean() - inner_c.vertex_mean()).length()
        - outer_c.radius()
        - inner_c.radius();
    if cfg.order_scale * diam <= gap {
        return far_pair_factor(&outer_c, n_outer, &inner_c, n_inner, cfg.min_order);
    }
    let mut f = |x: DVec3| point_to_polygon(x, n_outer, &inner_c);
    let mut total = 0.0;
    for cell in cells_of(&outer_c) {
        total += integrate_cell(cell, &inner_c, cfg, 0, &mut f);
    }
    total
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
    let inner_cells = cells_of(inner);
    let mut total = 0.0;
    for cell in cells_of(outer) {
        total += cell.integrate(order, &mut |x: DVec3| {
            let mut g = 0.0;
            for c in &inner_cells {
                g += c.integrate(order, &mut |y: DVec3| {
                    let d = y - x;
                    let r2 = d.length_squared();
                    (n_outer.dot(d) * -n_inner.dot(d)).max(0.0) / (r2 * r2)
                });
            }
            g
        });
    }
    total / PI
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
        // Tolerance 1e-4 relative: the stated accuracy.
        assert!((f - F_PARALLEL).abs() < 1e-4 * F_PARALLEL, "{f}");
    }

    #[test]
    fn perpendicular_unit_squares_sharing_an_edge_match_the_closed_form() {
        let (floor, n_f) = square(DVec3::ZERO, DVec3::X, DVec3::Y);
        let (wall, n_w) = square(DVec3::ZERO, DVec3::Y, DVec3::Z);
        let cfg = FormFactorConfig::default();
        let f = area_form_factor(&floor, n_f, &wall, n_w, &cfg);
        let g = area_form_factor(&wall, n_w, &floor, n_f, &cfg);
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
        let mut unit = |rng: &mut Pcg32| {
            let v = DVec3::new(
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
            );
            v.normalize()
        };
        let (mut worst, mut tested, mut worst_old) = (0.0f64, 0, 0.0f64);
        while tested < 400 {
            let shape = |rng: &mut Pcg32, unit: &mut dyn FnMut(&mut Pcg32) -> DVec3, c: DVec3| {
                let (u, w) = (unit(rng) * 0.5, unit(rng) * 0.5);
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
            };
            let (a, na) = shape(&mut rng, &mut unit, DVec3::ZERO);
            let dist = 3.0 + 17.0 * rng.next_f64();
            let dir = unit(&mut rng);
            let (b, nb) = shape(
                &mut rng,
                &mut unit,
                dir * (dist * 2.0 * a.radius().max(0.5) + 2.0),
            );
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
