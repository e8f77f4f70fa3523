//! Rung 4 (invariants): `TransportMatrix::validate` and reciprocity on every
//! built-in scene × every discretisation preset, the way obvhs loops over
//! its build presets, plus the edge cases: one patch, a patch
//! that sees nothing, ρ = 0 and ρ close to 1.

use crate::common::{assemble, scene, Assembled, RECIPROCITY_TOL, U};
use neumann::operator::OperatorConfig;
use neumann::patches::Discretisation;
use neumann::radiance::Rgb;
use neumann::scene::builtin::Builtin;
use neumann::scene::file::parse_scene;
use neumann::solve::{solve, SolveConfig};

/// The discretisation presets.
const DISCRETISATIONS: [Discretisation; 4] = [
    Discretisation::Count(1),
    Discretisation::Count(24),
    Discretisation::Count(200),
    Discretisation::Size(0.3),
];

/// Row-sum slack allowed by `validate`, on top of the sampling noise it
/// allows each row (5 σ of its sampled pairs' recorded noise). The scenes
/// without occluders have analytic factors: 1e-3 is the accuracy
/// `FormFactorConfig` documents (measured on 2026-12-12: rows ≤ 1 +
/// 2.3e-5); the Cornell box's rows carry the same quadrature error plus the
/// visibility estimate's noise, which `validate` takes from T itself (at
/// `Count(1)` a row's σ is ~0.6%, and a fixed 1e-2 failed 3 of 24 seeds).
const ROW_SUM_SLACK: f64 = 1e-3;

fn check_invariants(a: &Assembled, what: &str, slack: f64) {
    let areas = a.areas();
    // Tier-1 invariants: finite, ≥ 0, zero diagonal, rows ≤ 1 + slack,
    // reciprocity within the slack.
    if let Err(e) = a.t.validate(&areas, slack) {
        panic!("{what}: T is invalid: {e}");
    }
    // Reciprocity holds to rounding by construction (one Gᵢⱼ per pair).
    let r = a.t.reciprocity_error(&areas);
    assert!(
        r <= RECIPROCITY_TOL,
        "{what}: reciprocity error {r:e} > {RECIPROCITY_TOL:e} (4u float bound)"
    );
    // The patches tile the surfaces: Σ Aᵢ is the scene's area; rounding of
    // N additions, bound N·u relative.
    let total: f64 = areas.iter().sum();
    assert_close!(
        total,
        a.scene.total_area(),
        rel <= a.n() as f64 * U,
        "{what}: patch areas"
    );
}

#[test]
fn transport_validates_on_every_builtin_and_discretisation() {
    for b in [
        Builtin::Cornell,
        Builtin::Furnace,
        Builtin::Plates,
        Builtin::Corner,
    ] {
        // The sampled box at several seeds: its rows' noise differs by seed.
        let seeds = if b == Builtin::Cornell { 0..8 } else { 0..1 };
        for disc in DISCRETISATIONS {
            for seed in seeds.clone() {
                let cfg = OperatorConfig {
                    seed,
                    ..Default::default()
                };
                let a = assemble(scene(b.name(), &[]), disc, &cfg);
                check_invariants(
                    &a,
                    &format!("{} {disc:?} ({} patches), seed {seed}", b.name(), a.n()),
                    ROW_SUM_SLACK,
                );
            }
        }
    }
}

#[test]
fn transport_closed_furnace_rows_sum_to_one_at_default_settings() {
    // A closed scene: every row is 1 exactly in the continuum; tolerance
    // 1e-3 is the accuracy `FormFactorConfig` documents for the closed cube
    // "at any patch count" (measured on 2026-12-12: within 2.3e-5).
    for n in [6, 24, 54, 200, 600, 1000] {
        let a = assemble(
            scene("furnace", &[]),
            Discretisation::Count(n),
            &OperatorConfig::default(),
        );
        for (i, r) in a.t.row_sums().iter().enumerate() {
            assert_close!(*r, 1.0, abs <= 1e-3, "furnace {} patches, row {i}", a.n());
        }
    }
}

#[test]
fn transport_does_not_depend_on_albedo_or_emission() {
    // T is geometry and visibility only (DESIGN (3)); the furnace tests share
    // one T between albedos on this ground. Equality is exact: the same
    // floating-point operations run for the same geometry.
    let base = assemble(
        scene("furnace", &[]),
        Discretisation::Count(54),
        &OperatorConfig::default(),
    );
    for params in [
        [("albedo", "0"), ("emission", "1")],
        [("albedo", "0.99"), ("emission", "3")],
        [("albedo", "[0.9,0.5,0.2]"), ("emission", "0.5")],
    ] {
        let other = assemble(
            scene("furnace", &params),
            Discretisation::Count(54),
            &OperatorConfig::default(),
        );
        assert!(other.t == base.t, "furnace T changed with {params:?}");
    }
}

