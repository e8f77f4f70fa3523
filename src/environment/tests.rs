//! Tests of the environment light: the mapping against Mitsuba's, the
//! loader, the sampler's χ² and its consistency with eval/pdf.

use super::*;
use crate::sampling::{Pcg32, RandomStream};
use crate::stats::dist::chi2_upper;

/// A correct sampler fails the χ² tests at this level for 1 seed in
/// 10 000; each test runs on a fixed stream, so it is deterministic.
const CHI2_ALPHA: f64 = 1e-4;

fn assert_rgb_close(got: Rgb, want: Rgb, tol: f64, what: &str) {
    let err = (got - want).map(f64::abs).max_channel();
    assert!(
        err <= tol,
        "{what}: got {:?}, want {:?}, |diff| {err:e} > tol {tol:e}",
        got.0,
        want.0
    );
}

/// Writes pixels as f16 RGBA (alpha 0.25, which the loader ignores).
fn write_f16_rgba(path: &Path, width: usize, height: usize, pixels: &[Rgb]) {
    use exr::prelude::f16;
    exr::prelude::write_rgba_file(path, width, height, |x, y| {
        let p = pixels[y * width + x];
        (
            f16::from_f64(p[0]),
            f16::from_f64(p[1]),
            f16::from_f64(p[2]),
            f16::from_f64(0.25),
        )
    })
    .expect("write test EXR");
}

/// Writes `pixels` to `dir/name` as f32 RGB and loads it back.
fn load_written(dir: &Path, name: &str, w: usize, h: usize, pixels: &[Rgb], scale: f64) -> EnvMap {
    let path = dir.join(name);
    write_map(&path, w, h, pixels).expect("write test EXR");
    Environment::load_map(&path, scale).expect("load test EXR")
}

/// The sun map of the sampling tests: 64 × 33 (rows every 5.6°, the
/// horizon on row 16), a 3.4° sun 40° from the zenith, a blue gradient
/// sky and a black ground (so the rows below the horizon have zero
/// weight).
fn sun_sky() -> SunSky {
    SunSky {
        sun_dir: DVec3::new(0.3, 0.8, -0.5).normalize(),
        sun_half_angle: 0.06,
        sun_radiance: Rgb::new(2000.0, 1800.0, 1500.0),
        zenith: Rgb::new(0.3, 0.5, 1.0),
        horizon: Rgb::new(0.9, 0.9, 1.0),
        ground: Rgb::ZERO,
    }
}

fn sun_sky_map() -> EnvMap {
    let dir = tempfile::tempdir().expect("temp dir");
    load_written(
        dir.path(),
        "sun.exr",
        64,
        33,
        &sun_sky().pixels(64, 33),
        1.0,
    )
}

// ---------------------------------------------------------------
// Orientation and interpolation: Mitsuba's mapping (E1)–(E4).
// ---------------------------------------------------------------

/// (E1)/(E2) at the axes, as Mitsuba's `envmap` places them: u = 0
/// toward −z, ¼ toward +x, ½ toward +z, ¾ toward −x; v = 0 at +y, ½ on
/// the horizon, 1 at −y. Tolerance: a few ulps of atan2 (1e-15).
#[test]
fn direction_to_uv_puts_the_axes_where_mitsuba_does() {
    let cases = [
        (DVec3::new(0.0, 0.0, -1.0), [0.0, 0.5]),
        (DVec3::new(1.0, 0.0, 0.0), [0.25, 0.5]),
        (DVec3::new(0.0, 0.0, 1.0), [0.5, 0.5]),
        (DVec3::new(-1.0, 0.0, 0.0), [0.75, 0.5]),
        (DVec3::new(0.0, 3.0, -1e-300), [0.0, 0.0]),
        (DVec3::new(0.0, -1.0, -1e-300), [0.0, 1.0]),
        (DVec3::new(1.0, 1.0, 0.0), [0.25, 0.25]),
    ];
    for (d, want) in cases {
        let got = direction_to_uv(d);
        assert!(
            (got[0] - want[0]).abs() < 1e-15 && (got[1] - want[1]).abs() < 1e-15,
            "{d}: got {got:?}, want {want:?}"
        );
    }
    // (E2) inverts (E1): round trips of random directions (1e-14, a few
    // ulps through sin/cos and atan2).
    let mut rng = Pcg32::for_item(3, 0, 0);
    for _ in 0..1000 {
        let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]);
        let back = uv_to_direction(direction_to_uv(d));
        assert!((back - d).length() < 1e-14, "{d} → {back}");
    }
}

