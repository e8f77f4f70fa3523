//! Batched ray queries: rays in structure-of-arrays packets of [`LANES`], answered
//! ray-major by the Flat backend (each primitive against a whole packet) and ray by ray
//! by the Bvh backend.

use super::{Accel, Hit, Inner, PrimF32, RayF, LANES};
use glam::Vec3A;

/// Rays in structure-of-arrays `f32` form for the batched queries
/// [`Accel::closest_hits`] and [`Accel::occluded_many`], stored as packets of
/// [`LANES`] rays: each ray has an origin, a direction (need not be unit), a `t_max`
/// and up to two excluded primitive ids.
#[derive(Clone, Debug, Default)]
pub struct RayBatch {
    packets: Vec<Packet>,
    len: usize,
}

/// [`LANES`] rays, one array per coordinate. The lanes past the batch's last ray hold
/// stale rays of an earlier use (or none: `t_max` = 0); the queries drop their answers.
#[derive(Clone, Copy, Debug)]
struct Packet {
    o: [[f32; LANES]; 3],
    d: [[f32; LANES]; 3],
    t_max: [f32; LANES],
    par_eps: [f32; LANES],
    ex_a: [u32; LANES],
    ex_b: [u32; LANES],
}

impl Packet {
    const EMPTY: Packet = Packet {
        o: [[0.0; LANES]; 3],
        d: [[0.0; LANES]; 3],
        t_max: [0.0; LANES],
        par_eps: [0.0; LANES],
        ex_a: [u32::MAX; LANES],
        ex_b: [u32::MAX; LANES],
    };

    /// Lane k as the plane test wants it.
    #[inline(always)]
    fn ray(&self, k: usize) -> RayF {
        RayF {
            o: [self.o[0][k], self.o[1][k], self.o[2][k]],
            d: [self.d[0][k], self.d[1][k], self.d[2][k]],
            t_max: self.t_max[k],
            par_eps: self.par_eps[k],
        }
    }
}

impl RayBatch {
    /// Removes every ray (keeps the storage: the packets are overwritten, not
    /// re-initialised, as the batch fills again).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Number of rays.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are no rays.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Adds a ray with t in (0, t_max) that ignores primitives `ex_a` and `ex_b`
    /// (`u32::MAX` = none); closest-hit queries use `ex_a` only.
    pub fn push(&mut self, origin: Vec3A, dir: Vec3A, t_max: f32, ex_a: u32, ex_b: u32) {
        let r = RayF::new(origin, dir, t_max);
        self.push_prepared(r.o, r.d, t_max, r.par_eps, ex_a, ex_b);
    }

    /// [`RayBatch::push`] with the ray's [`super::par_eps`] computed by the caller (the
    /// lanes compute it for 8 rays at once): the same ray, bit for bit.
    #[inline]
    pub fn push_prepared(
        &mut self,
        o: [f32; 3],
        d: [f32; 3],
        t_max: f32,
        par_eps: f32,
        ex_a: u32,
        ex_b: u32,
    ) {
        let (q, k) = (self.len / LANES, self.len % LANES);
        if q == self.packets.len() {
            self.packets.push(Packet::EMPTY);
        }
        self.len += 1;
        let p = &mut self.packets[q];
        for c in 0..3 {
            p.o[c][k] = o[c];
            p.d[c][k] = d[c];
        }
        p.t_max[k] = t_max;
        p.par_eps[k] = par_eps;
        p.ex_a[k] = ex_a;
        p.ex_b[k] = ex_b;
    }

    /// The packets with the number of rays in each.
    fn packets(&self) -> impl Iterator<Item = (&Packet, usize)> {
        let len = self.len;
        self.packets[..len.div_ceil(LANES)]
            .iter()
            .enumerate()
            .map(move |(i, p)| (p, LANES.min(len - i * LANES)))
    }
}

