//! Tests of the ray queries, the batched queries and the offset rule.

use super::*;
use glam::{dvec3, vec3a, DMat3};

/// Tiny xorshift64* generator.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    fn f(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.f()
    }
    fn dir(&mut self) -> DVec3 {
        loop {
            let d = dvec3(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let l = d.length_squared();
            if l > 1e-4 && l <= 1.0 {
                return d / l.sqrt();
            }
        }
    }
}

fn quad(origin: DVec3, u: DVec3, v: DVec3, id: u32) -> Primitive {
    Primitive {
        shape: PrimShape::Quad { origin, u, v },
        id,
    }
}

/// Appends the 6 faces of the box [lo, hi], each split into `k × k` tiles, with front
/// normals pointing inward (`inward`) or outward, mapped through `x ↦ xf(x)` (affine).
fn push_box(
    out: &mut Vec<Primitive>,
    lo: DVec3,
    hi: DVec3,
    k: usize,
    inward: bool,
    rot: DMat3,
    shift: DVec3,
) {
    let ext = hi - lo;
    for axis in 0..3 {
        let b = (axis + 1) % 3;
        let c = (axis + 2) % 3;
        for side in 0..2 {
            let mut o = lo;
            if side == 1 {
                o[axis] = hi[axis];
            }
            let mut eu = DVec3::ZERO;
            eu[b] = ext[b] / k as f64;
            let mut ev = DVec3::ZERO;
            ev[c] = ext[c] / k as f64;
            // e_b × e_c = +e_axis: inward for the min side.
            let swap = (side == 1) == inward;
            for i in 0..k {
                for j in 0..k {
                    let oo = o + eu * i as f64 + ev * j as f64;
                    let (u, v) = if swap { (ev, eu) } else { (eu, ev) };
                    let id = out.len() as u32;
                    out.push(quad(rot * oo + shift, rot * u, rot * v, id));
                }
            }
        }
    }
}

fn rotation() -> DMat3 {
    DMat3::from_axis_angle(dvec3(1.0, 2.0, 3.0).normalize(), 0.7)
}

fn unit_quad() -> Vec<Primitive> {
    vec![quad(DVec3::ZERO, DVec3::X, DVec3::Y, 0)]
}

fn both(prims: &[Primitive]) -> [Accel; 2] {
    [
        Accel::build_with(prims, Backend::Flat),
        Accel::build_with(prims, Backend::Bvh),
    ]
}

/// A batch reused after a longer one (its packets overwritten, not
/// re-initialised, and its last packet's padding lanes stale) answers
/// exactly the scalar queries, with one answer per ray: closest hits and
/// shadow rays, both backends, batch lengths on and off a packet boundary.
#[test]
fn reused_ray_batches_answer_the_scalar_queries() {
    let mut prims = Vec::new();
    push_box(
        &mut prims,
        DVec3::splat(-1.0),
        DVec3::splat(1.0),
        3,
        true,
        rotation(),
        DVec3::ZERO,
    );
    push_box(
        &mut prims,
        dvec3(-0.3, -1.0, -0.2),
        dvec3(0.2, -0.4, 0.3),
        1,
        false,
        rotation(),
        DVec3::ZERO,
    );
    let mut rng = Rng(0x5eed);
    let rays: Vec<(Vec3A, Vec3A, f32, u32, u32)> = (0..45)
        .map(|i| {
            let o = rotation()
                * dvec3(
                    rng.range(-0.9, 0.9),
                    rng.range(-0.3, 0.9),
                    rng.range(-0.9, 0.9),
                );
            let d = dvec3(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            );
            let t_max = if i % 3 == 0 {
                f32::INFINITY
            } else {
                rng.range(0.1, 2.0) as f32
            };
            let ex = if i % 5 == 0 {
                i as u32 % prims.len() as u32
            } else {
                u32::MAX
            };
            (o.as_vec3a(), d.as_vec3a(), t_max, ex, u32::MAX)
        })
        .collect();
    for acc in both(&prims) {
        let mut batch = RayBatch::default();
        let (mut hits, mut blocked) = (Vec::new(), Vec::new());
        let (mut any_hit, mut any_blocked) = (0, 0);
        for n in [45, 13, 8, 0, 21, 45] {
            batch.clear();
            for &(o, d, t, a, b) in &rays[..n] {
                batch.push(o, d, t, a, b);
            }
            assert_eq!(batch.len(), n);
            acc.closest_hits(&batch, &mut hits);
            acc.occluded_many(&batch, &mut blocked);
            assert_eq!((hits.len(), blocked.len()), (n, n));
            for (k, &(o, d, t, a, b)) in rays[..n].iter().enumerate() {
                let want = acc.closest_hit(o, d, t, a);
                let got = hits[k];
                assert_eq!(
                    got.map(|h| (h.id, h.t.to_bits(), h.s.to_bits(), h.t_param.to_bits())),
                    want.map(|h| (h.id, h.t.to_bits(), h.s.to_bits(), h.t_param.to_bits())),
                    "ray {k} of {n}"
                );
                any_hit += usize::from(got.is_some());
                any_blocked += usize::from(blocked[k]);
                assert_eq!(
                    blocked[k],
                    acc.occluded(o, d, t, a, b),
                    "shadow ray {k} of {n}"
                );
            }
        }
        // 132 rays from inside the room; two thirds end at a finite
        // t_max, so some find nothing and some shadow rays are clear.
        assert!(any_hit > 60, "the rays find the boxes ({any_hit} hits)");
        assert!(
            (20..112).contains(&any_blocked),
            "shadow rays both blocked and clear ({any_blocked} of 132 blocked)"
        );
    }
}

