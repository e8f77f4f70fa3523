//! The main job on the glossy Cornell box (issue 10): the built-in
//! `cornell-glossy` is scenes/cornell_materials.toml, and the main job runs
//! it with small settings through the directional operator, writing the
//! same report page and files as on the Cornell box, with a passing
//! discrete cross-check over cells.

use neumann::main_job::{run_main_job, MainJobConfig};
use neumann::report::DecompositionConfig;
use neumann::scene::load_scene;
use neumann::solve::Solver;

#[test]
fn main_job_cornell_glossy_is_the_materials_scene_file() {
    let builtin = load_scene("cornell-glossy", &[], false).expect("built-in loads");
    let file = load_scene(
        concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell_materials.toml"),
        &[],
        false,
    )
    .expect("scene file loads");
    assert_eq!(builtin.source, "builtin:cornell-glossy");
    assert_eq!(
        neumann::scene::Scene {
            source: file.source.clone(),
            ..builtin
        },
        file,
        "the built-in differs from scenes/cornell_materials.toml"
    );
}

#[test]
fn main_job_runs_the_glossy_cornell_box() {
    // Small settings (about 10 s on 2 cores): 120 patches and M = 4 bins
    // for the decomposition, 60 patches × 8000 paths for the cross-check.
    // The reference is LU up to 300 unknowns, so the cells (> 300) take the
    // Gauss–Seidel branch the default glossy job takes.
    let mut cfg = MainJobConfig::for_scene("cornell-glossy");
    cfg.decomposition = DecompositionConfig {
        patches: 120,
        max_bounce: 6,
        resolution: 32,
        spp: 16,
        seed: 1,
        bins: Some(4),
    };
    cfg.camera_bounces = 3;
    cfg.crosscheck.patches = 60;
    cfg.crosscheck.samples = 8000;
    cfg.lu_max_unknowns = 300;
    let r = run_main_job(&cfg, false).expect("the glossy main job runs");
    let d = r.directional.as_ref().expect("the directional operator");
    assert!(d.cells > 300, "{} cells", d.cells);
    // M = 4 for gold and plastic, glass carries both hemispheres' bins in
    // its cells but records M.
    for m in ["gold", "glass", "plastic_floor"] {
        assert_eq!(d.bins.get(m), Some(&4), "{m}: {:?}", d.bins);
    }
    assert!(d.mirror_cells > 0);
    assert_eq!(r.lu.solver, Solver::GaussSeidel);
    // The reference's residual is at its 1e-12; Neumann's (1e-10) over
    // 1 − ρ(K) (ρ ≈ 0.8) bounds their difference by ~5e-10; 1e-8 leaves 20×.
    assert!(r.lu.converged);
    assert!(r.neumann_vs_lu < 1e-8, "{:e}", r.neumann_vs_lu);
    // Sₙ approaches L: the cumulative error falls bounce by bounce.
    for w in r.table.windows(2) {
        assert!(w[1].cumulative_error < w[0].cumulative_error, "{w:?}");
    }
    assert!(r.crosscheck.pass, "{:?}", r.crosscheck.outcome);

    let dir = tempfile::tempdir().expect("temp dir");
    r.write(dir.path()).expect("writes its files");
    let html = std::fs::read_to_string(dir.path().join("report.html")).expect("report.html");
    assert!(html.contains("glossy Cornell box"));
    assert!(
        html.contains("verdict PASS"),
        "cross-check verdict on the page"
    );
    assert!(html.contains("cannot show"), "what is not shown is stated");
    assert!(html.contains("Gauss–Seidel"), "the reference is named");
    assert!(html.matches("data:image/png;base64,").count() >= 2);
    let cc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("crosscheck.json")).unwrap())
            .unwrap();
    assert_eq!(cc["pass"], serde_json::Value::Bool(true));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run.json")).unwrap())
            .unwrap();
    let s = &run["summary"];
    assert_eq!(s["scene"], "builtin:cornell-glossy");
    assert_eq!(s["reference_solver"], "gauss-seidel");
    assert_eq!(s["directional"]["bins"]["gold"], 4);
    assert_eq!(run["operator_config"]["directional"]["bins"], 4);
    for f in [
        "bounce_3.exr",
        "total.exr",
        "contact_sheet.png",
        "convergence.png",
        "solve.json",
        "bounce_table.json",
    ] {
        assert!(dir.path().join(f).exists(), "{f}");
    }
}

#[test]
fn main_job_scene_and_out_options_are_checked_before_work() {
    use crate::common::{neumann_in, temp_dir};
    let dir = temp_dir();
    // An unknown scene: exit 2, the name and the built-ins in the message,
    // nothing written.
    let r = neumann_in(dir.path(), &["--scene", "nosuch.toml", "--out", "o"], &[]);
    r.expect_no_panic()
        .expect_code(2)
        .expect_stderr(&["nosuch.toml", "cornell-glossy"]);
    assert!(!dir.path().join("o").exists(), "output written");
    // The main job's options do not mix with a command.
    let r = neumann_in(dir.path(), &["--scene", "cornell", "solve", "cornell"], &[]);
    r.expect_no_panic()
        .expect_code(2)
        .expect_stderr(&["--scene"]);
}
