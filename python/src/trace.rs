//! The path tracer: camera renders per bounce, the patch probe, and the
//! bounce-by-bounce cross-check against the operator (DESIGN "The path
//! tracer", "The bounce-by-bounce cross-check"), with the settings checked
//! by the same library functions as `neumann render` and `crosscheck`.

use crate::arrays::{image3, images4, json_to_py, rgb3, to_json};
use crate::errors::{py_result, warn, ConfigError};
use crate::operator::{check_one_discretisation, discretisation};
use crate::scene::resolve;
use neumann::trace::TraceConfig;
use numpy::ndarray::Array2;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The tracer settings of the keywords (parsed as the command parses its flags).
#[allow(clippy::too_many_arguments)]
fn trace_config(
    mode: &str,
    max_bounces: usize,
    strategy: &str,
    light_samples: usize,
    all_lights: bool,
    rr_depth: usize,
    max_depth: usize,
    seed: u64,
) -> PyResult<TraceConfig> {
    Ok(TraceConfig {
        mode: py_result(mode.parse())?,
        max_bounces,
        strategy: py_result(strategy.parse())?,
        light_samples,
        all_lights,
        rr_depth,
        max_depth,
        seed,
        ..Default::default()
    })
}

/// Renders the scene's camera view as `neumann render` does, one image per
/// bounce.
///
/// - `spp`: samples per pixel; `max_bounces`: bounces k = 0..K binned
///   separately (longer paths go to `rest`); `mode`: `continuous` or
///   `discrete` (hit points moved to uniform points of their patch);
/// - `strategy`: direct light `mis`, `light`, `cosine` or
///   `uniform-hemisphere`; `light_samples` per vertex; `all_lights`;
///   `rr_depth`: Russian roulette after this many bounces; `max_depth`:
///   hard cap on a path's bounces;
/// - `patches` / `patch_size`: the patches (the discrete mode's cells).
///
/// Returns a dict: `bounces` `(K+1, H, W, 3)`, `rest`, `total` and
/// `stderr_total` `(H, W, 3)` (float32, radiance W/(m²·sr), row 0 at the
/// top), `spp`, `paths`, `rays`, `seconds`, `mean_total` `(3,)` (as
/// render.json), `config`. Raises `ConfigError` (no camera, a bad
/// setting), `SceneError`.
#[pyfunction]
#[pyo3(signature = (scene, *, spp = 64, max_bounces = 8, mode = "continuous", patches = None, patch_size = None, seed = 1, strategy = "mis", light_samples = 1, all_lights = false, rr_depth = 3, max_depth = 1000, set = None, allow_nonphysical = false))]
#[allow(clippy::too_many_arguments)]
pub fn render<'py>(
    py: Python<'py>,
    scene: &Bound<'py, PyAny>,
    spp: usize,
    max_bounces: usize,
    mode: &str,
    patches: Option<usize>,
    patch_size: Option<f64>,
    seed: u64,
    strategy: &str,
    light_samples: usize,
    all_lights: bool,
    rr_depth: usize,
    max_depth: usize,
    set: Option<&Bound<'py, PyDict>>,
    allow_nonphysical: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let scene = resolve(py, scene, set, allow_nonphysical)?;
    let cfg = trace_config(
        mode,
        max_bounces,
        strategy,
        light_samples,
        all_lights,
        rr_depth,
        max_depth,
        seed,
    )?;
    let cam = py_result(neumann::run::check_render(&scene.inner, spp, &cfg))?;
    let disc = discretisation(patches, patch_size)?;
    let s = scene.inner.clone();
    let r = py_result(py.detach(|| -> neumann::Result<_> {
        let grids = neumann::patches::plan_patches(&s, disc)?;
        let patches = neumann::patches::build_patches(&s, &grids);
        let tracer = neumann::trace::Tracer::new(&s, &patches, cfg);
        Ok(neumann::trace::render::render(&tracer, &cam, spp, false))
    }))?;
    let out = PyDict::new(py);
    let k = cfg.max_bounces + 1;
    out.set_item("bounces", images4(py, &r.bounce[..k]))?;
    out.set_item("rest", image3(py, &r.bounce[k]))?;
    out.set_item("total", image3(py, &r.total))?;
    out.set_item("stderr_total", image3(py, &r.stderr_total))?;
    out.set_item("spp", r.spp)?;
    out.set_item("paths", r.paths)?;
    out.set_item("rays", r.rays)?;
    out.set_item("seconds", r.seconds)?;
    out.set_item("mean_total", r.total.mean().to_array())?;
    out.set_item("config", json_to_py(py, &to_json(&cfg)?)?)?;
    Ok(out)
}