#[test]
fn quad_front_back_miss() {
    for acc in both(&unit_quad()) {
        let h = acc
            .closest_hit(
                vec3a(0.25, 0.75, 2.0),
                vec3a(0.0, 0.0, -0.5),
                f32::INFINITY,
                u32::MAX,
            )
            .expect("hit");
        assert_eq!(h.id, 0);
        assert!((h.t - 4.0).abs() < 1e-6, "t = {}", h.t);
        assert!((h.s - 0.25).abs() < 1e-6 && (h.t_param - 0.75).abs() < 1e-6);
        assert!(h.front);
        let h = acc
            .closest_hit(
                vec3a(0.5, 0.1, -3.0),
                vec3a(0.0, 0.0, 1.0),
                f32::INFINITY,
                u32::MAX,
            )
            .expect("hit from behind");
        assert!(!h.front);
        assert!((h.t - 3.0).abs() < 1e-6 && (h.s - 0.5).abs() < 1e-6);
        assert!((h.t_param - 0.1).abs() < 1e-6);
        // t_max shorter than the hit.
        assert!(acc
            .closest_hit(vec3a(0.5, 0.5, 3.0), -Vec3A::Z, 2.9, u32::MAX)
            .is_none());
        // Past the edge.
        assert!(acc
            .closest_hit(vec3a(1.01, 0.5, 1.0), -Vec3A::Z, f32::INFINITY, u32::MAX)
            .is_none());
        assert!(acc
            .closest_hit(vec3a(0.5, -0.01, 1.0), -Vec3A::Z, f32::INFINITY, u32::MAX)
            .is_none());
        // Pointing away.
        assert!(acc
            .closest_hit(vec3a(0.5, 0.5, 1.0), Vec3A::Z, f32::INFINITY, u32::MAX)
            .is_none());
        // Parallel.
        assert!(acc
            .closest_hit(vec3a(-1.0, 0.5, 0.0), Vec3A::X, f32::INFINITY, u32::MAX)
            .is_none());
        assert!(acc.occluded(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, 2.0, u32::MAX, u32::MAX));
        assert!(!acc.occluded(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, 2.0, 0, u32::MAX));
        assert!(!acc.occluded(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, 0.9, u32::MAX, u32::MAX));
    }
}

#[test]
fn triangle_inside_and_hypotenuse() {
    let tri = [Primitive {
        shape: PrimShape::Triangle {
            a: dvec3(1.0, 1.0, 1.0),
            b: dvec3(3.0, 1.0, 1.0),
            c: dvec3(1.0, 3.0, 1.0),
        },
        id: 7,
    }];
    for acc in both(&tri) {
        let h = acc
            .closest_hit(
                vec3a(1.5, 2.0, 0.0),
                Vec3A::Z * 2.0,
                f32::INFINITY,
                u32::MAX,
            )
            .expect("inside");
        assert_eq!(h.id, 7);
        assert!((h.t - 0.5).abs() < 1e-6);
        assert!((h.s - 0.25).abs() < 1e-6 && (h.t_param - 0.5).abs() < 1e-6);
        // Normal is +z, the ray travels +z: back side.
        assert!(!h.front);
        // Just outside the hypotenuse s + t = 1 (x + y = 4).
        assert!(acc
            .closest_hit(vec3a(2.01, 2.0, 0.0), Vec3A::Z, f32::INFINITY, u32::MAX)
            .is_none());
        // Just inside it.
        assert!(acc
            .closest_hit(vec3a(1.99, 2.0, 0.0), Vec3A::Z, f32::INFINITY, u32::MAX)
            .is_some());
    }
}