/// One bright pixel at (column 2, row 1) of an 8 × 5 map: eval returns
/// it at the pixel's direction (E3) — u = 2.5/8, θ = 45° — half of it
/// half-way to the next column or row, a quarter half-way to both, and
/// nothing one pixel spacing away. A pixel in the last column reaches
/// across u = 0 (the wrap). Tolerance 1e-12: the bilinear weights come
/// from f64 trig (≈1e-16 relative) on values of order 10.
#[test]
fn map_eval_reads_a_bright_pixel_where_mitsuba_puts_it() {
    let (w, h) = (8, 5);
    let bright = Rgb::new(3.0, 5.0, 7.0);
    let mut px = vec![Rgb::ZERO; w * h];
    px[w + 2] = bright; // (2, 1)
    px[3 * w + 7] = bright * 2.0; // (7, 3), the last column
    let dir = tempfile::tempdir().expect("temp dir");
    let map = load_written(dir.path(), "one.exr", w, h, &px, 1.0);
    let env = Environment::Map(map);
    // Pixel (2, 1) sits at φ = 2π·2.5/8 = 112.5°, θ = 45°, written out.
    let (phi, theta) = (2.0 * PI * 2.5 / 8.0, PI / 4.0);
    let d = DVec3::new(
        phi.sin() * theta.sin(),
        theta.cos(),
        -phi.cos() * theta.sin(),
    );
    assert_rgb_close(env.eval(d), bright, 1e-12, "at the pixel");
    let at = |u: f64, v: f64| env.eval(uv_to_direction([u, v]));
    assert_rgb_close(
        at(3.0 / 8.0, 0.25),
        bright * 0.5,
        1e-12,
        "half a column right",
    );
    assert_rgb_close(
        at(2.0 / 8.0, 0.25),
        bright * 0.5,
        1e-12,
        "half a column left",
    );
    assert_rgb_close(at(2.5 / 8.0, 0.375), bright * 0.5, 1e-12, "half a row down");
    assert_rgb_close(
        at(3.0 / 8.0, 0.125),
        bright * 0.25,
        1e-12,
        "half-way diagonally",
    );
    assert_rgb_close(at(3.5 / 8.0, 0.25), Rgb::ZERO, 1e-12, "one column right");
    assert_rgb_close(at(2.5 / 8.0, 0.5), Rgb::ZERO, 1e-12, "one row down");
    // The wrap: pixel (7, 3) at u = 7.5/8; half of it at u = 0 (−z side,
    // between the last and the first column), none at the first column.
    assert_rgb_close(at(7.5 / 8.0, 0.75), bright * 2.0, 1e-12, "last column");
    assert_rgb_close(
        at(0.0, 0.75),
        bright,
        1e-12,
        "u = 0: half of the last column",
    );
    // u = 0.999999: x = 7.499992, weight 0.500008 on the last column.
    assert_rgb_close(
        at(0.999_999, 0.75),
        bright * (1.0 + 1.6e-5),
        1e-9,
        "just below u = 1",
    );
    assert_rgb_close(at(0.5 / 8.0, 0.75), Rgb::ZERO, 1e-12, "first column");
    // Where eval is non-zero the density is too (the cells cover the
    // bilinear support), checked at random directions.
    let mut rng = Pcg32::for_item(5, 0, 0);
    for _ in 0..20_000 {
        let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]);
        if !env.eval(d).is_black() {
            assert!(
                env.pdf(d) > 0.0,
                "eval {:?} but pdf 0 at {d}",
                env.eval(d).0
            );
        }
    }
}

