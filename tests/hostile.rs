//! Hostile input, faults and huge requests (issue 15), one test per row of
//! its table, through the binary: values beyond the ranges the arithmetic
//! can carry, output paths that are special files, links or folders,
//! failed and interrupted writes, stale output sets, requests too large for
//! memory, coincident surfaces, and the messages a user is given.

use crate::common::{neumann_in, read_json, temp_dir, Run};
use std::path::Path;
use std::time::Duration;

/// A refusal comes before any work; a run that gets that far takes much
/// longer (hangs, gigabytes). Generous: the machine is shared (empirical,
/// refusals measured at < 0.1 s on 2026-12-16).
const QUICK: Duration = Duration::from_secs(10);

/// Two facing unit plates at distance 1, a lamp below (front +y), a white
/// one above (front −y).
const PLATES: &str = r#"[materials.white]
albedo = [0.5, 0.5, 0.5]
[materials.lamp]
albedo = [0, 0, 0]
emission = [1, 1, 1]
[[quad]]
material = "lamp"
origin = [0, 0, 0]
u = [0, 0, 1]
v = [1, 0, 0]
name = "lamp"
[[quad]]
material = "white"
origin = [0, 1, 0]
u = [1, 0, 0]
v = [0, 0, 1]
name = "top"
"#;

const CAMERA: &str =
    "[camera]\neye = [0.5, 0.5, 3]\nlook_at = [0.5, 0.5, 0]\nresolution = [8, 8]\n";

fn edit(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "{from:?} not in the scene");
    text.replacen(from, to, 1)
}

/// Writes `scene.toml` with `text` in `dir` and runs `args` there (the
/// scene path is `scene.toml`).
fn run_scene(dir: &Path, text: &str, args: &[&str]) -> Run {
    std::fs::write(dir.join("scene.toml"), text).expect("write the scene");
    neumann_in(dir, args, &[])
}

/// Exit 2 quickly, no panic, every needle on stderr, nothing on stdout
/// (no work was done and no result printed).
fn expect_refused(r: &Run, needles: &[&str]) {
    r.expect_no_panic().expect_code(2).expect_stderr(needles);
    assert!(r.stdout.trim().is_empty(), "work was done: {}", r.stdout);
    assert!(r.elapsed < QUICK, "the refusal took {:?}", r.elapsed);
}

/// Entries of `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("list the folder")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

// See: issue 15 ("overflowing coordinates": y = 1e308 hung solve and operator)
#[test]
fn r15_overflowing_coordinates_are_refused_naming_the_field() {
    let dir = temp_dir();
    for (from, to, field) in [
        (
            "origin = [0, 1, 0]",
            "origin = [0, 1e308, 0]",
            "quad[1].origin[1]",
        ),
        (
            "origin = [0, 1, 0]",
            "origin = [0, 2e15, 0]",
            "quad[1].origin[1]",
        ),
        // Was "a zero-area quad" (u × v overflowed).
        ("u = [0, 0, 1]", "u = [1e308, 0, 0]", "quad[0].u[0]"),
    ] {
        for command in ["solve", "operator"] {
            let r = run_scene(
                dir.path(),
                &edit(PLATES, from, to),
                &[command, "scene.toml", "--patches", "8", "--out", "o"],
            );
            expect_refused(&r, &["scene.toml", field, "1e15", "rescale"]);
            assert!(!r.stderr.contains("zero-area"), "{}", r.stderr);
        }
    }
    // A box whose corners leave the range although its centre is inside.
    let r = run_scene(
        dir.path(),
        &format!(
            "{PLATES}[[box]]\nmaterial = \"white\"\ncenter = [9e14, 0, 0]\nsize = [4e14, 1, 1]\n"
        ),
        &["solve", "scene.toml"],
    );
    expect_refused(&r, &["box[0]", "1e15"]);
    // The camera too.
    let r = run_scene(
        dir.path(),
        &format!("{PLATES}[camera]\neye = [0, 0, -1e300]\n"),
        &["solve", "scene.toml"],
    );
    expect_refused(&r, &["camera.eye[2]", "1e15"]);
}

