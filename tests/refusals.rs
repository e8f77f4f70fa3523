//! Work the tool must refuse, with exit status 2 and the numbers behind the
//! refusal (DESIGN "Stability is a feature"): a singular system (closed
//! furnace, albedo 1), a divergent series (albedo > 1), and a patch count
//! whose dense matrices do not fit in memory — refused before anything
//! large is allocated.

use crate::common::{decimal_after, neumann_in, number_after, scene, temp_dir};
use neumann::operator::{assemble_transport, Operator, OperatorConfig};
use neumann::patches::{discretise, Discretisation};
use neumann::radiance::Rgb;
use neumann::solve::{check_memory, solve, SolveConfig, Solver};
use std::time::Duration;

/// A refusal happens before any iteration or allocation; a run that gets
/// that far instead takes much longer (the 100 000-iteration budget, or a
/// multi-gigabyte assembly). Generous: the machine is shared (empirical,
/// refusals measured at < 0.1 s on 2026-12-12).
const QUICK: Duration = Duration::from_secs(10);

#[test]
fn refusal_unit_albedo_closed_furnace_is_singular() {
    // L = Le + K L has no solution when nothing is absorbed. The message
    // must say so, for every solver, before iterating (--max-iterations
    // keeps a missed refusal fast: it then ends with exit 1, not converged).
    let dir = temp_dir();
    let mut failures = Vec::new();
    for patches in ["6", "24"] {
        for solver in ["neumann", "jacobi", "gauss-seidel", "southwell", "lu"] {
            let r = neumann_in(
                dir.path(),
                &[
                    "solve",
                    "furnace",
                    "--set",
                    "albedo=1",
                    "--patches",
                    patches,
                    "--solver",
                    solver,
                    "--max-iterations",
                    "1000",
                ],
                &[],
            );
            r.expect_no_panic();
            if r.code != Some(2) || !r.stderr.contains("singular") {
                failures.push(format!(
                    "{patches} patches, {solver}: exit {:?}, stdout {:?}, stderr {:?}",
                    r.code,
                    r.stdout.trim(),
                    r.stderr.trim()
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "albedo 1 in the closed furnace was not refused as singular:\n{}",
        failures.join("\n")
    );
}

#[test]
fn refusal_unit_albedo_closed_furnace_is_singular_in_the_library() {
    let s = scene("furnace", &[("albedo", "1")]);
    let p = discretise(&s, Discretisation::Count(24)).expect("discretises");
    let (t, _) = assemble_transport(&s, &p, &OperatorConfig::default(), false);
    let op = Operator::new(t, &p);
    let le: Vec<Rgb> = p.patches.iter().map(|q| q.emission).collect();
    let sr = op.spectral_radius(1e-9, 10_000);
    let mut failures = Vec::new();
    for (solver, label) in Solver::ALL {
        let cfg = SolveConfig {
            solver,
            max_iterations: 1000,
            ..Default::default()
        };
        match solve(&op, &le, &sr, &cfg) {
            Err(e) if e.to_string().contains("singular") => {}
            Err(e) => failures.push(format!("{label}: refused without saying singular: {e}")),
            Ok(r) => failures.push(format!(
                "{label}: solved (converged {}, L₀ = {:.6e})",
                r.converged, r.total[0][0]
            )),
        }
    }
    assert!(
        failures.is_empty(),
        "albedo 1 in a closed furnace (24 patches, rows within {:.1e} of 1, ρ(K) bracket [{:.9}, {:.9}]) was not refused as singular:\n{}",
        op.row_sums().iter().map(|r| (r - 1.0).abs()).fold(0.0, f64::max),
        sr.lower[0],
        sr.upper[0],
        failures.join("\n")
    );
}

#[test]
fn refusal_albedo_above_one_with_flag_diverges() {
    let dir = temp_dir();
    let json = dir.path().join("s.json");
    let r = neumann_in(
        dir.path(),
        &[
            "solve",
            "furnace",
            "--set",
            "albedo=1.2",
            "--allow-nonphysical",
            "--patches",
            "24",
            "--json",
            json.to_str().unwrap(),
        ],
        &[],
    );
    r.expect_no_panic()
        .expect_code(2)
        .expect_stderr(&["diverges", "ρ(K)"]);
    assert!(r.elapsed < QUICK, "refusal took {:?}", r.elapsed);
    assert!(!json.exists(), "a refused solve wrote its JSON");
}

#[test]
fn refusal_albedo_above_one_without_flag_is_bad_input() {
    let dir = temp_dir();
    let r = neumann_in(
        dir.path(),
        &["solve", "furnace", "--set", "albedo=1.2", "--patches", "24"],
        &[],
    );
    r.expect_no_panic().expect_code(2).expect_stderr(&[
        "builtin:furnace",
        "materials.wall.albedo",
        "1.2",
        "--allow-nonphysical",
    ]);
}

/// Checks a memory refusal's message: the count asked, the memory it needs
/// (8·m·N² bytes, m matrices), the largest count that fits in 90% of the
/// limit, and returns that count.
fn check_memory_message(stderr: &str, m: u128) -> (u128, u128, f64) {
    let n = number_after(stderr, "refused: ").expect("the message starts with the patch count");
    let need_gib =
        decimal_after(stderr, "patches need ").expect("the message states the memory needed");
    let n_max = number_after(stderr, "at most ").expect("the message states the largest count");
    let suggested = number_after(stderr, "use --patches ").expect("the message suggests --patches");
    assert_eq!(n_max, suggested, "{stderr}");
    // The needed memory, printed with one decimal.
    let need = (8 * m * n * n) as f64 / (1u128 << 30) as f64;
    assert_close!(need_gib, need, abs <= 0.05 + 1e-9, "{stderr}");
    let avail_gib =
        decimal_after(stderr, "only ").expect("the message states the memory available");
    (n_max, n, avail_gib)
}

#[test]
fn refusal_patch_count_too_large_for_memory() {
    let dir = temp_dir();
    for command in ["solve", "operator"] {
        let r = neumann_in(
            dir.path(),
            &[command, "cornell", "--patches", "3000000", "--out", "o"],
            &[],
        );
        r.expect_no_panic().expect_code(2).expect_stderr(&[
            "refused",
            "GiB",
            "at most",
            "--patches",
        ]);
        assert!(r.elapsed < QUICK, "{command}: refusal took {:?}", r.elapsed);
        let (n_max, n, avail_gib) = check_memory_message(&r.stderr, 1);
        assert!(n >= 2_000_000, "the planned count {n} is near the request");
        // The suggested count fits in 90% of the available memory and one
        // more does not; the limit is known only to the printed 0.05 GiB.
        let gib = (1u128 << 30) as f64;
        let (lo, hi) = (
            0.9 * (avail_gib - 0.05) * gib,
            0.9 * (avail_gib + 0.05) * gib,
        );
        assert!(
            (8 * n_max * n_max) as f64 <= hi && (8 * (n_max + 1) * (n_max + 1)) as f64 > lo,
            "{command}: {n_max} inconsistent with {avail_gib} GiB: {}",
            r.stderr
        );
        assert!(!dir.path().join("o").exists(), "{command}: output written");
    }
}

#[test]
fn refusal_memory_limit_from_environment() {
    // NEUMANN_MEMORY_LIMIT = 1e8 bytes, 90% of it usable: 8·m·n_max² ≤ 9e7
    // < 8·m·(n_max + 1)² — n_max = 3354 for one matrix, 1936 for LU's three
    // (T and its two dense views: the three channels' f32 factors).
    let limit: u128 = 100_000_000;
    let dir = temp_dir();
    for (solver, m, expected) in [("neumann", 1u128, 3354u128), ("lu", 3, 1936)] {
        let r = neumann_in(
            dir.path(),
            &["solve", "cornell", "--patches", "5000", "--solver", solver],
            &[("NEUMANN_MEMORY_LIMIT", "100000000")],
        );
        r.expect_no_panic()
            .expect_code(2)
            .expect_stderr(&["refused", "GiB", solver]);
        assert!(r.elapsed < QUICK, "{solver}: refusal took {:?}", r.elapsed);
        let (n_max, n, _) = check_memory_message(&r.stderr, m);
        assert!((4000..=6000).contains(&n), "planned count {n}");
        let budget = limit / 10 * 9;
        assert!(
            8 * m * n_max * n_max <= budget && 8 * m * (n_max + 1) * (n_max + 1) > budget,
            "{solver}: suggested {n_max} is not the largest count that fits: {}",
            r.stderr
        );
        assert_eq!(n_max, expected, "{}", r.stderr);
    }
}

#[test]
fn refusal_memory_check_boundary_is_exact() {
    // check_memory at the edge: n_max fits, n_max + 1 is refused and names
    // n_max. Limits 1e8 and 12 GiB; one and three matrices.
    for limit in [100_000_000u128, 12 << 30] {
        for (solver, m) in [(Solver::Neumann, 1u128), (Solver::Lu, 3)] {
            let budget = limit / 10 * 9;
            let n_max = ((budget / (8 * m)) as f64).sqrt() as u128;
            // Integer check of the reference itself.
            assert!(8 * m * n_max * n_max <= budget && 8 * m * (n_max + 1).pow(2) > budget);
            assert!(check_memory(n_max as usize, solver, limit).is_ok());
            let e = check_memory(n_max as usize + 1, solver, limit)
                .expect_err("one patch more must be refused")
                .to_string();
            assert_eq!(number_after(&e, "at most "), Some(n_max), "{e}");
        }
    }
}

#[test]
fn refusal_over_counting_form_factors_diverge_near_albedo_one() {
    // DESIGN "Known traps": factors that over-count by 0.2% push ρ(K) above
    // 1 at albedo 0.999; the solve must refuse, not loop or print garbage.
    let s = scene("furnace", &[("albedo", "0.999")]);
    let p = discretise(&s, Discretisation::Count(24)).expect("discretises");
    let (mut t, _) = assemble_transport(&s, &p, &OperatorConfig::default(), false);
    t.scale(1.002);
    let op = Operator::new(t, &p);
    let le: Vec<Rgb> = p.patches.iter().map(|q| q.emission).collect();
    let sr = op.spectral_radius(1e-9, 10_000);
    // ρ(K) = 0.999·1.002·(1 − 2e-6) ≈ 1.001 (rows within 2e-6 of 1, measured).
    assert!(sr.max_lower() > 1.0, "{sr:?}");
    for (solver, label) in Solver::ALL {
        let cfg = SolveConfig {
            solver,
            ..Default::default()
        };
        let e = solve(&op, &le, &sr, &cfg)
            .err()
            .unwrap_or_else(|| panic!("{label}: a divergent series was solved"));
        assert!(e.to_string().contains("diverges"), "{label}: {e}");
    }
}