#[test]
fn transport_one_patch_scene_is_zero_and_solves_to_emission() {
    let text = r#"
[materials.lamp]
albedo = [0.7, 0.7, 0.7]
emission = [2, 3, 4]
[[quad]]
material = "lamp"
origin = [0, 0, 0]
u = [1, 0, 0]
v = [0, 1, 0]
"#;
    let s = parse_scene(text, "one.toml").expect("valid scene");
    s.validate(false).expect("valid scene");
    let a = assemble(s, Discretisation::Count(1), &OperatorConfig::default());
    assert_eq!(a.n(), 1);
    check_invariants(&a, "one patch", 1e-3);
    assert_eq!(a.t.get(0, 0), 0.0);
    let op = a.operator();
    let sr = op.spectral_radius(1e-9, 100);
    assert_eq!(sr.max(), 0.0, "K = 0 has ρ(K) = 0: {sr:?}");
    let r = solve(&op, &a.le(), &sr, &SolveConfig::default()).expect("solves");
    // Nothing is reflected: L = Le exactly, and L₁ = 0.
    assert_eq!(r.total, vec![Rgb::new(2.0, 3.0, 4.0)]);
    assert_eq!(r.bounces[1], vec![Rgb::ZERO]);
}

#[test]
fn transport_patches_that_see_nothing_have_zero_rows() {
    // Two coplanar squares side by side facing +z, below them a square
    // facing up at their backs, and below it one facing down, away from all:
    // no patch sees the front of another (one-sided surfaces, DESIGN "The
    // mathematics").
    let text = r#"
[materials.m]
emission = [1, 1, 1]
[[quad]]
material = "m"
origin = [0, 0, 0]
u = [1, 0, 0]
v = [0, 1, 0]
[[quad]]
material = "m"
origin = [1, 0, 0]
u = [1, 0, 0]
v = [0, 1, 0]
[[quad]]
material = "m"
origin = [0, 0, -1]
u = [1, 0, 0]
v = [0, 1, 0]
[[quad]]
material = "m"
origin = [0, 0, -2]
u = [0, 1, 0]
v = [1, 0, 0]
"#;
    let s = parse_scene(text, "blind.toml").expect("valid scene");
    s.validate(false).expect("valid scene");
    let a = assemble(s, Discretisation::Size(0.5), &OperatorConfig::default());
    check_invariants(&a, "blind patches", 1e-3);
    for (i, r) in a.t.row_sums().iter().enumerate() {
        assert_eq!(*r, 0.0, "patch {i} sees something");
    }
}

#[test]
fn transport_zero_albedo_reflects_nothing() {
    for name in ["plates", "corner", "furnace"] {
        let a = assemble(
            scene(name, &[("albedo", "0")]),
            Discretisation::Count(24),
            &OperatorConfig::default(),
        );
        check_invariants(&a, &format!("{name} ρ = 0"), 1e-3);
        let op = a.operator();
        let sr = op.spectral_radius(1e-9, 100);
        assert_eq!(sr.max(), 0.0, "{name}: K = 0 must have ρ(K) = 0: {sr:?}");
        let le = a.le();
        let r = solve(&op, &le, &sr, &SolveConfig::default()).expect("solves");
        assert_eq!(r.total, le, "{name}: L = Le when nothing reflects");
        for (k, b) in r.bounces.iter().enumerate().skip(1) {
            assert!(
                b.iter().flatten().all(|&x| x == 0.0),
                "{name}: bounce {k} is not zero"
            );
        }
    }
}

