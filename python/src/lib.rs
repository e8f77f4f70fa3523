//! The Python bindings of neumann: the native module `neumann._neumann`,
//! re-exported whole by the package `neumann` (py/neumann/).
//!
//! Each function is a thin layer over the library function the command
//! line calls (`neumann::run::run_solve` for `solve`, `check_render` and
//! `render` for `render`, `verify::command::crosscheck_command` for
//! `crosscheck`), so a call and the command with the same settings give the
//! same bits. Long work runs with the GIL released (`Python::detach`).
//! Errors become Python exceptions whose text is the command's message
//! (what follows `neumann: error: ` on its stderr); the flags they name
//! (`--patches`) are the keywords here (`patches`).
//!
//! Arrays: per-patch quantities are `(n, …)` in the patch order of the
//! command's JSON; per-bounce ones `(K+1, n, 3)` (bounce k first, then
//! patch, then channel r, g, b); images `(K+1, H, W, 3)` float32, row 0 at
//! the top. Radiance is patch-averaged outgoing radiance, W/(m²·sr).

use pyo3::prelude::*;

mod arrays;
mod errors;
mod operator;
mod scene;
mod trace;

/// The native module.
#[pymodule]
fn _neumann(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("NeumannError", py.get_type::<errors::NeumannError>())?;
    m.add("SceneError", py.get_type::<errors::SceneError>())?;
    m.add("ConfigError", py.get_type::<errors::ConfigError>())?;
    m.add("RefusedError", py.get_type::<errors::RefusedError>())?;
    m.add_class::<scene::Scene>()?;
    m.add_class::<operator::Patches>()?;
    m.add_class::<operator::Operator>()?;
    m.add_class::<operator::Solution>()?;
    m.add_function(wrap_pyfunction!(scene::load_scene, m)?)?;
    m.add_function(wrap_pyfunction!(operator::discretise, m)?)?;
    m.add_function(wrap_pyfunction!(operator::build_operator, m)?)?;
    m.add_function(wrap_pyfunction!(operator::solve, m)?)?;
    m.add_function(wrap_pyfunction!(trace::render, m)?)?;
    m.add_function(wrap_pyfunction!(trace::probe, m)?)?;
    m.add_function(wrap_pyfunction!(trace::crosscheck, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
