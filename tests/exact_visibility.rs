//! Exact visibility (src/operator/exact_visibility.rs): T without sampling
//! noise. Determinism across seeds, closed forms with an occluding wall, and
//! agreement with the sampled visibility at many rays within that
//! reference's own noise.

use crate::common::{assemble, f_parallel_rectangles, scene, RECIPROCITY_TOL};
use glam::DVec3;
use neumann::operator::transport::assemble_transport;
use neumann::operator::{Operator, OperatorConfig};
use neumann::patches::{discretise, Discretisation};
use neumann::radiance::Rgb;
use neumann::scene::{builtin, MaterialId, Scene, Shape, Surface};

fn cornell_config(seed: u64, exact: bool, rays: usize) -> OperatorConfig {
    let mut cfg = OperatorConfig {
        seed,
        ..Default::default()
    };
    cfg.visibility.rays = rays;
    cfg.visibility.exact_max_occluders = if exact { 16 } else { 0 };
    cfg
}

#[test]
fn exact_cornell_transport_does_not_depend_on_the_seed() {
    let s = scene("cornell", &[]);
    let patches = discretise(&s, Discretisation::Count(200)).unwrap();
    let (t1, st1) = assemble_transport(&s, &patches, &cornell_config(1, true, 64), false);
    let (t2, st2) = assemble_transport(&s, &patches, &cornell_config(2, true, 64), false);
    assert_eq!(st1.pairs_sampled, 0, "{st1:?}");
    assert!(st1.pairs_exact > 1000, "{st1:?}");
    assert_eq!(st1.segments, 0);
    assert_eq!(st1.pairs_exact, st2.pairs_exact);
    assert!(t1 == t2, "two seeds gave different exact T");
    let areas: Vec<f64> = patches.patches.iter().map(|p| p.area).collect();
    assert!(t1.reciprocity_error(&areas) <= RECIPROCITY_TOL);
    t1.validate(&areas, 1e-3).unwrap();
}

/// The plates (unit squares at distance 1, lower at z = 0 facing up, upper
/// at z = 1 facing down, one patch each) with a wall in the plane x = a
/// reaching through both plates' planes: a point of the lower plate sees
/// exactly the part of the upper one on its own side of the wall, so
/// G = a·F(a×1) + (1 − a)·F((1 − a)×1) with Howell's C-11 for the halves.
fn plates_with_wall(a: f64) -> Scene {
    let mut s = builtin::plates([0.5; 3], [1.0; 3]);
    s.surfaces.push(Surface {
        name: "wall".into(),
        shape: Shape::Quad {
            origin: DVec3::new(a, -1.0, -0.5),
            u: DVec3::Y * 3.0,
            v: DVec3::Z * 2.0,
        },
        material: MaterialId(1),
    });
    s
}

#[test]
fn a_wall_through_both_plates_splits_the_factor_exactly() {
    for a in [0.5, 0.3] {
        let s = plates_with_wall(a);
        let mut cfg = OperatorConfig::default();
        cfg.visibility.exact_max_occluders = 16;
        let asm = assemble(s, Discretisation::Size(1.0), &cfg);
        let (lo, hi) = (0, 1);
        assert_eq!(asm.patches.patches[lo].surface.0, 0);
        assert_eq!(asm.patches.patches[hi].surface.0, 1);
        let f = asm.t.get(lo, hi);
        let exact =
            a * f_parallel_rectangles(a, 1.0) + (1.0 - a) * f_parallel_rectangles(1.0 - a, 1.0);
        let unoccluded = f_parallel_rectangles(1.0, 1.0);
        assert!(
            (f - exact).abs() < 1e-6 * unoccluded,
            "wall at x = {a}: F = {f}, closed form {exact}, error {:e}",
            (f - exact).abs() / unoccluded
        );
    }
}

#[test]
fn exact_cornell_agrees_with_sampled_visibility_within_its_noise() {
    // Bounce 1 (ρ Σⱼ Fᵢⱼ Leⱼ) and row sums of the exact T against the mean
    // of SEEDS sampled assemblies; the noise of that mean is estimated from
    // the seeds' spread. Summed over patches, the squared differences must
    // be of the size of the squared noise (ratio ≈ 1 when unbiased, ≫ 1
    // for a bias beyond the noise; a ratio of sums over 100+ patches
    // scatters by a few tens of percent).
    const SEEDS: u64 = 4;
    const RAYS: usize = 4096;
    let s = scene("cornell", &[]);
    let patches = discretise(&s, Discretisation::Count(200)).unwrap();
    let le: Vec<Rgb> = patches.patches.iter().map(|p| p.emission).collect();
    let measures = |cfg: &OperatorConfig| {
        let (t, st) = assemble_transport(&s, &patches, cfg, false);
        let op = Operator::new(t, &patches);
        let mut l1 = vec![Rgb::ZERO; op.len()];
        op.apply_k(&le, &mut l1);
        let mut v: Vec<f64> = l1.iter().map(|x| x[0]).collect();
        v.extend(op.row_sums());
        (v, st)
    };
    let (exact, st) = measures(&cornell_config(1, true, RAYS));
    assert_eq!(st.pairs_sampled, 0);
    let runs: Vec<Vec<f64>> = (0..SEEDS)
        .map(|seed| {
            let (v, st) = measures(&cornell_config(100 + seed, false, RAYS));
            assert_eq!(st.pairs_exact, 0);
            v
        })
        .collect();
    let n = patches.len();
    for (what, range) in [("bounce 1", 0..n), ("row sums", n..2 * n)] {
        let (mut num, mut den, mut worst) = (0.0, 0.0, 0.0f64);
        for k in range {
            let mean = runs.iter().map(|r| r[k]).sum::<f64>() / SEEDS as f64;
            let var = runs.iter().map(|r| (r[k] - mean).powi(2)).sum::<f64>()
                / (SEEDS - 1) as f64
                / SEEDS as f64;
            num += (exact[k] - mean).powi(2);
            den += var;
            worst = worst.max((exact[k] - mean).abs());
        }
        let ratio = num / den.max(1e-300);
        eprintln!("{what}: Σ(exact − mean)² / Σ var(mean) = {ratio:.3}, max |diff| {worst:.3e}");
        assert!(
            ratio < 2.5,
            "{what}: exact and sampled differ by {ratio:.2}× their noise (max {worst:e})"
        );
    }
}