#[test]
fn transport_albedo_near_one_stays_convergent_and_bounded() {
    // ρ = 0.999 in the closed furnace: ρ(K) < 1, the series converges, and
    // since T ≥ 0 with row sums r ∈ [r_min, r_max], L = Σ ρᵏTᵏLe lies in
    // [1/(1 − ρ r_min), 1/(1 − ρ r_max)] exactly (Le = 1).
    let a = assemble(
        scene("furnace", &[("albedo", "0.999")]),
        Discretisation::Count(24),
        &OperatorConfig::default(),
    );
    check_invariants(&a, "furnace ρ = 0.999", 1e-3);
    let op = a.operator();
    let sr = op.spectral_radius(1e-9, 10_000);
    assert!(sr.max_upper() < 1.0, "ρ(K) bracket reaches 1: {sr:?}");
    let r = solve(&op, &a.le(), &sr, &SolveConfig::default()).expect("solves");
    assert!(
        r.converged,
        "not converged after {} iterations",
        r.iterations
    );
    let (lo, hi) = a.row_sum_range();
    let (l_lo, l_hi) = (1.0 / (1.0 - 0.999 * lo), 1.0 / (1.0 - 0.999 * hi));
    // Slack: Neumann stops at ‖L_n‖₂ ≤ 1e-10‖Le‖₂, so the truncated tail is
    // ≤ √N·1e-10·ρ/(1−ρ) ≈ 5e-7 absolute (5e-10 relative of L ≈ 1000); the
    // upper bound needs none (partial sums only undershoot).
    for (i, v) in r.total.iter().enumerate() {
        for &x in v {
            assert!(
                x >= l_lo * (1.0 - 1e-8) && x <= l_hi * (1.0 + 1e-12),
                "patch {i}: L = {x} outside [{l_lo}, {l_hi}]"
            );
        }
    }
}

#[test]
fn transport_validate_catches_planted_faults() {
    // The checks above have power: each planted fault is reported.
    let a = assemble(
        scene("furnace", &[]),
        Discretisation::Count(24),
        &OperatorConfig::default(),
    );
    let areas = a.areas();
    let n = a.n();
    assert!(a.t.validate(&areas, 1e-3).is_ok());
    // Over-counting by 0.2% (a 16×16 hemicube's 1.002, DESIGN "Known traps").
    let mut over = a.t.clone();
    over.scale(1.002);
    let e = over
        .validate(&areas, 1e-3)
        .expect_err("over-count accepted");
    assert!(e.contains("over-count"), "{e}");
    // One entry changed: reciprocity breaks (and nothing else).
    let entries = |f: &dyn Fn(usize, usize, f64) -> f64| {
        let data = (0..n * n).map(|k| f(k / n, k % n, a.t.get(k / n, k % n)));
        neumann::operator::TransportMatrix::from_row_major(n, data.collect())
    };
    let (i, j) = (0, n - 1);
    assert!(
        a.t.get(i, j) > 0.0,
        "patches on adjacent walls see each other"
    );
    let skew = entries(&|r, c, f| if (r, c) == (i, j) { f * 0.999 } else { f });
    let e = skew
        .validate(&areas, 1e-6)
        .expect_err("broken reciprocity accepted");
    assert!(e.contains("reciprocity"), "{e}");
    assert!(skew.reciprocity_error(&areas) > 9e-4);
    // A negative, a NaN, a self-factor.
    for (bad, what) in [(-1e-3, "negative"), (f64::NAN, "NaN"), (0.1, "diagonal")] {
        let (r0, c0) = if what == "diagonal" { (3, 3) } else { (i, j) };
        let m = entries(&|r, c, f| if (r, c) == (r0, c0) { bad } else { f });
        assert!(m.validate(&areas, 1e-3).is_err(), "{what} entry accepted");
    }
}

/// scenes/cornell.toml (the Mitsuba comparison's copy of the built-in) is
/// the built-in `cornell`: same surfaces with the same materials in the same order
/// (its boxes written as center/size/rotate_y_deg reproduce the built-in's
/// 7-digit matrices to 1e-6), same camera apart from the resolution.
#[test]
fn cornell_scene_file_is_the_builtin() {
    let path = format!("{}/scenes/cornell.toml", env!("CARGO_MANIFEST_DIR"));
    let file = neumann::scene::load_scene(&path, &[], false).unwrap();
    let builtin = Builtin::Cornell.build(&[]).unwrap();
    assert_eq!(file.materials.len(), builtin.materials.len());
    assert_eq!(file.surfaces.len(), builtin.surfaces.len());
    for (k, (a, b)) in file.surfaces.iter().zip(&builtin.surfaces).enumerate() {
        assert_eq!(a.name, b.name);
        // The file's materials are sorted by name, the built-in's are not.
        let (ma, mb) = (
            file.material_of(neumann::scene::SurfaceId(k as u32)),
            builtin.material_of(neumann::scene::SurfaceId(k as u32)),
        );
        assert_eq!(ma, mb, "{}", a.name);
        for (p, q) in a.shape.corners().iter().zip(b.shape.corners()) {
            assert!((*p - q).length() < 1e-6, "{}: {p} vs {q}", a.name);
        }
    }
    let (fc, bc) = (file.camera.unwrap(), builtin.camera.unwrap());
    assert_eq!(fc.resolution, [128, 128]);
    assert_eq!(
        (fc.eye, fc.look_at, fc.up, fc.fov_deg),
        (bc.eye, bc.look_at, bc.up, bc.fov_deg)
    );
}