#[test]
fn exclude_skips_to_next() {
    let prims = vec![
        quad(DVec3::ZERO, DVec3::X, DVec3::Y, 0),
        quad(dvec3(0.0, 0.0, -2.0), DVec3::X, DVec3::Y, 1),
    ];
    for acc in both(&prims) {
        let o = vec3a(0.5, 0.5, 0.0); // exactly on quad 0
        let h = acc
            .closest_hit(o, -Vec3A::Z, f32::INFINITY, 0)
            .expect("hit");
        assert_eq!(h.id, 1);
        assert!((h.t - 2.0).abs() < 1e-6);
        let h = acc
            .closest_hit(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, f32::INFINITY, u32::MAX)
            .expect("hit");
        assert_eq!(h.id, 0);
        let h = acc
            .closest_hit(vec3a(0.5, 0.5, 1.0), -Vec3A::Z, f32::INFINITY, 0)
            .expect("hit");
        assert_eq!(h.id, 1);
        assert!((h.t - 3.0).abs() < 1e-6);
        assert!(!acc.occluded(o, -Vec3A::Z, 10.0, 0, 1));
        assert!(acc.occluded(o, -Vec3A::Z, 10.0, 0, u32::MAX));
    }
}

/// Regression: obvhs' node test culls boxes left before t = 1e-4 and mishandles -0.0.
#[test]
fn near_hits_and_negative_zero_dirs() {
    let mut prims = Vec::new();
    push_box(
        &mut prims,
        DVec3::ZERO,
        DVec3::splat(1e-3),
        1,
        true,
        DMat3::IDENTITY,
        DVec3::ZERO,
    );
    for acc in both(&prims) {
        // 1e-6 above the floor (id 2, y = 0), straight down: t = 1e-6.
        let o = vec3a(5e-4, 1e-6, 5e-4);
        let h = acc
            .closest_hit(o, -Vec3A::Y, f32::INFINITY, u32::MAX)
            .expect("near hit");
        assert_eq!(h.id, 2, "{}", acc.backend());
        assert!((h.t - 1e-6).abs() < 1e-9 && h.front);
        assert!(acc.occluded(o, vec3a(0.3, -1.0, 0.2), 1.0, u32::MAX, u32::MAX));
        // -0.0 components along every axis.
        for (d, id) in [
            (-Vec3A::X, 0),
            (Vec3A::X, 1),
            (Vec3A::Y, 3),
            (-Vec3A::Z, 4),
            (Vec3A::Z, 5),
        ] {
            let h = acc.closest_hit(vec3a(5e-4, 5e-4, 5e-4), d, f32::INFINITY, u32::MAX);
            assert_eq!(h.map(|h| h.id), Some(id), "{} {d:?}", acc.backend());
            assert!((h.map_or(0.0, |h| h.t) - 5e-4).abs() < 1e-9);
        }
    }
}

#[test]
fn empty_and_single() {
    for acc in both(&[]) {
        assert!(acc.is_empty());
        assert!(acc
            .closest_hit(Vec3A::ZERO, Vec3A::Z, f32::INFINITY, u32::MAX)
            .is_none());
        assert!(!acc.occluded(Vec3A::ZERO, Vec3A::Z, f32::INFINITY, u32::MAX, u32::MAX));
    }
    let [f, b] = both(&unit_quad());
    assert_eq!((f.backend(), b.backend()), ("flat", "cwbvh"));
    assert_eq!(b.len(), 1);
    assert_eq!(Accel::build(&unit_quad()).backend(), "flat");
}

