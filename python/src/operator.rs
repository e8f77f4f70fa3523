//! Patches, the operator K = R∘T and its solves, DESIGN (1)–(5).
//!
//! `solve` is `neumann solve`: it calls `neumann::run::run_solve`, the
//! function behind the command, so its arrays are the command's JSON
//! values bit for bit. `build_operator` stops before the solve and keeps
//! T, so a notebook can look at T, swap R (`Operator.with_albedo`) and
//! solve again without recomputing a form factor.

use crate::arrays::{json_to_py, rgb2, rgb3, rows3, to_json, vec1};
use crate::errors::{py_result, warn, RefusedError};
use crate::scene::{resolve, Scene};
use neumann::operator::{Operator as Op, OperatorConfig, TransportMatrix};
use neumann::patches::PatchSet;
use neumann::radiance::Rgb;
use neumann::run::{Prepared, SolveRequest};
use neumann::solve::{SolveConfig, Solver};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

/// The patches of a discretised scene, in the order of the command's JSON.
#[pyclass(frozen, module = "neumann")]
#[derive(Clone)]
pub struct Patches {
    scene: Scene,
    set: Arc<PatchSet>,
}

/// The rejection of `patches` together with `patch_size` (the command's
/// argument parser refuses the two together).
pub fn check_one_discretisation(patches: Option<usize>, patch_size: Option<f64>) -> PyResult<()> {
    if patches.is_some() && patch_size.is_some() {
        return Err(crate::errors::ConfigError::new_err(
            "--patches: cannot be used with --patch-size; give one of them",
        ));
    }
    Ok(())
}

/// `patches` / `patch_size` checked as the commands check them (default
/// 1000 patches, as `solve`, `operator` and `render`).
pub fn discretisation(
    patches: Option<usize>,
    patch_size: Option<f64>,
) -> PyResult<neumann::patches::Discretisation> {
    check_one_discretisation(patches, patch_size)?;
    py_result(neumann::run::discretisation(
        patches,
        patch_size,
        neumann::run::DEFAULT_PATCHES,
    ))
}

/// Cuts `scene` into patches: `patches` about that many in total, or
/// `patch_size` the largest edge (scene units); default 1000 patches.
///
/// Raises `ConfigError` for a bad setting, `SceneError` for a bad scene.
#[pyfunction]
#[pyo3(signature = (scene, *, patches = None, patch_size = None, set = None, allow_nonphysical = false))]
pub fn discretise(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    patches: Option<usize>,
    patch_size: Option<f64>,
    set: Option<&Bound<'_, PyDict>>,
    allow_nonphysical: bool,
) -> PyResult<Patches> {
    let scene = resolve(py, scene, set, allow_nonphysical)?;
    let disc = discretisation(patches, patch_size)?;
    let s = scene.inner.clone();
    let set = py_result(py.detach(|| neumann::patches::discretise(&s, disc)))?;
    Ok(Patches {
        scene,
        set: Arc::new(set),
    })
}

#[pymethods]
impl Patches {
    /// Number of patches n.
    fn __len__(&self) -> usize {
        self.set.len()
    }

    /// The scene they were cut from.
    #[getter]
    fn scene(&self) -> Scene {
        self.scene.clone()
    }