/// Within the range, far from the origin, results are finite numbers.
#[test]
fn r15_coordinates_near_the_bound_solve_to_finite_values() {
    let dir = temp_dir();
    let far = PLATES
        .replace("origin = [0, 0, 0]", "origin = [1e14, 0, 0]")
        .replace("origin = [0, 1, 0]", "origin = [1e14, 1, 0]");
    let r = run_scene(
        dir.path(),
        &far,
        &["solve", "scene.toml", "--patches", "2", "--json", "s.json"],
    );
    r.expect_no_panic().expect_code(0);
    let j = read_json(&dir.path().join("s.json"));
    let total = j["total"].as_array().expect("total");
    assert_eq!(total.len(), 2, "one patch per plate: {j}");
    // The lamp (albedo 0) stays at Le = 1; the top plate gets ρ·F·Le with
    // F = 0.19982 (common::F_PLATES): 0.0999. At 1e14 a coordinate's f64
    // ulp is 0.016, so the quadrature points are that coarse: 10% slack.
    // A null would be NaN or inf.
    let value = |p: usize, c: usize| total[p][c].as_f64().expect("a number, not null");
    for c in 0..3 {
        assert_eq!(value(0, c), 1.0, "{j}");
        let expected = 0.5 * crate::common::F_PLATES;
        assert!((value(1, c) - expected).abs() <= 0.1 * expected, "{j}");
    }
    assert!(j["residual_history"]
        .as_array()
        .expect("residuals")
        .iter()
        .all(|r| r.as_f64().is_some()));
}

// See: issue 15 ("overflowing emission": null residuals, NaN pixels)
#[test]
fn r15_overflowing_emission_is_refused_naming_the_field() {
    let dir = temp_dir();
    for e in ["1e308", "1e39", "2e20"] {
        let text = edit(
            PLATES,
            "emission = [1, 1, 1]",
            &format!("emission = [1, {e}, 1]"),
        );
        let text = format!("{text}{CAMERA}");
        for args in [
            vec!["solve", "scene.toml", "--json", "s.json"],
            vec!["render", "scene.toml", "--spp", "1", "--out", "r"],
        ] {
            let r = run_scene(dir.path(), &text, &args);
            expect_refused(&r, &["materials.lamp.emission[1]", "1e20"]);
        }
    }
    let r = run_scene(
        dir.path(),
        &format!("{PLATES}[[point_light]]\nposition = [0.5, 0.5, 0.5]\nintensity = [1e30, 0, 0]\n"),
        &["solve", "scene.toml"],
    );
    expect_refused(&r, &["point_light[0].intensity[0]", "1e20"]);
    // A built-in's parameter goes through the same bound.
    let r = neumann_in(
        dir.path(),
        &["solve", "furnace", "--set", "emission=1e308"],
        &[],
    );
    expect_refused(&r, &["builtin:furnace", "emission", "1e20"]);
    assert!(
        listing(dir.path()) == ["scene.toml"],
        "{:?}",
        listing(dir.path())
    );
}

/// The last guard: a non-finite value about to be written is an error with
/// exit status 1 (a check failed), naming the file and the value.
#[test]
fn r15_non_finite_results_are_not_written() {
    use neumann::camera::Image;
    use neumann::output::{write_exr, ExrMeta, EXR_UNITS_TRACED};
    let dir = temp_dir();
    let mut img = Image::new(4, 3);
    img.data[4 * 2 + 1] = [0.0, f32::NAN, 0.0];
    let meta = ExrMeta {
        bounce: "2".into(),
        spp: Some(1),
        seed: 1,
        scene: "test".into(),
        units: EXR_UNITS_TRACED.into(),
        mode: "continuous".into(),
        max_bounces: 2,
        extra: Default::default(),
    };
    let path = dir.path().join("bounce_2.exr");
    let e = write_exr(&path, &img, &meta).expect_err("a NaN pixel is refused");
    assert_eq!(e.exit_code(), 1);
    let msg = e.to_string();
    assert!(
        msg.contains("bounce_2.exr") && msg.contains("pixel (1, 2)"),
        "{msg}"
    );
    assert!(listing(dir.path()).is_empty(), "{:?}", listing(dir.path()));
}