/// A map whose colour encodes the pixel: R = column, G = row, B =
/// (col+1)²(row+1)², stored as f16 RGBA (integers ≤ 2048 are exact in
/// f16; alpha 0.25 ignored). Bilinear interpolation reproduces linear
/// functions exactly, so G = (h − 1)·v everywhere and R = the
/// continuous column x = w·u − ½ (wrapped) except in the wrap cell,
/// where it falls linearly from w − 1 to 0; B is the product of the two
/// 1-D interpolants (bilinear of a separable function). Tolerance
/// 1e-9: f64 rounding of x, y (1e-15) times values up to 1600.
#[test]
fn map_eval_is_bilinear_with_the_u_wrap_and_applies_scale() {
    let (w, h) = (8, 5);
    let px: Vec<Rgb> = (0..w * h)
        .map(|k| {
            let (c, r) = ((k % w) as f64, (k / w) as f64);
            Rgb::new(c, r, (c + 1.0).powi(2) * (r + 1.0).powi(2))
        })
        .collect();
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("code.exr");
    write_f16_rgba(&path, w, h, &px);
    let scale = 2.5;
    let map = Environment::load_map(&path, scale).expect("load");
    assert_eq!((map.width(), map.height()), (w, h));
    let env = Environment::Map(map);
    let lerp_col = |x: f64, f: &dyn Fn(f64) -> f64| {
        let x0 = x.floor();
        let x1 = if x0 as usize + 1 == w { 0.0 } else { x0 + 1.0 };
        f(x0) * (1.0 - (x - x0)) + f(x1) * (x - x0)
    };
    let lerp_row = |y: f64, f: &dyn Fn(f64) -> f64| {
        let y0 = y.floor().min((h - 2) as f64);
        f(y0) * (1.0 - (y - y0)) + f(y0 + 1.0) * (y - y0)
    };
    let expect = |d: DVec3| -> Rgb {
        // Written from (E1) and (E4) of docs/environment.md.
        let u = d.x.atan2(-d.z) / (2.0 * PI);
        let v = (d.y / d.length()).acos() / PI;
        let x = (u * w as f64 - 0.5).rem_euclid(w as f64);
        let y = v * (h - 1) as f64;
        let r = lerp_col(x, &|c| c);
        let b = lerp_col(x, &|c| (c + 1.0).powi(2)) * lerp_row(y, &|r| (r + 1.0).powi(2));
        Rgb::new(r, y, b) * scale
    };
    // The axes: −z is u = 0 (x = 7.5, half-way through the wrap), +x is
    // x = 1.5, +z x = 3.5, −x x = 5.5; the poles are rows 0 and 4.
    let r_at = |d: DVec3| env.eval(d)[0] / scale;
    assert!((r_at(DVec3::new(0.0, 0.0, -1.0)) - 3.5).abs() < 1e-12);
    assert!((r_at(DVec3::new(1.0, 0.0, 0.0)) - 1.5).abs() < 1e-12);
    assert!((r_at(DVec3::new(0.0, 0.0, 1.0)) - 3.5).abs() < 1e-12);
    assert!((r_at(DVec3::new(-1.0, 0.0, 0.0)) - 5.5).abs() < 1e-12);
    assert!((env.eval(DVec3::new(0.0, 0.0, 1.0))[1] / scale - 2.0).abs() < 1e-12);
    assert!(
        env.eval(DVec3::new(0.02, 1.0, 0.01))[1] / scale < 0.03,
        "+y is row 0"
    );
    assert!(
        env.eval(DVec3::new(1e-9, -1.0, 0.0))[1] / scale > 3.99,
        "−y is row 4"
    );
    let mut rng = Pcg32::for_item(4, 0, 0);
    for _ in 0..5000 {
        let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]) * 3.0;
        assert_rgb_close(env.eval(d), expect(d), 1e-9, &format!("at {d}"));
    }
}

/// A 1 × 1 map is a constant sky and a 1 × 3 map is constant in u;
/// both sample consistently (χ² and mass checks below cover the
/// density; here eval only, exact up to rounding).
#[test]
fn map_one_pixel_and_one_column_maps_are_constant_where_they_should_be() {
    let one = EnvMap::from_pixels(1, 1, vec![Rgb::new(0.5, 1.0, 2.0)], 3.0).expect("1×1");
    let col = EnvMap::from_pixels(1, 3, vec![Rgb::ONE, Rgb::splat(2.0), Rgb::splat(4.0)], 1.0)
        .expect("1×3");
    let mut rng = Pcg32::for_item(6, 0, 0);
    for _ in 0..1000 {
        let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]);
        assert_rgb_close(one.eval(d), Rgb::new(1.5, 3.0, 6.0), 1e-15, "1×1");
        // Rows at v = 0, ½, 1: 1 → 2 → 4 linearly in v.
        let v = direction_to_uv(d)[1];
        let want = if v < 0.5 {
            1.0 + 2.0 * v
        } else {
            2.0 + 4.0 * (v - 0.5)
        };
        assert_rgb_close(col.eval(d), Rgb::splat(want), 1e-12, "1×3");
    }
}

// ---------------------------------------------------------------
// The sampling density: χ², mass, consistency (E5)–(E8).
// ---------------------------------------------------------------

/// Our own binning of the sphere: θ from +y in `n_theta` bands of equal
/// cos θ, φ' = atan2(z, x) (origin +x, toward +z, unlike the map's u)
/// in `n_phi` sectors. The map's cell edges in these angles, from (E1):
/// θ = πj/rows and, since u = (φ' + π/2)/(2π), φ' = 2π(i + ½)/w − π/2.
struct Bins {
    theta: Vec<f64>,
    phi: Vec<f64>,
    /// Where the density may jump: the map's cell edges (θ, φ').
    edges_theta: Vec<f64>,
    edges_phi: Vec<f64>,
}

