//! e10_directional on its --quick setting: the directional operator against
//! the continuous tracer on the glossy Cornell box, bounce by bounce.

#[path = "../experiments/e10_directional.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e10_directional_bounce_zero_is_exact_and_errors_are_charted() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let args = ExperimentArgs::quick(tmp.path().to_path_buf());
    let s = exp::run(&args).expect("e10 runs");
    for l in &s.levels {
        // Bounce 0 is Le on both sides (emission is constant per patch):
        // equal to rounding.
        assert!(
            l.rel_error[0] < 1e-12,
            "M = {}: bounce 0 off by {}",
            l.bins,
            l.rel_error[0]
        );
        let sum: f64 = l.share.iter().sum();
        assert!((sum - 1.0).abs() < 1e-9, "shares sum to {sum}");
        // Bounce 1 agrees with the tracer within its noise and the bins'
        // error (quick: 256 paths per patch, noise floor ~0.17 at k = 1;
        // measured 0.29–0.40): a sign or factor-of-2 bug in K is far outside.
        assert!(
            l.rel_error[1] < 0.5,
            "M = {}: bounce 1 off by {}",
            l.bins,
            l.rel_error[1]
        );
    }
    // The continuous error of bounce 2 falls as the bins refine (fixed
    // seeds, deterministic: measured 0.68 at M = 1, 0.31 at M = 16).
    let (first, last) = (&s.levels[0], s.levels.last().expect("levels"));
    assert!(
        last.rel_error[2] < 0.7 * first.rel_error[2],
        "bounce 2: {} at M = {} vs {} at M = {}",
        last.rel_error[2],
        last.bins,
        first.rel_error[2],
        first.bins
    );
    let d = exp_dir(&tmp);
    for f in [
        "results.csv",
        "summary.json",
        "error_vs_bins.svg",
        "error_vs_time.svg",
        "shares.svg",
    ] {
        assert!(d.join(f).exists(), "{f} missing");
    }
}

fn exp_dir(tmp: &tempfile::TempDir) -> std::path::PathBuf {
    tmp.path().to_path_buf()
}