impl Accel {
    /// [`Accel::closest_hit`] of every ray of `rays` (each with its own `t_max`,
    /// excluding its `ex_a`), into `out` (cleared first): the same hits, bit for bit.
    ///
    /// Flat backend: ray-major packets — [`LANES`] rays in the SIMD lanes against one
    /// primitive at a time, in primitive order with a strict `<`, so each lane ends on
    /// the smallest `t`, ties to the smallest primitive index, as the scalar query; no
    /// horizontal reduction. The Bvh backend answers ray by ray.
    pub fn closest_hits(&self, rays: &RayBatch, out: &mut Vec<Option<Hit>>) {
        out.clear();
        for (p, n) in rays.packets() {
            if let Inner::Flat(_) = &self.inner {
                let best = packet_closest(&self.prims, p);
                out.extend(best[..n].iter().map(|&(i, t, s, tp, den)| {
                    (i != u32::MAX).then(|| self.prims[i as usize].hit(t, s, tp, den))
                }));
            } else {
                out.extend((0..n).map(|k| {
                    let r = p.ray(k);
                    let (o, d) = (Vec3A::from_array(r.o), Vec3A::from_array(r.d));
                    self.closest_hit(o, d, r.t_max, p.ex_a[k])
                }));
            }
        }
    }

    /// [`Accel::occluded`] of every ray of `rays` (excluding its `ex_a` and `ex_b`),
    /// into `out` (cleared first); Flat answers ray-major packets as
    /// [`Accel::closest_hits`], stopping once every lane is blocked.
    pub fn occluded_many(&self, rays: &RayBatch, out: &mut Vec<bool>) {
        out.clear();
        for (p, n) in rays.packets() {
            if let Inner::Flat(_) = &self.inner {
                out.extend_from_slice(&packet_any(&self.prims, p)[..n]);
            } else {
                out.extend((0..n).map(|k| {
                    let r = p.ray(k);
                    let (o, d) = (Vec3A::from_array(r.o), Vec3A::from_array(r.d));
                    self.occluded(o, d, r.t_max, p.ex_a[k], p.ex_b[k])
                }));
            }
        }
    }
}

/// Per lane of a ray packet: (primitive index or `u32::MAX`, t, s, t_param, denom) of
/// its nearest accepted primitive (see [`Accel::closest_hits`]).
fn packet_closest(prims: &[PrimF32], rays: &Packet) -> [(u32, f32, f32, f32, f32); LANES] {
    let mut lane_t = [f32::INFINITY; LANES];
    let mut lane_s = [0.0f32; LANES];
    let mut lane_tp = [0.0f32; LANES];
    let mut lane_den = [0.0f32; LANES];
    let mut lane_i = [u32::MAX; LANES];
    for (i, p) in prims.iter().enumerate() {
        for k in 0..LANES {
            let (t, s, tp, den, ok) = p.test(&rays.ray(k));
            let better = ok & (p.id != rays.ex_a[k]) & (t < lane_t[k]);
            lane_t[k] = if better { t } else { lane_t[k] };
            lane_s[k] = if better { s } else { lane_s[k] };
            lane_tp[k] = if better { tp } else { lane_tp[k] };
            lane_den[k] = if better { den } else { lane_den[k] };
            lane_i[k] = if better { i as u32 } else { lane_i[k] };
        }
    }
    std::array::from_fn(|k| (lane_i[k], lane_t[k], lane_s[k], lane_tp[k], lane_den[k]))
}

/// Per lane of a ray packet: whether a primitive other than its two excluded ones
/// blocks it; checks after every [`LANES`] primitives whether all lanes are blocked.
fn packet_any(prims: &[PrimF32], rays: &Packet) -> [bool; LANES] {
    let mut blocked = [false; LANES];
    for chunk in prims.chunks(LANES) {
        for p in chunk {
            for (k, b) in blocked.iter_mut().enumerate() {
                let (.., ok) = p.test(&rays.ray(k));
                *b |= ok & (p.id != rays.ex_a[k]) & (p.id != rays.ex_b[k]);
            }
        }
        if blocked.iter().all(|&b| b) {
            break;
        }
    }
    blocked
}