impl Bins {
    fn new(n_theta: usize, n_phi: usize, env: &Environment) -> Self {
        let theta = (0..=n_theta)
            .map(|k| {
                (1.0 - 2.0 * k as f64 / n_theta as f64)
                    .clamp(-1.0, 1.0)
                    .acos()
            })
            .collect();
        let phi = (0..=n_phi)
            .map(|k| 2.0 * PI * k as f64 / n_phi as f64)
            .collect();
        let (edges_theta, edges_phi) = match env {
            Environment::Map(m) if m.sampling.is_some() => {
                let rows = cell_rows(m.height());
                (
                    (0..=rows).map(|j| PI * j as f64 / rows as f64).collect(),
                    (0..m.width())
                        .map(|i| {
                            (2.0 * PI * (i as f64 + 0.5) / m.width() as f64 - 0.5 * PI)
                                .rem_euclid(2.0 * PI)
                        })
                        .collect(),
                )
            }
            _ => (vec![], vec![]),
        };
        Bins {
            theta,
            phi,
            edges_theta,
            edges_phi,
        }
    }

    fn dir(theta: f64, phi: f64) -> DVec3 {
        DVec3::new(
            theta.sin() * phi.cos(),
            theta.cos(),
            theta.sin() * phi.sin(),
        )
    }

    fn index(&self, d: DVec3) -> usize {
        let (n_t, n_p) = (self.theta.len() - 1, self.phi.len() - 1);
        let cos = d.y.clamp(-1.0, 1.0);
        let it = (((1.0 - cos) / 2.0 * n_t as f64) as usize).min(n_t - 1);
        let phi = d.z.atan2(d.x).rem_euclid(2.0 * PI);
        let ip = ((phi / (2.0 * PI) * n_p as f64) as usize).min(n_p - 1);
        it * n_p + ip
    }

    /// ∫ pdf dω over bin k: θ and φ' split at every cell edge inside
    /// the bin, 2 × 2 Gauss–Legendre on pdf·sin θ in each piece. Where
    /// the density is as designed (constant × 1/sin θ on each cell),
    /// pdf·sin θ is constant on each piece and the rule is exact to
    /// rounding; a density of another shape gets an O(h⁴) rule.
    fn mass(&self, k: usize, pdf: &dyn Fn(DVec3) -> f64) -> f64 {
        let n_p = self.phi.len() - 1;
        let (it, ip) = (k / n_p, k % n_p);
        let split = |lo: f64, hi: f64, edges: &[f64]| -> Vec<f64> {
            let mut v = vec![lo, hi];
            v.extend(edges.iter().copied().filter(|&e| e > lo && e < hi));
            v.sort_by(f64::total_cmp);
            v
        };
        // Each piece cut in 8 again, for the densities that are not
        // constant per piece (the uniform sphere's sin θ: the 2-point
        // rule's relative error is ≤ h⁴/4320 ≈ 4e-9 at h = 0.505/8).
        let refine = |v: Vec<f64>| -> Vec<f64> {
            let mut out = vec![v[0]];
            for w in v.windows(2) {
                out.extend((1..=8).map(|k| w[0] + (w[1] - w[0]) * k as f64 / 8.0));
            }
            out
        };
        let ts = refine(split(self.theta[it], self.theta[it + 1], &self.edges_theta));
        let ps = split(self.phi[ip], self.phi[ip + 1], &self.edges_phi);
        let g = 0.5 / 3f64.sqrt();
        let mut sum = 0.0;
        for t in ts.windows(2) {
            for p in ps.windows(2) {
                let (tm, th) = (0.5 * (t[0] + t[1]), t[1] - t[0]);
                let (pm, ph) = (0.5 * (p[0] + p[1]), p[1] - p[0]);
                for a in [-g, g] {
                    for b in [-g, g] {
                        let theta = tm + a * th;
                        sum += 0.25 * th * ph * pdf(Self::dir(theta, pm + b * ph)) * theta.sin();
                    }
                }
            }
        }
        sum
    }
}

