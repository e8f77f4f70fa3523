//! e08_verdict_power on its `--quick` setting: the verdict catches large
//! planted faults at the bounce they act on and passes the correct tracer.

#[allow(dead_code)]
#[path = "../experiments/e08_verdict_power.rs"]
mod e08;

#[test]
fn e08_quick_detects_large_faults_where_they_act() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = e08::run(&neumann::experiment::ExperimentArgs::quick(
        dir.path().join("e08"),
    ))
    .expect("e08 --quick runs");
    let at = |fault: &str, eps: f64| {
        s.points
            .iter()
            .find(|p| p.fault == fault && (p.eps - eps).abs() < 1e-12)
            .unwrap_or_else(|| panic!("{fault} at {eps}"))
    };
    // The correct tracer: no false alarm in the quick seeds (4 seeds at
    // α = 0.01: P(any) ≤ 0.04, and the seeds are fixed).
    assert_eq!(at("t_scale", 0.0).detected, 0);
    // T × 1.05 makes bounce k 5k% too bright: every seed fails at k = 1 (a
    // 5% bias against a ~1% standard error).
    let t = at("t_scale", 0.05);
    assert_eq!(t.detected_per_bounce[1], t.seeds, "{t:?}");
    // The red wall's albedo × 1.05 changes bounce 1 on the red wall only.
    let a = at("albedo", 0.05);
    assert_eq!(a.detected_per_bounce[1], a.seeds, "{a:?}");
    // The uniform pdf mixed in at 30%: +10% per BRDF-sampled bounce, k ≥ 2.
    let p = at("pdf_mix", 0.3);
    assert_eq!(p.detected_per_bounce[1], 0, "{p:?}");
    assert_eq!(p.detected_per_bounce[2], p.seeds, "{p:?}");
    // Roulette forgetting 1/q at event 3 leaves bounces ≤ 3 exact.
    let r = at("roulette_at_3", 0.5);
    assert!(r.detected_per_bounce[..=3].iter().all(|&d| d == 0), "{r:?}");
    assert!(dir.path().join("e08/power_t_scale.svg").exists());
}
