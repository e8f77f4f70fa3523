#!/usr/bin/env python3
"""neumann's path tracer against Mitsuba 3 on the Cornell box, side by side.

Speed: paths/s of `neumann render cornell` at 256x256, 64 spp, paths of at
most 8 bounces, against Mitsuba 3 `mitsuba.cornell_box()` with the `path`
integrator at max_depth 9 (Mitsuba's image at max_depth d holds bounces
0..d-1), the same Russian-roulette start (rr_depth 5) and a box pixel filter,
in the same run on the same machine. Variants: scalar_rgb, and llvm_ad_rgb
when a libLLVM is found (DRJIT_LIBLLVM_PATH, or Debian's libLLVM-14).

Agreement: the image mean of each bounce k = 0..8. Mitsuba's bounce k is
the difference of renders at max_depth k+1 and k (rr_depth 100, so no
roulette); both sides use 4 seeds and the standard error of the mean over
seeds; z = (neumann - mitsuba) / sqrt(se_n^2 + se_m^2).

Usage: python3 scripts/compare_mitsuba.py [--quick]   (pip install mitsuba)
"""
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = "--quick" in sys.argv
RES, SPP, BOUNCES = 256, 64, 8
SEEDS = 2 if QUICK else 8
AGREE_SPP = 4 if QUICK else 16


def neumann_bin():
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    return os.path.join(ROOT, "target", "release", "neumann")


def run_neumann(binary, out, spp, seed, rr_depth):
    subprocess.run([binary, "render", "cornell", "--spp", str(spp), "--max-bounces", str(BOUNCES),
                    "--max-depth", str(BOUNCES), "--rr-depth", str(rr_depth), "--seed", str(seed),
                    "--out", out, "--quiet"], check=True, stdout=subprocess.DEVNULL)
    with open(os.path.join(out, "render.json")) as f:
        return json.load(f)


def find_libllvm():
    """Candidate libLLVMs: the user's choice, else Debian's, newest first.
    Dr.Jit 1.5 rejects LLVM 14 and its IR trips LLVM 15's x86 back end here;
    Debian's libllvm19 works (apt-get install libllvm19)."""
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return [os.environ["DRJIT_LIBLLVM_PATH"]]
    hits = glob.glob("/usr/lib/x86_64-linux-gnu/libLLVM*.so*")

    def version(path):
        digits = "".join(ch if ch.isdigit() else " " for ch in os.path.basename(path)).split()
        return int(digits[0]) if digits else 0
    return sorted(set(hits), key=version, reverse=True)


def mitsuba_scene(mi, max_depth, rr_depth, spp, seed=0):
    d = mi.cornell_box()
    d["integrator"] = {"type": "path", "max_depth": max_depth, "rr_depth": rr_depth}
    d["sensor"]["film"]["rfilter"] = {"type": "box"}
    d["sensor"]["sampler"] = {"type": "independent", "sample_count": spp, "seed": seed}
    return mi.load_dict(d)


def mitsuba_speed(variant):
    import mitsuba as mi
    mi.set_variant(variant)
    scene = mitsuba_scene(mi, BOUNCES + 1, 5, SPP)
    times = []
    for i in range(3):  # the first llvm render compiles its kernel: keep the best
        t0 = time.perf_counter()
        img = mi.render(scene, seed=i)
        mi.Bitmap(img)  # force evaluation
        times.append(time.perf_counter() - t0)
    return RES * RES * SPP / min(times)


def mitsuba_bounce_means():
    import mitsuba as mi
    import numpy as np
    mi.set_variant("scalar_rgb")
    per_depth = []
    for depth in range(0, BOUNCES + 2):
        means = []
        for seed in range(SEEDS):
            if depth == 0:
                means.append(np.zeros(3))
                continue
            scene = mitsuba_scene(mi, depth, 100, AGREE_SPP, seed)
            img = np.array(mi.render(scene, seed=seed))
            means.append(img.reshape(-1, 3).mean(axis=0))
        per_depth.append(np.array(means))
    # bounce k = image(max_depth k+1) - image(max_depth k), per seed
    return [per_depth[k + 1] - per_depth[k] for k in range(BOUNCES + 1)]


