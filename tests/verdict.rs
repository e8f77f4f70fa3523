//! The verdict keeps its promise (docs/verdict.md): calibrated false alarms
//! on coloured scenes with occluders and rare paths, most comparisons
//! tested, the three outcomes, and planted faults caught at the bounce the
//! theory names.
//!
//! Calibration tolerances come from the binomial distribution: with a true
//! false-alarm rate p ≤ α = 0.01, N = 30 independent checks give ≥ 3
//! failures with probability P(X ≥ 3 | 30, 0.01) = 0.0033, so "at most 2"
//! is a test that a calibrated verdict fails with probability < 0.4%; the
//! old verdict (32% false alarms) would pass it with probability 4e-4.

use neumann::patches::Discretisation;
use neumann::scene::load_scene;
use neumann::stats::dist::binomial_upper;
use neumann::trace::Mode;
use neumann::verify::calibrate::{calibrate, run_crosscheck, CrossCheckConfig};
use neumann::verify::Outcome;

fn two_rooms() -> String {
    format!("{}/scenes/two_rooms.toml", env!("CARGO_MANIFEST_DIR"))
}

/// A short calibration: coarse mesh, few paths, many seeds; the operator at
/// the cross-check's own visibility setting (4096 rays: at 1024 its noise
/// skews the two-room scene's bounce-1 p-values, KS D = 0.33).
fn short_config(patches: usize, samples: usize) -> CrossCheckConfig {
    CrossCheckConfig {
        samples,
        discretisation: Discretisation::Count(patches),
        ..Default::default()
    }
}

fn assert_calibrated(scene: &str, cfg: &CrossCheckConfig, seeds: usize) {
    let s = load_scene(scene, &[], false).expect("scene");
    let r = calibrate(&s, cfg, seeds, false).expect("calibrate");
    let allowed = 2;
    // The tolerance's own false-alarm probability under calibration.
    assert!(binomial_upper(allowed + 1, seeds, 0.01) < 0.005);
    assert!(
        r.false_alarms <= allowed,
        "{scene}: {} of {} checks of the correct tracer failed (ci95 {:?}): {:?}",
        r.false_alarms,
        seeds,
        r.ci95,
        r.runs
            .iter()
            .filter(|x| x.outcome == Outcome::Fail)
            .collect::<Vec<_>>()
    );
    assert_eq!(r.untestable, 0, "{scene}: every check must test something");
    // The p-values of every tested bounce are spread over (0, 1): a
    // Kolmogorov–Smirnov distance above 0.4 from 30 uniform values has
    // probability < 1e-4 (bounces tested at 20 or more seeds; with few
    // paths the highest bounces may be untestable).
    for b in r.bounces.iter().filter(|b| b.k > 0 && b.tested >= 20) {
        let d = b.ks_d.expect("tested");
        assert!(d < 0.4, "{scene}: bounce {} p-values KS D = {d}", b.k);
    }
    assert!(r.bounces[1].tested == seeds && r.bounces[2].tested == seeds);
}

#[test]
fn cornell_box_false_alarms_are_calibrated() {
    assert_calibrated("cornell", &short_config(60, 4000), 30);
}

#[test]
fn two_rooms_lit_through_a_door_false_alarms_are_calibrated() {
    // Coloured walls, a small light in room A only, room B lit through the
    // door: partly visible pairs, back faces, rare paths at k ≥ 2. With
    // 4000 paths per patch the paths through the door are too rare for the
    // skewness rule to see (6 of 30 failed, README); at 16000, 2 of 30.
    assert_calibrated(&two_rooms(), &short_config(40, 16000), 30);
}

#[test]
fn default_cornell_check_tests_most_comparisons() {
    let s = load_scene("cornell", &[], false).expect("cornell");
    let cfg = CrossCheckConfig::default();
    let run = run_crosscheck(&s, &cfg, cfg.discretisation, false).expect("crosscheck");
    let r = &run.report;
    assert_eq!(r.outcome, Outcome::Pass, "{:#?}", r.bounces);
    let n = run.prep.patches.len();
    // Bounce 0: exact emission, nothing statistical: p-value null.
    assert!(r.bounces[0].p_value.is_none());
    assert_eq!(r.bounces[0].dof, 0);
    for b in &r.bounces[1..=3] {
        // Measured 372, 522, 522 comparisons (dof 124, 354, 341) at seed 1;
        // the old verdict's dof was 366, 519, 519.
        assert!(
            b.tested >= 300,
            "k = {}: {} comparisons tested",
            b.k,
            b.tested
        );
        assert!(b.dof >= 100, "k = {}: dof {}", b.k, b.dof);
        assert!(
            b.untestable * 10 <= b.dof,
            "k = {}: {} untestable of {} dof",
            b.k,
            b.untestable,
            b.dof
        );
    }
    assert!(r.bounces[5].dof * 2 >= n, "k = 5: dof {}", r.bounces[5].dof);
}

