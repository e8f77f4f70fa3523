//! The lanes' tests: their rays against the scalar tracer's bit for bit, and
//! the rough and delta kernels against the f64 BSDFs lane by lane.

use super::*;
use crate::accel::{between_ray, offset_point, par_eps};
use crate::sampling::Pcg32;

/// The rays the lanes build equal the scalar tracer's bit for bit: the
/// origin is `offset_point(p, n, n)`, the shadow ray is
/// `between_ray(p, n, y, n_y)` and the thresholds are `par_eps` — on
/// vertices from 10⁻³ to 10³ in size (the offset's ulp changes with
/// the magnitude), normals that are not unit (the normalising branch),
/// axis-aligned unit normals (the skipped one) and light points that
/// are f32 (as the kernel's are), on the vertex's front side.
#[test]
#[allow(clippy::needless_range_loop)] // k is the lane of every array
fn lane_rays_are_the_scalar_rays_bit_for_bit() {
    let mut rng = Pcg32::for_item(11, 2, 3);
    let mut u = || rng.next_f64() - 0.5;
    let mut checked = 0;
    for trial in 0..200 {
        let scale = 10f64.powi(trial % 7 - 3);
        let (mut pk, mut y, mut out) = (EMPTY_IN, [[0.0f32; LANES]; 3], EMPTY_OUT);
        let mut cases = Vec::new();
        for k in 0..LANES {
            let p = DVec3::new(u(), u(), u()) * 4.0 * scale;
            let n = if k % 3 == 0 {
                DVec3::Y
            } else {
                DVec3::new(u(), u(), u()) * 3.0
            };
            let n_y = DVec3::new(u(), u(), u()) * 2.0;
            // A light point on n's side, rounded to f32.
            let side = DVec3::new(u(), u(), u()) + unit_normal(n);
            let yv = (p + side * scale).as_vec3a();
            let dir = DVec3::new(u(), u(), u()).normalize_or_zero().as_vec3a();
            for c in 0..3 {
                (pk.pd[c][k], pk.nd[c][k], pk.lno[c][k]) = (p[c], n[c], unit_normal(n_y)[c]);
                y[c][k] = yv[c];
                out.dir[c][k] = dir[c];
            }
            cases.push((p, n, yv.as_dvec3(), n_y, dir));
        }
        offsets(&pk, &y, &mut out);
        for (k, &(p, n, yv, n_y, dir)) in cases.iter().enumerate() {
            let o = lane3(&out.o, k);
            assert_eq!(o, offset_point(p, n, n).to_array(), "origin, lane {k}");
            let sd = lane3(&out.sd, k);
            if (yv - p).dot(n) <= 0.0 {
                continue; // not on the front side after rounding: never a lane's sample
            }
            let (o2, d2, len2) = between_ray(p, n, yv, n_y).expect("a non-empty segment");
            assert_eq!(o, o2.to_array(), "shadow origin, lane {k}");
            assert_eq!(sd, d2.to_array(), "shadow direction, lane {k}");
            assert_eq!(out.slen[k].to_bits(), len2.to_bits(), "length, lane {k}");
            assert_eq!(out.seps[k].to_bits(), par_eps(d2).to_bits(), "lane {k}");
            assert_eq!(out.deps[k].to_bits(), par_eps(dir).to_bits(), "lane {k}");
            checked += 1;
        }
    }
    assert!(checked > 1000, "only {checked} lanes checked");
}

