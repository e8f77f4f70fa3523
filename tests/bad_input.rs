//! Every bad input through the binary: exit status 2, a message naming the
//! file, the field and the fix, and no panic (DESIGN "Conventions": errors
//! are values; CONTRACT.md "Commands": 2 on bad input).

use crate::common::{neumann_in, temp_dir, Run};

/// A valid scene file; each case edits one thing.
const GOOD: &str = r#"[materials.white]
albedo = [0.8, 0.8, 0.8]
[materials.lamp]
emission = [1, 1, 1]
[[quad]]
material = "white"
origin = [-1.0, -1.0, 1.0]
u = [2.0, 0.0, 0.0]
v = [0.0, 0.0, -2.0]
name = "floor"
[[triangle]]
material = "lamp"
vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
"#;

/// Writes `text` as `scene.toml` in a fresh directory and solves it.
fn solve_file(text: &str, extra: &[&str]) -> Run {
    let dir = temp_dir();
    std::fs::write(dir.path().join("scene.toml"), text).expect("write the scene");
    let mut args = vec!["solve", "scene.toml", "--patches", "20"];
    args.extend_from_slice(extra);
    neumann_in(dir.path(), &args, &[])
}

/// `GOOD` with `from` replaced by `to` (which must occur).
fn edit(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "{from:?} is not in the scene");
    GOOD.replacen(from, to, 1)
}

/// Exit 2, no panic, nothing on stdout, and stderr holds every needle.
fn expect_bad_input(r: &Run, needles: &[&str]) {
    r.expect_no_panic().expect_code(2).expect_stderr(needles);
    assert!(
        r.stdout.trim().is_empty(),
        "bad input printed a result: {}",
        r.stdout
    );
}

#[test]
fn bad_input_good_scene_file_solves() {
    // The baseline every case below edits must itself be accepted.
    solve_file(GOOD, &[]).expect_no_panic().expect_code(0);
}

#[test]
fn bad_input_toml_syntax_error_names_line_and_column() {
    let r = solve_file(
        &edit("albedo = [0.8, 0.8, 0.8]", "albedo = [0.8, 0.8 0.8]"),
        &[],
    );
    expect_bad_input(&r, &["scene.toml", "syntax", "line 2", "column"]);
    let r = solve_file("[[quad]]\nmaterial = \"white\"\norigin = [1, 2,\n", &[]);
    expect_bad_input(&r, &["scene.toml", "syntax", "line 3", "column"]);
}

#[test]
fn bad_input_unknown_key_suggests_the_nearest() {
    let r = solve_file(&edit("origin =", "orign ="), &[]);
    expect_bad_input(
        &r,
        &[
            "scene.toml",
            "quad[0].orign",
            "did you mean `origin`",
            "valid keys",
        ],
    );
    let r = solve_file(
        &edit(
            "[materials.lamp]\n",
            "[materials.lamp]\nemision = [1, 1, 1]\n",
        ),
        &[],
    );
    expect_bad_input(&r, &["materials.lamp.emision", "did you mean `emission`"]);
}

#[test]
fn bad_input_unknown_material_lists_defined_ones() {
    let r = solve_file(&edit("material = \"lamp\"", "material = \"lmap\""), &[]);
    expect_bad_input(
        &r,
        &[
            "scene.toml",
            "triangle[0].material",
            "`lmap`",
            "did you mean `lamp`",
            "defined materials",
            "white",
        ],
    );
    let r = solve_file(&edit("material = \"white\"", "material = \"steel\""), &[]);
    expect_bad_input(&r, &["quad[0].material", "`steel`", "lamp, white"]);
}

#[test]
fn bad_input_albedo_outside_unit_interval() {
    for bad in ["1.5", "-0.1"] {
        let r = solve_file(
            &edit(
                "albedo = [0.8, 0.8, 0.8]",
                &format!("albedo = [0.8, {bad}, 0.8]"),
            ),
            &[],
        );
        expect_bad_input(&r, &["scene.toml", "materials.white.albedo", bad, "[0, 1]"]);
    }
    // Above 1 the message names the flag that allows it.
    let r = solve_file(
        &edit("albedo = [0.8, 0.8, 0.8]", "albedo = [0.8, 1.5, 0.8]"),
        &[],
    );
    expect_bad_input(&r, &["--allow-nonphysical"]);
}