#[test]
fn plates_never_reached_at_high_bounces_is_untestable_not_a_failure() {
    // Two facing coloured plates, 100 patches, few paths: bounces 4–5 are
    // reached by almost no path; that is no evidence against the tracer.
    let s = load_scene(
        "plates",
        &[("albedo".into(), "[0.8,0.5,0.3]".into())],
        false,
    )
    .expect("plates");
    for samples in [20, 100, 500] {
        let cfg = CrossCheckConfig {
            samples,
            discretisation: Discretisation::Count(100),
            ..Default::default()
        };
        let r = run_crosscheck(&s, &cfg, cfg.discretisation, false)
            .expect("crosscheck")
            .report;
        assert_ne!(r.outcome, Outcome::Fail, "{samples}: {:#?}", r.bounces);
        assert!(r.bounces.iter().all(|b| b.exact_mismatches == 0));
    }
}

#[test]
fn a_check_that_tests_nothing_is_untestable() {
    // A light facing away from the only other surface: nothing beyond
    // bounce 0 reaches any patch.
    let s = load_scene("plates", &[], false).expect("plates");
    let mut s2 = s.clone();
    // Flip the receiver so it faces away from the emitter.
    if let neumann::scene::Shape::Quad { u, v, .. } = &mut s2.surfaces[1].shape {
        std::mem::swap(u, v);
    }
    let cfg = CrossCheckConfig {
        samples: 200,
        discretisation: Discretisation::Count(8),
        ..Default::default()
    };
    let r = run_crosscheck(&s2, &cfg, cfg.discretisation, false)
        .expect("crosscheck")
        .report;
    assert_eq!(r.outcome, Outcome::Untestable, "{:#?}", r.bounces);
    assert_eq!(r.exit_code(), 3);
    assert!(!r.pass);
}

#[test]
fn continuous_furnace_is_calibrated() {
    // Every bounce of the furnace is exact in both modes; the continuous
    // tracer's k ≤ 1 enter the verdict. 20 seeds, at most 1 failure:
    // P(X ≥ 2 | 20, 0.01) = 0.017.
    let s = load_scene("furnace", &[("albedo".into(), "0.7".into())], false).expect("furnace");
    let mut cfg = short_config(24, 4000);
    cfg.mode = Mode::Continuous;
    let r = calibrate(&s, &cfg, 20, false).expect("calibrate");
    assert!(r.false_alarms <= 1, "{:?}", r.runs);
}

/// Planted faults: which bounce must fail follows from where the fault acts.
#[cfg(feature = "faults")]
mod power {
    use super::*;
    use neumann::trace::Fault;

    fn faulty(fault: Fault) -> neumann::verify::CrossCheckReport {
        let s = load_scene("cornell", &[], false).expect("cornell");
        let mut cfg = CrossCheckConfig::default();
        cfg.tracer.fault = Some(fault);
        run_crosscheck(&s, &cfg, cfg.discretisation, false)
            .expect("crosscheck")
            .report
    }

    #[test]
    fn roulette_without_reweighting_fails_only_beyond_event_3() {
        // Roulette starts after event 3's light sample: bounces ≤ 3 are
        // untouched (the same expectation), bounces ≥ 4 are too small.
        let r = faulty(Fault::RouletteNoReweight);
        assert_eq!(r.outcome, Outcome::Fail);
        for b in &r.bounces[..=3] {
            assert_ne!(b.outcome, Outcome::Fail, "k = {}: {:?}", b.k, b.failed_by);
        }
        assert!(r.bounces[4..].iter().any(|b| b.outcome == Outcome::Fail));
    }

    #[test]
    fn a_wrong_pdf_fails_from_bounce_2() {
        // The cosine direction's weight 2cos θ (mean 4/3) biases every
        // bounce that follows a BRDF-sampled direction: k ≥ 2 by 33%.
        let r = faulty(Fault::WrongPdf);
        assert_eq!(r.bounces[2].outcome, Outcome::Fail, "{:?}", r.bounces[2]);
        assert!(r.bounces[2].failed_by.iter().any(|f| f == "sum"));
    }
}
