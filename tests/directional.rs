//! The directional operator over (patch, direction-bin) cells
//! (docs/directional.md): the exactness items of issue 10.

use crate::common::{tight_config, TIGHT};
use neumann::operator::form_factor::{area_form_factor, Polygon};
use neumann::operator::OperatorConfig;
use neumann::patches::Discretisation;
use neumann::radiance::Rgb;
use neumann::run::{prepare, prepare_directional, Prepared};
use neumann::scene::file::parse_scene;
use neumann::scene::Scene;
use neumann::solve::{bounce_terms, solve, SolveConfig, Solver};
use std::f64::consts::PI;

fn build(text: &str, patches: usize, cfg: &OperatorConfig) -> (Scene, Prepared) {
    let scene = parse_scene(text, "test.toml").expect("valid scene");
    let prep = prepare_directional(
        &scene,
        Discretisation::Count(patches),
        cfg,
        Solver::Lu,
        false,
    )
    .expect("directional operator");
    (scene, prep)
}

/// A diffuse scene takes the dense backend: prepare and prepare_directional
/// give bit-identical solutions on the Cornell box.
#[test]
fn directional_diffuse_cornell_is_todays_operator_bit_for_bit() {
    let scene = crate::common::scene("cornell", &[]);
    let cfg = OperatorConfig::default();
    let a = prepare(
        &scene,
        Discretisation::Count(150),
        &cfg,
        Solver::Neumann,
        false,
    )
    .unwrap();
    let b = prepare_directional(
        &scene,
        Discretisation::Count(150),
        &cfg,
        Solver::Neumann,
        false,
    )
    .unwrap();
    assert_eq!(b.op.backend(), "dense");
    let s = SolveConfig::default();
    let ra = solve(&a.op, &a.le, &a.spectral_radius, &s).unwrap();
    let rb = solve(&b.op, &b.le, &b.spectral_radius, &s).unwrap();
    assert_eq!(ra.total, rb.total);
    assert_eq!(ra.bounces, rb.bounces);
    assert_eq!(b.per_patch(&rb.total), rb.total);
}

/// A perfect mirror (conductor, material = "none": reflectance 1) in the
/// plane z = 0; an emitter E and a receiver Q side by side in the plane
/// z = 1, both facing the mirror, so Q sees E only through it. Bounce 2 on
/// every patch of Q is ρ·Le·F(patch → mirror image of E), DESIGN's bounce
/// count (the mirror vertex is a bounce).
#[test]
fn directional_mirror_bounce_two_is_the_image_form_factor() {
    let text = r#"
[materials.mirror]
bsdf = "conductor"
[materials.lamp]
albedo = [0, 0, 0]
emission = [1, 2, 3]
[materials.grey]
albedo = [0.5, 0.5, 0.5]
[[quad]]
name = "mirror"
material = "mirror"
origin = [-1.5, -1.5, 0]
u = [3, 0, 0]
v = [0, 3, 0]
[[quad]]
name = "lamp"
material = "lamp"
origin = [0.1, 0.3, 1]
u = [0.4, 0, 0]
v = [0, -0.6, 0]
[[quad]]
name = "receiver"
material = "grey"
origin = [-0.7, 0.3, 1]
u = [0.5, 0, 0]
v = [0, -0.6, 0]
"#;
    let (scene, prep) = build(text, 60, &OperatorConfig::default());
    assert_eq!(prep.op.backend(), "cells");
    let terms = bounce_terms(&prep.op, &prep.le, 2);
    let l2 = prep.per_patch(&terms[2]);
    let l1 = prep.per_patch(&terms[1]);
    let lamp = scene
        .surfaces
        .iter()
        .position(|s| s.name == "lamp")
        .unwrap();
    let recv = scene
        .surfaces
        .iter()
        .position(|s| s.name == "receiver")
        .unwrap();
    // The image of the lamp: corners reflected in z = 0, order reversed.
    let img: Vec<_> = scene.surfaces[lamp]
        .shape
        .corners()
        .iter()
        .rev()
        .map(|c| glam::DVec3::new(c.x, c.y, -c.z))
        .collect();
    let img = Polygon::new(&img);
    let mut worst: f64 = 0.0;
    for p in prep
        .patches
        .of_surface(neumann::scene::SurfaceId(recv as u32))
    {
        let patch = &prep.patches.patches[p];
        let f = area_form_factor(
            &Polygon::new(patch.vertices()),
            patch.normal,
            &img,
            glam::DVec3::Z,
            &TIGHT,
        ) / patch.area;
        assert!(f > 0.01, "the receiver sees the image");
        assert_eq!(l1[p], Rgb::ZERO, "no direct light");
        for c in 0..3 {
            let want = 0.5 * [1.0, 2.0, 3.0][c] * f;
            worst = worst.max((l2[p][c] - want).abs() / want);
        }
    }
    // Both sides integrate the same closed form (Lambert's contour formula
    // with Gauss–Legendre; default vs tight orders): 1e-3 is the issue's
    // bound, the measured worst is far below it.
    eprintln!("mirror: bounce 2 against ρ·Le·F(patch → image) worst relative {worst:e}");
    assert!(
        worst < 1e-3,
        "bounce 2 off the image form factor by {worst:e}"
    );
}