/// The patch probe: `samples` independent paths from uniform points of
/// every patch, binned by bounce — the Monte Carlo estimate of what the
/// operator computes (DESIGN (6) in `discrete` mode).
///
/// Returns a dict: `mean` and `stderr` `(K+1, n, 3)` float64 (bounce k,
/// patch, channel; the order of `solve`'s `bounces` for the same
/// patches), `rest_mean` and `rest_stderr` `(n, 3)` (paths of more than K
/// bounces), `nonzero` `(K+2, n)` int (samples with a non-zero
/// contribution, rest last), `samples`, `rays`, `seconds`, `config`.
#[pyfunction]
#[pyo3(signature = (scene, *, samples = 1024, max_bounces = 8, mode = "discrete", patches = None, patch_size = None, seed = 1, strategy = "mis", light_samples = 1, all_lights = false, rr_depth = 3, max_depth = 1000, set = None, allow_nonphysical = false))]
#[allow(clippy::too_many_arguments)]
pub fn probe<'py>(
    py: Python<'py>,
    scene: &Bound<'py, PyAny>,
    samples: usize,
    max_bounces: usize,
    mode: &str,
    patches: Option<usize>,
    patch_size: Option<f64>,
    seed: u64,
    strategy: &str,
    light_samples: usize,
    all_lights: bool,
    rr_depth: usize,
    max_depth: usize,
    set: Option<&Bound<'py, PyDict>>,
    allow_nonphysical: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let scene = resolve(py, scene, set, allow_nonphysical)?;
    let cfg = trace_config(
        mode,
        max_bounces,
        strategy,
        light_samples,
        all_lights,
        rr_depth,
        max_depth,
        seed,
    )?;
    if samples < 2 {
        return Err(ConfigError::new_err(
            "--samples: must be at least 2 (a standard error needs two samples)",
        ));
    }
    py_result(neumann::run::check_trace(&cfg))?;
    let disc = discretisation(patches, patch_size)?;
    let s = scene.inner.clone();
    let r = py_result(py.detach(|| -> neumann::Result<_> {
        let set = neumann::patches::discretise(&s, disc)?;
        let tracer = neumann::trace::Tracer::new(&s, &set, cfg);
        Ok(neumann::trace::probe::probe_patches(
            &tracer, samples, false,
        ))
    }))?;
    // The probe keeps [patch][bin]; the bindings' order is [bin][patch].
    let k = cfg.max_bounces + 1;
    let by_bin = |v: &[Vec<neumann::radiance::Rgb>], b: std::ops::Range<usize>| {
        b.map(|j| v.iter().map(|p| p[j]).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    };
    let out = PyDict::new(py);
    out.set_item("mean", rgb3(py, &by_bin(&r.mean, 0..k)))?;
    out.set_item("stderr", rgb3(py, &by_bin(&r.stderr, 0..k)))?;
    let rest = |v: &[Vec<neumann::radiance::Rgb>]| {
        crate::arrays::rgb2(py, &v.iter().map(|p| p[k]).collect::<Vec<_>>())
    };
    out.set_item("rest_mean", rest(&r.mean))?;
    out.set_item("rest_stderr", rest(&r.stderr))?;
    let n = r.nonzero.len();
    let nonzero = Array2::from_shape_fn((k + 1, n), |(b, i)| r.nonzero[i][b] as i64);
    out.set_item("nonzero", nonzero.into_pyarray(py))?;
    out.set_item("samples", r.samples)?;
    out.set_item("rays", r.rays)?;
    out.set_item("seconds", r.seconds)?;
    out.set_item("config", json_to_py(py, &to_json(&cfg)?)?)?;
    Ok(out)
}

