//! # neumann — operator-form light transport
//!
//! The rendering equation L = Le + K L made concrete: surfaces are cut into
//! patches, the one-bounce operator K = R∘T is built as explicit matrices
//! (T the form factors, R the albedos), the Neumann series L = Σ Kᵏ Le is
//! summed bounce by bounce, and each bounce can be checked against a Monte
//! Carlo path tracer. The mathematics and its equation numbers are in
//! `docs/equations.md`: a comment citing `DESIGN (n)` means its equation
//! (n), and `DESIGN "Section"` its section of that name. The interfaces
//! other programs rely on (scene files, commands, JSON) are in
//! `docs/contract.md`, cited as `CONTRACT.md "Section"`; README.md has the
//! measured figures.
//!
//! Pipeline (data flows one way): [`scene`] → [`patches`] → [`operator`] →
//! [`solve`] → [`output`]; [`accel`] and [`camera`] serve image output.
//! [`main_job`] is the `neumann` binary's default job as a library function.
//!
//! ## Glossary
//! - `le`: emitted radiance Le per patch and channel; `rho`: albedo ρ;
//! - `f_ij`, `t`: form factor Fᵢⱼ, the transport matrix T;
//! - `k`: the operator K = R∘T; `bounces[k]`: the term Lₖ = Kᵏ Le;
//! - `total`: the solution L = Σₖ Lₖ; radiance is patch-averaged outgoing
//!   radiance in W/(m²·sr) (radiosity B = π L);
//! - `spp`: samples per pixel.
//!
//! ## Example
//! ```
//! use neumann::{scene, patches, operator, solve};
//! let s = scene::load_scene("furnace", &[("albedo".into(), "0.5".into())], false).unwrap();
//! let p = patches::discretise(&s, patches::Discretisation::Count(24)).unwrap();
//! let (t, _) = operator::assemble_transport(&s, &p, &Default::default(), false);
//! let op = operator::Operator::new(t, &p);
//! let le: Vec<neumann::radiance::Rgb> = p.patches.iter().map(|q| q.emission).collect();
//! let sr = op.spectral_radius(1e-9, 1000);
//! let r = solve::solve(&op, &le, &sr, &Default::default()).unwrap();
//! // Closed furnace: L = Le / (1 − ρ) = 2 everywhere.
//! assert!((r.total[0][0] - 2.0).abs() < 1e-4);
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod accel;
pub mod adaptive;
pub mod bsdf;
pub mod camera;
pub mod distribution;
pub mod environment;
pub mod error;
pub mod experiment;
pub mod export;
pub mod main_job;
pub mod operator;
pub mod output;
pub mod patches;
pub mod platform;
pub mod plot;
pub mod progress;
pub mod radiance;
pub mod report;
pub mod run;
pub mod sampling;
pub mod scene;
pub mod solve;
pub mod stats;
pub mod trace;
pub mod verify;

pub use error::{Error, Result};