/// χ² of `n` samples of `env` against its pdf over [`Bins`]: bins of
/// expected count < 5 pooled into one (itself added to the smallest
/// remaining bin if still < 5); a sample in a bin of zero mass fails
/// outright. Returns (χ², dof, p, Σ mass).
fn chi2_sample_vs_pdf(env: &Environment, n: usize, seed: u64) -> (f64, usize, f64, f64) {
    let bins = Bins::new(16, 32, env);
    let cells = (bins.theta.len() - 1) * (bins.phi.len() - 1);
    let mut counts = vec![0usize; cells];
    let mut rng = Pcg32::for_item(seed, 0, 0);
    for _ in 0..n {
        let s = env.sample([rng.next_f64(), rng.next_f64()]);
        assert!(
            s.pdf > 0.0 && s.pdf.is_finite(),
            "pdf {} at {}",
            s.pdf,
            s.dir
        );
        counts[bins.index(s.dir)] += 1;
    }
    let masses: Vec<f64> = (0..cells).map(|k| bins.mass(k, &|d| env.pdf(d))).collect();
    let total_mass: f64 = masses.iter().sum();
    let (mut obs, mut exp) = (Vec::new(), Vec::new());
    let (mut pool_o, mut pool_e) = (0usize, 0.0);
    for (&o, &m) in counts.iter().zip(&masses) {
        let e = m * n as f64;
        if m == 0.0 {
            assert_eq!(o, 0, "{o} samples in a bin of zero density");
        } else if e < 5.0 {
            pool_o += o;
            pool_e += e;
        } else {
            obs.push(o);
            exp.push(e);
        }
    }
    if pool_e >= 5.0 {
        obs.push(pool_o);
        exp.push(pool_e);
    } else if pool_e > 0.0 {
        let k = (0..exp.len())
            .min_by(|&a, &b| exp[a].total_cmp(&exp[b]))
            .expect("a bin");
        obs[k] += pool_o;
        exp[k] += pool_e;
    }
    let chi2: f64 = obs
        .iter()
        .zip(&exp)
        .map(|(&o, &e)| (o as f64 - e).powi(2) / e)
        .sum();
    let dof = obs.len() - 1;
    (chi2, dof, chi2_upper(dof as f64, chi2), total_mass)
}

/// The sun map: a 3.4° sun holding most of the luminance, a gradient
/// sky, a black ground (zero-weight rows), the poles; 10⁶ samples over
/// 512 bins of our own (16 bands of cos θ × 32 sectors of φ' from +x).
#[test]
fn map_sampling_chi2_against_its_pdf_on_sun_and_sky() {
    let env = Environment::Map(sun_sky_map());
    let (chi2, dof, p, mass) = chi2_sample_vs_pdf(&env, 1_000_000, 17);
    println!("sun-sky map 64×33: χ² = {chi2:.1} ({dof} dof), p = {p:.3}");
    // Σ of the exact per-bin masses is 1 to rounding (512 bins × ~16
    // pieces, each ~1e-16 relative).
    assert!((mass - 1.0).abs() < 1e-10, "pdf integrates to {mass}");
    assert!(p > CHI2_ALPHA, "χ² = {chi2} ({dof} dof), p = {p}");
}

/// Maps at the edges of the construction: light only on the north-pole
/// row (the density ∝ 1/sin θ at the pole), only on the horizon row
/// (every other cell row zero), a 1 × 1 map, a 1 × 3 map, and a map of
/// one row (cells spanning the whole θ range). 2·10⁵ samples each.
#[test]
fn map_sampling_chi2_on_poles_zero_rows_and_tiny_maps() {
    let (w, h) = (16, 9);
    let row_only = |r: usize| -> Vec<Rgb> {
        (0..w * h)
            .map(|k| {
                if k / w == r {
                    Rgb::new(1.0, 2.0, 0.5) * (1.0 + (k % w) as f64)
                } else {
                    Rgb::ZERO
                }
            })
            .collect()
    };
    let maps = [
        (
            "north pole row",
            EnvMap::from_pixels(w, h, row_only(0), 1.0),
        ),
        ("horizon row", EnvMap::from_pixels(w, h, row_only(4), 1.0)),
        ("1×1", EnvMap::from_pixels(1, 1, vec![Rgb::ONE], 1.0)),
        (
            "1×3",
            EnvMap::from_pixels(1, 3, vec![Rgb::ONE, Rgb::ZERO, Rgb::splat(3.0)], 1.0),
        ),
        (
            "5×1",
            EnvMap::from_pixels(5, 1, (0..5).map(|i| Rgb::splat(i as f64)).collect(), 1.0),
        ),
    ];
    for (i, (name, map)) in maps.into_iter().enumerate() {
        let env = Environment::Map(map.expect("valid map"));
        let (chi2, dof, p, mass) = chi2_sample_vs_pdf(&env, 200_000, 30 + i as u64);
        println!("{name}: χ² = {chi2:.1} ({dof} dof), p = {p:.3}, mass {mass}");
        assert!(
            (mass - 1.0).abs() < 1e-10,
            "{name}: pdf integrates to {mass}"
        );
        assert!(p > CHI2_ALPHA, "{name}: χ² = {chi2} ({dof} dof), p = {p}");
    }
}

