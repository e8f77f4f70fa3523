//! e06_direct_lighting_strategies runs (`--quick`) and ranks the
//! direct-lighting strategies as the lecture predicts for the Cornell box.
//!
//! The experiment is compiled into this test crate as a module, so the test
//! calls its `run` directly (no process, no argument parsing). Only
//! equal-spp figures are asserted: they are deterministic for a fixed seed,
//! while the equal-time spp depend on measured timings.

#[path = "../experiments/e06_direct_lighting_strategies.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e06_mis_and_light_sampling_beat_brdf_sampling_at_equal_spp() {
    let tmp = tempfile::tempdir().expect("temporary folder");
    let args = ExperimentArgs::quick(tmp.path().join("e06"));
    let s = exp::run(&args).expect("e06 --quick runs");
    let st = &s.strategies;
    let e = |label: &str| {
        st.method(label)
            .unwrap_or_else(|| panic!("method {label} missing"))
            .rmse_equal_spp
    };
    let (uniform, cosine, light, mis) =
        (e("uniform_hemisphere"), e("cosine"), e("light"), e("mis"));
    let table =
        format!("uniform {uniform:.3e}, cosine {cosine:.3e}, light {light:.3e}, mis {mis:.3e}");
    assert!(
        [uniform, cosine, light, mis]
            .iter()
            .all(|x| x.is_finite() && *x > 0.0),
        "{table}"
    );

    // MIS lowest of the four. Against uniform and cosine sampling the gap is
    // a factor ~35 at 16 spp (measured 2026-12-12), so half is a safe bound.
    assert!(mis < 0.5 * uniform && mis < 0.5 * cosine, "{table}");
    // Against light sampling MIS is tied in this scene: the light hangs 1 cm
    // under the ceiling, which it cannot light, so no lit surface comes close
    // to it, where cosine samples would help. Measured 2026-12-12 at 16 spp,
    // seeds 1–5: mis/light = 1.018, 0.911, 0.976, 1.003, 0.972 (at 1–64 spp
    // 0.91–1.05) — the RMSE over 64×64×3 values fluctuates by a few per
    // cent. So "lowest" is asserted up to that resolution: mis ≤ 1.06·light.
    assert!(mis <= 1.06 * light, "{table}");
    // Light sampling beats uniform hemisphere sampling (factor ~40 measured).
    assert!(light < 0.5 * uniform, "{table}");

    // The equal-time budget is MIS's own cost at equal spp, so MIS gets
    // exactly equal_spp (rounding of budget / time per sample·pixel).
    assert_eq!(
        st.method("mis").map(|m| m.equal_time_spp),
        Some(st.equal_spp)
    );

    // Several lights: sampling every light beats one light chosen ∝ power at
    // equal spp (factor ~7 measured 2026-12-12; the small lights near the
    // walls are chosen with ~12% probability but dominate there).
    let l = &s.lights;
    let one = l
        .method("one_light_by_power")
        .expect("one light")
        .rmse_equal_spp;
    let all = l
        .method("all_lights_m1")
        .expect("all lights")
        .rmse_equal_spp;
    assert!(
        all < 0.5 * one,
        "all lights {all:.3e}, one ∝ power {one:.3e}"
    );

    // The run folder holds what the experiment says it wrote.
    let out = &args.out;
    crate::common::assert_files_written(
        out,
        &s.files,
        &[
            "rmse_vs_spp.png",
            "lights_rmse_vs_spp.svg",
            "direct.png",
            "direct_mis_equal_spp.exr",
            "direct_uniform_hemisphere_equal_time.png",
            "reference.exr",
        ],
    );
    let a = crate::common::read_exr_attributes(&out.join("direct_mis_equal_spp.exr"));
    assert_eq!(a["neumann:bounce"], "1", "{a:?}");
    assert_eq!(a["neumann:method"], "mis", "{a:?}");
    let csv = crate::common::read_run_folder(out);
    for metric in ["rmse_equal_spp", "rmse_equal_time", "seconds_per_sample"] {
        assert!(
            csv.lines().any(|l| l.contains(&format!(",{metric},"))),
            "no {metric} rows"
        );
    }
}
