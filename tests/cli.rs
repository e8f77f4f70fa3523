//! The command line's outputs against CONTRACT.md: the JSON of `solve`,
//! `operator`'s Matrix Market and CSV, the EXR views of `solve --out`, the
//! determinism promised by DESIGN "Conventions", and the main job (no
//! arguments).

use crate::common::{
    assert_run_record, image_mean, neumann_in, num, read_exr, read_exr_attributes, read_json,
    rgb_list, scene, temp_dir, vec3, F_PLATES, RECIPROCITY_TOL, U,
};
use neumann::radiance::Rgb;
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

/// The patches.csv header of CONTRACT.md (id, surface, area, centroid,
/// normal, albedo rgb, emission rgb).
const CSV_HEADER: &str =
    "id,surface,area,cx,cy,cz,nx,ny,nz,albedo_r,albedo_g,albedo_b,emission_r,emission_g,emission_b";

/// Field `key` of a JSON object.
fn field<'a>(v: &'a Value, key: &str) -> &'a Value {
    v.get(key)
        .unwrap_or_else(|| panic!("JSON has no field `{key}`"))
}

/// A parsed `T.mtx`: N and the entries (0-based).
fn read_matrix_market(path: &Path) -> (usize, HashMap<(usize, usize), f64>) {
    let text = std::fs::read_to_string(path).expect("T.mtx is readable");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("%%MatrixMarket matrix coordinate real general"),
        "Matrix Market header"
    );
    let mut lines = lines.skip_while(|l| l.starts_with('%'));
    let dims: Vec<usize> = lines
        .next()
        .expect("a size line")
        .split_whitespace()
        .map(|x| x.parse().expect("integer sizes"))
        .collect();
    assert_eq!(dims.len(), 3, "size line is `rows cols nnz`");
    assert_eq!(dims[0], dims[1], "T is square");
    let (n, nnz) = (dims[0], dims[2]);
    let mut entries = HashMap::new();
    for line in lines {
        let parts: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(parts.len(), 3, "entry line `i j value`: {line:?}");
        let (i, j): (usize, usize) = (parts[0].parse().unwrap(), parts[1].parse().unwrap());
        let f: f64 = parts[2].parse().expect("a real value");
        assert!(
            (1..=n).contains(&i) && (1..=n).contains(&j),
            "1-based indices in 1..={n}: {line:?}"
        );
        assert!(
            f.is_finite() && f > 0.0,
            "stored entries are positive: {line:?}"
        );
        assert!(
            entries.insert((i - 1, j - 1), f).is_none(),
            "duplicate entry {line:?}"
        );
    }
    assert_eq!(entries.len(), nnz, "nnz matches the entries");
    (n, entries)
}

/// Rows of patches.csv (after checking the header), split on commas.
fn read_patches_csv(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).expect("patches.csv is readable");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(CSV_HEADER), "patches.csv header");
    lines
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .inspect(|r| assert_eq!(r.len(), 15, "15 columns: {r:?}"))
        .collect()
}