/// The constant sky: uniform over the sphere (E8); every one of our 512
/// bins has the same mass 1/512, found by the quadrature to ≤ 4e-9
/// relative (the 2-point rule on sin θ, see [`Bins::mass`]).
#[test]
fn constant_sky_chi2_against_the_uniform_sphere() {
    let env = Environment::Constant {
        radiance: Rgb::new(0.2, 0.3, 0.5),
    };
    let (chi2, dof, p, mass) = chi2_sample_vs_pdf(&env, 200_000, 41);
    println!("constant sky: χ² = {chi2:.1} ({dof} dof), p = {p:.3}");
    assert!((mass - 1.0).abs() < 1e-8, "pdf integrates to {mass}");
    assert!(p > CHI2_ALPHA, "χ² = {chi2} ({dof} dof), p = {p}");
    let s = env.sample([0.3, 0.7]);
    assert_eq!(s.radiance, Rgb::new(0.2, 0.3, 0.5));
    assert_eq!(s.pdf, PDF_UNIFORM_SPHERE);
    assert!((s.dir.length() - 1.0).abs() < 1e-15);
}

/// What sample() returns is what eval() and pdf() say at its
/// direction: radiance to 1e-10 relative (eval from the (u, v) the
/// sample was drawn at vs from the direction: one round trip through
/// (E1)/(E2) moves u by ~1e-15, times the map's steepest relative slope,
/// the sun's edge: 2000 against a sky of ~1 across 1/64 in u, 1.3e5),
/// pdf to 1e-9 relative (the same, through the
/// 1/sin θ of a direction near the pole, where sin θ loses ~1e-12 of
/// relative precision at θ ~ 1e-4).
#[test]
fn map_sample_radiance_and_pdf_match_eval_and_pdf() {
    let env = Environment::Map(sun_sky_map());
    let mut rng = Pcg32::for_item(8, 0, 0);
    let mut worst = (0.0f64, 0.0f64);
    for _ in 0..100_000 {
        let s = env.sample([rng.next_f64(), rng.next_f64()]);
        assert!((s.dir.length() - 1.0).abs() < 1e-14);
        let l = env.eval(s.dir);
        let dl = (s.radiance - l).map(f64::abs).max_channel() / l.max_channel().max(1e-300);
        let dp = (s.pdf - env.pdf(s.dir)).abs() / s.pdf;
        worst = (worst.0.max(dl), worst.1.max(dp));
    }
    assert!(
        worst.0 < 1e-10,
        "radiance differs by {:e} relative",
        worst.0
    );
    assert!(worst.1 < 1e-9, "pdf differs by {:e} relative", worst.1);
    println!(
        "sample vs eval/pdf: worst relative radiance {:e}, pdf {:e}",
        worst.0, worst.1
    );
}

/// A black map (all zero, or scale 0) cannot be importance sampled:
/// uniform over the sphere, with a note saying so.
#[test]
fn map_black_falls_back_to_the_uniform_sphere_with_a_note() {
    for map in [
        EnvMap::from_pixels(4, 3, vec![Rgb::ZERO; 12], 1.0),
        EnvMap::from_pixels(4, 3, vec![Rgb::ONE; 12], 0.0),
    ] {
        let map = map.expect("valid");
        let note = map.sampling_note().expect("a note for a black map");
        assert!(
            note.contains("black") && note.contains("uniformly"),
            "{note}"
        );
        let env = Environment::Map(map);
        let s = env.sample([0.25, 0.5]);
        assert_eq!(s.pdf, PDF_UNIFORM_SPHERE);
        assert_eq!(env.pdf(DVec3::new(0.3, -0.2, 0.9)), PDF_UNIFORM_SPHERE);
        assert!(s.radiance.is_black());
        let (chi2, dof, p, _) = chi2_sample_vs_pdf(&env, 50_000, 51);
        assert!(p > CHI2_ALPHA, "χ² = {chi2} ({dof} dof), p = {p}");
    }
    assert!(sun_sky_map().sampling_note().is_none());
}

// ---------------------------------------------------------------
// Importance sampling against uniform sampling.
// ---------------------------------------------------------------

