//! Library vectors as numpy arrays (copies: the arrays own their data).

use neumann::radiance::Rgb;
use numpy::ndarray::{Array1, Array2, Array3, Array4};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArray4};
use pyo3::prelude::*;

/// `(n,)` float64.
pub fn vec1<'py>(py: Python<'py>, v: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    Array1::from_vec(v).into_pyarray(py)
}

/// `(n, 3)` float64 from one `[f64; 3]` per row.
pub fn rows3<'py>(
    py: Python<'py>,
    v: impl IntoIterator<Item = [f64; 3]>,
) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = v.into_iter().flatten().collect();
    let n = flat.len() / 3;
    Array2::from_shape_vec((n, 3), flat)
        .expect("three values per row")
        .into_pyarray(py)
}

/// `(n, 3)` float64 from colours.
pub fn rgb2<'py>(py: Python<'py>, v: &[Rgb]) -> Bound<'py, PyArray2<f64>> {
    rows3(py, v.iter().map(|c| c.to_array()))
}

/// `(K, n, 3)` float64 from K vectors of n colours.
pub fn rgb3<'py>(py: Python<'py>, v: &[Vec<Rgb>]) -> Bound<'py, PyArray3<f64>> {
    let n = v.first().map_or(0, Vec::len);
    let flat: Vec<f64> = v
        .iter()
        .flat_map(|b| b.iter().flat_map(|c| c.to_array()))
        .collect();
    Array3::from_shape_vec((v.len(), n, 3), flat)
        .expect("one colour per patch per bounce")
        .into_pyarray(py)
}

/// `(H, W, 3)` float32 of one image (row-major, row 0 at the top).
pub fn image3<'py>(py: Python<'py>, img: &neumann::camera::Image) -> Bound<'py, PyArray3<f32>> {
    let flat: Vec<f32> = img.data.iter().flatten().copied().collect();
    Array3::from_shape_vec((img.height as usize, img.width as usize, 3), flat)
        .expect("width × height pixels")
        .into_pyarray(py)
}

/// `(K, H, W, 3)` float32 of K images of one size.
pub fn images4<'py>(py: Python<'py>, imgs: &[neumann::camera::Image]) -> Bound<'py, PyArray4<f32>> {
    let (w, h) = imgs
        .first()
        .map_or((0, 0), |i| (i.width as usize, i.height as usize));
    let flat: Vec<f32> = imgs
        .iter()
        .flat_map(|i| i.data.iter().flatten().copied())
        .collect();
    Array4::from_shape_vec((imgs.len(), h, w, 3), flat)
        .expect("images of one size")
        .into_pyarray(py)
}

/// A serde value as a Python object (through `json.loads`, so numbers keep
/// every bit: serde_json writes the shortest text that reads back exactly).
pub fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// Serialises `value` as JSON text.
pub fn to_json<T: serde::Serialize>(value: &T) -> PyResult<String> {
    serde_json::to_string(value)
        .map_err(|e| crate::errors::NeumannError::new_err(format!("encoding JSON failed: {e}")))
}
