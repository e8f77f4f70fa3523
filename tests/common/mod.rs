//! Shared fixtures of the integration tests: the `assert_close!`
//! macro, the closed-form form factors, operators assembled once and shared
//! between tests, and a runner for the `neumann` binary.

use neumann::operator::form_factor::FormFactorConfig;
use neumann::operator::{assemble_transport, Operator, OperatorConfig, TransportMatrix};
use neumann::patches::{discretise, Discretisation, PatchSet};
use neumann::radiance::Rgb;
use neumann::scene::{load_scene, Scene};
use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Asserts `actual ≈ expected`, printing both values, the difference and the
/// tolerance on failure. Forms:
/// - `assert_close!(a, e, rel <= tol)`: |a − e| ≤ tol·|e|;
/// - `assert_close!(a, e, abs <= tol)`: |a − e| ≤ tol;
///
/// each optionally followed by `, "context {}", args…`.
#[macro_export]
macro_rules! assert_close {
    (@context) => { String::new() };
    (@context $($ctx:tt)+) => { format!("\n  context:  {}", format_args!($($ctx)+)) };
    ($actual:expr, $expected:expr, rel <= $tol:expr $(, $($ctx:tt)+)?) => {{
        let (a, e, tol): (f64, f64, f64) = ($actual, $expected, $tol);
        let diff = (a - e).abs();
        let ctx = $crate::assert_close!(@context $($($ctx)+)?);
        let pass = diff <= tol * e.abs(); // false when either side is NaN
        if !pass {
            panic!(
                "assert_close!({}, {}) failed{ctx}\n  actual:   {a:.17e}\n  expected: {e:.17e}\n  diff:     {diff:.3e} (relative {:.3e})\n  tol:      {tol:.3e} relative",
                stringify!($actual),
                stringify!($expected),
                diff / e.abs(),
            );
        }
    }};
    ($actual:expr, $expected:expr, abs <= $tol:expr $(, $($ctx:tt)+)?) => {{
        let (a, e, tol): (f64, f64, f64) = ($actual, $expected, $tol);
        let diff = (a - e).abs();
        let ctx = $crate::assert_close!(@context $($($ctx)+)?);
        let pass = diff <= tol; // false when either side is NaN
        if !pass {
            panic!(
                "assert_close!({}, {}) failed{ctx}\n  actual:   {a:.17e}\n  expected: {e:.17e}\n  diff:     {diff:.3e}\n  tol:      {tol:.3e} absolute",
                stringify!($actual),
                stringify!($expected),
            );
        }
    }};
}

/// Unit roundoff of f64, u = ε/2 = 2⁻⁵³ (Higham's notation).
pub const U: f64 = f64::EPSILON / 2.0;

/// Bound on `TransportMatrix::reciprocity_error` for T assembled from one
/// symmetric Gᵢⱼ: Fᵢⱼ = fl(G/Aᵢ) and the check's fl(Aᵢ·Fᵢⱼ) are two
/// roundings per side, so |AᵢFᵢⱼ − AⱼFⱼᵢ| ≤ 4u·G/(1 − 2u) (float bound).
pub const RECIPROCITY_TOL: f64 = 4.0 * U * (1.0 + 1e-9);

pub use neumann::operator::form_factor::{f_parallel_rectangles, f_perpendicular_rectangles};

/// F between the `plates` (unit squares at distance 1): C-11 with X = Y = 1.
pub const F_PLATES: f64 = 0.19982489569838746;
/// F between the `corner` squares: C-14 with W = H = 1.
pub const F_CORNER: f64 = 0.20004377607540316;

/// A tightened quadrature: Gauss–Legendre order 4..16 with order scale 8.
/// Measured on 2026-12-12: furnace row sums within 1.1e-10 of 1 at 6, 54 and
/// 600 patches (defaults: 2.3e-5), 1.5 s for 600 patches on 2 cores.
pub const TIGHT: FormFactorConfig = FormFactorConfig {
    min_order: 4,
    max_order: 16,
    order_scale: 8.0,
    refine_ratio: 1.0,
    max_depth: 8,
};

/// A built-in scene (or scene file) with `key=value` parameters, validated.
pub fn scene(name: &str, params: &[(&str, &str)]) -> Scene {
    let params: Vec<(String, String)> = params
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    load_scene(name, &params, false).unwrap_or_else(|e| panic!("loading {name}: {e}"))
}

