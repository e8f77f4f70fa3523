//! Rung 1 (closed form): form factors through the public pipeline — built-in
//! scene → `discretise` → `assemble_transport` → T — against Howell's
//! catalogue, DESIGN (2). The refined meshes check that summing the
//! patch-to-patch factors recovers the whole-square value, which exercises
//! the adjacent-patch (shared edge) treatment of the quadrature.

use crate::common::{
    assemble, f_parallel_rectangles, f_perpendicular_rectangles, scene, F_CORNER, F_PLATES,
};
use neumann::operator::OperatorConfig;
use neumann::patches::Discretisation;
use neumann::scene::file::parse_scene;
use neumann::scene::SurfaceId;

/// The issue's stated accuracy of a form factor (relative).
const FF_TOL: f64 = 1e-4;

/// Σ_{i∈from, j∈to} Aᵢ Fᵢⱼ: the area-weighted factor between two surfaces.
fn surface_to_surface(a: &crate::common::Assembled, from: u32, to: u32) -> f64 {
    let (ri, rj) = (
        a.patches.of_surface(SurfaceId(from)),
        a.patches.of_surface(SurfaceId(to)),
    );
    let mut g = 0.0;
    for i in ri {
        for j in rj.clone() {
            g += a.patches.patches[i].area * a.t.get(i, j);
        }
    }
    g
}

#[test]
fn form_factor_closed_forms_reproduce_the_catalogue_values() {
    // The constants the tests use are the closed forms themselves: rounding
    // only (a dozen operations near 1, bound ~1e-15).
    assert_close!(f_parallel_rectangles(1.0, 1.0), F_PLATES, rel <= 1e-14);
    assert_close!(f_perpendicular_rectangles(1.0, 1.0), F_CORNER, rel <= 1e-14);
    // Reciprocity of the perpendicular formula: A₁F₁₂ = A₂F₂₁ with
    // W=2, H=1 (floor area 2, wall area 1); rounding only.
    assert_close!(
        2.0 * f_perpendicular_rectangles(2.0, 1.0),
        f_perpendicular_rectangles(1.0, 2.0),
        rel <= 1e-14
    );
}

#[test]
fn form_factor_plates_one_patch_matches_closed_form() {
    let a = assemble(
        scene("plates", &[]),
        Discretisation::Count(1),
        &OperatorConfig::default(),
    );
    assert_eq!(a.n(), 2, "one patch per square");
    // Tolerance: the issue's stated accuracy, 1e-4 relative.
    assert_close!(a.t.get(0, 1), F_PLATES, rel <= FF_TOL, "lower → upper");
    assert_close!(a.t.get(1, 0), F_PLATES, rel <= FF_TOL, "upper → lower");
    assert_eq!(a.t.get(0, 0), 0.0);
    assert_eq!(a.t.get(1, 1), 0.0);
}

#[test]
fn form_factor_corner_one_patch_matches_closed_form() {
    let a = assemble(
        scene("corner", &[]),
        Discretisation::Count(1),
        &OperatorConfig::default(),
    );
    assert_eq!(a.n(), 2, "one patch per square");
    // Tolerance: the issue's stated accuracy, 1e-4 relative; the shared edge
    // makes the integrand singular, which is what this checks.
    assert_close!(a.t.get(0, 1), F_CORNER, rel <= FF_TOL, "floor → wall");
    assert_close!(a.t.get(1, 0), F_CORNER, rel <= FF_TOL, "wall → floor");
}