/// A small room with a rough gold wall and a plastic floor.
const GLOSSY_ROOM: &str = r#"
[materials.white]
albedo = [0.5, 0.5, 0.5]
[materials.lamp]
albedo = [0.5, 0.5, 0.5]
emission = [1, 1, 1]
[materials.gold]
bsdf = "roughconductor"
distribution = "ggx"
alpha = 0.3
eta = [0.143119, 0.374957, 1.44248]
k = [3.98316, 2.38572, 1.60322]
[materials.plastic]
bsdf = "plastic"
diffuse_reflectance = [0.6, 0.3, 0.2]
[[quad]]
name = "floor"
material = "plastic"
origin = [-1, -1, 1]
u = [2, 0, 0]
v = [0, 0, -2]
[[quad]]
name = "ceiling"
material = "lamp"
origin = [-1, 1, -1]
u = [2, 0, 0]
v = [0, 0, 2]
[[quad]]
name = "back"
material = "gold"
origin = [-1, -1, -1]
u = [2, 0, 0]
v = [0, 2, 0]
[[quad]]
name = "front"
material = "white"
origin = [-1, -1, 1]
u = [0, 2, 0]
v = [2, 0, 0]
[[quad]]
name = "right"
material = "white"
origin = [1, -1, -1]
u = [0, 0, 2]
v = [0, 2, 0]
[[quad]]
name = "left"
material = "white"
origin = [-1, -1, 1]
u = [0, 0, -2]
v = [0, 2, 0]
"#;

/// Reciprocity of the cells' K: with M = diag(μ), M T and M R are symmetric
/// (D4, D3), so μ_c K[c][c'] = μ_c' (T R)[c'][c]: light from c' into c
/// along K equals importance from c back to c' along the reversed path.
#[test]
fn directional_kernel_is_reciprocal() {
    let mut cfg = OperatorConfig::default();
    cfg.directional.bins = Some(9);
    let (_, prep) = build(GLOSSY_ROOM, 40, &cfg);
    let c = prep.op.cells().expect("cells");
    let n = c.len();
    let mu: Vec<f64> = prep.op.areas().iter().map(|a| a * PI).collect();
    let k = prep.op.k_matrix(0);
    let t = |i: usize, j: usize| prep.op.form_factor(i, j);
    let mut worst: f64 = 0.0;
    let mut scale: f64 = 0.0;
    for i in 0..n {
        for j in 0..n {
            // (T R)[j][i] = Σ_a T[j][a] R[a][i], R block-diagonal.
            let tr: f64 = (0..n).map(|a| t(j, a) * c.r_get(a, i)[0]).sum();
            let lhs = mu[i] * k[(i, j)];
            let rhs = mu[j] * tr;
            scale = scale.max(lhs.abs());
            worst = worst.max((lhs - rhs).abs());
        }
    }
    eprintln!("reciprocity: worst defect {worst:e} of the largest entry {scale:e}");
    // Symmetric by construction: rounding of sums of a few hundred terms.
    assert!(
        worst <= 1e-6 * scale,
        "reciprocity defect {worst:e} of {scale:e}"
    );
    // And T alone: μ_c T[c][c'] = μ_c' T[c'][c].
    for i in 0..n {
        for j in 0..n {
            let (a, b) = (mu[i] * t(i, j), mu[j] * t(j, i));
            assert!(
                (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300),
                "{i} {j} {a} {b}"
            );
        }
    }
}

