//! Statistics shared by the cross-check, the tracer's accumulators and the
//! experiments: distribution functions (from `statrs`, with the few that no
//! kept crate provides written here), moment accumulators and fits.
//!
//! One home per idea: a z-score, a p-value, a Welford update or a slope fit
//! is computed here and nowhere else.

pub mod accum;
pub mod dist;
pub mod fit;
pub mod moments;
pub mod norms;