/// Cuts both squares of a two-square built-in into cells×cells patches and
/// checks the area-weighted sum Σ AᵢFᵢⱼ over each square (area 1, so it is
/// F itself) against the 1-patch value and the closed form. Tolerance: the
/// issue's 1e-4 relative.
fn assert_refined_sums_match(name: &str, closed_form: f64) {
    let one = assemble(
        scene(name, &[]),
        Discretisation::Count(1),
        &OperatorConfig::default(),
    );
    let f1 = one.t.get(0, 1);
    for cells in [4usize, 8, 16] {
        let a = assemble(
            scene(name, &[]),
            Discretisation::Size(1.0 / cells as f64),
            &OperatorConfig::default(),
        );
        assert_eq!(a.n(), 2 * cells * cells);
        for (from, to) in [(0, 1), (1, 0)] {
            let g = surface_to_surface(&a, from, to);
            let what = format!("{name} {cells}×{cells}, surface {from} → {to}");
            assert_close!(g, f1, rel <= FF_TOL, "{what}");
            assert_close!(g, closed_form, rel <= FF_TOL, "{what}");
        }
    }
}

#[test]
fn form_factor_refined_plates_sum_to_the_one_patch_value() {
    assert_refined_sums_match("plates", F_PLATES);
}

#[test]
fn form_factor_refined_corner_sums_to_the_one_patch_value() {
    // The `cells` pairs along the shared edge are edge-adjacent, the others
    // vertex-adjacent or apart; their sum must still be F.
    assert_refined_sums_match("corner", F_CORNER);
}

#[test]
fn form_factor_patches_of_one_square_do_not_see_each_other() {
    // Coplanar patches exchange nothing (planar surfaces, DESIGN (2)).
    for name in ["plates", "corner"] {
        let a = assemble(
            scene(name, &[]),
            Discretisation::Size(0.25),
            &OperatorConfig::default(),
        );
        for s in 0..2 {
            let r = a.patches.of_surface(SurfaceId(s));
            for i in r.clone() {
                for j in r.clone() {
                    assert_eq!(a.t.get(i, j), 0.0, "{name}: F[{i},{j}] on one square");
                }
            }
        }
    }
}

#[test]
fn form_factor_non_square_rectangles_match_closed_form() {
    // A 2×1 pair of parallel rectangles at distance 1 and a 2-deep floor
    // with a 1-high wall on a common edge of length 1, from a scene file.
    let text = r#"
[materials.m]
[[quad]]
material = "m"
origin = [0, 0, 0]
u = [2, 0, 0]
v = [0, 1, 0]
[[quad]]
material = "m"
origin = [0, 0, 1]
u = [0, 1, 0]
v = [2, 0, 0]
[[quad]]
material = "m"
origin = [0, 0, 5]
u = [0, 1, 0]
v = [-2, 0, 0]
[[quad]]
material = "m"
origin = [0, 0, 5]
u = [0, 0, 1]
v = [0, 1, 0]
"#;
    // Quads 0–1: parallel 2×1 rectangles at distance 1, facing each other.
    // Quads 2–3, far above: a floor x ∈ [−2, 0] facing +z (y × −x = +z) and
    // a wall in the plane x = 0 facing −x (z × y = −x), sharing the edge
    // x = 0, z = 5 of length 1. Neither pair sees the other's front.
    let s = parse_scene(text, "rectangles.toml").expect("valid scene");
    s.validate(false).expect("valid scene");
    let a = assemble(s, Discretisation::Size(2.0), &OperatorConfig::default());
    assert_eq!(a.n(), 4, "one patch per rectangle");
    // Tolerance: the issue's 1e-4 relative.
    let f_par = f_parallel_rectangles(2.0, 1.0);
    assert_close!(a.t.get(0, 1), f_par, rel <= FF_TOL, "2×1 parallel");
    assert_close!(a.t.get(1, 0), f_par, rel <= FF_TOL, "2×1 parallel, reverse");
    let f_floor_wall = f_perpendicular_rectangles(2.0, 1.0);
    let f_wall_floor = f_perpendicular_rectangles(1.0, 2.0);
    assert_close!(a.t.get(2, 3), f_floor_wall, rel <= FF_TOL, "floor → wall");
    assert_close!(a.t.get(3, 2), f_wall_floor, rel <= FF_TOL, "wall → floor");
}