    /// `(n,)` patch areas Aᵢ, scene units².
    #[getter]
    fn areas<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.set.patches.iter().map(|p| p.area).collect())
    }

    /// `(n, 3)` albedo ρᵢ per channel (linear RGB, 0..1).
    #[getter]
    fn albedo<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let v: Vec<Rgb> = self.set.patches.iter().map(|p| p.albedo).collect();
        rgb2(py, &v)
    }

    /// `(n, 3)` emitted radiance Leᵢ per channel, W/(m²·sr).
    #[getter]
    fn emission<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let v: Vec<Rgb> = self.set.patches.iter().map(|p| p.emission).collect();
        rgb2(py, &v)
    }

    /// `(n, 3)` centroids, scene units.
    #[getter]
    fn centroids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows3(py, self.set.patches.iter().map(|p| p.centroid.to_array()))
    }

    /// `(n, 3)` unit front normals.
    #[getter]
    fn normals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rows3(py, self.set.patches.iter().map(|p| p.normal.to_array()))
    }

    /// `(n, 4, 3)` corners in order (front side by the right-hand rule); a
    /// triangle's fourth corner repeats its third, so every row draws as a
    /// closed polygon.
    #[getter]
    fn corners<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let n = self.set.len();
        let flat: Vec<f64> = self
            .set
            .patches
            .iter()
            .flat_map(|p| {
                let v = p.vertices();
                (0..4).flat_map(move |c| v[c.min(v.len() - 1)].to_array())
            })
            .collect();
        Array3::from_shape_vec((n, 4, 3), flat)
            .expect("four corners per patch")
            .into_pyarray(py)
    }

    /// `(n,)` index of each patch's surface in `scene.surfaces`.
    #[getter]
    fn surface_index<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        numpy::ndarray::Array1::from_iter(self.set.patches.iter().map(|p| p.surface.0 as i64))
            .into_pyarray(py)
    }

    /// Each patch's surface name (the JSON's `surface`).
    #[getter]
    fn surfaces(&self) -> Vec<String> {
        self.set
            .patches
            .iter()
            .map(|p| self.scene.inner.surfaces[p.surface.0 as usize].name.clone())
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "neumann.Patches({} patches of {:?})",
            self.set.len(),
            self.scene.inner.source
        )
    }
}

/// The one-bounce operator K = R∘T of a discretised scene: T (the form
/// factors Fᵢⱼ) and R = diag(ρ) kept apart, with ρ(K).
#[pyclass(frozen, module = "neumann")]
#[derive(Clone)]
pub struct Operator {
    scene: Scene,
    prep: Arc<Prepared>,
    op_cfg: OperatorConfig,
}

/// Builds the operator of `scene` as `neumann solve` does before solving
/// (same patches, same T for the same `seed`).
///
/// `visibility_rays`: shadow segments per partly visible pair (default
/// 64); `exact_occluders`: pairs with at most this many candidate
/// occluders get exact visibility (see `neumann solve --help`).
///
/// Raises `ConfigError`, `SceneError`, or `RefusedError` (too many patches
/// for memory; a non-diffuse material or an environment).
#[pyfunction]
#[pyo3(signature = (scene, *, patches = None, patch_size = None, seed = 1, visibility_rays = None, exact_occluders = None, set = None, allow_nonphysical = false))]
#[allow(clippy::too_many_arguments)]
pub fn build_operator(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    patches: Option<usize>,
    patch_size: Option<f64>,
    seed: u64,
    visibility_rays: Option<usize>,
    exact_occluders: Option<usize>,
    set: Option<&Bound<'_, PyDict>>,
    allow_nonphysical: bool,
) -> PyResult<Operator> {
    let scene = resolve(py, scene, set, allow_nonphysical)?;
    check_one_discretisation(patches, patch_size)?;
    let op_cfg = py_result(neumann::run::operator_config(
        seed,
        visibility_rays,
        exact_occluders,
        neumann::operator::visibility::VisibilityConfig::default().rays,
    ))?;
    let disc = discretisation(patches, patch_size)?;
    let s = scene.inner.clone();
    let prep =
        py_result(py.detach(|| neumann::run::prepare(&s, disc, &op_cfg, Solver::Neumann, false)))?;
    Ok(Operator {
        scene,
        prep: Arc::new(prep),
        op_cfg,
    })
}

/// `neumann solve` with the solve's settings checked as the command checks them.
fn solve_config(
    bounces: usize,
    solver: &str,
    tol: f64,
    max_iterations: usize,
) -> PyResult<SolveConfig> {
    let cfg = SolveConfig {
        solver: py_result(solver.parse())?,
        bounces,
        tol,
        max_iterations,
        ..Default::default()
    };
    py_result(neumann::run::check_solve_config(&cfg))?;
    Ok(cfg)
}

#[pymethods]
impl Operator {
    /// Number of patches n.
    fn __len__(&self) -> usize {
        self.prep.patches.len()
    }

    /// The patches (areas, albedos, emission, centroids, …).
    #[getter]
    fn patches(&self) -> Patches {
        Patches {
            scene: self.scene.clone(),
            set: Arc::new(self.prep.patches.clone()),
        }
    }