/// A scene, its patches and its transport matrix T.
pub struct Assembled {
    /// The scene.
    pub scene: Scene,
    /// Its patches.
    pub patches: PatchSet,
    /// The form factors.
    pub t: TransportMatrix,
}

impl Assembled {
    /// Patch areas Aᵢ.
    pub fn areas(&self) -> Vec<f64> {
        self.patches.patches.iter().map(|p| p.area).collect()
    }

    /// Emission Le per patch.
    pub fn le(&self) -> Vec<Rgb> {
        self.patches.patches.iter().map(|p| p.emission).collect()
    }

    /// Number of patches N.
    pub fn n(&self) -> usize {
        self.patches.len()
    }

    /// K = R∘T with the scene's own albedos.
    pub fn operator(&self) -> Operator {
        Operator::new(self.t.clone(), &self.patches)
    }

    /// Smallest and largest row sum of T.
    pub fn row_sum_range(&self) -> (f64, f64) {
        self.t
            .row_sums()
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &r| {
                (lo.min(r), hi.max(r))
            })
    }

    /// max |Σⱼ Fᵢⱼ − 1|.
    pub fn row_sum_error(&self) -> f64 {
        self.t
            .row_sums()
            .iter()
            .map(|r| (r - 1.0).abs())
            .fold(0.0, f64::max)
    }
}

/// Discretises and assembles T through the public pipeline.
pub fn assemble(scene: Scene, disc: Discretisation, cfg: &OperatorConfig) -> Assembled {
    let patches = discretise(&scene, disc).unwrap_or_else(|e| panic!("discretise: {e}"));
    let (t, _) = assemble_transport(&scene, &patches, cfg, false);
    Assembled { scene, patches, t }
}

/// Default operator settings with a tightened form-factor quadrature.
pub fn tight_config() -> OperatorConfig {
    OperatorConfig {
        form_factors: TIGHT,
        ..Default::default()
    }
}

/// The Cornell box at about 300 patches (310), default settings, assembled
/// once for every test that needs it.
pub fn cornell_300() -> &'static Assembled {
    static CELL: OnceLock<Assembled> = OnceLock::new();
    CELL.get_or_init(|| {
        assemble(
            scene("cornell", &[]),
            Discretisation::Count(300),
            &OperatorConfig::default(),
        )
    })
}

/// Patch counts of the furnace tests (one patch per wall, 3×3, 10×10).
pub const FURNACE_COUNTS: [usize; 3] = [6, 54, 600];

/// The furnace (albedo 0.5) at `FURNACE_COUNTS[index]` patches with the
/// [`TIGHT`] quadrature, assembled once. T depends on geometry only
/// (DESIGN (3)); `furnace_transport_does_not_depend_on_albedo` checks that
/// sharing it between albedos is sound.
pub fn furnace_tight(index: usize) -> &'static Assembled {
    static CELLS: [OnceLock<Assembled>; 3] = [OnceLock::new(), OnceLock::new(), OnceLock::new()];
    CELLS[index].get_or_init(|| {
        assemble(
            scene("furnace", &[]),
            Discretisation::Count(FURNACE_COUNTS[index]),
            &tight_config(),
        )
    })
}

/// The furnace (albedo 0.5) at `FURNACE_COUNTS[index]` patches with default
/// settings, assembled once.
pub fn furnace_default(index: usize) -> &'static Assembled {
    static CELLS: [OnceLock<Assembled>; 3] = [OnceLock::new(), OnceLock::new(), OnceLock::new()];
    CELLS[index].get_or_init(|| {
        assemble(
            scene("furnace", &[]),
            Discretisation::Count(FURNACE_COUNTS[index]),
            &OperatorConfig::default(),
        )
    })
}

/// K for a shared furnace T with uniform albedo `rho`, the albedo taken
/// from the patches of `furnace --set albedo=rho` (the public pipeline for R).
pub fn furnace_operator(a: &Assembled, rho: &str) -> (Operator, Vec<Rgb>) {
    let s = scene("furnace", &[("albedo", rho)]);
    let disc = Discretisation::Count(a.n());
    let patches = discretise(&s, disc).expect("furnace discretises");
    assert_eq!(patches.len(), a.n(), "same discretisation as the shared T");
    let le = patches.patches.iter().map(|p| p.emission).collect();
    (Operator::new(a.t.clone(), &patches), le)
}

