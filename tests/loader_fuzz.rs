//! Property test of the scene loader (issue 15): random bytes and mutated
//! copies of the shipped scenes/*.toml go through parsing, validation and
//! the coincidence check that `Common::load` runs. Every case must end in
//! a scene or a clean error naming the file, within a bounded time: never
//! a panic, an abort or a hang.
//!
//! CI runs `NEUMANN_FUZZ_CASES` cases (default 2000 mutated and 501 random, about 2 s; 20,000 took 16 s on 2026-12-16); a long
//! run sets it higher, e.g. `NEUMANN_FUZZ_CASES=100000 cargo test
//! --release --test tests -- loader_fuzz`.

use neumann::scene::file::parse_scene;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

/// A case that takes longer hangs: parsing and checking a scene of a few
/// kB takes milliseconds (measured 2026-12-16); generous for a shared
/// machine, as the hang detector it is, not a timing.
const HANG: Duration = Duration::from_secs(30);

/// Tokens a hostile user or a corrupted file might put anywhere.
const TOKENS: &[&str] = &[
    "1e308",
    "-1e308",
    "1e39",
    "2e15",
    "-2e15",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "0",
    "-0.0",
    "18446744073709551616",
    "-9223372036854775808",
    "4294967296",
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "=",
    ",",
    "\"",
    "'",
    "\n",
    "#",
    "[[quad]]\n",
    "[[triangle]]\n",
    "[[box]]\n",
    "[camera]\n",
    "[environment]\n",
    "[[point_light]]\n",
    "[materials.x]\n",
    "material = \"x\"\n",
    "resolution = [0, 4294967296]\n",
    "resolution = [16384, 16384]\n",
    "size = [0, 0, 0]\n",
    "rotate_y_deg = 1e300\n",
    "fov_deg = 180\n",
    "bsdf = \"dielectric\"\n",
    "bsdf = \"roughconductor\"\n",
    "alpha = -1\n",
    "int_ior = 0\n",
    "eta = [nan, 1, 1]\n",
    "map = \"/dev/zero\"\n",
    "map = \"env_sun.exr\"\n",
    "map = \"..\"\n",
    "scale = -1\n",
    "radiance = [1e30, 0, 0]\n",
    "vertices = [[0,0,0],[0,0,0],[0,0,0]]\n",
    "origin = [1e15, 1e15, 1e15]\n",
    "u = [1e-300, 0, 0]\n",
    "emission = [1e20, 1e20, 1e20]\n",
    "albedo = [1, 1, 1]\n",
    "albedo = [2, -1, nan]\n",
    "ü",
    "\u{0}",
    "\u{feff}",
];

/// One edit of a text: at a position (a fraction of its length), delete a
/// span, insert a token, duplicate or drop a line, or replace the number
/// there with a hostile one.
#[derive(Clone, Debug)]
enum Edit {
    Delete(f64, usize),
    Insert(f64, usize),
    DuplicateLine(f64),
    DropLine(f64),
    Number(f64, usize),
}

fn edit_strategy() -> impl Strategy<Value = Edit> {
    let at = 0.0..1.0f64;
    prop_oneof![
        (at.clone(), 1..40usize).prop_map(|(a, n)| Edit::Delete(a, n)),
        (at.clone(), 0..TOKENS.len()).prop_map(|(a, t)| Edit::Insert(a, t)),
        at.clone().prop_map(Edit::DuplicateLine),
        at.clone().prop_map(Edit::DropLine),
        (at, 0..TOKENS.len()).prop_map(|(a, t)| Edit::Number(a, t)),
    ]
}

