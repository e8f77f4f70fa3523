#!/usr/bin/env python3
"""e12_verify_mitsuba: check Mitsuba 3's path tracer bounce by bounce with
`neumann crosscheck --images`, and show that planted errors are caught.

Steps (every number lands in OUT/e12.json and the table printed at the end):
 1. The Cornell box (scenes/cornell.toml at RES x RES) and two planted
    variants: the small box's albedo 3% higher (its own material), and the
    light 2% brighter (--quick: the albedo 10% off).
 2. `neumann export VARIANT --format mitsuba`, rendered by Mitsuba 3 in the
    image protocol (scripts/mitsuba_protocol.py: K = 0..KMAX, SEEDS seeds,
    SPP spp); `neumann render VARIANT --images-protocol` for neumann's own
    tracer.
 3. `neumann crosscheck cornell.toml --images DIR` for each: always against
    the correct scene's per-pixel reference (computed once, then read with
    --reference), so a planted variant must fail.
 4. False alarms: FA_SETS further independent seed sets of neumann's
    correct tracer (and MI_FA_SETS of Mitsuba's), each a full check at
    α = 0.01; the count of failures is the measured false-alarm rate.

Usage:
  python3 scripts/e12_verify_mitsuba.py [--quick] [--out DIR] [--fa-sets N] [--mi-fa-sets N] [--power-sets N] [--no-build]
--quick (CI): 64 x 64 pixels, 16 spp, 8 seeds, K = 0..3, 2 false-alarm sets,
the small box's albedo 10% off (3% is below what 64 x 64 x 16 spp can see);
full: 256 x 256 (the scene's), 64 spp, 8 seeds, K = 0..5, 4 + 1 sets.
Without the `mitsuba` package the Mitsuba part is skipped with a message
and neumann's own tracer is still checked. llvm_ad_rgb is used when a
libLLVM works in a child process (Debian libllvm19), scalar_rgb otherwise.
Exit status: 0 when every correct render passes and every planted error
fails, 1 otherwise.
"""
import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)


def have_mitsuba():
    try:
        import mitsuba  # noqa: F401
        return True
    except ImportError:
        return False


def pick_variant():
    """llvm_ad_rgb with the first libLLVM that renders in a child process."""
    from compare_mitsuba import find_libllvm
    for llvm in find_libllvm():
        env = dict(os.environ, DRJIT_LIBLLVM_PATH=llvm)
        code = ("import mitsuba as mi; mi.set_variant('llvm_ad_rgb'); "
                "mi.render(mi.load_dict(mi.cornell_box()), spp=1)")
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=300)
        if r.returncode == 0:
            os.environ["DRJIT_LIBLLVM_PATH"] = llvm
            return "llvm_ad_rgb"
    return "scalar_rgb"


def write_variants(out, res, albedo_pc):
    """The correct scene and the planted variants as TOML files."""
    with open(os.path.join(ROOT, "scenes", "cornell.toml")) as f:
        base = f.read().replace("resolution = [128, 128]", f"resolution = [{res}, {res}]")
    assert f"resolution = [{res}, {res}]" in base
    white = [0.885809, 0.698859, 0.666422]
    albedo = base.replace(
        'name = "small_box"\nmaterial = "white"', 'name = "small_box"\nmaterial = "white_small"'
    ) + "\n[materials.white_small]\nalbedo = [{}]\n".format(
        ", ".join(repr(round(c * (1 + albedo_pc / 100), 9)) for c in white))
    assert albedo != base
    light = [18.387, 13.9873, 6.75357]
    emitter = base.replace("emission = [18.387, 13.9873, 6.75357]",
                           "emission = [{}]".format(", ".join(repr(round(c * 1.02, 9)) for c in light)))
    assert emitter != base
    os.makedirs(os.path.join(out, "scenes"), exist_ok=True)
    paths = {}
    for name, text in [("correct", base), (f"albedo+{albedo_pc}%", albedo), ("emitter+2%", emitter)]:
        p = os.path.join(out, "scenes", name.replace("+", "_").replace("%", "pc") + ".toml")
        with open(p, "w") as f:
            f.write(text)
        paths[name] = p
    return paths


