//! Coincident surfaces: two planar surfaces in the same plane whose
//! polygons overlap (with equal or opposite fronts). Which of the two a ray
//! meets first is then decided by rounding — differently in every renderer
//! and between the operator's visibility and the tracer's rays — so a scene
//! with them has no well-defined answer (measured: a glass box standing
//! exactly on a plastic floor put neumann and Mitsuba 3 1.3% apart at
//! bounce 3, README "Mitsuba 3"). Found by grouping the surfaces by plane
//! and clipping each pair's polygons in that plane (Sutherland–Hodgman).

use super::{Scene, SurfaceId};
use glam::{DVec2, DVec3};

/// Relative tolerance on the overlap (as a fraction of the smaller area)
/// below which two surfaces in one plane are not called coincident; planes
/// are equal when normals and offsets (relative to the scene's size) agree
/// to 1e-7.
pub const COINCIDENT_TOL: f64 = 1e-9;

/// A pair of coincident surfaces and the area they share.
#[derive(Clone, Debug, PartialEq)]
pub struct CoincidentPair {
    /// The first surface (the lower index).
    pub a: SurfaceId,
    /// The second surface.
    pub b: SurfaceId,
    /// Overlap area, scene units².
    pub overlap: f64,
    /// Whether their fronts face the same way.
    pub same_side: bool,
}

/// Area of a simple polygon (shoelace), positive when counter-clockwise.
fn signed_area(p: &[DVec2]) -> f64 {
    (0..p.len())
        .map(|i| p[i].perp_dot(p[(i + 1) % p.len()]))
        .sum::<f64>()
        * 0.5
}

/// `subject` clipped to the convex counter-clockwise polygon `clip`.
fn clip_convex(subject: &[DVec2], clip: &[DVec2]) -> Vec<DVec2> {
    let mut out = subject.to_vec();
    for i in 0..clip.len() {
        let (a, b) = (clip[i], clip[(i + 1) % clip.len()]);
        let inside = |p: DVec2| (b - a).perp_dot(p - a) >= 0.0;
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (p, q) = (input[j], input[(j + 1) % input.len()]);
            let cross = |p: DVec2, q: DVec2| {
                let (dp, dq) = ((b - a).perp_dot(p - a), (b - a).perp_dot(q - a));
                p + (q - p) * (dp / (dp - dq))
            };
            match (inside(p), inside(q)) {
                (true, true) => out.push(q),
                (true, false) => out.push(cross(p, q)),
                (false, true) => {
                    out.push(cross(p, q));
                    out.push(q);
                }
                (false, false) => {}
            }
        }
        if out.is_empty() {
            break;
        }
    }
    out
}