/// Largest |x − y| over patches and channels.
pub fn max_abs_diff(x: &[Rgb], y: &[Rgb]) -> f64 {
    x.iter()
        .zip(y)
        .flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs()))
        .fold(0.0, f64::max)
}

/// Largest |x| over patches and channels.
pub fn max_abs(x: &[Rgb]) -> f64 {
    x.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max)
}

/// ‖Le + K x − x‖₂ / ‖Le‖₂ computed from the entries of T and ρ directly
/// (independent of `Operator::apply_k`).
pub fn residual_from_entries(op: &Operator, le: &[Rgb], x: &[Rgb]) -> f64 {
    let n = op.len();
    let (mut r2, mut le2) = (0.0, 0.0);
    for i in 0..n {
        for c in 0..3 {
            let tx: f64 = (0..n).map(|j| op.form_factor(i, j) * x[j][c]).sum();
            let r = le[i][c] + op.albedo(i)[c] * tx - x[i][c];
            r2 += r * r;
            le2 += le[i][c] * le[i][c];
        }
    }
    (r2 / le2).sqrt()
}

/// The result of one run of the binary.
pub struct Run {
    /// Exit status (None when killed by a signal).
    pub code: Option<i32>,
    /// Standard output.
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
    /// Wall time.
    pub elapsed: Duration,
}

impl Run {
    /// Panics with the whole output unless the exit status is `code`.
    pub fn expect_code(&self, code: i32) -> &Self {
        assert_eq!(
            self.code,
            Some(code),
            "exit status {:?}, expected {code}\n--- stdout\n{}\n--- stderr\n{}",
            self.code,
            self.stdout,
            self.stderr
        );
        self
    }

    /// Panics unless stderr holds every one of `needles`.
    pub fn expect_stderr(&self, needles: &[&str]) -> &Self {
        for n in needles {
            assert!(
                self.stderr.contains(n),
                "stderr does not mention {n:?}\n--- stderr\n{}",
                self.stderr
            );
        }
        self
    }

    /// Panics if the binary panicked.
    pub fn expect_no_panic(&self) -> &Self {
        assert!(
            !self.stderr.contains("panicked") && !self.stdout.contains("panicked"),
            "the binary panicked\n--- stderr\n{}",
            self.stderr
        );
        self
    }
}

/// Runs `neumann ARGS` in `dir` with `env` added (and NEUMANN_MEMORY_LIMIT
/// and RAYON_NUM_THREADS removed unless given, so the host cannot change the result).
pub fn neumann_in(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Run {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_neumann"));
    cmd.args(args)
        .current_dir(dir)
        .env_remove("NEUMANN_MEMORY_LIMIT")
        .env_remove("RAYON_NUM_THREADS");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let start = Instant::now();
    let out = cmd.output().expect("the neumann binary runs");
    Run {
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        elapsed: start.elapsed(),
    }
}

/// A fresh temporary directory (removed when dropped).
pub fn temp_dir() -> tempfile::TempDir {
    tempfile::tempdir().expect("a temporary directory")
}

/// Reads a JSON file.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// A JSON value as f64.
pub fn num(v: &serde_json::Value) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("expected a number, found {v}"))
}

/// A JSON `[x, y, z]` as an array.
pub fn vec3(v: &serde_json::Value) -> [f64; 3] {
    let a = v
        .as_array()
        .unwrap_or_else(|| panic!("expected [x,y,z], found {v}"));
    assert_eq!(a.len(), 3, "expected three numbers, found {v}");
    [num(&a[0]), num(&a[1]), num(&a[2])]
}

/// A JSON list of `[r, g, b]`, one per patch.
pub fn rgb_list(v: &serde_json::Value) -> Vec<Rgb> {
    v.as_array()
        .unwrap_or_else(|| panic!("expected a list, found {v}"))
        .iter()
        .map(|x| Rgb(vec3(x)))
        .collect()
}

/// An RGB EXR image as (width, height, pixels).
pub fn read_exr(path: &Path) -> (usize, usize, Vec<[f32; 3]>) {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![[0.0f32; 3]; res.width() * res.height()]),
        |(w, px): &mut (usize, Vec<[f32; 3]>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px[pos.y() * *w + pos.x()] = [r, g, b];
        },
    )
    .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let size = img.layer_data.size;
    let (_, px) = img.layer_data.channel_data.pixels;
    (size.width(), size.height(), px)
}