/// The char boundary at or before `at` of `s`.
fn boundary(s: &str, at: f64) -> usize {
    let mut i = ((s.len() as f64) * at) as usize;
    i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn apply(text: &str, e: &Edit) -> String {
    let mut s = text.to_string();
    match *e {
        Edit::Delete(at, n) => {
            let i = boundary(&s, at);
            let mut j = (i + n).min(s.len());
            while !s.is_char_boundary(j) {
                j += 1;
            }
            s.replace_range(i..j, "");
        }
        Edit::Insert(at, t) => {
            let i = boundary(&s, at);
            s.insert_str(i, TOKENS[t]);
        }
        Edit::DuplicateLine(at) | Edit::DropLine(at) => {
            let mut lines: Vec<&str> = s.lines().collect();
            if !lines.is_empty() {
                let k = ((lines.len() as f64) * at) as usize % lines.len();
                if matches!(e, Edit::DropLine(_)) {
                    lines.remove(k);
                } else {
                    lines.insert(k, lines[k]);
                }
            }
            s = lines.join("\n");
        }
        Edit::Number(at, t) => {
            // The first number at or after the position.
            let i = boundary(&s, at);
            if let Some(off) = s[i..].find(|c: char| c.is_ascii_digit()) {
                let start = i + off;
                let end = s[start..]
                    .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e' || c == '-'))
                    .map_or(s.len(), |k| start + k);
                s.replace_range(start..end, TOKENS[t]);
            }
        }
    }
    s
}

/// The shipped scenes: (path, text).
fn seeds() -> Vec<(PathBuf, String)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut v: Vec<(PathBuf, String)> = std::fs::read_dir(&dir)
        .expect("scenes/")
        .filter_map(|e| {
            let p = e.ok()?.path();
            (p.extension()? == "toml").then(|| {
                let text = std::fs::read_to_string(&p).expect("read a shipped scene");
                (p, text)
            })
        })
        .collect();
    v.sort();
    assert!(v.len() >= 4, "the shipped scenes are missing: {v:?}");
    v
}

/// Loads `text` as the file `path` the way the commands do (parse,
/// validate, coincidence check) in a thread; `Err` names a hang.
fn load_bounded(path: PathBuf, text: String) -> Result<Result<usize, String>, String> {
    let (tx, rx) = mpsc::channel();
    let file = path.display().to_string();
    std::thread::spawn(move || {
        let r = parse_scene(&text, &file).and_then(|s| {
            s.validate(false)?;
            let _ = s.ambiguous_surfaces();
            Ok(s.surfaces.len())
        });
        let _ = tx.send(r.map_err(|e| e.to_string()));
    });
    match rx.recv_timeout(HANG) {
        Ok(r) => Ok(r),
        // The thread panicked (the sender dropped without a value).
        Err(mpsc::RecvTimeoutError::Disconnected) => Err("the loader panicked".into()),
        Err(mpsc::RecvTimeoutError::Timeout) => Err(format!("no answer in {HANG:?}: a hang")),
    }
}

fn cases() -> u32 {
    std::env::var("NEUMANN_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000)
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        // Nothing written into the source tree; a failure prints its input.
        failure_persistence: None,
        ..Config::default()
    })
}

/// An error must name the file it is about.
fn check_outcome(path: &std::path::Path, r: Result<Result<usize, String>, String>) {
    match r {
        Err(hang_or_panic) => panic!("{hang_or_panic}"),
        Ok(Ok(n)) => assert!(n > 0, "a scene without surfaces was accepted"),
        Ok(Err(msg)) => assert!(
            msg.contains(&path.display().to_string()) && msg.contains("field `"),
            "an error that does not name the file and the field: {msg}"
        ),
    }
}

#[test]
fn loader_fuzz_mutated_shipped_scenes_load_or_fail_cleanly() {
    let seeds = seeds();
    let strategy = (
        0..seeds.len(),
        proptest::collection::vec(edit_strategy(), 1..8),
    );
    runner(cases())
        .run(&strategy, |(k, edits)| {
            let (path, text) = &seeds[k];
            let mutated = edits.iter().fold(text.clone(), |t, e| apply(&t, e));
            check_outcome(path, load_bounded(path.clone(), mutated));
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn loader_fuzz_random_bytes_fail_cleanly() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes/random.toml");
    let strategy = proptest::collection::vec(any::<u8>(), 0..600);
    runner(cases() / 4 + 1)
        .run(&strategy, |bytes| {
            let text = String::from_utf8_lossy(&bytes).into_owned();
            check_outcome(&path, load_bounded(path.clone(), text));
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
}

/// The mutations do reach the checks: a sample of them is accepted and a
/// sample refused (so the property above is not vacuous).
#[test]
fn loader_fuzz_mutations_are_neither_all_accepted_nor_all_refused() {
    let seeds = seeds();
    let (path, text) = &seeds[0];
    let (mut ok, mut refused) = (0, 0);
    for (i, t) in TOKENS.iter().enumerate() {
        let e = Edit::Number(i as f64 / TOKENS.len() as f64, i);
        match load_bounded(path.clone(), apply(text, &e)) {
            Ok(Ok(_)) => ok += 1,
            Ok(Err(_)) => refused += 1,
            Err(h) => panic!("{t:?}: {h}"),
        }
    }
    assert!(ok > 0 && refused > 0, "accepted {ok}, refused {refused}");
}
