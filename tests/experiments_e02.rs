//! e02_neumann_convergence (quick setting): the Neumann series converges at
//! the rate DESIGN (5) predicts, the solvers agree, and the run folder holds
//! what the experiment's docs promise.

#[path = "../experiments/e02_neumann_convergence.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e02_neumann_convergence_matches_spectral_radius_and_writes_its_files() {
    let dir = tempfile::tempdir().expect("temporary folder");
    let args = ExperimentArgs::quick(dir.path().to_path_buf());
    let s = exp::run(&args).expect("e02 quick run");

    // The slope of ln‖Sₙ − L‖ against n is ln ρ(K) for every furnace.
    // Tolerance 5 % (the brief's): in a closed furnace Le is the Perron
    // vector up to the row-sum error of T (≤ 1e-3), so the error is
    // ρⁿ⁺¹ up to that; measured 2026-12-12: relative differences ≤ 4e-8.
    let furnaces: Vec<_> = s.curves.iter().filter(|c| c.albedo.is_some()).collect();
    assert_eq!(furnaces.len(), 4, "albedos 0.5, 0.9, 0.99, 0.999");
    for c in &furnaces {
        assert!(
            c.fit_points >= 5,
            "{}: only {} points in the fit",
            c.scene,
            c.fit_points
        );
        let rel = (c.fitted_slope - c.log_rho).abs() / c.log_rho.abs();
        assert!(
            rel <= 0.05,
            "{}: fitted slope {:.6e} vs ln ρ {:.6e} (rel diff {rel:.3e}, tol 0.05)",
            c.scene,
            c.fitted_slope,
            c.log_rho
        );
        // ρ(K) of a closed furnace is its albedo up to the row-sum error of
        // T (FormFactorConfig default: within 1e-3 of 1).
        let a = c.albedo.expect("furnace");
        assert!(
            (c.spectral_radius - a).abs() <= 1e-3 * a,
            "{}: ρ(K) = {} vs albedo {a} (tol 1e-3 relative)",
            c.scene,
            c.spectral_radius
        );
    }
    // Every curve either reached its target or stopped at the recorded cap.
    for c in &s.curves {
        assert!(
            c.cap_hit || c.final_error_l2 <= 1e-9,
            "{}: stopped at {:.2e} without hitting the cap",
            c.scene,
            c.final_error_l2
        );
    }

    // Neumann, Jacobi, Gauss–Seidel and LU agree. Tolerance 1e-6 (the
    // brief's); each iterative solve stops at residual 1e-12, so its error is
    // ≤ 1e-12·cond(I − K) ≈ 1e-9 at albedo 0.999 (cond ≈ 1/(1 − ρ)).
    assert!(
        s.max_rel_diff_vs_lu <= 1e-6,
        "max relative difference from LU {:.3e} (tol 1e-6)",
        s.max_rel_diff_vs_lu
    );
    // The solver table has every solver, scene and threshold, and LU needs one step.
    assert_eq!(s.solver_table.len(), s.curves.len() * 5 * 3);
    for r in s.solver_table.iter().filter(|r| r.solver == "lu") {
        assert_eq!(r.iterations, 1);
    }

    // The files.
    let d = dir.path();
    for f in ["results.csv", "config.json", "run.json", "summary.json"] {
        assert!(d.join(f).is_file(), "{f} missing in {}", d.display());
    }
    for stem in &s.plots {
        for ext in ["svg", "png"] {
            let p = d.join(format!("{stem}.{ext}"));
            assert!(p.is_file(), "{} missing", p.display());
        }
    }
    assert!(s.plots.iter().any(|p| p == "convergence"));
    let csv = crate::common::read_run_folder(d);
    assert!(csv.lines().count() > 100, "results.csv has too few rows");
}