fn compare_backends(prims: &[Primitive], rays: usize, seed: u64, lo: f64, hi: f64) -> usize {
    let [flat, bvh] = both(prims);
    assert_eq!(flat.backend(), "flat");
    assert_eq!(bvh.backend(), "cwbvh");
    let mut rng = Rng(seed);
    let mut hits = 0;
    for i in 0..rays {
        let o = dvec3(rng.range(lo, hi), rng.range(lo, hi), rng.range(lo, hi)).as_vec3a();
        let d = (rng.dir() * rng.range(0.1, 10.0)).as_vec3a();
        let t_max = if i % 4 == 0 {
            rng.range(0.0, 2.0) as f32
        } else {
            f32::INFINITY
        };
        let ex = if i % 3 == 0 {
            (rng.next_u64() % prims.len() as u64) as u32
        } else {
            u32::MAX
        };
        let a = flat.closest_hit(o, d, t_max, ex);
        let b = bvh.closest_hit(o, d, t_max, ex);
        match (a, b) {
            (None, None) => {}
            (Some(a), Some(b)) => {
                assert_eq!(a.id, b.id, "ray {i}: {a:?} vs {b:?}");
                assert!(
                    (a.t - b.t).abs() <= 1e-5 * a.t.abs(),
                    "ray {i}: {a:?} vs {b:?}"
                );
                assert_eq!((a.s, a.t_param, a.front), (b.s, b.t_param, b.front));
                assert!(a.t > 0.0 && a.t < t_max && a.id != ex);
                hits += 1;
            }
            _ => {
                panic!("ray {i}: flat {a:?} vs bvh {b:?} o={o:?} d={d:?} tmax={t_max} ex={ex}")
            }
        }
        let hit = a.is_some();
        assert_eq!(flat.occluded(o, d, t_max, ex, u32::MAX), hit, "ray {i}");
        assert_eq!(bvh.occluded(o, d, t_max, ex, u32::MAX), hit, "ray {i}");
    }
    hits
}

#[test]
fn flat_and_bvh_agree_boxes() {
    let mut prims = Vec::new();
    push_box(
        &mut prims,
        DVec3::ZERO,
        DVec3::splat(10.0),
        1,
        true,
        DMat3::IDENTITY,
        DVec3::ZERO,
    );
    let mut rng = Rng(0x1234_5678);
    for _ in 0..20 {
        let c = dvec3(
            rng.range(1.0, 9.0),
            rng.range(1.0, 9.0),
            rng.range(1.0, 9.0),
        );
        let h = dvec3(
            rng.range(0.2, 1.0),
            rng.range(0.2, 1.0),
            rng.range(0.2, 1.0),
        );
        push_box(&mut prims, c - h, c + h, 1, false, rotation(), DVec3::ZERO);
    }
    assert_eq!(prims.len(), 126);
    let hits = compare_backends(&prims, 100_000, 42, 0.0, 10.0);
    // Rays with infinite t_max inside a closed box always hit (unless excluded wall).
    assert!(hits > 70_000, "hits = {hits}");
}

#[test]
fn flat_and_bvh_agree_triangles() {
    let mut rng = Rng(99);
    let prims: Vec<Primitive> = (0..2000)
        .map(|i| {
            let a = dvec3(rng.f(), rng.f(), rng.f());
            let b = a + rng.dir() * 0.05;
            let c = a + rng.dir() * 0.05;
            Primitive {
                shape: PrimShape::Triangle { a, b, c },
                id: i,
            }
        })
        .collect();
    let hits = compare_backends(&prims, 100_000, 7, 0.0, 1.0);
    assert!(hits > 10_000, "hits = {hits}");
}

#[test]
fn seams_never_leak() {
    let mut rng = Rng(5);
    // Axis-aligned and rotated pairs of coplanar quads sharing an edge.
    for (rot, shift) in [
        (DMat3::IDENTITY, DVec3::ZERO),
        (rotation(), dvec3(3.3, -1.7, 2.9)),
    ] {
        let (u, v) = (rot * dvec3(1.0, 0.0, 0.0), rot * dvec3(0.0, 1.0, 0.0));
        let o = shift;
        let prims = vec![quad(o, u, v, 0), quad(o + u, u * 0.7, v, 1)];
        for acc in both(&prims) {
            for _ in 0..10_000 {
                let target = o + u + v * rng.f();
                let mut d = rng.dir();
                if d.dot(u.cross(v)).abs() < 0.05 {
                    d = u.cross(v);
                }
                let origin = target + d * rng.range(0.1, 5.0);
                let h = acc.closest_hit(
                    origin.as_vec3a(),
                    (target - origin).as_vec3a(),
                    f32::INFINITY,
                    u32::MAX,
                );
                let h = h.expect("ray through the seam leaked");
                assert!((h.t - 1.0).abs() < 1e-4);
            }
        }
    }
}