    /// The scene.
    #[getter]
    fn scene(&self) -> Scene {
        self.scene.clone()
    }

    /// T, the form factors Fᵢⱼ (row i receives from column j): a
    /// `scipy.sparse.csr_array` `(n, n)` of its non-zeros, or with
    /// `dense=True` a numpy `(n, n)` float64 array.
    #[pyo3(signature = (*, dense = false))]
    fn t<'py>(&self, py: Python<'py>, dense: bool) -> PyResult<Bound<'py, PyAny>> {
        let op = &self.prep.op;
        let n = op.len();
        if dense {
            let mut m = Array2::<f64>::zeros((n, n));
            for (i, j, f) in op.transport_nonzeros() {
                m[(i, j)] = f;
            }
            return Ok(m.into_pyarray(py).into_any());
        }
        let (mut data, mut indices, mut indptr) = (Vec::new(), Vec::new(), vec![0i64]);
        for (i, j, f) in op.transport_nonzeros() {
            while indptr.len() <= i {
                indptr.push(data.len() as i64);
            }
            data.push(f);
            indices.push(j as i64);
        }
        while indptr.len() <= n {
            indptr.push(data.len() as i64);
        }
        let sparse = py.import("scipy.sparse")?;
        let parts = (
            data.into_pyarray(py),
            indices.into_pyarray(py),
            indptr.into_pyarray(py),
        );
        sparse.call_method1("csr_array", (parts, (n, n)))
    }

    /// `(n,)` row sums Σⱼ Fᵢⱼ of T (1 in a closed scene).
    #[getter]
    fn row_sums<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.prep.op.row_sums())
    }

    /// ρ(K): the largest channel's estimate (what limits convergence, DESIGN (5)).
    #[getter]
    fn spectral_radius(&self) -> f64 {
        self.prep.spectral_radius.max()
    }

    /// ρ(K) per channel: `{"estimate", "lower", "upper"}` (each `(3,)`,
    /// the Collatz–Wielandt bracket) and `"iterations"`.
    #[getter]
    fn spectral_radius_channels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &to_json(&self.prep.spectral_radius)?)
    }

    /// `(n, 3)` emitted radiance Le, the series' source, W/(m²·sr).
    #[getter]
    fn emission<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        rgb2(py, &self.prep.le)
    }

    /// `(n, 3)` albedo ρ, the diagonal of R.
    #[getter]
    fn albedo<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rho: Vec<Rgb> = (0..self.prep.op.len())
            .map(|i| self.prep.op.albedo(i))
            .collect();
        rgb2(py, &rho)
    }

    /// The operator configuration (as the JSON's `operator_config`).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &to_json(&self.op_cfg)?)
    }

    /// The same T with R replaced: `albedo` `(n, 3)` in [0, 1] (above 1
    /// only if the scene was loaded with `allow_nonphysical`); ρ(K) is
    /// estimated again. No form factor is recomputed.
    ///
    /// Raises `ValueError` for a wrong shape or value, `RefusedError` for
    /// a scene with point lights (their first-bounce source depends on the
    /// albedo: change the material with `Scene.with_material` instead).
    fn with_albedo(&self, py: Python<'_>, albedo: PyReadonlyArray2<'_, f64>) -> PyResult<Operator> {
        let a = albedo.as_array();
        let n = self.prep.op.len();
        if a.shape() != [n, 3] {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "albedo has shape {:?}; the operator has {n} patches, so it takes ({n}, 3)",
                a.shape()
            )));
        }
        if !self.scene.inner.point_lights.is_empty() {
            return Err(RefusedError::new_err(
                "refused: the scene has point lights, whose first-bounce source E₁ depends on the albedo; change the material with Scene.with_material and build the operator again",
            ));
        }
        let hi = if self.scene.allow_nonphysical {
            f64::INFINITY
        } else {
            1.0
        };
        let rho: Vec<Rgb> = a.outer_iter().map(|r| Rgb::new(r[0], r[1], r[2])).collect();
        if let Some((i, c)) = rho.iter().enumerate().find(|(_, c)| {
            c.iter()
                .any(|&x| !(x.is_finite() && (0.0..=hi).contains(&x)))
        }) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "albedo[{i}] = {:?}: albedo must be a finite number in [0, 1] per channel (above 1 only for a scene loaded with allow_nonphysical=True)",
                c.to_array()
            )));
        }
        let old = &self.prep;
        let cfg = self.op_cfg;
        let prep = py.detach(|| {
            let t = TransportMatrix::from_row_major(n, {
                let mut data = vec![0.0; n * n];
                for (i, j, f) in old.op.transport_nonzeros() {
                    data[i * n + j] = f;
                }
                data
            });
            let mut patches = old.patches.clone();
            for (p, r) in patches.patches.iter_mut().zip(&rho) {
                p.albedo = *r;
            }
            let op = Op::from_parts(t, rho, old.op.areas().to_vec());
            let spectral_radius = op.spectral_radius(cfg.spectral_tol, cfg.spectral_max_iterations);
            Prepared {
                patches,
                op,
                le: old.le.clone(),
                direct: old.direct.clone(),
                stats: old.stats,
                spectral_radius,
                t_patches: old.t_patches,
                t_form_factors: old.t_form_factors,
            }
        });
        Ok(Operator {
            scene: self.scene.clone(),
            prep: Arc::new(prep),
            op_cfg: self.op_cfg,
        })
    }

    /// Solves L = Le + K L (DESIGN (1), (4)) as `neumann solve` would with
    /// this operator; see `neumann.solve` for the settings.
    #[pyo3(signature = (*, bounces = 8, solver = "neumann", tol = 1e-10, max_iterations = 100_000))]
    fn solve(
        &self,
        py: Python<'_>,
        bounces: usize,
        solver: &str,
        tol: f64,
        max_iterations: usize,
    ) -> PyResult<Solution> {
        let cfg = solve_config(bounces, solver, tol, max_iterations)?;
        let (scene, prep, op_cfg) = (&self.scene.inner, &self.prep, &self.op_cfg);
        let (report, json) =
            py_result(py.detach(|| neumann::run::solve_prepared(scene, prep, &cfg, op_cfg)))?;
        let note = neumann::run::bounces_note(&cfg, &report);
        Solution::new(py, self.clone(), &report, &json, note)
    }

    fn __repr__(&self) -> String {
        format!(
            "neumann.Operator({} patches of {:?}, ρ(K) = {:.6})",
            self.prep.patches.len(),
            self.scene.inner.source,
            self.prep.spectral_radius.max()
        )
    }
}