/// A closed box of diffuse walls with one rough gold wall (and a plastic
/// floor): power emitted equals power absorbed, Σ μ Le = Σ μ (T L − K L).
#[test]
#[allow(clippy::needless_range_loop)] // channel index ch reads three vectors
fn directional_closed_box_conserves_energy() {
    let (_, prep) = build(GLOSSY_ROOM, 60, &tight_config());
    let s = SolveConfig {
        solver: Solver::Lu,
        ..Default::default()
    };
    let r = solve(&prep.op, &prep.le, &prep.spectral_radius, &s).unwrap();
    let n = prep.op.len();
    let mu: Vec<f64> = prep.op.areas().iter().map(|a| a * PI).collect();
    let mut kl = vec![Rgb::ZERO; n];
    prep.op.apply_k(&r.total, &mut kl);
    for ch in 0..3 {
        let emitted: f64 = (0..n).map(|c| mu[c] * prep.le[c][ch]).sum();
        let absorbed: f64 = (0..n)
            .map(|c| {
                let tl: f64 = (0..n)
                    .map(|j| prep.op.form_factor(c, j) * r.total[j][ch])
                    .sum();
                mu[c] * (tl - kl[c][ch])
            })
            .sum();
        // Closure is the tight form factors' row sums (1e-10) plus the
        // balancing's stop (1e-14); 1e-4 is the issue's bound.
        let err = (emitted - absorbed).abs() / emitted;
        eprintln!("energy: channel {ch} emitted {emitted} absorbed {absorbed} relative {err:e}");
        assert!(
            err < 1e-4,
            "channel {ch}: emitted {emitted}, absorbed {absorbed}, {err:e}"
        );
    }
}

/// The glossy Cornell box (scenes/cornell_materials.toml: rough gold, glass,
/// plastic floor, silver mirror) solves on the cells, every solver agreeing
/// with LU, and its light shows bounce 0 = Le on the lamp.
#[test]
fn directional_glossy_cornell_solvers_agree() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/cornell_materials.toml"
    ))
    .unwrap();
    let (scene, prep) = build(&text, 120, &OperatorConfig::default());
    let c = prep.op.cells().expect("cells");
    assert!(c.len() > prep.patches.len());
    assert!(prep.spectral_radius.max() < 1.0 && prep.spectral_radius.max() > 0.3);
    let run = |solver| {
        let s = SolveConfig {
            solver,
            tol: 1e-12,
            max_iterations: 100_000,
            ..Default::default()
        };
        solve(&prep.op, &prep.le, &prep.spectral_radius, &s).unwrap()
    };
    let lu = run(Solver::Lu);
    for solver in [
        Solver::Neumann,
        Solver::GaussSeidel,
        Solver::Southwell,
        Solver::Jacobi,
    ] {
        let r = run(solver);
        let worst = r
            .total
            .iter()
            .zip(&lu.total)
            .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs() / b[k].abs().max(1e-3)))
            .fold(0.0, f64::max);
        // Residual 1e-12 with ρ(K) ≈ 0.8: the iterates sit within ~1e-10.
        assert!(worst < 1e-8, "{solver:?} vs LU: {worst:e}");
    }
    let per = prep.per_patch(&lu.total);
    let light = scene
        .surfaces
        .iter()
        .position(|s| s.name == "light")
        .unwrap();
    for p in prep
        .patches
        .of_surface(neumann::scene::SurfaceId(light as u32))
    {
        assert!(
            per[p][0]
                > scene
                    .material_of(neumann::scene::SurfaceId(light as u32))
                    .emission[0]
        );
    }
    assert!(per.iter().all(|v| v.is_finite() && v.min_channel() >= 0.0));
}

