//! Scenes: a built-in name, a TOML file path, or a dict in the TOML schema
//! (docs/contract.md "Scene files"), loaded and checked exactly as the
//! command line loads them; `Scene.with_material` changes one material.

use crate::errors::{py_result, warn, SceneError};
use neumann::radiance::Rgb;
use neumann::scene::builtin::Builtin;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::sync::Arc;

/// What a dict scene is called in messages (its `source`); relative paths
/// inside it (an environment map) are relative to the working directory.
pub const DICT_SOURCE: &str = "<dict>";

/// A loaded, checked scene (immutable; `with_material` returns a new one).
#[pyclass(frozen, module = "neumann")]
#[derive(Clone)]
pub struct Scene {
    pub inner: Arc<neumann::scene::Scene>,
    /// Whether albedo above 1 was allowed (kept for `with_material`).
    pub allow_nonphysical: bool,
}

/// Loads a scene: a built-in name (`cornell`, `furnace`, `plates`,
/// `corner`) with `set` parameters, a TOML file path, or a dict in the TOML
/// schema (`{"materials": {...}, "quad": [{...}], ...}`). Coincident
/// surfaces give a `UserWarning` (the command refuses them unless
/// `--allow-coincident`, then prints the same line as a warning).
///
/// Raises `SceneError` (the command's message) on a bad scene.
#[pyfunction]
#[pyo3(signature = (scene, *, set = None, allow_nonphysical = false))]
pub fn load_scene(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    set: Option<&Bound<'_, PyDict>>,
    allow_nonphysical: bool,
) -> PyResult<Scene> {
    resolve(py, scene, set, allow_nonphysical)
}

/// The scene of a `scene` argument: a `Scene` as it is (then `set` must be
/// empty), else loaded by [`load_scene`].
pub fn resolve(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    set: Option<&Bound<'_, PyDict>>,
    allow_nonphysical: bool,
) -> PyResult<Scene> {
    let params = match set {
        Some(d) => d
            .iter()
            .map(|(k, v)| Ok((k.extract::<String>()?, param_text(&v)?)))
            .collect::<PyResult<Vec<_>>>()?,
        None => Vec::new(),
    };
    if let Ok(s) = scene.cast::<Scene>() {
        if !params.is_empty() {
            return Err(crate::errors::ConfigError::new_err(
                "--set: `set` applies when a built-in scene is loaded by name; this Scene is loaded already",
            ));
        }
        return Ok(s.get().clone());
    }
    let loaded = if let Ok(name) = scene.extract::<String>() {
        py.detach(|| neumann::scene::load_scene(&name, &params, allow_nonphysical))
    } else if let Ok(path) = scene.extract::<std::path::PathBuf>() {
        let name = path.to_string_lossy().into_owned();
        py.detach(|| neumann::scene::load_scene(&name, &params, allow_nonphysical))
    } else if let Ok(d) = scene.cast::<PyDict>() {
        if !params.is_empty() {
            return Err(crate::errors::ConfigError::new_err(format!(
                "--set: `set` sets parameters of built-in scenes ({}); a dict scene states its values itself",
                Builtin::NAMES.join(", ")
            )));
        }
        let table = toml_table(d, "")?;
        let text = toml::to_string(&table).map_err(|e| {
            SceneError::new_err(format!("{DICT_SOURCE}: the dict is not a TOML table: {e}"))
        })?;
        neumann::scene::file::parse_scene(&text, DICT_SOURCE)
            .and_then(|s| s.validate(allow_nonphysical).map(|()| s))
    } else {
        return Err(PyTypeError::new_err(format!(
            "scene must be a built-in name or file path (str or os.PathLike), a dict in the TOML schema, or a neumann.Scene, not {}",
            scene.get_type().name()?
        )));
    };
    let s = py_result(loaded)?;
    // The command refuses these without --allow-coincident; here they warn
    // (a notebook may turn `UserWarning` into errors with `warnings`).
    for w in py_result(neumann::run::coincident_check(&s, true))? {
        warn(py, &w)?;
    }
    Ok(Scene {
        inner: Arc::new(s),
        allow_nonphysical,
    })
}

/// A `set` value as the text `--set key=value` would carry: numbers as
/// Python writes them, a colour as `r,g,b`.
fn param_text(v: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(s) = v.extract::<String>() {
        return Ok(s);
    }
    if let Ok(seq) = v.extract::<Vec<f64>>() {
        return Ok(seq
            .iter()
            .map(|x| format!("{x}"))
            .collect::<Vec<_>>()
            .join(","));
    }
    Ok(v.str()?.to_string())
}

/// A Python dict as a TOML table; `path` names the place in messages.
fn toml_table(d: &Bound<'_, PyDict>, path: &str) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| {
            SceneError::new_err(format!(
                "{DICT_SOURCE}: a key of `{}` is not a string: {}",
                if path.is_empty() { "(top)" } else { path },
                k.repr().map(|r| r.to_string()).unwrap_or_default()
            ))
        })?;
        let here = if path.is_empty() {
            key.clone()
        } else {
            format!("{path}.{key}")
        };
        t.insert(key, toml_value(&v, &here)?);
    }
    Ok(t)
}