/// The rough pass's kernel against [`RoughConductor`]'s f64 `eval`,
/// `pdf` and `sample` on random lanes (vertex, normal, light quad,
/// view, α from 0.05 to 0.8, gold's index): the next-event factor
/// s·F·g = f·cos·w/p_L to a relative 2e-4 (D's 1/t² and the f32 light
/// geometry amplify the rounding; lanes within 2° of either horizon
/// skipped), the sampled direction, weight and pdf to 1e-3 (absolute,
/// relative for the pdf) from the same two uniform numbers, and the
/// failed samples the same ones but for a few at the horizon.
#[test]
fn rough_kernel_is_the_f64_rough_conductor_to_f32_rounding() {
    use crate::bsdf::microfacet::Microfacet;
    let mut rng = Pcg32::for_item(3, 1, 4);
    let mut u = || rng.next_f64();
    let (eta, k) = (
        Rgb::new(0.143119, 0.374957, 1.44248),
        Rgb::new(3.98316, 2.38572, 1.60322),
    );
    let ll = LaneLights {
        lights: Vec::new(),
        sample_lights: true,
        mis: true,
        uniform: false,
    };
    let f = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32];
    let back = |v: [f32; 3]| DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64);
    let (mut nee_checked, mut dirs_checked, mut failed_apart) = (0, 0, 0);
    for _ in 0..500 {
        let mut sh = LaneShading::rough();
        let (mut pk, mut cases) = (EMPTY_IN, Vec::new());
        for l in 0..LANES {
            let p = DVec3::new(u(), u(), u()) * 2.0 - 1.0;
            let n = (DVec3::new(u(), u(), u()) * 2.0 - 1.0).normalize();
            let frame = Frame::from_normal(n);
            let (th, ph) = (1.55 * u(), 2.0 * std::f64::consts::PI * u());
            let wi = back(f(DVec3::new(
                th.sin() * ph.cos(),
                th.sin() * ph.sin(),
                th.cos(),
            )));
            let alpha = 0.05 + 0.75 * u();
            let bsdf = RoughConductor {
                distribution: Microfacet::new(MicrofacetType::Ggx, alpha, true),
                eta,
                k,
                specular_reflectance: Rgb::new(0.9, 0.7, 0.5),
            };
            // A light quad above the vertex, facing it.
            let lo = p + n * (0.5 + u()) + (frame.t * (u() - 0.5) + frame.b * (u() - 0.5)) * 2.0;
            let (e1, e2) = (frame.t * 0.3, frame.b * 0.2);
            let ln = -n;
            let ul = [u() as f32, u() as f32];
            let ud = [u() as f32, u() as f32];
            for c in 0..3 {
                pk.pd[c][l] = p[c];
                pk.nd[c][l] = n[c];
                pk.lo[c][l] = lo[c] as f32;
                pk.le1[c][l] = e1[c] as f32;
                pk.le2[c][l] = e2[c] as f32;
                pk.ln[c][l] = ln[c] as f32;
                pk.lno[c][l] = ln[c];
                pk.ceta[c][l] = eta[c] as f32;
                pk.ck[c][l] = k[c] as f32;
                pk.wi[c][l] = wi[c] as f32;
                pk.ft[c][l] = frame.t[c] as f32;
                pk.fb[c][l] = frame.b[c] as f32;
            }
            (pk.tri[l], pk.same[l], pk.pdf_a[l]) = (0.0, 0.0, (1.0 / 0.06) as f32);
            pk.alpha[l] = alpha as f32;
            pk.ul[0][l] = ul[0];
            pk.ul[1][l] = ul[1];
            pk.ud[0][l] = ud[0];
            pk.ud[1][l] = ud[1];
            sh.items.push(Item {
                path: 0,
                light: 0,
                pre: bsdf.specular_reflectance,
                lobe: Lobe::Rough,
            });
            cases.push((p, n, frame, wi, bsdf, [lo, e1, e2], ul, ud));
        }
        sh.inputs.push(pk);
        sh.outputs.push(EMPTY_OUT);
        sh.kernel(&ll);
        let out = &sh.outputs[0];
        for (l, &(p, n, frame, wi, bsdf, [lo, e1, e2], ul, ud)) in cases.iter().enumerate() {
            // The light sample in f64 from the same (f32) inputs.
            let r = |v: DVec3| back(f(v));
            let y = r(lo) + r(e1) * ul[0] as f64 + r(e2) * ul[1] as f64;
            let d = y - p;
            let (r2, dir) = (d.length_squared(), d.normalize());
            // The light faces the vertex (its normal is −n): cos θ_y = cos θₓ.
            let (cos_x, cos_y) = (n.dot(dir), dir.dot(n));
            if cos_x > 0.035 && cos_y > 0.035 {
                let p_l = (1.0 / 0.06f32) as f64 * r2 / cos_y;
                let wo = frame.to_local(dir);
                let p_b = Bsdf::RoughConductor(bsdf).pdf(wi, wo);
                let want = bsdf.eval(wi, wo) * (p_l / (p_l * p_l + p_b * p_b));
                let got = bsdf.specular_reflectance * rgb_lane(&out.fr, l) * out.g[l] as f64;
                for c in 0..3 {
                    assert!(
                        (got[c] - want[c]).abs() <= 2e-4 * want[c] + 1e-12,
                        "lane {l} channel {c}: {} vs {}",
                        got[c],
                        want[c]
                    );
                }
                nee_checked += 1;
            }
            let s = bsdf.sample(wi, [ud[0] as f64, ud[1] as f64]);
            match s {
                Some(s) if s.wo.z > 0.035 => {
                    let got_dir = DVec3::new(
                        out.dir[0][l] as f64,
                        out.dir[1][l] as f64,
                        out.dir[2][l] as f64,
                    );
                    assert!(
                        (got_dir - frame.to_world(s.wo)).length() < 1e-3,
                        "lane {l} direction"
                    );
                    assert!(
                        (out.rpdf[l] as f64 - s.pdf).abs() <= 2e-4 * s.pdf,
                        "lane {l} pdf {} vs {}",
                        out.rpdf[l],
                        s.pdf
                    );
                    let w = bsdf.specular_reflectance * rgb_lane(&out.rw, l);
                    for c in 0..3 {
                        assert!(
                            (w[c] - s.weight[c]).abs() < 1e-3,
                            "lane {l} weight {w:?} vs {:?}",
                            s.weight
                        );
                    }
                    assert!((out.cos[l] as f64 - s.wo.z).abs() < 1e-3);
                    dirs_checked += 1;
                }
                Some(_) => {}
                None => failed_apart += (out.rpdf[l] > 0.0) as usize,
            }
        }
    }
    assert!(
        nee_checked > 2000 && dirs_checked > 2000,
        "{nee_checked} {dirs_checked}"
    );
    assert!(
        failed_apart < 8,
        "{failed_apart} samples failed in f64 only"
    );
}