// See: issue 15 ("special files": the rename replaced a device, a symlink
// and a FIFO with regular files)
#[test]
fn r15_special_files_are_refused_and_links_written_through() {
    use std::os::unix::fs::FileTypeExt;
    let dir = temp_dir();
    let d = dir.path();
    // A character device: refused before the work, left as it is.
    let r = neumann_in(
        d,
        &["solve", "furnace", "--patches", "6", "--json", "/dev/null"],
        &[],
    );
    expect_refused(&r, &["--json", "/dev/null", "a device", "`-`"]);
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());
    // A FIFO.
    let fifo = d.join("pipe");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if made.map(|s| s.success()).unwrap_or(false) {
        let r = neumann_in(
            d,
            &["solve", "furnace", "--patches", "6", "--json", "pipe"],
            &[],
        );
        expect_refused(&r, &["--json", "FIFO"]);
        assert!(std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo());
        std::fs::remove_file(&fifo).unwrap();
    }
    // A symbolic link: its target gets the JSON, the link stays a link.
    std::fs::create_dir(d.join("real")).unwrap();
    std::fs::write(d.join("real/s.json"), "old").unwrap();
    std::os::unix::fs::symlink("real/s.json", d.join("link.json")).unwrap();
    let r = neumann_in(
        d,
        &["solve", "furnace", "--patches", "6", "--json", "link.json"],
        &[],
    );
    r.expect_no_panic().expect_code(0);
    assert!(std::fs::symlink_metadata(d.join("link.json"))
        .unwrap()
        .file_type()
        .is_symlink());
    let j = read_json(&d.join("real/s.json"));
    assert_eq!(j["patches"].as_array().map(Vec::len), Some(6));
    assert_eq!(listing(d), ["link.json", "real"]);
    assert_eq!(listing(&d.join("real")), ["s.json"]);
    // `-`: the JSON alone on standard output, the summary on stderr.
    let r = neumann_in(
        d,
        &["solve", "furnace", "--patches", "6", "--json", "-"],
        &[],
    );
    r.expect_no_panic().expect_code(0);
    let j: serde_json::Value = serde_json::from_str(&r.stdout).expect("stdout is the JSON");
    assert_eq!(j["patches"].as_array().map(Vec::len), Some(6));
    assert!(r.stderr.contains("6 patches"), "{}", r.stderr);
}

// See: issue 15 ("failed writes": temporaries and ten EXRs left behind)
#[test]
fn r15_bad_output_paths_fail_before_the_work_and_leave_nothing() {
    let dir = temp_dir();
    let d = dir.path();
    std::fs::create_dir(d.join("adir")).unwrap();
    let r = neumann_in(d, &["solve", "cornell", "--json", "adir"], &[]);
    expect_refused(&r, &["--json", "adir", "a folder"]);
    let r = neumann_in(
        d,
        &["solve", "cornell", "--json", "no/such/dir/s.json"],
        &[],
    );
    expect_refused(&r, &["--json", "does not exist"]);
    assert!(listing(&d.join("adir")).is_empty());
    // render --out d where d/total.exr is a folder.
    std::fs::create_dir_all(d.join("o/total.exr")).unwrap();
    let r = neumann_in(d, &["render", "cornell", "--spp", "1", "--out", "o"], &[]);
    expect_refused(&r, &["--out", "`total.exr/`"]);
    assert_eq!(listing(&d.join("o")), ["total.exr"]);
    assert!(listing(&d.join("o/total.exr")).is_empty());
    // --out an existing file: a clear message, not "File exists (os error 17)".
    std::fs::write(d.join("f"), "mine").unwrap();
    for args in [
        vec!["render", "cornell", "--spp", "1", "--out", "f"],
        vec!["operator", "cornell", "--out", "f"],
    ] {
        let r = neumann_in(d, &args, &[]);
        expect_refused(&r, &["--out", "is a file, not a folder"]);
        assert!(!r.stderr.contains("os error 17"), "{}", r.stderr);
    }
    // A folder of someone else's files is not replaced.
    std::fs::create_dir(d.join("mine")).unwrap();
    std::fs::write(d.join("mine/notes.txt"), "keep").unwrap();
    let r = neumann_in(d, &["solve", "furnace", "--out", "mine"], &[]);
    expect_refused(&r, &["--out", "`notes.txt`", "new or empty folder"]);
    assert_eq!(
        std::fs::read_to_string(d.join("mine/notes.txt")).unwrap(),
        "keep"
    );
    assert_eq!(listing(d), ["adir", "f", "mine", "o"]);
}