/// ∫ L(ω) cos⁺θ dω (irradiance on an upward plate, normal +y) of a map
/// by quadrature over its eval cells in (s, v): 4 × 4 Gauss–Legendre
/// per cell on L · max(cos θ, 0) · 2π² sin θ. L is bilinear inside a
/// cell and the horizon is a cell edge (v = ½ on a 33-row map), so the
/// integrand is smooth on each cell and the rule's error is far below
/// the Monte Carlo errors compared with it (< 1e-8 relative).
fn irradiance_by_quadrature(map: &EnvMap) -> Rgb {
    let (w, rows) = (map.width(), cell_rows(map.height()));
    let nodes = [
        (-0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
        (-0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
        (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
        (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
    ];
    let (du, dv) = (1.0 / w as f64, 1.0 / rows as f64);
    let mut sum = Rgb::ZERO;
    for j in 0..rows {
        for i in 0..w {
            for &(a, wa) in &nodes {
                for &(b, wb) in &nodes {
                    let u = (i as f64 + 0.5 * (1.0 + a)) * du + 0.5 * du;
                    let v = (j as f64 + 0.5 * (1.0 + b)) * dv;
                    let theta = PI * v;
                    let f = theta.cos().max(0.0) * 2.0 * PI * PI * theta.sin();
                    sum += map.eval_uv([u, v]) * (f * 0.25 * wa * wb * du * dv);
                }
            }
        }
    }
    sum
}

/// Mean and standard error of the luminance of f over n samples.
fn mean_se(values: impl Iterator<Item = f64>) -> (f64, f64, f64, usize) {
    let (mut n, mut mean, mut m2) = (0usize, 0.0, 0.0);
    for x in values {
        n += 1;
        let d = x - mean;
        mean += d / n as f64;
        m2 += d * (x - mean);
    }
    let var = m2 / (n - 1) as f64;
    (mean, (var / n as f64).sqrt(), var, n)
}

/// Irradiance on an upward plate under the sun map, luminance of
/// ∫ L cos⁺θ dω: the importance-sampled and the uniform-sphere
/// estimates (2·10⁵ samples each) agree within 4 combined standard
/// errors, each is within 4 of its own standard errors of the
/// quadrature value, and importance sampling has the lower variance.
#[test]
fn map_importance_sampling_beats_uniform_for_irradiance_under_the_sun() {
    let map = sun_sky_map();
    let reference = irradiance_by_quadrature(&map).luminance();
    let env = Environment::Map(map);
    let n = 200_000;
    let mut rng = Pcg32::for_item(61, 0, 0);
    let is = mean_se((0..n).map(|_| {
        let s = env.sample([rng.next_f64(), rng.next_f64()]);
        s.radiance.luminance() * s.dir.y.max(0.0) / s.pdf
    }));
    let mut rng = Pcg32::for_item(62, 0, 0);
    let uni = mean_se((0..n).map(|_| {
        let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]);
        env.eval(d).luminance() * d.y.max(0.0) / PDF_UNIFORM_SPHERE
    }));
    let ratio = uni.2 / is.2;
    println!(
        "irradiance (luminance): quadrature {reference:.4}, importance {:.4} ± {:.4}, \
         uniform {:.4} ± {:.4}; variance ratio uniform/importance = {ratio:.1}",
        is.0, is.1, uni.0, uni.1
    );
    let combined = (is.1 * is.1 + uni.1 * uni.1).sqrt();
    assert!(
        (is.0 - uni.0).abs() <= 4.0 * combined,
        "IS {is:?} vs uniform {uni:?}"
    );
    assert!(
        (is.0 - reference).abs() <= 4.0 * is.1,
        "IS {is:?} vs quadrature {reference}"
    );
    assert!(
        (uni.0 - reference).abs() <= 4.0 * uni.1,
        "uniform {uni:?} vs quadrature {reference}"
    );
    assert!(
        ratio > 1.0,
        "importance sampling variance {} ≥ uniform {}",
        is.2,
        uni.2
    );
}

// ---------------------------------------------------------------
// The generator and the loader's messages.
// ---------------------------------------------------------------

/// The sun-sky generator writes the disc where eval reads it: the
/// brightest direction is the sun's, eval there is sun + sky, eval
/// away from it is the sky; and the disc keeps its power, ∫ (map with
/// sun − map without) dω = sun radiance × 2π(1 − cos α) within 1%
/// (the footprint coverage from a 32 × 32 grid and the box footprint vs
/// the bilinear hat, both O(1e-3) at 2.8° pixels; measured −1.9e-4 on 2026-12-16).
#[test]
fn sun_sky_map_puts_the_sun_where_eval_reads_it() {
    let ss = SunSky {
        sun_dir: DVec3::new(-0.6, 0.5, 0.4).normalize(),
        sun_half_angle: 0.1,
        ..sun_sky()
    };
    let (w, h) = (128, 65);
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("sunsky.exr");
    write_sun_sky_map(&path, w, h, &ss).expect("write");
    let map = Environment::load_map(&path, 1.0).expect("load");
    let sun = map.eval(ss.sun_dir);
    assert_rgb_close(
        sun,
        ss.sun_radiance + ss.sky(ss.sun_dir),
        1e-3 * 2000.0,
        "at the sun",
    );
    let away = DVec3::new(0.6, 0.5, -0.4).normalize();
    assert_rgb_close(map.eval(away), ss.sky(away), 0.02, "away from the sun");
    // The brightest pixel's direction is within a pixel of the sun.
    let k = (0..w * h)
        .max_by(|&a, &b| {
            map.pixel(a % w, a / w)
                .luminance()
                .total_cmp(&map.pixel(b % w, b / w).luminance())
        })
        .expect("pixels");
    let d = uv_to_direction(pixel_uv(w, h, k % w, k / w));
    assert!(
        d.angle_between(ss.sun_dir) < PI / (h - 1) as f64 * 1.5,
        "brightest pixel at {d}"
    );
    // Power of the disc.
    let no_sun = SunSky {
        sun_radiance: Rgb::ZERO,
        ..ss
    };
    let sky_map = EnvMap::from_pixels(w, h, no_sun.pixels(w, h), 1.0).expect("map");
    let sun_map = EnvMap::from_pixels(w, h, ss.pixels(w, h), 1.0).expect("map");
    let power = |m: &EnvMap| -> f64 {
        // Luminance of ∫ L dω, midpoint rule on an 8 × 8 grid in each
        // eval cell (L bilinear there, so smooth; error ~1e-4 relative).
        let (cw, rows) = (m.width(), cell_rows(m.height()));
        let k = 8;
        let mut s = 0.0;
        for j in 0..rows * k {
            for i in 0..cw * k {
                let u = (i as f64 + 0.5) / (cw * k) as f64 + 0.5 / cw as f64;
                let v = (j as f64 + 0.5) / (rows * k) as f64;
                s += m.eval_uv([u, v]).luminance() * 2.0 * PI * PI * (PI * v).sin()
                    / (cw * k * rows * k) as f64;
            }
        }
        s
    };
    let got = power(&sun_map) - power(&sky_map);
    let want = ss.sun_radiance.luminance() * 2.0 * PI * (1.0 - ss.sun_half_angle.cos());
    println!(
        "sun power: {got:.4} from the map, {want:.4} analytic ({:+.2e})",
        got / want - 1.0
    );
    assert!((got / want - 1.0).abs() < 0.01, "sun power {got} vs {want}");
}

/// Every refusal names the file and says what to do.
#[test]
fn load_map_errors_name_the_file_and_the_fix() {
    let dir = tempfile::tempdir().expect("temp dir");
    let missing = dir.path().join("nowhere.exr");
    let text = dir.path().join("notes.exr");
    std::fs::write(&text, "this is not an image").expect("write");
    let empty = dir.path().join("empty.exr");
    std::fs::write(&empty, b"").expect("write");
    let grey = dir.path().join("grey.exr");
    let channels = exr::image::SpecificChannels::build()
        .with_channel("Y")
        .with_pixel_fn(|_| (0.5f32,));
    exr::image::write::WritableImage::write(&exr::image::Image::from_channels((4, 2), channels))
        .to_file(&grey)
        .expect("write Y-only EXR");
    let good = dir.path().join("good.exr");
    write_map(&good, 2, 3, &[Rgb::ONE; 6]).expect("write");
    let cases: [(&Path, f64, &[&str]); 6] = [
        (
            &missing,
            1.0,
            &["nowhere.exr", "no such file", "check the path"],
        ),
        (
            &text,
            1.0,
            &["notes.exr", "not an OpenEXR file", "convert it"],
        ),
        (&empty, 1.0, &["empty.exr", "empty (0 bytes)"]),
        (
            &grey,
            1.0,
            &[
                "grey.exr",
                "no layer with R, G and B",
                "it has: Y",
                "RGB or RGBA",
            ],
        ),
        (dir.path(), 1.0, &["is a directory"]),
        (&good, -1.0, &["good.exr", "scale = -1", "≥ 0"]),
    ];
    for (path, scale, words) in cases {
        let err = Environment::load_map(path, scale).expect_err("must fail");
        for w in words {
            assert!(err.contains(w), "message lacks `{w}`: {err}");
        }
    }
    assert!(EnvMap::from_pixels(0, 0, vec![], 1.0)
        .expect_err("zero size")
        .contains("0 × 0"));
    assert!(write_sun_sky_map(&good, 4, 1, &sun_sky()).is_err());
    let nan = EnvMap::from_pixels(2, 1, vec![Rgb::ONE, Rgb::splat(f64::NAN)], 1.0);
    assert!(nan.expect_err("NaN").contains("column 1, row 0"));
    // The good one loads, and remembers where from.
    let map = Environment::load_map(&good, 1.0).expect("good map");
    assert_eq!(map.source(), Some(good.as_path()));
}