def neumann_bounce_means(binary):
    import mitsuba as mi
    import numpy as np
    mi.set_variant("scalar_rgb")
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(SEEDS):
            d = os.path.join(tmp, f"s{seed}")
            run_neumann(binary, d, AGREE_SPP, seed + 1, 100)
            out.append([np.array(mi.Bitmap(os.path.join(d, f"bounce_{k}.exr"))).reshape(-1, 3).mean(axis=0)
                        for k in range(BOUNCES + 1)])
    out = np.array(out)  # seeds x bounces x 3
    return [out[:, k, :] for k in range(BOUNCES + 1)]


def main():
    import numpy as np
    binary = neumann_bin()
    with tempfile.TemporaryDirectory() as tmp:
        runs = [run_neumann(binary, os.path.join(tmp, f"r{i}"), SPP, 1, 5) for i in range(3)]
    ours = max(r["paths_per_s"] for r in runs)
    print(f"neumann render cornell {RES}x{RES}, {SPP} spp, <= {BOUNCES} bounces: {ours / 1e6:.3f} M paths/s "
          f"({runs[0]['threads']} threads; best of 3)")
    scalar = mitsuba_speed("scalar_rgb")
    print(f"mitsuba 3 scalar_rgb, max_depth {BOUNCES + 1}: {scalar / 1e6:.3f} M paths/s")
    print(f"ratio neumann / mitsuba scalar_rgb: {ours / scalar:.2f}x")
    for llvm in find_libllvm():
        # In a child process: an incompatible libLLVM aborts the process.
        env = dict(os.environ, DRJIT_LIBLLVM_PATH=llvm)
        code = (f"import sys; sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r}); "
                "import compare_mitsuba as c; print(c.mitsuba_speed('llvm_ad_rgb'))")
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        try:
            vec = float(r.stdout.strip().splitlines()[-1])
            print(f"mitsuba 3 llvm_ad_rgb ({os.path.basename(llvm)}): {vec / 1e6:.3f} M paths/s")
            print(f"ratio neumann / mitsuba llvm_ad_rgb: {ours / vec:.2f}x")
            break
        except (ValueError, IndexError):
            print(f"mitsuba llvm_ad_rgb failed with {os.path.basename(llvm)} (exit {r.returncode}): "
                  f"{(r.stderr.strip().splitlines() or ['no message'])[0][:200]}")
    else:
        print("mitsuba llvm_ad_rgb: no working libLLVM (apt-get install libllvm19, or set DRJIT_LIBLLVM_PATH)")
    print(f"\nper-bounce image means ({SEEDS} seeds x {AGREE_SPP} spp each side), channel-averaged:")
    m, n = mitsuba_bounce_means(), neumann_bounce_means(binary)
    print(f"{'k':>2} {'neumann':>12} {'mitsuba':>12} {'z (max over rgb)':>18}")
    worst = 0.0
    for k in range(BOUNCES + 1):
        mn, mm = n[k].mean(axis=0), m[k].mean(axis=0)
        se = np.sqrt(n[k].var(axis=0, ddof=1) / SEEDS + m[k].var(axis=0, ddof=1) / SEEDS) + 1e-30
        z = (mn - mm) / se
        if k == 0:
            z = np.where(np.abs(mn - mm) <= 1e-6 * np.abs(mm).max(), 0.0, z)
        worst = max(worst, float(np.abs(z).max()))
        print(f"{k:>2} {mn.mean():>12.6f} {mm.mean():>12.6f} {float(np.abs(z).max()):>18.2f}")
    print(f"largest |z| {worst:.2f}")


if __name__ == "__main__":
    main()