/// The delta pass (kernel and [`LaneShading::push_delta`]'s factor)
/// against [`Bsdf::sample`] in f64, lane by lane, on random vertices,
/// normals and views: glass (η = 1.5, coloured s_r and s_t) from both
/// sides, across the critical angle, with the same lobe number; the
/// mirror (silver's η + ik) from its front. The same lobe (cos θi is
/// the frame's wi.z to the bit, so R and u < R are the scalar step's),
/// the direction to 1e-12 (the kernel works in the world, the scalar
/// step in the frame), the pdf and the weight to 1e-12 relative, the
/// origin `offset_point(p, n, d)` and the threshold `par_eps(d)` bit
/// for bit from the kernel's direction.
#[test]
fn delta_kernel_is_the_f64_mirror_and_glass() {
    use crate::bsdf::Conductor;
    let mut rng = Pcg32::for_item(5, 9, 2);
    let mut u = || rng.next_f64();
    let glass = Dielectric {
        eta: 1.5,
        specular_reflectance: Rgb::new(0.9, 0.8, 0.7),
        specular_transmittance: Rgb::new(0.6, 0.7, 0.8),
    };
    let silver = Conductor {
        eta: Rgb::new(0.155276, 0.116728, 0.138388),
        k: Rgb::new(4.82835, 3.12222, 2.1469),
        specular_reflectance: Rgb::ONE,
    };
    let near = |a: DVec3, b: DVec3| (a - b).length() < 1e-12;
    let st = PathState {
        v: super::super::Vertex {
            p: DVec3::ZERO,
            n: DVec3::Z,
            surface: SurfaceId(0),
            patch: crate::patches::PatchId(0),
        },
        wi: DVec3::Z,
        beta: Rgb::ONE,
        depth: 1,
        bin: 1,
        rest: 2,
    };
    let mut lane = Lane {
        rng: Pcg32::for_item(1, 2, 3),
        st,
    };
    let mut counts = [0usize; 4];
    for _ in 0..400 {
        let mut sh = LaneShading::delta();
        let mut cases = Vec::new();
        for l in 0..LANES {
            let p = (DVec3::new(u(), u(), u()) - 0.5) * 4.0;
            let n = (DVec3::new(u(), u(), u()) * 2.0 - 1.0).normalize();
            let frame = Frame::from_normal(n);
            let mirror = l % 3 == 0;
            let (th, ph) = (std::f64::consts::PI * u(), 2.0 * std::f64::consts::PI * u());
            let mut wl = DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
            if mirror {
                wl.z = wl.z.abs().max(1e-3);
            }
            let wi = frame.to_world(wl).normalize();
            (lane.st.v.p, lane.st.v.n, lane.st.wi) = (p, n, wi);
            let bsdf = if mirror {
                LaneBsdf::Mirror {
                    bsdf: &silver,
                    cos_i: wi.dot(n),
                }
            } else {
                LaneBsdf::Glass(&glass)
            };
            let before = lane.rng.clone();
            sh.push_delta(l, bsdf, &mut lane);
            // The lobe number push_delta drew (glass) or −1 (mirror).
            let ul = if mirror {
                -1.0
            } else {
                before.clone().next_f64()
            };
            assert_eq!(sh.inputs[0].dlobe[l], ul);
            cases.push((p, n, frame, wi, mirror, ul));
        }
        sh.kernel_delta();
        let out = &sh.outputs[0];
        for (l, &(p, n, frame, wi, mirror, ul)) in cases.iter().enumerate() {
            let wl = frame.to_local(wi);
            assert_eq!(wl.z.to_bits(), n.dot(wi).to_bits(), "lane {l}: cos θi");
            let b = if mirror {
                Bsdf::Conductor(silver)
            } else {
                Bsdf::Dielectric(glass)
            };
            let s = b
                .sample(wl, ul.max(0.0), [0.5, 0.5])
                .expect("a delta sample");
            let d = DVec3::new(out.ddir[0][l], out.ddir[1][l], out.ddir[2][l]);
            assert!(
                near(d, frame.to_world(s.wo)),
                "lane {l}: {d} vs {}",
                frame.to_world(s.wo)
            );
            let it = &sh.items[l];
            let (weight, pdf) = if mirror {
                counts[0] += 1;
                (it.pre, 1.0)
            } else if out.drefl[l] > 0.5 {
                counts[1] += 1;
                assert_eq!(
                    s.eta, 1.0,
                    "lane {l}: reflected where the f64 step refracts"
                );
                (glass.specular_reflectance, out.dpdf[l])
            } else {
                counts[if wl.z > 0.0 { 2 } else { 3 }] += 1;
                assert_ne!(
                    s.eta, 1.0,
                    "lane {l}: refracted where the f64 step reflects"
                );
                (it.pre * out.dw[l], out.dpdf[l])
            };
            assert!(
                (pdf - s.pdf).abs() <= 1e-12 * s.pdf,
                "lane {l}: pdf {pdf} vs {}",
                s.pdf
            );
            for c in 0..3 {
                let e = s.weight[c];
                assert!(
                    (weight[c] - e).abs() <= 1e-12 * e,
                    "lane {l}: {weight:?} vs {e}"
                );
            }
            let o = out.o.map(|a| a[l]);
            assert_eq!(
                o,
                crate::accel::offset_point(p, n, d).to_array(),
                "lane {l}: origin"
            );
            let df = [d.x as f32, d.y as f32, d.z as f32];
            assert_eq!(out.dir.map(|a| a[l]), df);
            assert_eq!(
                out.deps[l].to_bits(),
                par_eps(glam::Vec3A::from(df)).to_bits()
            );
        }
    }
    // Mirror lanes, glass reflections, refractions in and out.
    assert!(counts.iter().all(|&c| c > 100), "{counts:?}");
}