/// The result of a solve: per-bounce terms, the total, the solver's record.
#[pyclass(frozen, module = "neumann")]
pub struct Solution {
    operator: Operator,
    bounces: Py<PyArray3<f64>>,
    total: Py<PyArray2<f64>>,
    residual_history: Py<PyArray1<f64>>,
    json: String,
    n_bounces: usize,
    solver: Solver,
    iterations: usize,
    converged: bool,
    seconds: f64,
}

impl Solution {
    fn new(
        py: Python<'_>,
        operator: Operator,
        report: &neumann::solve::SolveReport,
        json: &neumann::run::SolveJson,
        note: Option<String>,
    ) -> PyResult<Solution> {
        if let Some(n) = note {
            warn(py, &n)?;
        }
        Ok(Solution {
            operator,
            bounces: rgb3(py, &report.bounces).unbind(),
            total: rgb2(py, &report.total).unbind(),
            residual_history: vec1(py, report.residual_history.clone()).unbind(),
            json: to_json(json)?,
            n_bounces: report.bounces.len(),
            solver: report.solver,
            iterations: report.iterations,
            converged: report.converged,
            seconds: report.seconds,
        })
    }
}

#[pymethods]
impl Solution {
    /// `(K+1, n, 3)` float64: bounce term Lₖ = Kᵏ Le per patch and channel,
    /// k = 0..K (fewer when the series reached `tol` first, with a
    /// warning), W/(m²·sr). The JSON's `bounces`.
    #[getter]
    fn bounces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        self.bounces.bind(py).clone()
    }

    /// `(n, 3)` float64: the solution L = Σₖ Lₖ, W/(m²·sr). The JSON's `total`.
    #[getter]
    fn total<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.total.bind(py).clone()
    }

    /// ‖Le + K x − x‖/‖Le‖ after each iteration.
    #[getter]
    fn residual_history<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.residual_history.bind(py).clone()
    }

    /// The operator that was solved (patches, T, ρ(K)).
    #[getter]
    fn operator(&self) -> Operator {
        self.operator.clone()
    }

    /// The patches, in the order of `bounces` and `total`.
    #[getter]
    fn patches(&self) -> Patches {
        self.operator.patches()
    }

    /// ρ(K) (the JSON's `spectral_radius`).
    #[getter]
    fn spectral_radius(&self) -> f64 {
        self.operator.prep.spectral_radius.max()
    }

    /// The solver's label (`neumann`, `jacobi`, `gauss-seidel`, `southwell`, `lu`).
    #[getter]
    fn solver(&self) -> &'static str {
        self.solver.label()
    }

    /// Iterations done.
    #[getter]
    fn iterations(&self) -> usize {
        self.iterations
    }

    /// Whether the residual reached `tol`.
    #[getter]
    fn converged(&self) -> bool {
        self.converged
    }

    /// Wall time of the solve, seconds.
    #[getter]
    fn seconds(&self) -> f64 {
        self.seconds
    }

    /// The command's JSON as a dict (`patches`, `bounces`, `total`,
    /// `spectral_radius`, `row_sum_min`, `row_sum_max`, `timings_s`, and the
    /// extensions), without the `run` record the command adds.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.json)
    }

    fn __repr__(&self) -> String {
        format!(
            "neumann.Solution({} patches, {} bounce terms, {} {} iterations, converged: {})",
            self.operator.prep.patches.len(),
            self.n_bounces,
            self.solver.label(),
            self.iterations,
            self.converged
        )
    }
}