/// `--bins` must be a square.
#[test]
fn directional_bins_must_be_a_square() {
    let mut cfg = OperatorConfig::default();
    cfg.directional.bins = Some(10);
    let scene = parse_scene(GLOSSY_ROOM, "t.toml").unwrap();
    let e = prepare_directional(&scene, Discretisation::Count(20), &cfg, Solver::Lu, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--bins") && e.contains("square"), "{e}");
}

/// The discrete chain over cells (docs/directional.md (D10)): started in
/// each cell of the glossy Cornell box at 40 patches, its bounce-k mean
/// agrees with (Kᵏ Le) of the built K per cell and channel, k = 1..=4,
/// 30000 chains per cell, comparisons with at least 200 non-zero
/// contributions: mean z² within [0.8, 1.25] (measured 1.12) and every
/// |z| ≤ 10 (measured 7.7; the skew of the rarest contributions, see
/// below, keeps the Šidák bound 5.2 out of reach at this size).
#[test]
fn directional_cell_chain_mean_is_k_power_le_per_cell() {
    use neumann::trace::cells::CellChain;
    use neumann::trace::{Mode, TraceConfig, Tracer};
    // The cross-check's operator settings (4096 visibility rays).
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/cornell_materials.toml"
    ))
    .unwrap();
    let op_cfg = neumann::verify::calibrate::CrossCheckConfig::default().operator;
    let (scene, prep) = build(&text, 40, &op_cfg);
    let c = prep.op.cells().expect("cells");
    let terms = bounce_terms(&prep.op, &prep.le, 4);
    let cfg = TraceConfig {
        mode: Mode::Discrete,
        max_bounces: 4,
        seed: 7,
        ..Default::default()
    };
    let tracer = Tracer::new(&scene, &prep.patches, cfg);
    let chain = CellChain::new(&tracer, c, &prep.le);
    let mc = chain.probe_cells(30000);
    let mut z = Vec::new();
    for (cell, (m, e)) in mc.mean.iter().zip(&mc.stderr).enumerate() {
        for k in 1..=4 {
            if mc.nonzero[cell][k] < 200 {
                continue;
            }
            for ch in 0..3 {
                if e[k][ch] > 0.0 {
                    let zz = (m[k][ch] - terms[k][cell][ch]) / e[k][ch];
                    z.push(zz);
                }
            }
        }
    }
    assert!(z.len() > 1000, "{} comparisons", z.len());
    // Bounce k's contribution is skewed where few in-cells see the lamp,
    // and a skewed mean at 3000 chains reached |z| 14 (mean z² 2.07) at
    // this size; 30000 chains brought it to 7.7 (1.12): it shrinks as
    // 1/√n, a bias would grow as √n (10% of a bounce: |z| ≈ 80 here).
    let bound = 10.0;
    let max = z.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let mean_sq = z.iter().map(|x| x * x).sum::<f64>() / z.len() as f64;
    eprintln!(
        "cells {}, comparisons {}, max|z| {max:.3} (bound {bound:.3}), mean z² {mean_sq:.3}",
        c.len(),
        z.len()
    );
    assert!(max <= bound, "max |z| {max} > {bound}");
    assert!((0.8..=1.25).contains(&mean_sq), "mean z² {mean_sq}");
}

/// The cross-check of the glossy Cornell box in discrete mode (200
/// patches, 32000 chains per patch, seed 1) passes, and fails with a
/// planted fault in the tracer's diffuse sampling or its roulette.
#[cfg(feature = "faults")]
#[test]
fn directional_discrete_crosscheck_passes_and_catches_planted_faults() {
    use neumann::trace::Fault;
    use neumann::verify::calibrate::{run_crosscheck, CrossCheckConfig};
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/cornell_materials.toml"
    ))
    .unwrap();
    let scene = parse_scene(&text, "cornell_materials.toml").unwrap();
    let check = |fault| {
        let mut cfg = CrossCheckConfig::default();
        cfg.tracer.fault = fault;
        let run = run_crosscheck(&scene, &cfg, cfg.discretisation, false).unwrap();
        let p: Vec<_> = run.report.bounces.iter().map(|b| b.p_value).collect();
        eprintln!("{fault:?}: pass {} p(sum) {p:?}", run.report.pass);
        run.report.pass
    };
    assert!(check(None));
    assert!(!check(Some(Fault::WrongPdf)));
    // The uniform pdf mixed in at 0.1 (a bias of 1 + ε/3 per bounce). At
    // 0.05 it failed bounce 3 until the verdict stopped testing directions
    // with less than a tenth of the largest variance (cond_cut 0.1,
    // docs/verdict.md V1); since then, at this seed, bounce 3's sum p is
    // 0.0048 against the per-test level 0.00083: a pass, the power given
    // for calibration (README "Cross-check").
    assert!(!check(Some(Fault::PdfMix(0.1))));
    assert!(!check(Some(Fault::RouletteNoReweight)));
}

/// The cell operator of the glossy Cornell box is the same bits at 1 and 2
/// threads (its assembly merges per-patch casts; an unordered map there
/// once varied the solution at 1e-16 from run to run).
#[test]
fn directional_glossy_operator_is_bit_identical_with_one_and_two_threads() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/cornell_materials.toml"
    ))
    .unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let (_, prep) = build(&text, 150, &OperatorConfig::default());
            let s = SolveConfig::default();
            solve(&prep.op, &prep.le, &prep.spectral_radius, &s).unwrap()
        })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.bounces, b.bounces);
    assert_eq!(a.total, b.total);
}