#[test]
fn cli_solve_json_has_the_contract_fields() {
    let dir = temp_dir();
    let r = neumann_in(
        dir.path(),
        &[
            "solve",
            "cornell",
            "--patches",
            "300",
            "--bounces",
            "5",
            "--json",
            "s.json",
        ],
        &[],
    );
    r.expect_no_panic().expect_code(0);
    let j = read_json(&dir.path().join("s.json"));
    let cornell = scene("cornell", &[]);
    let names: Vec<&str> = cornell.surfaces.iter().map(|s| s.name.as_str()).collect();
    let (lo, hi) = cornell
        .surfaces
        .iter()
        .flat_map(|s| s.shape.corners())
        .fold(
            ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(mut lo, mut hi), p| {
                for (i, x) in p.to_array().into_iter().enumerate() {
                    lo[i] = lo[i].min(x);
                    hi[i] = hi[i].max(x);
                }
                (lo, hi)
            },
        );

    // patches: id, surface, area, centroid, normal, albedo, emission.
    let patches = field(&j, "patches").as_array().expect("patches is a list");
    let n = patches.len();
    assert!((250..=350).contains(&n), "about 300 patches, got {n}");
    let mut area = 0.0;
    for (k, p) in patches.iter().enumerate() {
        assert_eq!(field(p, "id").as_u64(), Some(k as u64), "ids are 0..N");
        let s = field(p, "surface").as_str().expect("surface is a name");
        assert!(names.contains(&s), "unknown surface {s:?}");
        let a = num(field(p, "area"));
        assert!(a > 0.0);
        area += a;
        // Inside the scene's bounding box (Mitsuba's tall box reaches
        // y = −1.01, below the floor, so the room's [-1, 1]³ is not it).
        let c = vec3(field(p, "centroid"));
        assert!(
            (0..3).all(|i| lo[i] <= c[i] && c[i] <= hi[i]),
            "centroid {c:?} outside the scene's bounds {lo:?}..{hi:?}"
        );
        let nrm = vec3(field(p, "normal"));
        // Unit normal: rounding of a normalisation, bound a few u.
        let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
        assert_close!(len, 1.0, abs <= 1e-12, "patch {k} normal");
        let alb = vec3(field(p, "albedo"));
        assert!(
            alb.iter().all(|x| (0.0..=1.0).contains(x)),
            "albedo {alb:?}"
        );
        let em = vec3(field(p, "emission"));
        assert!(em.iter().all(|x| *x >= 0.0), "emission {em:?}");
    }
    // Σ Aᵢ = the box's area; rounding of N additions, N·u relative.
    assert_close!(area, cornell.total_area(), rel <= n as f64 * U);

    // bounces: K + 1 = 6 lists of N × [r,g,b]; total: N × [r,g,b].
    let bounces: Vec<Vec<Rgb>> = field(&j, "bounces")
        .as_array()
        .expect("bounces is a list")
        .iter()
        .map(rgb_list)
        .collect();
    assert_eq!(bounces.len(), 6, "--bounces 5 keeps L₀ … L₅");
    assert!(bounces.iter().all(|b| b.len() == n));
    let total = rgb_list(field(&j, "total"));
    assert_eq!(total.len(), n);

    // Bounce 0 is the emission, exactly.
    for (k, p) in patches.iter().enumerate() {
        assert_eq!(
            bounces[0][k],
            Rgb(vec3(field(p, "emission"))),
            "L₀ = Le at patch {k}"
        );
    }

    // total = Σ_{k≤K} Lₖ + remainder, remainder = Σ_{k>K} Lₖ ≥ 0, and
    // remainder ≤ ‖L_K‖∞·q/(1 − q) with q = ‖K‖∞ ≤ max ρ · max row sum.
    let rs_min = num(field(&j, "row_sum_min"));
    let rs_max = num(field(&j, "row_sum_max"));
    assert!(
        0.0 <= rs_min && rs_min <= rs_max,
        "row sums [{rs_min}, {rs_max}]"
    );
    let rho_max = patches
        .iter()
        .flat_map(|p| vec3(field(p, "albedo")))
        .fold(0.0, f64::max);
    let q = rho_max * rs_max;
    assert!(q < 1.0, "‖K‖∞ ≤ {q}");
    let last_max = bounces[5].iter().flatten().fold(0.0f64, |m, x| m.max(*x));
    let tail_bound = last_max * q / (1.0 - q);
    for k in 0..n {
        for c in 0..3 {
            let partial: f64 = bounces.iter().map(|b| b[k][c]).sum();
            let rest = total[k][c] - partial;
            // Slack: rounding of the sums (≈ 1e-15·L) and the solver's
            // truncation (residual ≤ 1e-10 relative).
            let slack = 1e-9 * total[k][c].abs() + 1e-12;
            assert!(
                rest >= -slack && rest <= tail_bound + slack,
                "patch {k} channel {c}: total − Σ bounces = {rest:e} outside [0, {tail_bound:e}]"
            );
        }
    }

    // spectral_radius: ρ(K) ≤ ‖K‖∞; and Kx ≥ μx with x = L₄ ≥ 0, Kx = L₅
    // gives ρ(K) ≥ μ = min over x > 0 of L₅/L₄ (subinvariance).
    let sr = num(field(&j, "spectral_radius"));
    assert!(
        sr > 0.0 && sr <= q * (1.0 + 1e-12),
        "ρ(K) = {sr}, ‖K‖∞ ≤ {q}"
    );
    let mu_best = (0..3)
        .map(|c| {
            bounces[4]
                .iter()
                .zip(&bounces[5])
                .filter(|(x, _)| x[c] > 0.0)
                .map(|(x, kx)| kx[c] / x[c])
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    assert!(
        sr >= mu_best * (1.0 - 1e-6),
        "ρ(K) = {sr} below the Collatz–Wielandt lower bound {mu_best} (slack: the 1e-6 tolerance of the estimate)"
    );

    // timings_s: patches, form_factors, solve, each ≥ 0.
    let t = field(&j, "timings_s");
    for key in ["patches", "form_factors", "solve"] {
        let s = num(field(t, key));
        assert!(s >= 0.0 && s.is_finite(), "timings_s.{key} = {s}");
    }
}

#[test]
fn cli_solve_furnace_bounces_follow_albedo_powers() {
    // `--set albedo=0.5` through the binary, default settings: with T ≥ 0
    // and row sums in [r_min, r_max] (from the JSON), Le = 1 gives
    // (ρ r_min)ᵏ ≤ Lₖ ≤ (ρ r_max)ᵏ and 1/(1 − ρ r_min) ≤ L ≤ 1/(1 − ρ r_max).
    // Slack: JSON prints 17 significant digits, rounding of k mat-vecs ≤
    // 1e-12 relative; the Neumann tail ≤ √N·1e-10/(1−ρ) (≤ 2e-9 relative).
    let dir = temp_dir();
    neumann_in(
        dir.path(),
        &[
            "solve",
            "furnace",
            "--set",
            "albedo=0.5",
            "--patches",
            "54",
            "--json",
            "f.json",
        ],
        &[],
    )
    .expect_no_panic()
    .expect_code(0);
    let j = read_json(&dir.path().join("f.json"));
    let (lo, hi) = (num(field(&j, "row_sum_min")), num(field(&j, "row_sum_max")));
    // The documented accuracy of a closed cube's rows.
    assert!(
        (1.0 - lo).abs() <= 1e-3 && (hi - 1.0).abs() <= 1e-3,
        "rows [{lo}, {hi}]"
    );
    let rho = 0.5f64;
    let bounces: Vec<Vec<Rgb>> = field(&j, "bounces")
        .as_array()
        .expect("bounces")
        .iter()
        .map(rgb_list)
        .collect();
    assert_eq!(bounces.len(), 9);
    for (k, b) in bounces.iter().enumerate() {
        let (b_lo, b_hi) = ((rho * lo).powi(k as i32), (rho * hi).powi(k as i32));
        for (i, v) in b.iter().enumerate() {
            for x in v {
                assert!(
                    *x >= b_lo * (1.0 - 1e-12) && *x <= b_hi * (1.0 + 1e-12),
                    "bounce {k}, patch {i}: {x} outside [{b_lo}, {b_hi}]"
                );
            }
        }
    }
    let (t_lo, t_hi) = (1.0 / (1.0 - rho * lo), 1.0 / (1.0 - rho * hi));
    for (i, v) in rgb_list(field(&j, "total")).iter().enumerate() {
        for x in v {
            assert!(
                *x >= t_lo * (1.0 - 1e-8) && *x <= t_hi * (1.0 + 1e-12),
                "total, patch {i}: {x} outside [{t_lo}, {t_hi}]"
            );
        }
    }
    // ρ(K) = ρ within the row-sum accuracy (issue: 1e-3).
    assert_close!(num(field(&j, "spectral_radius")), rho, abs <= 1e-3);
}

#[test]
fn cli_solve_out_writes_one_exr_per_bounce_and_the_total() {
    let dir = temp_dir();
    let r = neumann_in(
        dir.path(),
        &["solve", "cornell", "--patches", "300", "--out", "res"],
        &[],
    );
    r.expect_no_panic().expect_code(0);
    let res = dir.path().join("res");
    // Default --bounces 8: bounce_0 … bounce_8 and total, nothing more.
    for name in (0..=8)
        .map(|k| format!("bounce_{k}.exr"))
        .chain(["total.exr".to_string(), "solve.json".to_string()])
    {
        let len = std::fs::metadata(res.join(&name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .len();
        assert!(len > 0, "{name} is empty");
    }
    assert!(!res.join("bounce_9.exr").exists());
    let j = read_json(&res.join("solve.json"));
    assert_eq!(field(&j, "bounces").as_array().unwrap().len(), 9);
    // run.json states the settings (the default seed 1, the solve's tolerances).
    let run = read_json(&res.join("run.json"));
    assert!(field(&run, "command_line").is_array());
    assert_eq!(field(&run, "operator_config")["seed"].as_u64(), Some(1));
    assert_eq!(field(&run, "solve_config")["bounces"].as_u64(), Some(8));
    assert!(field(&run, "solve_config")["closed_tol"].is_number());
    assert_run_record(&run, "solve --out run.json");
    // The operator's camera views say so (CONTRACT.md "EXR metadata").
    for (name, bounce) in [("bounce_2.exr", "2"), ("total.exr", "total")] {
        let a = read_exr_attributes(&res.join(name));
        assert_eq!(a["neumann:bounce"], bounce, "{name}: {a:?}");
        assert_eq!(a["neumann:mode"], "operator", "{name}");
        assert_eq!(a["neumann:spp"], "none", "{name}");
        assert_eq!(a["neumann:max_bounces"], "8", "{name}");
        assert_eq!(a["neumann:solver"], "neumann", "{name}");
        assert!(a["neumann:units"].contains("patch-averaged"), "{name}");
    }

    // The images: the default camera's 256×256, linear in the patch values,
    // so total ≥ Σ_{k≤8} bounce_k pixel by pixel (the remainder ≥ 0).
    let (w, h, total) = read_exr(&res.join("total.exr"));
    assert_eq!((w, h), (256, 256), "the Cornell camera's resolution");
    let mut sum = vec![[0.0f64; 3]; w * h];
    let mut means = Vec::new();
    for k in 0..=8 {
        let (wk, hk, px) = read_exr(&res.join(format!("bounce_{k}.exr")));
        assert_eq!((wk, hk), (w, h));
        for (s, p) in sum.iter_mut().zip(&px) {
            for c in 0..3 {
                s[c] += p[c] as f64;
            }
        }
        means.push(image_mean(&px));
    }
    let mean_total = image_mean(&total);
    for c in 0..3 {
        assert!(mean_total[c] > 0.0, "total image is black in channel {c}");
        assert!(
            means[0][c] > 0.0,
            "the light is in view (bounce 0, channel {c})"
        );
        assert!(
            mean_total[c] >= means[0][c],
            "channel {c}: total mean {} < bounce-0 mean {}",
            mean_total[c],
            means[0][c]
        );
        assert!(
            means[1][c] > 0.0,
            "direct light (bounce 1) is black in channel {c}"
        );
    }
    for (i, (t, s)) in total.iter().zip(&sum).enumerate() {
        for c in 0..3 {
            // Slack: f32 storage of 10 images, ~10·2⁻²⁴ relative.
            let slack = 1e-6 * s[c].abs() + 1e-7;
            assert!(
                t[c] as f64 >= s[c] - slack,
                "pixel {i} channel {c}: total {} < Σ bounces {}",
                t[c],
                s[c]
            );
        }
    }
}

#[test]
fn cli_render_exrs_carry_their_metadata_and_repeat_byte_for_byte() {
    // CONTRACT.md "EXR metadata": every EXR of `render` names its bounce,
    // spp, seed, scene, units, mode, bounce count and the crate version;
    // the same seed gives the same bytes, whatever the thread count.
    let dir = temp_dir();
    let args = |out: &'static str| {
        [
            "render",
            "cornell",
            "--spp",
            "4",
            "--max-bounces",
            "2",
            "--seed",
            "7",
            "--patches",
            "100",
            "--quiet",
            "--out",
            out,
        ]
    };
    for (out, threads) in [("a", "1"), ("b", "2")] {
        neumann_in(dir.path(), &args(out), &[("RAYON_NUM_THREADS", threads)])
            .expect_no_panic()
            .expect_code(0);
    }
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let version = env!("CARGO_PKG_VERSION");
    for (name, bounce) in [
        ("bounce_0.exr", "0"),
        ("bounce_1.exr", "1"),
        ("bounce_2.exr", "2"),
        ("rest.exr", "rest"),
        ("total.exr", "total"),
        ("stderr_total.exr", "stderr_total"),
    ] {
        let attrs = read_exr_attributes(&a.join(name));
        let get = |k: &str| {
            attrs
                .get(k)
                .unwrap_or_else(|| panic!("{name}: no {k} in {attrs:?}"))
                .as_str()
        };
        assert_eq!(get("neumann:bounce"), bounce, "{name}");
        assert_eq!(get("neumann:spp"), "4", "{name}");
        assert_eq!(get("neumann:seed"), "7", "{name}");
        assert_eq!(get("neumann:scene"), "builtin:cornell", "{name}");
        assert_eq!(get("neumann:mode"), "continuous", "{name}");
        assert_eq!(get("neumann:max_bounces"), "2", "{name}");
        assert_eq!(get("neumann:version"), version, "{name}");
        assert_eq!(get("software"), format!("neumann {version}"), "{name}");
        assert!(get("neumann:units").starts_with("W/(m^2 sr)"), "{name}");
        let standard_error = get("neumann:units").contains("standard error");
        assert_eq!(standard_error, bounce == "stderr_total", "{name}");
        let tc: Value = serde_json::from_str(get("neumann:trace_config")).expect("JSON");
        assert_eq!(tc["seed"].as_u64(), Some(7), "{name}");
        // Byte for byte: pixels, header order and block order alike.
        let (x, y) = (
            std::fs::read(a.join(name)).expect("a"),
            std::fs::read(b.join(name)).expect("b"),
        );
        assert!(x == y, "{name} differs between two runs with seed 7");
    }
    // The pixels are still there and sum: total ≈ Σ bounces + rest.
    let (w, h, total) = read_exr(&a.join("total.exr"));
    assert_eq!((w, h), (256, 256));
    let parts: Vec<_> = ["bounce_0.exr", "bounce_1.exr", "bounce_2.exr", "rest.exr"]
        .iter()
        .map(|n| read_exr(&a.join(n)).2)
        .collect();
    for (i, t) in total.iter().enumerate() {
        for c in 0..3 {
            let s: f64 = parts.iter().map(|p| p[i][c] as f64).sum();
            // f32 means of the same samples: rounding only.
            assert!(
                (t[c] as f64 - s).abs() <= 1e-5 * s.abs() + 1e-6,
                "pixel {i}"
            );
        }
    }
}

#[test]
fn cli_run_records_state_the_build() {
    // CONTRACT.md "Run records": crate and compiler versions, git commit and
    // dirty flag, CPU model and threads in every record: render.json, the
    // run.json of operator, and the `run` of the JSON results.
    let dir = temp_dir();
    let d = dir.path();
    let small = ["--patches", "24", "--quiet"];
    let runs: [&[&str]; 5] = [
        &["render", "furnace", "--spp", "1", "--out", "r"],
        &["operator", "furnace", "--out", "o", "--json", "o.json"],
        &["solve", "furnace", "--json", "s.json"],
        &[
            "crosscheck",
            "furnace",
            "--samples",
            "400",
            "--bounces",
            "2",
            "--json",
            "c.json",
        ],
        &[
            "calibrate",
            "furnace",
            "--samples",
            "400",
            "--bounces",
            "2",
            "--seeds",
            "2",
            "--out",
            "k",
            "--json",
            "k.json",
        ],
    ];
    for args in runs {
        let args: Vec<&str> = args.iter().chain(&small).copied().collect();
        neumann_in(d, &args, &[("RAYON_NUM_THREADS", "2")])
            .expect_no_panic()
            .expect_code(0);
    }
    for file in [
        "r/render.json",
        "o/run.json",
        "o.json",
        "s.json",
        "c.json",
        "k.json",
        "k/calibrate.json",
    ] {
        let run = &read_json(&d.join(file))["run"];
        assert_run_record(run, file);
        assert_eq!(run["threads"].as_u64(), Some(2), "{file}");
    }
    // The results are still where they were, beside the record.
    assert!(read_json(&d.join("s.json"))["total"].is_array());
    assert!(read_json(&d.join("c.json"))["bounces"].is_array());
    assert!(read_json(&d.join("k.json"))["false_alarms"].is_number());
    // Built from a git checkout (git answers in the crate's folder, as it
    // did for build.rs), the commit is known; skipped outside git (a tarball).
    let in_git = std::process::Command::new("git")
        .args(["ls-files", "--error-unmatch", "Cargo.toml"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .is_ok_and(|o| o.status.success());
    if in_git {
        let run = &read_json(&d.join("s.json"))["run"];
        assert!(run["git_commit"].is_string(), "{run}");
        assert!(run["git_dirty"].is_boolean(), "{run}");
    }
}

#[test]
fn cli_operator_writes_matrix_market_and_patches_csv() {
    let dir = temp_dir();
    let r = neumann_in(
        dir.path(),
        &[
            "operator",
            "cornell",
            "--patches",
            "200",
            "--out",
            "op",
            "--json",
            "o.json",
        ],
        &[],
    );
    r.expect_no_panic().expect_code(0);
    let (n, t) = read_matrix_market(&dir.path().join("op/T.mtx"));
    let rows = read_patches_csv(&dir.path().join("op/patches.csv"));
    let j = read_json(&dir.path().join("o.json"));
    assert_eq!(rows.len(), n, "one CSV row per patch");
    assert_eq!(field(&j, "patches").as_u64(), Some(n as u64));
    assert!((150..=250).contains(&n), "about 200 patches, got {n}");

    // patches.csv: ids 0..N, areas tile the box, unit normals, known surfaces.
    let cornell = scene("cornell", &[]);
    let names: Vec<&str> = cornell.surfaces.iter().map(|s| s.name.as_str()).collect();
    let parse = |s: &str| -> f64 { s.parse().unwrap_or_else(|_| panic!("number: {s:?}")) };
    let mut areas = Vec::new();
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0], k.to_string(), "ids are 0..N");
        assert!(names.contains(&r[1].as_str()), "unknown surface {:?}", r[1]);
        areas.push(parse(&r[2]));
        let nrm: Vec<f64> = r[6..9].iter().map(|s| parse(s)).collect();
        let len = nrm.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert_close!(len, 1.0, abs <= 1e-12, "patch {k} normal");
        for s in &r[9..15] {
            assert!(parse(s) >= 0.0, "albedo/emission ≥ 0: {r:?}");
        }
    }
    // Areas printed with 18 significant digits: exact; Σ by N·u relative.
    assert_close!(
        areas.iter().sum::<f64>(),
        cornell.total_area(),
        rel <= n as f64 * U
    );

    // T.mtx: no diagonal, symmetric pattern, reciprocity with the CSV areas
    // (values printed with 18 significant digits round-trip exactly, so the
    // 4u bound of the library applies).
    let mut row_sums = vec![0.0; n];
    for (&(i, j), &f) in &t {
        assert_ne!(i, j, "a planar patch does not see itself");
        let back = *t
            .get(&(j, i))
            .unwrap_or_else(|| panic!("F[{i},{j}] stored but F[{j},{i}] not"));
        let (a, b) = (areas[i] * f, areas[j] * back);
        assert!(
            (a - b).abs() <= RECIPROCITY_TOL * a.max(b),
            "reciprocity A_i F_ij = A_j F_ji fails at ({i},{j}): {a:e} vs {b:e}"
        );
        row_sums[i] += f;
    }
    // Row sums as the JSON prints them; summation order differs, bound N·u.
    let (lo, hi) = row_sums
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    assert_close!(lo, num(field(&j, "row_sum_min")), abs <= n as f64 * U);
    assert_close!(hi, num(field(&j, "row_sum_max")), abs <= n as f64 * U);
}

#[test]
fn cli_operator_plates_one_patch_entries_match_closed_form() {
    let dir = temp_dir();
    let r = neumann_in(
        dir.path(),
        &["operator", "plates", "--patches", "2", "--out", "op"],
        &[],
    );
    r.expect_no_panic().expect_code(0);
    let (n, t) = read_matrix_market(&dir.path().join("op/T.mtx"));
    assert_eq!(n, 2);
    assert_eq!(t.len(), 2, "only F₁₂ and F₂₁ are non-zero");
    // Tolerance: the issue's 1e-4 relative.
    assert_close!(t[&(0, 1)], F_PLATES, rel <= 1e-4);
    assert_close!(t[&(1, 0)], F_PLATES, rel <= 1e-4);
}

#[test]
fn cli_solve_result_is_independent_of_thread_count() {
    // DESIGN "Conventions": identical whatever the thread count (visibility
    // streams derive from the seed and the pair), so bit for bit.
    let dir = temp_dir();
    let mut results = Vec::new();
    for threads in ["1", "2"] {
        let json = format!("s{threads}.json");
        neumann_in(
            dir.path(),
            &["solve", "cornell", "--patches", "150", "--json", &json],
            &[("RAYON_NUM_THREADS", threads)],
        )
        .expect_no_panic()
        .expect_code(0);
        results.push(read_json(&dir.path().join(json)));
    }
    for key in [
        "patches",
        "bounces",
        "total",
        "spectral_radius",
        "row_sum_min",
        "row_sum_max",
    ] {
        assert!(
            field(&results[0], key) == field(&results[1], key),
            "`{key}` differs between 1 and 2 threads"
        );
    }
}

#[test]
fn cli_solve_seed_repeats_exactly_and_reaches_the_visibility_sampling() {
    // Sampled visibility (--exact-occluders 0): same seed → same result;
    // another seed → different visibility samples (the Cornell box has
    // partly occluded pairs). Exact visibility (the default): the seed has
    // nothing to reach, every seed gives the same T.
    let dir = temp_dir();
    let mut totals = Vec::new();
    for (seed, exact, name) in [
        ("1", "0", "a.json"),
        ("1", "0", "b.json"),
        ("2", "0", "c.json"),
        ("1", "16", "d.json"),
        ("2", "16", "e.json"),
    ] {
        neumann_in(
            dir.path(),
            &[
                "solve",
                "cornell",
                "--patches",
                "50",
                "--seed",
                seed,
                "--exact-occluders",
                exact,
                "--json",
                name,
            ],
            &[],
        )
        .expect_no_panic()
        .expect_code(0);
        totals.push(field(&read_json(&dir.path().join(name)), "total").clone());
    }
    assert!(
        totals[0] == totals[1],
        "the same seed gave different results"
    );
    assert!(
        totals[0] != totals[2],
        "the seed does not reach the visibility sampling"
    );
    assert!(
        totals[3] == totals[4],
        "exact visibility depends on the seed"
    );
}

#[test]
fn main_job_writes_the_cornell_bounce_decomposition() {
    let dir = temp_dir();
    let r = neumann_in(dir.path(), &[], &[]);
    r.expect_no_panic().expect_code(0);

    let out = dir.path().join("out");

    // The per-bounce table as the job wrote it, k = 0..=16.
    let table = read_json(&out.join("bounce_table.json"));
    let rows: Vec<(usize, f64, f64)> = table
        .as_array()
        .expect("bounce_table.json is an array")
        .iter()
        .map(|r| {
            (
                field(r, "bounce").as_u64().expect("bounce") as usize,
                field(r, "energy_share").as_f64().expect("energy_share"),
                field(r, "cumulative_error")
                    .as_f64()
                    .expect("cumulative_error"),
            )
        })
        .collect();
    assert_eq!(
        rows.iter().map(|r| r.0).collect::<Vec<_>>(),
        (0..=16).collect::<Vec<_>>(),
        "table rows for bounces 0..=16"
    );
    // Shares are positive and, being Φ(S₁₆)/Φ(L), add up to less than 1
    // (S₁₆ falls short of L by about 1e-4 relative, far above rounding).
    let shares: f64 = rows.iter().map(|r| r.1).sum();
    assert!(rows.iter().all(|r| r.1 > 0.0), "{rows:?}");
    assert!(shares < 1.0, "shares add to {shares}");
    // Sₙ increases towards L componentwise, so ‖Sₙ − L‖ decreases strictly.
    for w in rows.windows(2) {
        assert!(w[1].2 < w[0].2, "cumulative error does not decrease: {w:?}");
    }
    // Empirical, measured on 2026-12-12: 8.2e-5 after 16 bounces
    // (ρ(K) ≈ 0.655); 1e-3 leaves a margin of 12.
    assert!(
        rows[16].2 < 1e-3,
        "after 16 bounces the error is {}",
        rows[16].2
    );
    // The printed table shows the same rows.
    assert!(
        r.stdout.contains("energy share") && r.stdout.contains("vs LU"),
        "{}",
        r.stdout
    );

    // run.json: the run record with the configuration actually used and
    // the headline numbers.
    let run = read_json(&out.join("run.json"));
    assert!(field(&run, "command_line").is_array());
    assert!(field(&run, "timings_s")["total"].as_f64().is_some());
    assert_run_record(&run, "out/run.json");
    // Neumann to convergence against LU: the residual 1e-10 over (1 − ρ(K))
    // gives ≈ 3e-10 (measured 1.7e-10 on 2026-12-12); 1e-8 is the bound.
    let agree = field(&run, "summary")["neumann_vs_lu"]
        .as_f64()
        .expect("summary.neumann_vs_lu");
    assert!(agree < 1e-8, "Neumann vs LU: {agree:e}");
    let config = field(&run, "config");
    let seed = config["decomposition"]["seed"].as_u64().expect("seed");
    assert_eq!(field(&run, "operator_config")["seed"].as_u64(), Some(seed));
    assert_eq!(field(&run, "trace_config")["seed"].as_u64(), Some(seed));
    assert_eq!(
        config["crosscheck"]["operator"]["visibility"]["rays"].as_u64(),
        Some(4096)
    );
    assert_eq!(config["crosscheck"]["samples"].as_u64(), Some(32000));
    for key in [
        "point_light_samples",
        "spectral_tol",
        "spectral_max_iterations",
    ] {
        assert!(field(&run, "operator_config")[key].is_number(), "{key}");
    }
    for key in ["closed_tol", "lu_residual_floor"] {
        assert!(field(&run, "solve_config")[key].is_number(), "{key}");
    }

    // out/: the JSON of the contract (recording the operator that was
    // built: the decomposition's seed), the images.
    let j = read_json(&out.join("solve.json"));
    assert_eq!(field(&j, "operator_config")["seed"].as_u64(), Some(seed));
    let n = field(&j, "patches").as_array().expect("patches").len();
    assert!((900..=1100).contains(&n), "about 1000 patches, got {n}");
    assert_eq!(field(&j, "bounces").as_array().unwrap().len(), 17);
    for name in (0..=8).map(|k| format!("bounce_{k}.exr")).chain(
        [
            "total.exr",
            "preview.png",
            "run.json",
            "contact_sheet.png",
            "convergence.svg",
            "convergence.png",
            "crosscheck.json",
            "report.html",
        ]
        .map(String::from),
    ) {
        let len = std::fs::metadata(out.join(&name))
            .unwrap_or_else(|e| panic!("out/{name}: {e}"))
            .len();
        assert!(len > 0, "out/{name} is empty");
    }
    let (w, h, px) = read_exr(&out.join("total.exr"));
    assert_eq!((w, h), (256, 256));
    let a = read_exr_attributes(&out.join("bounce_8.exr"));
    assert_eq!(a["neumann:bounce"], "8", "{a:?}");
    assert_eq!(a["neumann:mode"], "operator", "{a:?}");
    assert_eq!(a["neumann:seed"], seed.to_string(), "{a:?}");
    assert!(
        image_mean(&px).iter().all(|m| *m > 0.0),
        "total image is black"
    );
    // The report page (issue: experiments): self-contained, with the
    // contact sheet, the convergence plot, the cross-check verdict, timings.
    let html = std::fs::read_to_string(out.join("report.html")).expect("out/report.html");
    assert!(
        html.matches("data:image/png;base64,").count() >= 2,
        "contact sheet and convergence plot embedded"
    );
    assert!(
        html.contains("Discrete cross-check") && html.contains("verdict PASS"),
        "cross-check verdict"
    );
    assert!(html.contains("Timings"));
    assert!(!html.contains("http://") && !html.contains("https://") && !html.contains("<script"));
    let cc = read_json(&out.join("crosscheck.json"));
    assert_eq!(cc["pass"], serde_json::Value::Bool(true));
}
