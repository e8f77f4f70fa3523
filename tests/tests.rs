//! neumann's integration tests: one test crate, run with
//! `cargo test --release`. Modules, cheapest rung first:
//!
//! - `common`: `assert_close!`, closed-form form factors, shared fixtures
//!   (operators assembled once), the runner for the `neumann` binary;
//! - `form_factors`: analytic form factors through the public pipeline
//!   (plates, corner, refined meshes, non-square rectangles);
//! - `exact_visibility`: exact T for polygonal occluders: the same for
//!   every seed, closed forms with a wall through two plates, agreement
//!   with sampled visibility within the samples' noise;
//! - `invariants`: `validate()` and reciprocity on every built-in scene ×
//!   discretisation, closed-scene row sums, and the edge cases (one patch,
//!   patches that see nothing, ρ = 0, ρ = 0.999), and scenes/cornell.toml
//!   (the Mitsuba comparison's copy) = the built-in `cornell`;
//! - `hierarchical`: the hierarchical operator against the dense one on
//!   the same patches (ε = 0 is the dense T, errors shrink with ε,
//!   reciprocity, LU = Neumann on it, `solve --operator hierarchical`);
//! - `furnace`: Lₖ = ρᵏ Le, L = Le/(1 − ρ), Sₙ = Le(1 − ρⁿ⁺¹)/(1 − ρ);
//! - `solvers`: Neumann, Jacobi, Gauss–Seidel, Southwell against LU; the
//!   mixed-precision LU against Neumann, bit-identical at 1 and 2 threads,
//!   its f64 fallback near ρ(K) = 1;
//! - `spectral`: ρ(K) and its Collatz–Wielandt bracket against an
//!   eigen-decomposition;
//! - `refusals`: singular, divergent and too-large-for-memory work;
//! - `bad_input`: every bad input through the binary (exit 2, the file, the
//!   field and the fix, no panic);
//! - `hostile`: issue 15's table, row by row: values beyond the ranges
//!   (exit 2 naming the field), special files, links and folders as output
//!   paths, failed and interrupted writes (no temporary, no partial set),
//!   stale output sets, memory refusals of images and of scene files with
//!   too many surfaces, rows of T above 1, the messages, a closed stdout;
//! - `loader_fuzz`: random and mutated scene files through the loader (a
//!   clean result or error, never a panic or a hang);
//! - `directional`: the directional operator over (patch, bin) cells: a
//!   diffuse scene builds today's operator bit for bit, the mirror-image
//!   closed form of bounce 2, reciprocity and energy balance, every solver
//!   agreeing on the glossy Cornell box;
//! - `environment`: the sky in the tracer (ρL under a constant sky, a
//!   closed scene ignores it, the importance-sampled map against BRDF
//!   sampling);
//! - `export`: `neumann export` (the pbrt-v4 file parsed for its
//!   structure, refusals, the Mitsuba XML balanced) and `crosscheck
//!   --images` (synthetic images pass and a 2% bias fails; render
//!   --images-protocol then crosscheck --images through the binary);
//! - `materials`: non-diffuse BSDFs in the tracer (a mirror furnace sees
//!   Le at every bounce; glass creates no energy) and the operator
//!   commands refusing them;
//! - `mesh`: `[[mesh]]` OBJ scenes: the Cornell box as OBJ triangles gives
//!   the built-in's per-wall solution and passes the cross-check, the
//!   furnished room runs through solve, render and crosscheck, coincident
//!   mesh faces are found, bad meshes are refused naming file and face;
//! - `cli`: CONTRACT.md's JSON, Matrix Market, CSV and EXR outputs,
//!   determinism, and the main job;
//! - `main_job`: the main job on the glossy Cornell box (`cornell-glossy`,
//!   the built-in that is scenes/cornell_materials.toml) with small
//!   settings: the directional operator, the report page and a passing
//!   cross-check;
//! - `verdict`: the cross-check's calibration on coloured scenes (Cornell,
//!   two rooms joined by a door), its coverage, outcomes and power;
//! - `trace`: the path tracer against exact furnace answers (probe and every
//!   pixel, both modes), the Cornell discrete cross-check, calibration of
//!   the error bars, power against planted faults (`--features faults`),
//!   and bit-identical renders with 1 and 2 threads;
//! - `experiments_e0N`: each experiment of experiments/ on its `--quick`
//!   setting (the source is included with `#[path]` and its `run` called),
//!   asserting the science: shares and partial sums (e01), fitted slopes
//!   against log ρ and solver agreement (e02), a non-empty monotone Pareto
//!   front (e03), acne, refusals and the point-light zero (e04), bounces 0–1
//!   passing and k ≥ 2 shrinking under refinement (e05), MIS/light against
//!   BRDF sampling (e06), RMSE ∝ N^(−1/2) (e07), mirror and glass light
//!   arriving at higher bounces than diffuse light (e09), the directional
//!   operator's bounce 0 exact and its per-bounce errors charted (e10).

#[macro_use]
mod common;

mod adaptive;
mod bad_input;
mod cli;
mod directional;
mod environment;
mod exact_visibility;
mod experiments_e01;
mod experiments_e02;
mod experiments_e03;
mod experiments_e04;
mod experiments_e05;
mod experiments_e06;
mod experiments_e07;
#[cfg(feature = "faults")]
mod experiments_e08;
mod experiments_e09;
mod experiments_e10;
mod experiments_e11;
mod experiments_e13;
mod export;
mod form_factors;
mod furnace;
mod hierarchical;
mod hostile;
mod invariants;
mod loader_fuzz;
mod main_job;
mod materials;
mod mesh;
mod refusals;
mod solvers;
mod spectral;
mod trace;
mod verdict;