// See: issue 15 ("stale outputs": bounce_3…8 stayed beside a 2-bounce run)
#[test]
fn r15_rerender_replaces_the_output_set_whole() {
    let dir = temp_dir();
    let d = dir.path();
    let text = format!("{PLATES}{CAMERA}");
    let r = run_scene(
        d,
        &text,
        &[
            "render",
            "scene.toml",
            "--spp",
            "1",
            "--max-bounces",
            "8",
            "--out",
            "r",
        ],
    );
    r.expect_no_panic().expect_code(0);
    assert!(d.join("r/bounce_8.exr").exists());
    let r = neumann_in(
        d,
        &[
            "render",
            "scene.toml",
            "--spp",
            "1",
            "--max-bounces",
            "2",
            "--out",
            "r",
        ],
        &[],
    );
    r.expect_no_panic().expect_code(0);
    assert_eq!(
        listing(&d.join("r")),
        [
            "bounce_0.exr",
            "bounce_1.exr",
            "bounce_2.exr",
            "preview.png",
            "render.json",
            "rest.exr",
            "stderr_total.exr",
            "total.exr"
        ]
    );
    assert_eq!(read_json(&d.join("r/render.json"))["max_bounces"], 2);
    // No temporary or swapped-out folder beside it.
    assert_eq!(listing(d), ["r", "scene.toml"]);
}

// See: issue 15 ("interruption while writing": 688 bounce files, no total)
#[cfg(feature = "faults")]
#[test]
fn r15_interrupt_while_writing_leaves_no_partial_set() {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let dir = temp_dir();
    let d = dir.path();
    std::fs::write(d.join("scene.toml"), format!("{PLATES}{CAMERA}")).unwrap();
    for (signal, code) in [("-INT", 130), ("-TERM", 143)] {
        // The fault stalls the first write before its rename, with its
        // temporary on disk inside the staged folder: the signal lands
        // mid-write, deterministically.
        let mut child = Command::new(env!("CARGO_BIN_EXE_neumann"))
            .args([
                "render",
                "scene.toml",
                "--spp",
                "1",
                "--max-bounces",
                "4",
                "--out",
                "r",
            ])
            .current_dir(d)
            .env("NEUMANN_FAULT_STALL_WRITE", "1")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn neumann");
        let stderr = child.stderr.take().unwrap();
        let mut lines = BufReader::new(stderr).lines();
        let stalled = lines
            .by_ref()
            .map_while(|l| l.ok())
            .find(|l| l.contains("fault: stalled writing"));
        assert!(stalled.is_some(), "the write never stalled");
        let staged = listing(d);
        assert!(
            staged.iter().any(|n| n.starts_with("r.tmp")),
            "no staged folder while writing: {staged:?}"
        );
        let killed = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .expect("kill");
        assert!(killed.success());
        let status = child.wait().expect("wait");
        assert_eq!(status.code(), Some(code), "{signal}");
        assert_eq!(listing(d), ["scene.toml"], "{signal}: leftovers");
    }
}