#[test]
fn bad_input_non_finite_coordinate() {
    // TOML has nan and inf literals; they must not reach the geometry.
    for (from, to, field) in [
        ("origin = [-1.0,", "origin = [nan,", "quad[0].origin[0]"),
        ("u = [2.0, 0.0, 0.0]", "u = [2.0, inf, 0.0]", "quad[0].u[1]"),
        (
            "v = [0.0, 0.0, -2.0]",
            "v = [0.0, 0.0, -inf]",
            "quad[0].v[2]",
        ),
        (
            "[1, 0, 0], [0, 1, 0]]",
            "[1, 0, 0], [0, nan, 0]]",
            "triangle[0].vertices[2][1]",
        ),
    ] {
        let r = solve_file(&edit(from, to), &[]);
        expect_bad_input(&r, &["scene.toml", field, "finite"]);
    }
}

#[test]
fn bad_input_zero_area_quad() {
    for (from, to) in [
        ("v = [0.0, 0.0, -2.0]", "v = [4.0, 0.0, 0.0]"),
        ("u = [2.0, 0.0, 0.0]", "u = [0.0, 0.0, 0.0]"),
    ] {
        let r = solve_file(&edit(from, to), &[]);
        expect_bad_input(&r, &["scene.toml", "quad[0]", "zero-area", "not parallel"]);
    }
}

#[test]
fn bad_input_degenerate_triangle() {
    for to in [
        "[[0, 0, 0], [1, 0, 0], [2, 0, 0]]",
        "[[0, 0, 0], [0, 0, 0], [0, 1, 0]]",
    ] {
        let r = solve_file(&edit("[[0, 0, 0], [1, 0, 0], [0, 1, 0]]", to), &[]);
        expect_bad_input(
            &r,
            &[
                "scene.toml",
                "triangle[0]",
                "degenerate triangle",
                "collinear",
            ],
        );
    }
}

#[test]
fn bad_input_wrong_types_and_missing_fields() {
    for (from, to, needles) in [
        (
            "origin = [-1.0, -1.0, 1.0]",
            "origin = \"here\"",
            ["quad[0].origin", "three numbers"],
        ),
        (
            "origin = [-1.0, -1.0, 1.0]",
            "origin = [-1.0, 1.0]",
            ["quad[0].origin", "three numbers"],
        ),
        (
            "origin = [-1.0, -1.0, 1.0]\n",
            "",
            ["quad[0].origin", "missing"],
        ),
        (
            "material = \"white\"\n",
            "",
            ["quad[0].material", "missing"],
        ),
        (
            "vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]",
            "vertices = [[0, 0, 0], [1, 0, 0]]",
            ["triangle[0].vertices", "three points"],
        ),
    ] {
        let r = solve_file(&edit(from, to), &[]);
        let mut all = vec!["scene.toml"];
        all.extend(needles);
        expect_bad_input(&r, &all);
    }
}

#[test]
fn bad_input_bad_box_and_camera() {
    let r = solve_file(
        &format!("{GOOD}[[box]]\nmaterial = \"white\"\nsize = [1, 0, 1]\n"),
        &[],
    );
    expect_bad_input(&r, &["scene.toml", "box[0].size", "positive"]);
    let r = solve_file(&format!("{GOOD}[camera]\nfov_deg = 200\n"), &[]);
    expect_bad_input(&r, &["scene.toml", "camera.fov_deg", "(0, 180)"]);
    let r = solve_file(
        &format!("{GOOD}[camera]\neye = [0, 0, 1]\nlook_at = [0, 0, 1]\n"),
        &[],
    );
    expect_bad_input(&r, &["scene.toml", "camera"]);
    let r = solve_file(&format!("{GOOD}[camera]\nresolution = [0, 64]\n"), &[]);
    expect_bad_input(&r, &["scene.toml", "camera.resolution"]);
}

#[test]
fn bad_input_empty_scene_file() {
    let r = solve_file("", &[]);
    expect_bad_input(&r, &["scene.toml", "no surfaces", "[[quad]]"]);
}

#[test]
fn bad_input_missing_file_names_it_and_the_builtins() {
    let dir = temp_dir();
    let r = neumann_in(dir.path(), &["solve", "no_such_scene.toml"], &[]);
    expect_bad_input(
        &r,
        &[
            "no_such_scene.toml",
            "cannot read",
            "cornell, furnace, plates, corner",
        ],
    );
    // A misspelt built-in is a missing file that lists the real names.
    let r = neumann_in(dir.path(), &["solve", "cornel"], &[]);
    expect_bad_input(&r, &["cornel", "cornell, furnace, plates, corner"]);
}

