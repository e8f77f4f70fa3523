//! `solve --adapt` from the command line: the JSON's `adaptive` block
//! (docs/contract.md) and the refusals, each naming its flag.

use crate::common::{neumann_in, temp_dir};

#[test]
fn solve_adapt_records_its_rounds_and_its_mesh() {
    let dir = temp_dir();
    let json = dir.path().join("a.json");
    let r = neumann_in(
        dir.path(),
        &[
            "solve",
            "cornell",
            "--patches",
            "60",
            "--adapt",
            "0",
            "--adapt-max-patches",
            "150",
            "--adapt-rounds",
            "2",
            "--json",
            json.to_str().unwrap(),
        ],
        &[],
    );
    r.expect_code(0)
        .expect_stderr(&["adapt round 0:", "adapt round 2:"]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let a = &v["adaptive"];
    let rounds = a["rounds"].as_array().unwrap();
    assert_eq!(rounds.len(), 3);
    let n = v["patches"].as_array().unwrap().len();
    assert!(n <= 150 && n > rounds[0]["patches"].as_u64().unwrap() as usize);
    assert_eq!(rounds[2]["patches"].as_u64().unwrap() as usize, n);
    // Each split adds 3 patches.
    for w in rounds.windows(2) {
        let (n0, k, n1) = (
            w[0]["patches"].as_u64().unwrap(),
            w[0]["split"].as_u64().unwrap(),
            w[1]["patches"].as_u64().unwrap(),
        );
        assert_eq!(n0 + 3 * k, n1);
    }
    assert_eq!(a["patch_depth"].as_array().unwrap().len(), n);
    assert_eq!(v["total"].as_array().unwrap().len(), n);
    assert_eq!(a["stopped"], "rounds");
    // The patches still tile the box: areas add up to the uniform mesh's.
    let area: f64 = v["patches"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["area"].as_f64().unwrap())
        .sum();
    let want = neumann::scene::builtin::cornell().total_area();
    assert!((area - want).abs() < 1e-9 * want, "{area} vs {want}");
}

#[test]
fn solve_adapt_refuses_what_it_cannot_do() {
    let dir = temp_dir();
    for (args, needles) in [
        (&["--adapt", "nan"][..], &["--adapt", "tolerance"][..]),
        (&["--adapt=-1"][..], &["--adapt", "a number ≥ 0"][..]),
        (
            &["--adapt-rounds", "2"][..],
            &["--adapt-rounds", "add --adapt TOL"][..],
        ),
        (
            &["--adapt", "1e-3", "--adapt-rounds", "0"][..],
            &["--adapt-rounds"][..],
        ),
        (
            &["--adapt", "1e-3", "--operator", "hierarchical"][..],
            &["--adapt", "dense operator only"][..],
        ),
    ] {
        let mut all = vec!["solve", "cornell", "--patches", "40"];
        all.extend_from_slice(args);
        let r = neumann_in(dir.path(), &all, &[]);
        r.expect_no_panic().expect_stderr(needles);
        assert_ne!(r.code, Some(0), "{args:?} was accepted");
    }
}