// See: issue 15 ("huge requests": 16384² aborted with exit 134)
#[test]
fn r15_huge_camera_is_refused_before_allocation_with_what_fits() {
    let dir = temp_dir();
    let text = format!(
        "{PLATES}[camera]\neye = [0.5, 0.5, 3]\nlook_at = [0.5, 0.5, 0]\nresolution = [16384, 16384]\n"
    );
    std::fs::write(dir.path().join("scene.toml"), &text).unwrap();
    let limit: u128 = 4_000_000_000;
    let r = neumann_in(
        dir.path(),
        &["render", "scene.toml", "--spp", "1", "--out", "r"],
        &[("NEUMANN_MEMORY_LIMIT", "4000000000")],
    );
    expect_refused(&r, &["refused", "16384×16384", "GiB", "camera.resolution"]);
    // The suggested resolution (same aspect) fits in 90% of the limit at
    // the stated bytes per pixel, and the request did not.
    let per_pixel = crate::common::number_after(&r.stderr, "GiB (").expect("bytes per pixel");
    let fit = crate::common::number_after(&r.stderr, "at most ").expect("pixels that fit");
    let side = crate::common::number_after(&r.stderr, "e.g. ").expect("a resolution");
    let budget = limit / 10 * 9;
    assert!(
        fit * per_pixel <= budget && (fit + 1) * per_pixel > budget,
        "{}",
        r.stderr
    );
    assert!(
        side * side <= fit && (side + 1) * (side + 1) > fit,
        "{}",
        r.stderr
    );
    assert!(16384u128 * 16384 * per_pixel > budget);
    // Bounce counts: capped, with the reason.
    let r = neumann_in(
        dir.path(),
        &[
            "render",
            "scene.toml",
            "--spp",
            "1",
            "--max-bounces",
            "10000",
            "--out",
            "r",
        ],
        &[],
    );
    expect_refused(&r, &["--max-bounces", "above 64"]);
    assert_eq!(listing(dir.path()), ["scene.toml"]);
}

// See: issue 15 (a 534,893-quad file refused after 10 s and 2.3 GB with
// "use --patches 51425" although --patches 100 was given)
#[test]
fn r15_scene_with_too_many_surfaces_is_refused_while_read() {
    let dir = temp_dir();
    // NEUMANN_MEMORY_LIMIT = 1e8: at most 3354 patches (refusals.rs), so
    // 5000 one-patch quads cannot fit whatever --patches says.
    let mut text = String::from("[materials.white]\nalbedo = [0.5, 0.5, 0.5]\n");
    for k in 0..5000 {
        text.push_str(&format!(
            "[[quad]]\nmaterial = \"white\"\norigin = [{k}, 0, 0]\nu = [1, 0, 0]\nv = [0, 0, 1]\n"
        ));
    }
    std::fs::write(dir.path().join("scene.toml"), &text).unwrap();
    for command in ["solve", "operator"] {
        let r = neumann_in(
            dir.path(),
            &[command, "scene.toml", "--patches", "100", "--out", "o"],
            &[("NEUMANN_MEMORY_LIMIT", "100000000")],
        );
        expect_refused(
            &r,
            &[
                "scene.toml",
                "5000 surfaces",
                "5000 [[quad]]",
                "at most 3354 surfaces",
            ],
        );
        assert!(!r.stderr.contains("use --patches"), "{}", r.stderr);
    }
    // Fewer patches asked than surfaces, where they fit: a note, not a
    // silent change.
    let r = neumann_in(dir.path(), &["solve", "furnace", "--patches", "1"], &[]);
    r.expect_no_panic().expect_code(0).expect_stderr(&[
        "note: --patches 1",
        "6 surfaces",
        "at least 6",
    ]);
}

// See: issue 15 ("coincident surfaces": rows summed to 1.09, no warning)
#[test]
fn r15_rows_above_one_are_warned_naming_the_rows() {
    let dir = temp_dir();
    // A small lamp under two coincident 40×40 plates facing it: each plate
    // alone takes F ≈ 0.998 of the lamp's hemisphere, both ≈ 2.
    let text = r#"[materials.white]
albedo = [0.5, 0.5, 0.5]
[materials.lamp]
emission = [1, 1, 1]
[[quad]]
material = "lamp"
origin = [-0.05, 0, -0.05]
u = [0, 0, 0.1]
v = [0.1, 0, 0]
name = "lamp"
"#;
    let plate = |name: &str| {
        format!("[[quad]]\nmaterial = \"white\"\norigin = [-20, 1, -20]\nu = [40, 0, 0]\nv = [0, 0, 40]\nname = \"{name}\"\n")
    };
    let text = format!("{text}{}{}", plate("first"), plate("second"));
    let text = text.as_str();
    // Refused by default, naming both surfaces and the flag.
    let r = run_scene(dir.path(), text, &["solve", "scene.toml", "--patches", "3"]);
    expect_refused(
        &r,
        &["`first` and `second`", "coincident", "--allow-coincident"],
    );
    let r = neumann_in(
        dir.path(),
        &[
            "solve",
            "scene.toml",
            "--patches",
            "3",
            "--allow-coincident",
        ],
        &[],
    );
    r.expect_no_panic().expect_code(0).expect_stderr(&[
        "warning",
        "rows of T sum above 1",
        "patch 0 (`lamp`)",
        "coincide",
        "`first` and `second`",
    ]);
    // The shipped plates: no such warning.
    let r = neumann_in(dir.path(), &["solve", "plates", "--patches", "8"], &[]);
    r.expect_no_panic().expect_code(0);
    assert!(!r.stderr.contains("warning"), "{}", r.stderr);
}