/// A Python value as a TOML value: bool, int, float, str, list/tuple,
/// dict, or anything with `tolist()` (numpy arrays and scalars).
fn toml_value(v: &Bound<'_, PyAny>, path: &str) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(v.extract()?));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(toml::Value::Table(toml_table(d, path)?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v
            .try_iter()?
            .enumerate()
            .map(|(i, x)| toml_value(&x?, &format!("{path}[{i}]")))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    if v.hasattr("tolist")? {
        return toml_value(&v.call_method0("tolist")?, path);
    }
    Err(SceneError::new_err(format!(
        "{DICT_SOURCE}: field `{path}`: {} of type {} has no TOML form (use numbers, strings, lists and dicts)",
        v.repr()?,
        v.get_type().name()?
    )))
}

fn rgb_tuple(c: Rgb) -> (f64, f64, f64) {
    (c[0], c[1], c[2])
}

#[pymethods]
impl Scene {
    /// Where the scene came from: a file path, `builtin:NAME` or `<dict>`.
    #[getter]
    fn source(&self) -> String {
        self.inner.source.clone()
    }

    /// Surface names, in surface order (patches keep their surface's name).
    #[getter]
    fn surfaces(&self) -> Vec<String> {
        self.inner.surfaces.iter().map(|s| s.name.clone()).collect()
    }

    /// Each surface's material name, in surface order.
    #[getter]
    fn surface_materials(&self) -> Vec<String> {
        self.inner
            .surfaces
            .iter()
            .map(|s| self.inner.materials[s.material.0 as usize].name.clone())
            .collect()
    }

    /// Materials by name: `{"albedo": (r, g, b), "emission": (r, g, b)
    /// (radiance, W/(m²·sr)), "bsdf": None or the Mitsuba plugin name}`.
    #[getter]
    fn materials<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        for m in &self.inner.materials {
            let d = PyDict::new(py);
            d.set_item("albedo", rgb_tuple(m.albedo))?;
            d.set_item("emission", rgb_tuple(m.emission))?;
            d.set_item("bsdf", m.bsdf.as_ref().map(|b| b.plugin_name()))?;
            out.set_item(&m.name, d)?;
        }
        Ok(out)
    }

    /// The camera as `{"eye", "look_at", "up", "fov_deg", "resolution"}`,
    /// or None.
    #[getter]
    fn camera<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(c) = &self.inner.camera else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("eye", c.eye.to_array())?;
        d.set_item("look_at", c.look_at.to_array())?;
        d.set_item("up", c.up.to_array())?;
        d.set_item("fov_deg", c.fov_deg)?;
        d.set_item("resolution", c.resolution)?;
        Ok(Some(d))
    }

    /// A copy with material `name`'s albedo and/or emission replaced
    /// (each `(r, g, b)` or one number for all three), checked as a scene
    /// file's would be.
    ///
    /// Raises `SceneError` for an unknown material or an invalid value.
    #[pyo3(signature = (name, *, albedo = None, emission = None))]
    fn with_material(
        &self,
        name: &str,
        albedo: Option<&Bound<'_, PyAny>>,
        emission: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Scene> {
        let mut s = (*self.inner).clone();
        let Some(m) = s.materials.iter_mut().find(|m| m.name == name) else {
            let names: Vec<&str> = self
                .inner
                .materials
                .iter()
                .map(|m| m.name.as_str())
                .collect();
            return Err(SceneError::new_err(format!(
                "{}: field `materials.{name}`: no such material; the scene's materials are {}",
                self.inner.source,
                names.join(", ")
            )));
        };
        if let Some(a) = albedo {
            m.albedo = colour(a)?;
        }
        if let Some(e) = emission {
            m.emission = colour(e)?;
        }
        py_result(s.validate(self.allow_nonphysical))?;
        Ok(Scene {
            inner: Arc::new(s),
            allow_nonphysical: self.allow_nonphysical,
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "neumann.Scene({:?}: {} surfaces, {} materials{})",
            self.inner.source,
            self.inner.surfaces.len(),
            self.inner.materials.len(),
            if self.inner.camera.is_some() {
                ", camera"
            } else {
                ""
            }
        )
    }
}

/// `(r, g, b)` or one number as a colour.
fn colour(v: &Bound<'_, PyAny>) -> PyResult<Rgb> {
    if let Ok(x) = v.extract::<f64>() {
        return Ok(Rgb::splat(x));
    }
    let c: Vec<f64> = v
        .extract()
        .map_err(|_| PyTypeError::new_err("a colour is (r, g, b) or one number"))?;
    match c[..] {
        [r, g, b] => Ok(Rgb::new(r, g, b)),
        _ => Err(PyTypeError::new_err(format!(
            "a colour has 3 channels (r, g, b), not {}",
            c.len()
        ))),
    }
}