/// The text attributes of an EXR's (first) header, name → value: the
/// custom `neumann:*` ones and the standard `software`. Read pedantically,
/// so a malformed header fails here.
pub fn read_exr_attributes(path: &Path) -> std::collections::BTreeMap<String, String> {
    use exr::meta::attribute::AttributeValue;
    let meta = exr::meta::MetaData::read_from_file(path, true)
        .unwrap_or_else(|e| panic!("reading the header of {}: {e}", path.display()));
    let layer = &meta.headers[0].own_attributes;
    let mut out: std::collections::BTreeMap<String, String> = layer
        .other
        .iter()
        .filter_map(|(k, v)| match v {
            AttributeValue::Text(t) => Some((k.to_string(), t.to_string())),
            _ => None,
        })
        .collect();
    if let Some(s) = &layer.software_name {
        out.insert("software".into(), s.to_string());
    }
    out
}

/// A run record (CONTRACT.md "Run records") with plausible build and
/// machine facts: this crate's version, the compiler, the git commit and
/// dirty flag (both known or both null), the CPU model, the thread count.
pub fn assert_run_record(run: &serde_json::Value, what: &str) {
    let version = env!("CARGO_PKG_VERSION");
    assert_eq!(
        run["crate_version"].as_str(),
        Some(version),
        "{what}: {run}"
    );
    assert_eq!(run["version"].as_str(), Some(version), "{what}: {run}");
    let rustc = run["rustc_version"].as_str().unwrap_or("");
    assert!(
        rustc.starts_with("rustc "),
        "{what}: rustc_version {rustc:?}"
    );
    let cpu = run["cpu_model"].as_str().unwrap_or("");
    assert!(!cpu.trim().is_empty(), "{what}: cpu_model {cpu:?}");
    assert!(
        run["threads"].as_u64().is_some_and(|t| t >= 1),
        "{what}: threads"
    );
    assert!(run["command_line"].is_array(), "{what}: command_line");
    assert!(run["timings_s"].is_object(), "{what}: timings_s");
    match (&run["git_commit"], &run["git_dirty"]) {
        (serde_json::Value::String(c), serde_json::Value::Bool(_)) => assert!(
            c.len() == 40 && c.chars().all(|ch| ch.is_ascii_hexdigit()),
            "{what}: git_commit {c:?}"
        ),
        (serde_json::Value::Null, serde_json::Value::Null) => {}
        (c, d) => panic!("{what}: git_commit {c} and git_dirty {d} (both known or both null)"),
    }
}

/// Mean of each channel of an image.
pub fn image_mean(px: &[[f32; 3]]) -> [f64; 3] {
    let mut m = [0.0; 3];
    for p in px {
        for c in 0..3 {
            m[c] += p[c] as f64;
        }
    }
    m.map(|x| x / px.len() as f64)
}

/// The unsigned integer right after `prefix` in `text`, if any.
pub fn number_after(text: &str, prefix: &str) -> Option<u128> {
    let rest = &text[text.find(prefix)? + prefix.len()..];
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    digits.parse().ok()
}

/// The decimal number right after `prefix` in `text`, if any.
pub fn decimal_after(text: &str, prefix: &str) -> Option<f64> {
    let rest = &text[text.find(prefix)? + prefix.len()..];
    let s: String = rest
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    s.parse().ok()
}

/// The header of every experiment's results.csv (long format).
pub const RESULTS_HEADER: &str = "experiment,scene,n_patches,solver,bounce,spp,patch,metric,value";

/// The standard files of an experiment's results folder: config.json,
/// run.json and results.csv exist and the CSV starts with the long-format
/// header. Returns the CSV text for further checks.
pub fn read_run_folder(dir: &Path) -> String {
    for f in ["config.json", "run.json", "results.csv"] {
        assert!(dir.join(f).is_file(), "{f} missing in {}", dir.display());
    }
    assert_run_record(&read_json(&dir.join("run.json")), "experiment run.json");
    let csv = std::fs::read_to_string(dir.join("results.csv")).expect("results.csv");
    assert_eq!(
        csv.lines().next(),
        Some(RESULTS_HEADER),
        "results.csv header in {}",
        dir.display()
    );
    csv
}

/// Every file an experiment lists as written exists in `dir`, and the list
/// holds each of `expected`.
pub fn assert_files_written(dir: &Path, written: &[String], expected: &[&str]) {
    for f in written {
        assert!(dir.join(f).is_file(), "{} missing", dir.join(f).display());
    }
    for f in expected {
        assert!(written.iter().any(|x| x == f), "{f} not written");
    }
}