// See: issue 15 ("messages")
#[test]
fn r15_messages_name_the_flag_the_field_and_a_fix_that_works() {
    let dir = temp_dir();
    let d = dir.path();
    let r = neumann_in(d, &["solve", "plates", "--patch-size", "1e-6"], &[]);
    expect_refused(&r, &["--patch-size", "larger --patch-size"]);
    assert!(!r.stderr.contains("--patches:"), "{}", r.stderr);
    let r = run_scene(
        d,
        &format!("{PLATES}[camera]\neye = [0, 0, 3]\nlook_at = [0, 0, 3]\n"),
        &["solve", "scene.toml"],
    );
    expect_refused(&r, &["camera.look_at", "equals camera.eye"]);
    assert!(!r.stderr.contains("camera.up"), "{}", r.stderr);
    let r = run_scene(
        d,
        &format!("{PLATES}[camera]\nup = [0, 0, -1]\n"),
        &["solve", "scene.toml"],
    );
    expect_refused(&r, &["camera.up", "parallel"]);
    let r = neumann_in(d, &["render", "plates", "--spp", "1", "--out", "r"], &[]);
    expect_refused(&r, &["builtin:plates has no camera", "cornell"]);
    assert!(
        !r.stderr.contains("add a [camera] section to"),
        "{}",
        r.stderr
    );
    let r = neumann_in(d, &["solve", "cornel"], &[]);
    expect_refused(&r, &["did you mean `cornell`?"]);
    let r = neumann_in(d, &["crosscheck", "furnace", "--levels", "3"], &[]);
    expect_refused(&r, &["--levels", "--mode continuous"]);
    // A singular system gets a fix a scene file can take, and the one of
    // a built-in.
    let r = neumann_in(
        d,
        &["solve", "furnace", "--set", "albedo=1", "--patches", "6"],
        &[],
    );
    r.expect_no_panic().expect_code(2).expect_stderr(&[
        "singular",
        "albedo = [0.999, 0.999, 0.999]",
        "--set albedo=0.999",
    ]);
}

/// Every command's --help states the --patches default.
#[test]
fn r15_help_states_the_patches_default() {
    let dir = temp_dir();
    for (command, default) in [
        ("solve", "1000"),
        ("render", "1000"),
        ("operator", "1000"),
        ("crosscheck", "200"),
        ("calibrate", "200"),
    ] {
        let r = neumann_in(dir.path(), &[command, "--help"], &[]);
        r.expect_no_panic().expect_code(0);
        let line = r
            .stdout
            .lines()
            .skip_while(|l| !l.contains("--patches <"))
            .take(2)
            .collect::<Vec<_>>()
            .join(" ");
        let default = format!("{command}: about {default}");
        assert!(line.contains(&default), "{command} --help: {line}");
    }
}

// See: issue 15 (`crosscheck … | head` must not panic on a broken pipe)
#[test]
fn r15_closed_stdout_is_not_a_panic() {
    use std::process::{Command, Stdio};
    let dir = temp_dir();
    let mut child = Command::new(env!("CARGO_BIN_EXE_neumann"))
        .args([
            "crosscheck",
            "furnace",
            "--patches",
            "6",
            "--samples",
            "200",
            "--quiet",
            "--json",
            "c.json",
        ])
        .current_dir(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    // The reader goes away before the first line.
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        matches!(out.status.code(), Some(0 | 1 | 3)),
        "{:?} {stderr}",
        out.status
    );
    // The command went on to write its JSON.
    assert!(read_json(&dir.path().join("c.json"))["bounces"].is_array());
}