/// Solves `scene` as `neumann solve SCENE` does, with the same settings
/// (keywords are the command's flags) and the same numbers bit for bit.
///
/// - `scene`: built-in name, file path, dict in the TOML schema, or `Scene`;
/// - `patches` (about that many, default 1000) or `patch_size` (largest
///   edge, scene units);
/// - `bounces`: terms Lₖ kept, k = 0..bounces; `solver`: `neumann`,
///   `jacobi`, `gauss-seidel`, `southwell` or `lu`; `tol`: relative
///   residual at which iteration stops; `max_iterations`: budget;
/// - `seed`: master seed (the visibility sampling).
///
/// Returns a `Solution`: `bounces` `(K+1, n, 3)`, `total` `(n, 3)`
/// (float64, W/(m²·sr)), in the patch order of the command's JSON.
/// Raises `ConfigError`, `SceneError`, `RefusedError` with the command's
/// messages.
#[pyfunction]
#[pyo3(signature = (scene, *, patches = None, patch_size = None, bounces = 8, solver = "neumann", seed = 1, tol = 1e-10, max_iterations = 100_000, visibility_rays = None, exact_occluders = None, set = None, allow_nonphysical = false))]
#[allow(clippy::too_many_arguments)]
pub fn solve(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    patches: Option<usize>,
    patch_size: Option<f64>,
    bounces: usize,
    solver: &str,
    seed: u64,
    tol: f64,
    max_iterations: usize,
    visibility_rays: Option<usize>,
    exact_occluders: Option<usize>,
    set: Option<&Bound<'_, PyDict>>,
    allow_nonphysical: bool,
) -> PyResult<Solution> {
    let scene = resolve(py, scene, set, allow_nonphysical)?;
    check_one_discretisation(patches, patch_size)?;
    let request = SolveRequest {
        patches,
        patch_size,
        seed,
        visibility_rays,
        exact_occluders,
        bins: None,
        solve: SolveConfig {
            solver: py_result(solver.parse())?,
            bounces,
            tol,
            max_iterations,
            ..Default::default()
        },
        hierarchical: None,
        adapt: None,
    };
    let s = scene.inner.clone();
    let run = py_result(py.detach(|| neumann::run::run_solve(&s, &request, false)))?;
    let operator = Operator {
        scene,
        prep: Arc::new(run.prep),
        op_cfg: run.operator_config,
    };
    Solution::new(py, operator, &run.report, &run.json, run.note)
}
