//! Criterion benchmark of the path tracer: `render cornell` at 256×256,
//! 64 spp, paths of at most 8 bounces (Russian roulette from bounce 5, as
//! Mitsuba's `path` integrator at max_depth 9 and rr_depth 5), reported as
//! paths/s through criterion's throughput, with the wavefront integrator
//! (`render`'s default, diffuse shading over f32 lanes) and the scalar one
//! side by side (the same estimator). The side-by-side comparison with
//! Mitsuba 3 is `scripts/compare_mitsuba.py` (README "Performance").

use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use neumann::patches::{discretise, Discretisation};
use neumann::scene::load_scene;
use neumann::trace::render::{render_with, Integrator};
use neumann::trace::{TraceConfig, Tracer};
use std::hint::black_box;
use std::time::Duration;

fn bench_render(c: &mut Criterion) {
    let scene = load_scene("cornell", &[], false).expect("cornell");
    let patches = discretise(&scene, Discretisation::Count(1000)).expect("patches");
    let cam = scene.camera.clone().expect("camera");
    // criterion's test mode (`cargo test --benches`) runs one iteration: keep it small.
    let quick = !std::env::args().any(|a| a == "--bench");
    let spp = if quick { 1 } else { 64 };
    let cfg = TraceConfig {
        max_bounces: 8,
        max_depth: 8,
        rr_depth: 5,
        ..Default::default()
    };
    let tracer = Tracer::new(&scene, &patches, cfg);
    let mut group = c.benchmark_group("render");
    group.sample_size(10);
    group.sampling_mode(SamplingMode::Flat);
    group.measurement_time(Duration::from_secs(30));
    let paths = cam.resolution[0] as u64 * cam.resolution[1] as u64 * spp as u64;
    group.throughput(Throughput::Elements(paths));
    for (integrator, label) in [
        (Integrator::Wavefront, "wavefront"),
        (Integrator::Scalar, "scalar"),
    ] {
        group.bench_function(format!("cornell/256x256/{spp}spp/8bounces/{label}"), |b| {
            b.iter(|| black_box(render_with(&tracer, &cam, spp, integrator, false)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