/// Shadow rays between the floor and the back wall of a tiled, rotated, shifted box.
/// Returns the fraction reported occluded; `fixed` uses `offset_point_fixed`.
fn acne_fraction(acc: &Accel, prims: &[Primitive], scale: f64, fixed: Option<f32>) -> f64 {
    const K: usize = 8;
    let rot = rotation();
    let shift = dvec3(0.31, 0.47, 0.23) * scale;
    let to_world = |x: DVec3| rot * (x * scale) + shift;
    // Face order in push_box: axis 0 min, max, axis 1 min (floor, y = 0), max, axis 2 ...
    let floor = 2 * K * K..3 * K * K;
    let back = 5 * K * K..6 * K * K; // z = 1
    let locate = |range: std::ops::Range<usize>, p: DVec3| -> (u32, DVec3) {
        for pr in &prims[range] {
            if let PrimShape::Quad { origin, u, v } = pr.shape {
                let n = u.cross(v);
                let w = p - origin;
                let s = w.dot(v.cross(n)) / n.length_squared();
                let t = w.dot(n.cross(u)) / n.length_squared();
                if (-1e-12..=1.0 + 1e-12).contains(&s) && (-1e-12..=1.0 + 1e-12).contains(&t) {
                    return (pr.id, n.normalize());
                }
            }
        }
        panic!("point not on face");
    };
    let mut rng = Rng(2024);
    let n_pairs = 20_000;
    let mut blocked = 0;
    for i in 0..n_pairs {
        // Near-edge distances are log-uniform in [1e-5, 1e-4] of the box size.
        let near = |rng: &mut Rng| 1e-5 * 10f64.powf(rng.f());
        let pz = if i % 2 == 0 {
            1.0 - near(&mut rng)
        } else {
            rng.range(0.0, 1.0)
        };
        let qy = if i % 3 == 0 {
            near(&mut rng)
        } else {
            rng.range(0.0, 1.0)
        };
        let p = to_world(dvec3(rng.f(), 0.0, pz));
        let q = to_world(dvec3(rng.f(), qy, 1.0));
        let (id_p, n_p) = locate(floor.clone(), p);
        let (id_q, n_q) = locate(back.clone(), q);
        let occ = match fixed {
            None => acc.occluded_between(p, n_p, id_p, q, n_q, id_q),
            Some(eps) => {
                let a = offset_point_fixed(p, n_p, q - p, eps);
                let b = offset_point_fixed(q, n_q, p - q, eps);
                let d = b - a;
                acc.occluded(a, d.normalize(), d.length(), id_p, id_q)
            }
        };
        blocked += occ as usize;
    }
    blocked as f64 / n_pairs as f64
}

#[test]
fn offset_is_scale_robust_and_fixed_eps_acnes() {
    for scale in [1.0, 1e3, 1e5] {
        let mut prims = Vec::new();
        push_box(
            &mut prims,
            DVec3::ZERO,
            DVec3::splat(scale),
            8,
            true,
            rotation(),
            dvec3(0.31, 0.47, 0.23) * scale,
        );
        for acc in both(&prims) {
            let f = acne_fraction(&acc, &prims, scale, None);
            assert_eq!(f, 0.0, "scale {scale} backend {}: {f}", acc.backend());
            if scale == 1e5 {
                let f = acne_fraction(&acc, &prims, scale, Some(1e-7));
                eprintln!("fixed eps acne at 1e5 ({}): {f}", acc.backend());
                assert!(f > 0.0, "fixed epsilon should show acne");
            }
        }
    }
}

#[test]
fn offset_point_magnitude() {
    // Scale 1: 32 ulps of 1.0 = 2^-18 along +z.
    let p = offset_point(DVec3::ZERO, DVec3::Z, DVec3::Z);
    assert_eq!(p, vec3a(0.0, 0.0, 2f32.powi(-18)));
    // Flipped side.
    let p = offset_point(DVec3::ZERO, DVec3::Z * 5.0, -DVec3::ONE);
    assert_eq!(p, vec3a(0.0, 0.0, -2f32.powi(-18)));
    // At 1e5 the offset is 32 ulps of 1e5 = 32 · 2^-7 = 0.25.
    let p = offset_point(dvec3(1e5, 0.0, 0.0), DVec3::Y, DVec3::Y);
    assert_eq!(p, vec3a(1e5, 0.25, 0.0));
    let p = offset_point_fixed(dvec3(1.0, 2.0, 3.0), DVec3::X, DVec3::X, 0.5);
    assert_eq!(p, vec3a(1.5, 2.0, 3.0));
}