/// Compares the operator with the path tracer per patch and per bounce,
/// as `neumann crosscheck` does (`mode`: `discrete`, exact at every bounce,
/// or `continuous`, exact at bounces 0 and 1; `samples` paths per patch;
/// bounces k = 0..`bounces`; family-wise false-alarm rate `alpha`;
/// `levels` mesh levels, each 4× the patches; default 200 patches and
/// 4096 visibility rays; `camera=True` adds the pixel-by-pixel check at
/// `camera_resolution` and `spp`).
///
/// Returns the command's JSON as a dict (`mode`, `pass`, `outcome`,
/// `bounces`, `patches`, `levels`, `config`, and `camera`), without the
/// run record; `exit_code` is the command's exit status (0 pass, 1 fail,
/// 3 untestable). Notes the command prints become `UserWarning`s.
#[pyfunction]
#[pyo3(signature = (scene, *, mode = "discrete", samples = 32000, bounces = 5, alpha = 0.01, patches = None, patch_size = None, seed = 1, levels = 1, visibility_rays = None, exact_occluders = None, camera = false, camera_resolution = 48, spp = 4096, set = None, allow_nonphysical = false))]
#[allow(clippy::too_many_arguments)]
pub fn crosscheck<'py>(
    py: Python<'py>,
    scene: &Bound<'py, PyAny>,
    mode: &str,
    samples: usize,
    bounces: usize,
    alpha: f64,
    patches: Option<usize>,
    patch_size: Option<f64>,
    seed: u64,
    levels: usize,
    visibility_rays: Option<usize>,
    exact_occluders: Option<usize>,
    camera: bool,
    camera_resolution: u32,
    spp: usize,
    set: Option<&Bound<'py, PyDict>>,
    allow_nonphysical: bool,
) -> PyResult<Bound<'py, PyAny>> {
    use neumann::verify::command::{
        crosscheck_command, crosscheck_config, CameraRequest, CheckFlags, CrossCheckRequest,
    };
    let scene = resolve(py, scene, set, allow_nonphysical)?;
    check_one_discretisation(patches, patch_size)?;
    let mut notes = Vec::new();
    let config = py_result(crosscheck_config(
        &CheckFlags {
            mode,
            samples,
            bounces,
            alpha,
            patches,
            patch_size,
            seed,
            visibility_rays,
            exact_occluders,
        },
        |n| notes.push(n.to_string()),
    ))?;
    let request = py_result(
        CrossCheckRequest {
            config,
            levels,
            camera: camera.then_some(CameraRequest {
                resolution: camera_resolution,
                spp,
            }),
        }
        .checked(),
    )?;
    let s = scene.inner.clone();
    let (r, level_notes) = py_result(py.detach(|| {
        let mut level_notes = Vec::new();
        crosscheck_command(&s, &request, false, |level, _| {
            let kept = level.report.bounces.len();
            if kept < level.bounces_before_trim {
                level_notes.push(format!(
                    "no path reached bounce {} or beyond; reporting k = 0..={} of the {} requested",
                    kept - 1,
                    kept - 1,
                    bounces
                ));
            }
        })
        .map(|r| (r, level_notes))
    }))?;
    for n in notes.iter().chain(&level_notes) {
        warn(py, n)?;
    }
    let mut v = r
        .to_json(&request.config)
        .map_err(|e| crate::errors::NeumannError::new_err(format!("encoding JSON failed: {e}")))?;
    v["exit_code"] = r.exit_code().into();
    json_to_py(py, &to_json(&v)?)
}
