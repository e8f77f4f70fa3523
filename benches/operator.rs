//! Criterion benchmarks of the operator pipeline on the `cornell` built-in.
//!
//! What is measured, and why:
//! - `assemble_T/cornell/{1000,4000}`: building the form-factor matrix T
//!   ([`assemble_transport`], default [`OperatorConfig`]). Assembly is
//!   O(N²) pairs plus the shadow segments of the penumbra pairs, and it
//!   dominates every run, so its scaling from 1000 to 4000 patches is the
//!   figure that bounds the usable patch count.
//! - `solve/{neumann,jacobi,gauss-seidel,southwell}/4000`: each iterative
//!   solver to a relative residual of 1e-10 on a T built once, outside the
//!   timing (8 bounce terms kept, the `SolveConfig` default).
//!   Every sweep reads the dense N×N matrix, so these compare iteration
//!   counts times memory traffic.
//! - `solve/lu/2000`: the dense reference solve (the blocked f32 LU of
//!   I − K refined in f64, `solve::lu`), at `Count(2000)`.
//! - `lu/{mixed,nalgebra}/{1000,4000}`: the LU solver as `solve` runs it
//!   (three channels, refinement, residual check and 8 bounce terms)
//!   beside nalgebra's unblocked LU of the same three matrices, the solver
//!   it replaced (one `lu().solve()` per channel; 32.6 s at 3967 patches,
//!   so nalgebra is measured at `Count(1000)` only). scripts/lu_compare.sh
//!   times two `neumann` binaries against each other at 1000–4000.
//!
//! The ids carry the requested `Discretisation::Count`; the actual patch
//! counts (3967 for 4000, 982 for 1000, 2052 for 2000) are printed when a
//! benchmark first builds its input. Samples are few (criterion's minimum,
//! 10, flat sampling) because single iterations take seconds; target times
//! are short on purpose, so most benchmarks run one iteration per sample
//! and criterion's "Unable to complete 10 samples" warning is expected.
//!
//! Not timed, printed once from the setup of the 4000-patch solver
//! benchmarks: the accuracy of bounce 1 (K·Le, the direct light) with the
//! default visibility sampling, as the relative area-weighted L2 difference
//! ‖L₁ − L₁_ref‖ / ‖L₁_ref‖ (‖x‖² = Σᵢ Aᵢ Σ_c x²ᵢc) against a reference
//! T with `visibility.rays = 4096`, at `Count(1000)`. The reference casts
//! 64× the default's shadow segments: about 20 s at 1000 patches, but
//! about 5 minutes at 4000 (measured once outside this suite; the figure
//! there was 2.8e-4), which the suite's budget does not allow. Set
//! `NEUMANN_BENCH_ACCURACY=0` to skip it.
//!
//! Inputs are built lazily inside the benchmark closures, so a filter
//! (`cargo bench --bench operator -- assemble_T`) and `--list` build only
//! what they run. Without `--bench` (`cargo test --benches`, criterion's
//! test mode, one iteration each) every size is divided by 20 so the smoke
//! test stays quick.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, SamplingMode};
use neumann::operator::visibility::VisibilityConfig;
use neumann::operator::{assemble_transport, Operator, OperatorConfig};
use neumann::patches::{discretise, Discretisation, PatchSet};
use neumann::radiance::Rgb;
use neumann::run::{prepare, Prepared};
use neumann::scene::{load_scene, Scene};
use neumann::solve::{solve, SolveConfig, Solver};
use neumann::stats::norms::rel_area_diff;
use std::cell::OnceCell;
use std::hint::black_box;
use std::time::Duration;

/// Patch counts of the assembly benchmarks.
const ASSEMBLE_N: [usize; 2] = [1000, 4000];
/// Patch count of the iterative solver benchmarks.
const SOLVE_N: usize = 4000;
/// Patch count of the LU benchmark (see the module docs).
const LU_N: usize = 2000;
/// Patch count of the bounce-1 accuracy figure (see the module docs).
const ACCURACY_N: usize = 1000;
/// Shadow segments per penumbra pair of the accuracy reference.
const REFERENCE_RAYS: usize = 4096;
/// Every size is divided by this in criterion's test mode.
const TEST_DIVISOR: usize = 20;

/// True for a measuring run (`cargo bench`), false in criterion's test mode
/// (no `--bench`, or `--bench --test`), decided as criterion decides it.
fn measuring() -> bool {
    let args: Vec<String> = std::env::args().collect();
    args.iter().any(|a| a == "--bench") && !args.iter().any(|a| a == "--test")
}

/// `n`, or `n / TEST_DIVISOR` in test mode.
fn size(n: usize) -> usize {
    if measuring() {
        n
    } else {
        n / TEST_DIVISOR
    }
}

fn cornell() -> Scene {
    load_scene("cornell", &[], false).expect("the cornell built-in loads")
}

fn cornell_patches(scene: &Scene, n: usize) -> PatchSet {
    let p = discretise(scene, Discretisation::Count(n)).expect("cornell discretises");
    eprintln!("cornell, Count({n}): {} patches", p.len());
    p
}

/// Scene, patches, T (default config), K, ρ(K) and Le for `Count(n)`.
fn prepared(n: usize) -> Prepared {
    let p = prepare(
        &cornell(),
        Discretisation::Count(n),
        &OperatorConfig::default(),
        Solver::Lu,
        false,
    )
    .expect("the cornell operator fits in memory");
    eprintln!(
        "cornell, Count({n}): {} patches, T in {:.1} s, ρ(K) = {:.4}",
        p.patches.len(),
        p.t_form_factors,
        p.spectral_radius.max()
    );
    p
}