impl Scene {
    /// Every pair of coincident surfaces, with their shared area.
    pub fn coincident_surfaces(&self) -> Vec<CoincidentPair> {
        let size = self
            .surfaces
            .iter()
            .flat_map(|s| s.shape.corners())
            .fold(0.0f64, |m, p| m.max(p.abs().max_element()))
            .max(1.0);
        // (canonical normal, offset, front sign, surface) per surface.
        let planes: Vec<(DVec3, f64, f64, usize)> = self
            .surfaces
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                let n = s.shape.try_normal()?;
                let c = s.shape.corners();
                // Canonical side: the largest component positive (robust to
                // the rounding of rotated shapes' normals).
                let big = if n.x.abs() >= n.y.abs() && n.x.abs() >= n.z.abs() {
                    n.x
                } else if n.y.abs() >= n.z.abs() {
                    n.y
                } else {
                    n.z
                };
                let sign = if big > 0.0 { 1.0 } else { -1.0 };
                let m = n * sign;
                Some((m, m.dot(c[0]), sign, i))
            })
            .collect();
        let q_tol = 1e-7;
        let same_plane = |p: &(DVec3, f64, f64, usize), q: &(DVec3, f64, f64, usize)| {
            (p.0 - q.0).length() <= 10.0 * q_tol && (p.1 - q.1).abs() <= 10.0 * q_tol * size
        };
        // Group by plane (normal and offset quantised far below any
        // modelling precision, 1e-7 of the scene's size), then sweep each
        // group along one in-plane axis so that only pairs whose extents
        // overlap are clipped: O(N log N + pairs) for large flat meshes.
        let q = q_tol;
        let mut groups: std::collections::HashMap<[i64; 4], Vec<usize>> = Default::default();
        for (k, pl) in planes.iter().enumerate() {
            let key = [
                (pl.0.x / q).round() as i64,
                (pl.0.y / q).round() as i64,
                (pl.0.z / q).round() as i64,
                (pl.1 / (q * size)).round() as i64,
            ];
            groups.entry(key).or_default().push(k);
        }
        let mut out = Vec::new();
        for members in groups.values().filter(|m| m.len() > 1) {
            let (t, _) = crate::sampling::basis(planes[members[0]].0);
            let extent = |k: usize| {
                let c = self.surfaces[planes[k].3].shape.corners();
                let along: Vec<f64> = c.iter().map(|p| p.dot(t)).collect();
                let lo = along.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = along.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                (lo, hi)
            };
            let mut sweep: Vec<(f64, f64, usize)> = members
                .iter()
                .map(|&k| (extent(k).0, extent(k).1, k))
                .collect();
            sweep.sort_by(|x, y| x.0.total_cmp(&y.0));
            for x in 0..sweep.len() {
                for y in x + 1..sweep.len() {
                    if sweep[y].0 >= sweep[x].1 {
                        break;
                    }
                    let (px, py) = (&planes[sweep[x].2], &planes[sweep[y].2]);
                    if same_plane(px, py) {
                        if let Some(pair) = self.overlap(px, py) {
                            out.push(pair);
                        }
                    }
                }
            }
        }
        out.sort_by_key(|p| (p.a, p.b));
        out
    }

    /// The coincident pairs whose answer depends on rounding: fronts on the
    /// same side, or back to back where a ray can reach the shared face from
    /// inside (a transmissive `dielectric` on either side). Back-to-back
    /// opaque surfaces — a closed box standing on a floor — are harmless:
    /// no ray reaches the shared face from between them. They are not when
    /// a body is open (a box without its bottom standing on a larger
    /// triangle): the larger triangle's patches then reach the shared face
    /// from inside, where the operator drops the coplanar face as an
    /// occluder and the tracer meets one of the two by rounding
    /// (measured on the furnished room's touching books, README "Meshes");
    /// [`Scene::coincident_surfaces`] lists those pairs too.
    pub fn ambiguous_surfaces(&self) -> Vec<CoincidentPair> {
        let transmissive = |s: SurfaceId| {
            matches!(
                self.material_of(s).bsdf,
                Some(crate::bsdf::Bsdf::Dielectric(_))
            )
        };
        self.coincident_surfaces()
            .into_iter()
            .filter(|p| p.same_side || transmissive(p.a) || transmissive(p.b))
            .collect()
    }

    /// The overlap of two surfaces known to share a plane.
    fn overlap(
        &self,
        p: &(DVec3, f64, f64, usize),
        q: &(DVec3, f64, f64, usize),
    ) -> Option<CoincidentPair> {
        let n = p.0;
        let (t, b) = crate::sampling::basis(n);
        let flat = |i: usize| -> Vec<DVec2> {
            let mut v: Vec<DVec2> = self.surfaces[i]
                .shape
                .corners()
                .iter()
                .map(|c| DVec2::new(c.dot(t), c.dot(b)))
                .collect();
            if signed_area(&v) < 0.0 {
                v.reverse();
            }
            v
        };
        let (pa, pb) = (flat(p.3), flat(q.3));
        let area = signed_area(&clip_convex(&pa, &pb));
        let smaller = signed_area(&pa).min(signed_area(&pb));
        (area > COINCIDENT_TOL * smaller).then(|| CoincidentPair {
            a: SurfaceId(p.3.min(q.3) as u32),
            b: SurfaceId(p.3.max(q.3) as u32),
            overlap: area,
            same_side: p.2 == q.2,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::file::parse_scene;

    fn scene(extra: &str) -> Scene {
        parse_scene(
            &format!(
                "[materials.w]\nalbedo = [0.5, 0.5, 0.5]\n[[quad]]\nname = \"floor\"\nmaterial = \"w\"\norigin = [-1, 0, 1]\nu = [2, 0, 0]\nv = [0, 0, -2]\n{extra}"
            ),
            "t.toml",
        )
        .unwrap()
    }

    #[test]
    fn a_box_standing_on_the_floor_is_coincident_a_lifted_one_is_not() {
        let on = scene("[[box]]\nname = \"b\"\nmaterial = \"w\"\ncenter = [0.2, 0.3, 0]\nsize = [0.6, 0.6, 0.6]\nrotate_y_deg = -17\n");
        let pairs = on.coincident_surfaces();
        assert_eq!(pairs.len(), 1, "{pairs:?}");
        let p = &pairs[0];
        assert_eq!(on.surfaces[p.a.0 as usize].name, "floor");
        assert_eq!(on.surfaces[p.b.0 as usize].name, "b_bottom");
        assert!(!p.same_side, "floor faces up, the box's bottom down");
        // The whole 0.6 × 0.6 bottom lies on the floor (rotation keeps the area).
        assert!((p.overlap - 0.36).abs() < 1e-9, "overlap {}", p.overlap);
        let lifted =
            scene("[[box]]\nmaterial = \"w\"\ncenter = [0.2, 0.305, 0]\nsize = [0.6, 0.6, 0.6]\n");
        assert!(lifted.coincident_surfaces().is_empty());
    }

    #[test]
    fn touching_at_an_edge_or_apart_in_the_plane_is_not_coincident() {
        let edge = scene(
            "[[quad]]\nmaterial = \"w\"\norigin = [1, 0, 1]\nu = [1, 0, 0]\nv = [0, 0, -2]\n",
        );
        assert!(edge.coincident_surfaces().is_empty());
        let half = scene(
            "[[quad]]\nmaterial = \"w\"\norigin = [0, 0, 1]\nu = [2, 0, 0]\nv = [0, 0, -2]\n",
        );
        let pairs = half.coincident_surfaces();
        assert_eq!(pairs.len(), 1);
        assert!(pairs[0].same_side && (pairs[0].overlap - 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_builtins_have_no_ambiguous_pair() {
        // The Cornell box's boxes stand on its floor: coincident back to
        // back, opaque, harmless.
        for name in ["cornell", "furnace", "plates", "corner"] {
            let s = crate::scene::load_scene(name, &[], false).unwrap();
            assert!(s.ambiguous_surfaces().is_empty(), "{name}");
        }
    }

    #[test]
    fn glass_on_the_floor_is_ambiguous() {
        let text = "[materials.glass]\nbsdf = \"dielectric\"\n[[box]]\nname = \"g\"\nmaterial = \"glass\"\ncenter = [0, 0.3, 0]\nsize = [0.6, 0.6, 0.6]\n";
        let s = scene(text);
        let amb = s.ambiguous_surfaces();
        assert_eq!(amb.len(), 1, "{amb:?}");
        assert_eq!(s.surfaces[amb[0].b.0 as usize].name, "g_bottom");
    }
}