#[test]
fn bad_input_unknown_builtin_parameter() {
    let dir = temp_dir();
    let r = neumann_in(dir.path(), &["solve", "furnace", "--set", "albedox=1"], &[]);
    expect_bad_input(
        &r,
        &[
            "builtin:furnace",
            "albedox",
            "unknown parameter",
            "albedo, emission",
        ],
    );
    let r = neumann_in(
        dir.path(),
        &["solve", "cornell", "--set", "albedo=0.5"],
        &[],
    );
    expect_bad_input(&r, &["builtin:cornell", "albedo", "no parameters"]);
    let r = neumann_in(
        dir.path(),
        &["solve", "furnace", "--set", "albedo=abc"],
        &[],
    );
    expect_bad_input(&r, &["albedo", "`abc`", "albedo=0.9"]);
    let r = neumann_in(dir.path(), &["solve", "furnace", "--set", "albedo"], &[]);
    expect_bad_input(&r, &["--set", "key=value"]);
}

#[test]
fn bad_input_set_on_a_scene_file() {
    let r = solve_file(GOOD, &["--set", "albedo=0.5"]);
    expect_bad_input(&r, &["--set", "scene.toml", "built-in"]);
}

#[test]
fn bad_input_unknown_solver_lists_the_solvers() {
    let dir = temp_dir();
    let r = neumann_in(dir.path(), &["solve", "furnace", "--solver", "gauss"], &[]);
    expect_bad_input(
        &r,
        &[
            "--solver",
            "`gauss`",
            "neumann, jacobi, gauss-seidel, southwell, lu",
        ],
    );
}

#[test]
fn bad_input_numeric_options_out_of_range() {
    let dir = temp_dir();
    for (args, needles) in [
        (vec!["--patches", "0"], vec!["--patches", "at least 1"]),
        (vec!["--patch-size=-1"], vec!["--patch-size", "positive"]),
        (
            vec!["--patch-size", "nan"],
            vec!["--patch-size", "positive"],
        ),
        (vec!["--tol", "0"], vec!["--tol", "positive"]),
        (
            vec!["--visibility-rays", "0"],
            vec!["--visibility-rays", "at least 1"],
        ),
    ] {
        let mut all = vec!["solve", "furnace"];
        all.extend(&args);
        let r = neumann_in(dir.path(), &all, &[]);
        expect_bad_input(&r, &needles);
    }
    let r = neumann_in(
        dir.path(),
        &["operator", "furnace", "--patches", "0", "--out", "o"],
        &[],
    );
    expect_bad_input(&r, &["--patches", "at least 1"]);
}

#[test]
fn bad_input_command_line_usage_errors_exit_2() {
    // clap's own errors: unknown flag, missing scene, non-numeric count.
    let dir = temp_dir();
    for args in [
        vec!["solve", "furnace", "--bogus"],
        vec!["solve"],
        vec!["solve", "furnace", "--patches", "many"],
        vec!["frobnicate"],
    ] {
        let r = neumann_in(dir.path(), &args, &[]);
        r.expect_no_panic().expect_code(2).expect_stderr(&["error"]);
    }
}

/// Flags that used to be clamped silently are refused, naming the flag,
/// before any work (exit 2); a `--bounces` beyond what the series needs is
/// said, not hidden.
#[test]
fn bad_input_clamps_are_refusals_or_notes() {
    let dir = crate::common::temp_dir();
    let out = dir.path().join("r");
    let out = out.to_str().unwrap();
    for (flag, value) in [
        ("--light-samples", "0"),
        ("--max-depth", "0"),
        ("--max-bounces", "100000"),
    ] {
        let r = neumann_in(
            dir.path(),
            &["render", "cornell", "--spp", "1", flag, value, "--out", out],
            &[],
        );
        expect_bad_input(&r, &[flag]);
        assert!(
            !std::path::Path::new(out).exists(),
            "{flag}: refused after writing output"
        );
    }
    let r = neumann_in(
        dir.path(),
        &[
            "solve",
            "furnace",
            "--patches",
            "6",
            "--max-iterations",
            "0",
        ],
        &[],
    );
    expect_bad_input(&r, &["--max-iterations"]);
    let r = neumann_in(
        dir.path(),
        &["solve", "furnace", "--patches", "6", "--bounces", "100000"],
        &[],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(
        r.stderr.contains("--bounces 100000") && r.stderr.contains("terms"),
        "{}",
        r.stderr
    );
}