/// Prints the relative area-weighted L2 difference of bounce 1 between the
/// default [`OperatorConfig`] and [`REFERENCE_RAYS`] shadow segments.
fn print_bounce1_accuracy(n: usize) {
    if std::env::var("NEUMANN_BENCH_ACCURACY").is_ok_and(|v| v == "0") {
        return;
    }
    let scene = cornell();
    let patches = cornell_patches(&scene, n);
    let le: Vec<Rgb> = patches.patches.iter().map(|q| q.emission).collect();
    let bounce1 = |cfg: &OperatorConfig| {
        let (t, stats) = assemble_transport(&scene, &patches, cfg, false);
        let op = Operator::new(t, &patches);
        let mut l1 = vec![Rgb::ZERO; op.len()];
        op.apply_k(&le, &mut l1);
        (l1, op.areas().to_vec(), stats.seconds)
    };
    let (l1, area, secs) = bounce1(&OperatorConfig::default());
    let reference = OperatorConfig {
        visibility: VisibilityConfig {
            rays: REFERENCE_RAYS,
            ..VisibilityConfig::default()
        },
        ..OperatorConfig::default()
    };
    let (l1_ref, _, secs_ref) = bounce1(&reference);
    let rel = rel_area_diff(&area, &l1, &l1_ref);
    eprintln!(
        "bounce-1 accuracy, cornell {} patches: ‖L₁(rays={}) − L₁(rays={REFERENCE_RAYS})‖_A / ‖L₁(rays={REFERENCE_RAYS})‖_A = {rel:.3e} (T in {secs:.1} s and {secs_ref:.1} s)",
        patches.len(),
        VisibilityConfig::default().rays,
    );
}

fn bench_assembly(c: &mut Criterion) {
    let scene = cornell();
    let cfg = OperatorConfig::default();
    let mut group = c.benchmark_group("assemble_T");
    group
        .sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_secs(1));
    for n in ASSEMBLE_N.map(size) {
        // One assembly takes ~1 s at 1000 patches and 5–15 s at 4000 (load):
        // at 4000 a short target time leaves one iteration per sample.
        group.measurement_time(Duration::from_secs(if n > 2000 { 20 } else { 8 }));
        let patches = OnceCell::new();
        group.bench_function(BenchmarkId::new("cornell", n), |b| {
            let patches = patches.get_or_init(|| cornell_patches(&scene, n));
            b.iter(|| assemble_transport(&scene, black_box(patches), &cfg, false));
        });
    }
    group.finish();
}

fn bench_solvers(c: &mut Criterion) {
    let big = OnceCell::new();
    let small = OnceCell::new();
    let mut group = c.benchmark_group("solve");
    group
        .sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));
    for (solver, label) in Solver::ALL {
        let (n, input) = if solver == Solver::Lu {
            (size(LU_N), &small)
        } else {
            (size(SOLVE_N), &big)
        };
        let cfg = SolveConfig {
            solver,
            bounces: 8,
            tol: 1e-10,
            max_iterations: 100_000,
            ..SolveConfig::default()
        };
        group.bench_function(BenchmarkId::new(label, n), |b| {
            let p: &Prepared = input.get_or_init(|| {
                if solver != Solver::Lu {
                    print_bounce1_accuracy(size(ACCURACY_N));
                }
                prepared(n)
            });
            b.iter(|| {
                let r = solve(&p.op, black_box(&p.le), &p.spectral_radius, &cfg)
                    .expect("the cornell box is solvable");
                assert!(r.converged, "{label} did not converge");
                r
            });
        });
    }
    group.finish();
}

/// Patch counts of the LU benchmarks, and the largest nalgebra is run at.
const LU_BENCH_N: [usize; 2] = [1000, 4000];
const NALGEBRA_MAX_N: usize = 1000;

fn bench_lu(c: &mut Criterion) {
    let mut group = c.benchmark_group("lu");
    group
        .sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));
    let cfg = SolveConfig {
        solver: Solver::Lu,
        ..SolveConfig::default()
    };
    for n in LU_BENCH_N.map(size) {
        let input = OnceCell::new();
        group.bench_function(BenchmarkId::new("mixed", n), |b| {
            let p: &Prepared = input.get_or_init(|| prepared(n));
            b.iter(|| {
                let r = solve(&p.op, black_box(&p.le), &p.spectral_radius, &cfg)
                    .expect("the cornell box is solvable");
                assert!(r.converged, "LU did not converge");
                r
            });
        });
        if n <= size(NALGEBRA_MAX_N) {
            group.bench_function(BenchmarkId::new("nalgebra", n), |b| {
                let p: &Prepared = input.get_or_init(|| prepared(n));
                b.iter(|| {
                    (0..3)
                        .map(|c| {
                            let b = nalgebra::DVector::from_iterator(
                                p.le.len(),
                                p.le.iter().map(|v| v[c]),
                            );
                            p.op.i_minus_k_matrix(c)
                                .lu()
                                .solve(&b)
                                .expect("not singular")
                        })
                        .collect::<Vec<_>>()
                });
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_assembly, bench_solvers, bench_lu);
criterion_main!(benches);
