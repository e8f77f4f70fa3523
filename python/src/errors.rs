//! The library's errors as Python exceptions, and its notes as warnings.
//!
//! `NeumannError` (a `ValueError`: every error of the library is about its
//! input) with `SceneError` (a scene file, dict or built-in parameter),
//! `ConfigError` (a setting, named by its command-line flag) and
//! `RefusedError` (work that cannot be done as asked: memory, a divergent
//! series); a file that cannot be read is an `OSError`. The text is the
//! command line's message.

use pyo3::exceptions::{PyOSError, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use std::ffi::CString;

pyo3::create_exception!(
    neumann,
    NeumannError,
    PyValueError,
    "An error of neumann's input; the text is the command line's message."
);
pyo3::create_exception!(
    neumann,
    SceneError,
    NeumannError,
    "A scene (file, dict or built-in parameter) is invalid: `FILE: field `F`: reason`."
);
pyo3::create_exception!(
    neumann,
    ConfigError,
    NeumannError,
    "A setting is invalid; the message names it by its command-line flag (`--patches` for `patches`)."
);
pyo3::create_exception!(
    neumann,
    RefusedError,
    NeumannError,
    "The work cannot be done as asked (too large for memory, a divergent series), with the numbers and the fix."
);

/// The Python exception for a library error.
pub fn to_py(e: neumann::Error) -> PyErr {
    let msg = e.to_string();
    match e {
        neumann::Error::Scene { .. } => SceneError::new_err(msg),
        neumann::Error::InvalidConfig { .. } => ConfigError::new_err(msg),
        neumann::Error::Refused { .. } => RefusedError::new_err(msg),
        neumann::Error::Io { .. } => PyOSError::new_err(msg),
        _ => NeumannError::new_err(msg),
    }
}

/// A library result as a Python one.
pub fn py_result<T>(r: neumann::Result<T>) -> PyResult<T> {
    r.map_err(to_py)
}

/// Issues `message` as a `UserWarning` (what the command prints as
/// `warning: …` or `note: …` on stderr).
pub fn warn(py: Python<'_>, message: &str) -> PyResult<()> {
    let text = CString::new(message.replace('\0', " ")).expect("NULs replaced");
    PyErr::warn(py, &py.get_type::<PyUserWarning>(), &text, 2)
}