def crosscheck(binary, scene, images, out, name, reference):
    report = os.path.join(out, "checks", name)
    js = os.path.join(out, "checks", name + ".json")
    os.makedirs(report, exist_ok=True)
    cmd = [binary, "crosscheck", scene, "--images", images, "--report", report, "--json", js, "--quiet"]
    if reference:
        cmd += ["--reference", reference]
    t0 = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode not in (0, 1):
        sys.exit(f"{' '.join(cmd)} exited {r.returncode}:\n{r.stderr}")
    print(r.stdout, end="")
    with open(js) as f:
        j = json.load(f)
    j["seconds"] = time.time() - t0
    return j, report


def summary(j):
    return [{"k": b["k"], "outcome": b["outcome"], "failed_by": b["failed_by"], "p_value": b["p_value"],
             "p_value_exact_reference": b["p_value_exact_reference"], "p_max": b["p_max"],
             "max_abs_t": b["max_abs_t"], "mean_t": b["mean_t"], "rel_bias": b["rel_bias"],
             "reference_rel_bound": b["reference_rel_bound"]} for b in j["bounces"]]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-build", action="store_true", help="use target/release/neumann as it is (no cargo build)")
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "e12_verify_mitsuba"))
    ap.add_argument("--fa-sets", type=int, default=None)
    ap.add_argument("--mi-fa-sets", type=int, default=None)
    ap.add_argument("--power-sets", type=int, default=0,
                    help="further seed sets of neumann's tracer on the planted albedo scene (power over seeds)")
    a = ap.parse_args()
    res, spp, seeds, kmax = (64, 16, 8, 3) if a.quick else (256, 64, 8, 5)
    fa_sets = a.fa_sets if a.fa_sets is not None else (2 if a.quick else 4)
    mi_fa_sets = a.mi_fa_sets if a.mi_fa_sets is not None else (0 if a.quick else 1)
    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    from compare_mitsuba import neumann_bin
    binary = neumann_bin()  # reads --no-build from the command line
    t_start = time.time()
    scenes = write_variants(out, res, 10 if a.quick else 3)
    mitsuba = have_mitsuba()
    variant = pick_variant() if mitsuba else None
    if not mitsuba:
        print("e12: the `mitsuba` package is not installed (pip install mitsuba): "
              "skipping the Mitsuba renders; checking neumann's own tracer only")
    rows, reference = [], None

    def check(renderer, name, images):
        nonlocal reference
        tag = f"{renderer}_{name}".replace("+", "_").replace("%", "pc")
        j, report = crosscheck(binary, scenes["correct"], images, out, tag, reference)
        if reference is None:
            reference = report  # the first check computed it; the others read it
        rows.append({"renderer": renderer, "variant": name, "outcome": j["outcome"],
                     "seconds": j["seconds"], "bounces": summary(j)})
        return j

    # Mitsuba 3: the correct scene, the planted ones, extra seed sets
    if mitsuba:
        from mitsuba_protocol import render_protocol
        for name, toml in scenes.items():
            xml = os.path.join(out, "scenes", os.path.basename(toml).replace(".toml", ".xml"))
            subprocess.run([binary, "export", toml, "--format", "mitsuba", "--out", xml,
                            "--max-bounces", str(kmax), "--spp", str(spp)], check=True, stdout=subprocess.DEVNULL)
            images = os.path.join(out, "mitsuba", os.path.basename(toml)[:-5])
            secs = render_protocol(xml, images, kmax, seeds, spp, variant)
            print(f"mitsuba {variant}: {name}, {seeds} seeds x K = 0..{kmax} at {spp} spp in {secs:.1f} s")
            check("mitsuba", name, images)
        for f in range(mi_fa_sets):
            images = os.path.join(out, "mitsuba", f"correct_set{f + 2}")
            render_protocol(os.path.join(out, "scenes", "correct.xml"), images, kmax, seeds, spp, variant,
                            first_seed=1 + (f + 1) * seeds)
            check("mitsuba", f"correct (seed set {f + 2})", images)

    # neumann's own tracer: the same, and its false alarms over seed sets
    for name, toml in scenes.items():
        images = os.path.join(out, "neumann", os.path.basename(toml)[:-5])
        subprocess.run([binary, "render", toml, "--spp", str(spp), "--max-bounces", str(kmax),
                        "--images-protocol", images, "--seeds", str(seeds), "--seed", "1", "--quiet"],
                       check=True, stdout=subprocess.DEVNULL)
        check("neumann", name, images)
    for f in range(fa_sets):
        images = os.path.join(out, "neumann", f"correct_set{f + 2}")
        subprocess.run([binary, "render", scenes["correct"], "--spp", str(spp), "--max-bounces", str(kmax),
                        "--images-protocol", images, "--seeds", str(seeds),
                        "--seed", str(1 + (f + 1) * seeds), "--quiet"], check=True, stdout=subprocess.DEVNULL)
        check("neumann", f"correct (seed set {f + 2})", images)

    albedo_name = [n for n in scenes if n.startswith("albedo")][0]
    for f in range(a.power_sets):
        images = os.path.join(out, "neumann", f"albedo_set{f + 2}")
        subprocess.run([binary, "render", scenes[albedo_name], "--spp", str(spp), "--max-bounces", str(kmax),
                        "--images-protocol", images, "--seeds", str(seeds),
                        "--seed", str(1 + (f + 1) * seeds), "--quiet"], check=True, stdout=subprocess.DEVNULL)
        check("neumann", f"{albedo_name} (seed set {f + 2})", images)

    # Verdicts, false alarms, the table
    correct = [r for r in rows if r["variant"].startswith("correct")]
    planted = [r for r in rows if not r["variant"].startswith("correct")]
    false_alarms = sum(r["outcome"] == "fail" for r in correct)
    missed = sum(r["outcome"] != "fail" for r in planted)
    result = {"settings": {"resolution": res, "spp": spp, "seeds": seeds, "k_max": kmax,
                           "mitsuba_variant": variant, "alpha": 0.01, "quick": a.quick,
                           "false_alarm_sets": {"neumann": fa_sets + 1, "mitsuba": (mi_fa_sets + 1) if mitsuba else 0}},
              "rows": rows, "false_alarms": false_alarms, "correct_checks": len(correct),
              "planted_missed": missed, "planted_checks": len(planted),
              "seconds": time.time() - t_start, "mitsuba_skipped": not mitsuba}
    with open(os.path.join(out, "e12.json"), "w") as f:
        json.dump(result, f, indent=1)
    print()
    print("| renderer | scene | verdict | " + " | ".join(f"k={k}" for k in range(kmax + 1)) + " |")
    print("|---|---|---|" + "---|" * (kmax + 1))
    for r in rows:
        cells = []
        for b in r["bounces"]:
            mark = "FAIL" if b["outcome"] == "fail" else b["outcome"]
            p = "-" if b["p_value"] is None else f"{b['p_value']:.2g}"
            pm = "-" if b["p_max"] is None else f"{b['p_max']:.2g}"
            cells.append(f"{mark} {100 * b['rel_bias']:+.2f}% (p {p}/{pm}, max t {b['max_abs_t']:.1f})")
        print(f"| {r['renderer']} | {r['variant']} | {r['outcome']} | " + " | ".join(cells) + " |")
    print(f"\nfalse alarms: {false_alarms} of {len(correct)} correct checks (α = 0.01 each); "
          f"planted errors caught: {len(planted) - missed} of {len(planted)}; {time.time() - t_start:.0f} s")
    print(f"wrote {out}/e12.json")
    return 0 if false_alarms == 0 and missed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
