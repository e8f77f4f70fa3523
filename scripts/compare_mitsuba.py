#!/usr/bin/env python3
"""neumann's path tracer against Mitsuba 3.

Two modes.

Default (no --scene): the Cornell box, speed and image means, side by side.
Speed: paths/s of `neumann render cornell` at 256x256, 64 spp, paths of at
most 8 bounces, against Mitsuba 3 `mitsuba.cornell_box()` with the `path`
integrator at max_depth 9 (Mitsuba's image at max_depth d holds bounces
0..d-1), the same Russian-roulette start (rr_depth 5) and a box pixel filter,
in the same run on the same machine. Variants: scalar_rgb, and llvm_ad_rgb
when a libLLVM is found (DRJIT_LIBLLVM_PATH, or Debian's libLLVM, newest
first). Agreement: the image mean of each bounce k = 0..8. Mitsuba's bounce
k is the difference of renders at max_depth k+1 and k (rr_depth 100, so no
roulette); both sides use several seeds and the standard error of the mean
over seeds; z = (neumann - mitsuba) / sqrt(se_n^2 + se_m^2).

--scene PATH: one TOML scene (docs/contract.md "Scene files") in both
renderers, per bounce k = 0..5 and per image window. Mitsuba's side comes
from our own translation (scripts/mitsuba_scene.py); its bounce k is
image(max_depth k+1) - image(max_depth k) within one seed (same random
numbers, so each difference is exactly that bounce's paths), rr_depth 100.
neumann's side is `neumann render PATH --spp S --max-bounces 5 --max-depth 6
--rr-depth 100 --seed s`, bounce_0.exr ... bounce_5.exr. The image is split
into a 4x4 grid of windows; per window, channel and bounce: the mean over
pixels for each seed, its mean and standard error over seeds, and
z = (neumann - mitsuba) / sqrt(se_n^2 + se_m^2). A window agrees when
|z| <= 4 or |difference| <= 2% of its mean (the mean of the two means'
magnitudes). Writes OUT/compare.json (every number and the settings),
OUT/compare.png (per bounce the window means of both with 1-se error bars,
and the z histogram) and prints a table. Mitsuba's numbers are cached in
scenes/mitsuba_ref/STEM-KEY.json, KEY the sha256 of the scene file (and the
map it names) and the settings, so a rerun renders only neumann. When
neumann cannot render the scene (today: non-diffuse `bsdf` and
[environment] are not read yet) the Mitsuba side is still rendered and
cached, neumann's error is printed and the exit status is 3.
Exit status: 0 every window agrees, 1 some window does not, 2 bad input,
3 neumann could not render (nothing compared).

--speed [--scene PATH] [--rounds R] [--baseline-bin OLD]: paths/s only, at
64 spp, paths of at most 8 bounces, rr from 5, box filter: R rounds, each
renders once with neumann (and every OLD binary), Mitsuba scalar_rgb and
llvm_ad_rgb, the two Mitsuba variants kept loaded in child processes (llvm's
kernel compiled before the first round); prints the median and range of each
and of the per-round ratios, and the load average; OUT/speed.json.
--no-build (any mode): use target/release/neumann as it is, without `cargo
build` (e.g. while a test build holds cargo's lock). Every mode builds the
`faults` binary, the one the tests use; it renders identically.

Usage:
  python3 scripts/compare_mitsuba.py [--quick]
  python3 scripts/compare_mitsuba.py --speed [--scene PATH] [--rounds R] [--baseline-bin OLD]
  python3 scripts/compare_mitsuba.py --scene scenes/cornell.toml [--quick]
      [--spp S] [--seeds N] [--first-seed F] [--res W H] [--out DIR] [--no-cache]
      [--mitsuba-only]
The script installs Mitsuba 3 (pip install mitsuba numpy matplotlib openexr)
into .venv-mitsuba/ at the repository root when `import mitsuba` fails, and
reruns itself there. llvm_ad_rgb needs Debian's libllvm19 (apt-get install
-y libllvm19); without it scalar_rgb is used (slower, same numbers).
"""
import argparse
import glob
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
QUICK = "--quick" in sys.argv
VENV = os.path.join(ROOT, ".venv-mitsuba")
PACKAGES = ["mitsuba", "numpy", "matplotlib", "openexr"]
RES, SPP, BOUNCES = 256, 64, 8
SEEDS = 2 if QUICK else 8
AGREE_SPP = 4 if QUICK else 16


def neumann_bin():
    if "--no-build" in sys.argv:
        return os.path.join(ROOT, "target", "release", "neumann")
    # The test command's build (`cargo test --release --features faults`
    # builds the binary and the examples with these features, dev-
    # dependencies included): after the tests it compiles nothing, and the
    # tests' binary (tests/hostile.rs needs its faults) is not replaced by a
    # plain one. Without --fault it renders identically.
    subprocess.run(["cargo", "build", "--release", "--quiet", "--features", "faults", "--bins", "--examples"],
                   cwd=ROOT, check=True)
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
    return sorted(set(hits), key=lambda p: (-version(p), p))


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


def cornell_main():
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


# --------------------------------------------------------------------------
# --speed: both Mitsuba variants and neumann side by side, alternating rounds.


def speed_worker(variant, scene_path, threads):
    """Child process (one per variant, so an incompatible libLLVM aborts only
    it): loads the scene once (the built-in Cornell box, or a TOML scene
    through our translation) at 64 spp, max_depth 9, rr_depth 5, box filter,
    renders once untimed (llvm_ad_rgb compiles its kernel then), then for each
    line read on stdin renders once more and prints `seconds paths`."""
    import drjit as dr
    import mitsuba as mi
    mi.set_variant(variant)
    dr.set_thread_count(threads)
    if scene_path == "cornell":
        scene = mitsuba_scene(mi, BOUNCES + 1, 5, SPP)
        w = h = RES
    else:
        import mitsuba_scene as ms
        desc = ms.describe(scene_path)
        with tempfile.TemporaryDirectory() as tmp:
            d = ms.to_dict(desc, mi, tmp, max_depth=BOUNCES + 1, rr_depth=5, spp=SPP)
            scene = mi.load_dict(d)
        w, h = desc["camera"]["resolution"]
    mi.Bitmap(mi.render(scene, seed=0))
    print("ready", flush=True)
    for i, _ in enumerate(sys.stdin, start=1):
        t0 = time.perf_counter()
        mi.Bitmap(mi.render(scene, seed=i))  # Bitmap forces the evaluation
        print(f"{time.perf_counter() - t0} {w * h * SPP}", flush=True)


def start_worker(variant, scene_path, threads, llvm=None, entry="compare_mitsuba.speed_worker", extra=()):
    """A child process running `entry(variant, scene_path, threads, *extra)`
    (a function of a module in scripts/), once it has printed `ready`."""
    env = dict(os.environ)
    if llvm:
        env["DRJIT_LIBLLVM_PATH"] = llvm
    module, func = entry.rsplit(".", 1)
    args = ", ".join(repr(a) for a in (variant, scene_path, threads, *extra))
    code = (f"import sys; sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r}); "
            f"import {module} as c; c.{func}({args})")
    p = subprocess.Popen([sys.executable, "-c", code], env=env, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline().strip()
    if line != "ready":
        p.kill()
        err = (p.stderr.read().strip().splitlines() or ["no message"])[-1][:200]
        return None, err
    return p, None


def worker_round(p):
    p.stdin.write("go\n")
    p.stdin.flush()
    sec, paths = p.stdout.readline().split()
    return float(paths) / float(sec)


def speed_command(binary, scene_path, spp, seed, out, max_depth=BOUNCES):
    """`neumann render` at the --speed settings: paths of at most BOUNCES
    bounces, roulette from bounce 5 (Mitsuba: max_depth BOUNCES + 1, rr_depth 5).
    At max_depth BOUNCES the last bounce lacks the BSDF-sampled half of its
    MIS (Mitsuba's has it); max_depth BOUNCES + 1 traces that ray too and
    puts the light of event BOUNCES + 1 in rest.exr."""
    return [binary, "render", scene_path, "--spp", str(spp), "--max-bounces", str(BOUNCES),
            "--max-depth", str(max_depth), "--rr-depth", "5", "--seed", str(seed), "--out", out, "--quiet"]


def neumann_round(binary, scene_path, threads, seed):
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(speed_command(binary, scene_path, SPP, seed, tmp), check=True, stdout=subprocess.DEVNULL,
                       env=dict(os.environ, RAYON_NUM_THREADS=str(threads)))
        with open(os.path.join(tmp, "render.json")) as f:
            return json.load(f)["paths_per_s"]


def speed_main(args):
    """Rounds of: each neumann binary, Mitsuba scalar_rgb, Mitsuba llvm_ad_rgb
    (both kept loaded in their own processes), one render each, in turn, so
    a change of load hits every renderer alike. Reports the median M paths/s
    of each, the per-round ratios neumann / Mitsuba (median, min, max) and
    the load average; writes them to OUT/speed.json."""
    import numpy as np
    scene = args.scene or "cornell"
    bins = [("neumann", neumann_bin())] + [(f"neumann[{b}]", os.path.abspath(b)) for b in args.baseline_bin]
    workers = []
    for variant in ["scalar_rgb", "llvm_ad_rgb"]:
        llvms = [None] if variant == "scalar_rgb" else find_libllvm()
        for llvm in llvms:
            p, err = start_worker(variant, scene, args.threads, llvm)
            if p:
                workers.append((f"mitsuba {variant}", p))
                break
            print(f"mitsuba {variant} failed{f' with {os.path.basename(llvm)}' if llvm else ''}: {err}")
    load0 = os.getloadavg()
    rates = {name: [] for name, _ in bins + workers}
    for r in range(args.rounds):
        for name, b in bins:
            rates[name].append(neumann_round(b, scene, args.threads, r + 1))
        for name, p in workers:
            rates[name].append(worker_round(p))
        print(f"  round {r + 1}/{args.rounds}: " + ", ".join(f"{n} {v[-1] / 1e6:.3f}" for n, v in rates.items()),
              flush=True)
    for _, p in workers:
        p.stdin.close()
        p.wait()
    load1 = os.getloadavg()
    print(f"\n{scene}: {RES if scene == 'cornell' else ''} {SPP} spp, <= {BOUNCES} bounces, rr from 5, "
          f"{args.threads} threads each, {args.rounds} alternating rounds; load average "
          f"{load0[0]:.2f} before, {load1[0]:.2f} after")
    print(f"{'renderer':<28} {'median M paths/s':>17} {'min':>8} {'max':>8}")
    for n, v in rates.items():
        print(f"{n:<28} {np.median(v) / 1e6:>17.3f} {min(v) / 1e6:>8.3f} {max(v) / 1e6:>8.3f}")
    ratios = {}
    for n, _ in bins:
        for m, _ in workers + [b for b in bins if b[0] != n]:
            q = np.array(rates[n]) / np.array(rates[m])
            ratios[f"{n} / {m}"] = {"median": float(np.median(q)), "min": float(q.min()), "max": float(q.max())}
    print(f"\n{'per-round ratio':<50} {'median':>7} {'min':>6} {'max':>6}")
    for k, q in ratios.items():
        print(f"{k:<50} {q['median']:>7.2f} {q['min']:>6.2f} {q['max']:>6.2f}")
    stem = "cornell" if scene == "cornell" else os.path.splitext(os.path.basename(scene))[0]
    out = args.out or os.path.join(ROOT, "results", "mitsuba", stem)
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "speed.json"), "w") as f:
        json.dump({"scene": scene, "spp": SPP, "max_bounces": BOUNCES, "rr_depth": 5, "threads": args.threads,
                   "rounds": args.rounds, "loadavg_before": load0, "loadavg_after": load1,
                   "paths_per_s": rates, "ratios": ratios,
                   "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, f, indent=1)
    print(f"wrote {os.path.join(out, 'speed.json')}")


# --------------------------------------------------------------------------
# Setup: Mitsuba in a venv of its own, the llvm variant when a libLLVM works.


def ensure_packages(script=__file__):
    """Import what the script needs; if that fails, make .venv-mitsuba (pip
    install mitsuba numpy matplotlib openexr) and rerun `script` (this one,
    or the caller's) in it."""
    try:
        import matplotlib  # noqa: F401
        import mitsuba  # noqa: F401
        import numpy  # noqa: F401
        import OpenEXR  # noqa: F401
        return
    except ImportError as e:
        missing = e.name
    python = os.path.join(VENV, "bin", "python")
    if os.path.realpath(sys.prefix) == os.path.realpath(VENV):
        sys.exit(f"compare_mitsuba: `{missing}` is missing from {VENV} even after installing; "
                 f"try: {python} -m pip install {' '.join(PACKAGES)}")
    if not os.path.exists(python):
        print(f"compare_mitsuba: creating {VENV} (python -m venv; pip install {' '.join(PACKAGES)})", flush=True)
        subprocess.run([sys.executable, "-m", "venv", VENV], check=True)
    probe = subprocess.run([python, "-c", "import mitsuba, numpy, matplotlib, OpenEXR"], capture_output=True)
    if probe.returncode != 0:
        subprocess.run([python, "-m", "pip", "install", "--quiet", *PACKAGES], check=True)
    os.execv(python, [python, os.path.abspath(script), *sys.argv[1:]])


def pick_variant(requested=None):
    """llvm_ad_rgb with the first libLLVM that renders (each tried in a child
    process: an incompatible libLLVM aborts the process), else scalar_rgb."""
    if requested == "scalar_rgb":
        return "scalar_rgb", None
    code = ("import mitsuba as mi; mi.set_variant('llvm_ad_rgb'); d = mi.cornell_box(); "
            "d['sensor']['film']['width'] = d['sensor']['film']['height'] = 16; "
            "import numpy as np; print(float(np.array(mi.render(mi.load_dict(d), spp=1)).mean()))")
    for llvm in find_libllvm():
        r = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, DRJIT_LIBLLVM_PATH=llvm),
                           capture_output=True, text=True)
        if r.returncode == 0:
            os.environ["DRJIT_LIBLLVM_PATH"] = llvm
            return "llvm_ad_rgb", llvm
    if requested == "llvm_ad_rgb":
        sys.exit("compare_mitsuba: no libLLVM works with llvm_ad_rgb (apt-get install -y libllvm19)")
    return "scalar_rgb", None


# --------------------------------------------------------------------------
# --scene: per bounce, per window.

MAX_BOUNCES = 5
RR_DEPTH = 100
GRID = (4, 4)               # windows: rows, columns
Z_LIMIT = 4.0
REL_LIMIT = 0.02
CACHE_DIR = os.path.join(ROOT, "scenes", "mitsuba_ref")


def window_edges(n, parts):
    return [round(i * n / parts) for i in range(parts + 1)]


def window_means(img, grid=GRID):
    """[rows, cols, 3] means of an [H, W, 3] image over a grid of windows."""
    import numpy as np
    h, w = img.shape[:2]
    ys, xs = window_edges(h, grid[0]), window_edges(w, grid[1])
    return np.array([[img[ys[r]:ys[r + 1], xs[c]:xs[c + 1]].reshape(-1, 3).mean(axis=0)
                      for c in range(grid[1])] for r in range(grid[0])])


def read_exr(path):
    import numpy as np
    import OpenEXR
    with OpenEXR.File(path) as f:
        ch = f.channels()
        if "RGB" in ch:
            return np.array(ch["RGB"].pixels, dtype=np.float64)
        return np.stack([np.array(ch[c].pixels, dtype=np.float64) for c in "RGB"], axis=-1)


def scene_settings(args, desc):
    return {"resolution": list(desc["camera"]["resolution"]), "spp": args.spp, "seeds": args.seeds,
            "first_seed": args.first_seed, "max_bounces": MAX_BOUNCES, "rr_depth": RR_DEPTH, "grid": list(GRID)}


def cache_path(scene_path, desc, settings):
    import mitsuba_scene as ms
    digest = ms.file_digest(scene_path, ms.referenced_files(desc))
    key = hashlib.sha256(json.dumps({"scene": digest, "settings": settings}, sort_keys=True).encode()).hexdigest()
    stem = os.path.splitext(os.path.basename(scene_path))[0]
    return os.path.join(CACHE_DIR, f"{stem}-{key[:16]}.json"), digest, key


def write_cache(path, record):
    """One top-level key per line, each value compact (the arrays are long)."""
    body = ",\n".join(f"{json.dumps(k)}: {json.dumps(v, separators=(',', ':'))}" for k, v in record.items())
    with open(path + ".tmp", "w") as f:
        f.write("{\n" + body + "\n}\n")
    os.replace(path + ".tmp", path)


def mitsuba_side(desc, settings, variant, threads):
    """Per seed, bounce, window and channel: Mitsuba's window means."""
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    import mitsuba_scene as ms
    mi.set_variant(variant)
    dr.set_thread_count(threads)
    K, spp, seeds = settings["max_bounces"], settings["spp"], settings["seeds"]
    first = settings["first_seed"]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        scenes = [mi.load_dict(ms.to_dict(desc, mi, tmp, max_depth=d, rr_depth=settings["rr_depth"], spp=spp))
                  for d in range(1, K + 2)]
    windows = np.zeros((seeds, K + 1, *settings["grid"], 3))
    image_means = np.zeros((seeds, K + 1, 3))
    lowest = np.full(K + 1, np.inf)     # most negative pixel of a bounce image (rounding only)
    bounce_images = np.zeros((K + 1, settings["resolution"][1], settings["resolution"][0], 3))
    for s in range(seeds):
        prev = 0.0
        for d, scene in enumerate(scenes, start=1):
            img = np.array(mi.render(scene, seed=first + s, spp=spp), dtype=np.float64)
            b = img - prev
            prev = img
            windows[s, d - 1] = window_means(b, settings["grid"])
            image_means[s, d - 1] = b.reshape(-1, 3).mean(axis=0)
            lowest[d - 1] = min(lowest[d - 1], float(b.min()))
            bounce_images[d - 1] += b / seeds
        print(f"  mitsuba seed {first + s}: {time.perf_counter() - t0:.1f} s", flush=True)
    return {"windows": windows.tolist(), "image_means": image_means.tolist(),
            "lowest_pixel": lowest.tolist(), "seconds": time.perf_counter() - t0,
            "mitsuba_seeds": list(range(first, first + seeds))}, bounce_images


def neumann_scene_copy(scene_path, desc):
    """The scene file itself, or a copy beside it (so a relative map path still
    resolves) with the camera resolution the comparison uses."""
    with open(scene_path, "rb") as f:
        import tomllib
        t = tomllib.load(f)
    want = desc["camera"]["resolution"]
    if list(t.get("camera", {}).get("resolution", [256, 256])) == list(want):
        return scene_path, None
    text = open(scene_path).read()
    new, n = re.subn(r"(?m)^resolution\s*=\s*\[[^\]]*\]", f"resolution = [{want[0]}, {want[1]}]", text)
    if n != 1:
        sys.exit(f"compare_mitsuba: --res needs exactly one `resolution = [w, h]` line in {scene_path}")
    stem, ext = os.path.splitext(scene_path)
    copy = f"{stem}.tmp{want[0]}x{want[1]}{ext}"
    with open(copy, "w") as f:
        f.write(new)
    return copy, copy


def neumann_side(binary, scene_path, desc, settings, threads):
    import numpy as np
    K, spp, seeds = settings["max_bounces"], settings["spp"], settings["seeds"]
    path, tmpcopy = neumann_scene_copy(scene_path, desc)
    windows = np.zeros((seeds, K + 1, *settings["grid"], 3))
    image_means = np.zeros((seeds, K + 1, 3))
    bounce_images = None
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for s in range(seeds):
                out = os.path.join(tmp, f"s{s}")
                cmd = [binary, "render", path, "--spp", str(spp), "--max-bounces", str(K),
                       # K + 1 events: bounce K also needs the ray its vertex
                       # scatters (the BSDF-sampled half of its MIS); the
                       # (K+1)th event's light lands in `rest`.
                       "--max-depth", str(K + 1),
                       "--rr-depth", str(settings["rr_depth"]), "--seed", str(settings["first_seed"] + s + 1),
                       "--out", out, "--quiet"]
                r = subprocess.run(cmd, capture_output=True, text=True,
                                   env=dict(os.environ, RAYON_NUM_THREADS=str(threads)))
                if r.returncode != 0:
                    return None, None, {"command": cmd, "exit": r.returncode, "stderr": r.stderr.strip()}
                for k in range(K + 1):
                    b = read_exr(os.path.join(out, f"bounce_{k}.exr"))
                    if bounce_images is None:
                        bounce_images = np.zeros((K + 1, *b.shape))
                    windows[s, k] = window_means(b, settings["grid"])
                    image_means[s, k] = b.reshape(-1, 3).mean(axis=0)
                    bounce_images[k] += b / seeds
            print(f"  neumann: {seeds} seeds in {time.perf_counter() - t0:.1f} s", flush=True)
    finally:
        if tmpcopy:
            os.remove(tmpcopy)
    return {"windows": windows.tolist(), "image_means": image_means.tolist(),
            "seconds": time.perf_counter() - t0,
            "neumann_seeds": list(range(settings["first_seed"] + 1, settings["first_seed"] + seeds + 1)),
            "command": cmd}, bounce_images, None


def mean_se(x):
    import numpy as np
    x = np.asarray(x)
    return x.mean(axis=0), x.std(axis=0, ddof=1) / np.sqrt(x.shape[0])


def compare(n, m):
    """Window by window: means, standard errors, z and the agreement rule."""
    import numpy as np
    mn, sen = mean_se(n)
    mm, sem = mean_se(m)
    diff = mn - mm
    se = np.sqrt(sen ** 2 + sem ** 2)
    empty = (se == 0) & (diff == 0)         # nothing reaches the window on either side
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(se > 0, diff / np.where(se > 0, se, 1.0), np.where(diff == 0, 0.0, np.inf))
    scale = 0.5 * (np.abs(mn) + np.abs(mm))
    rel_ok = np.abs(diff) <= REL_LIMIT * scale
    agree = (np.abs(z) <= Z_LIMIT) | rel_ok
    return {"neumann_mean": mn, "neumann_se": sen, "mitsuba_mean": mm, "mitsuba_se": sem,
            "z": z, "agree": agree, "within_2pct": rel_ok, "empty": empty}


def plot(path, title, mit, neu, cmp_, settings):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    K = settings["max_bounces"]
    gy, gx = settings["grid"]
    nwin = gy * gx
    fig, axes = plt.subplots(2, 4, figsize=(17, 7.5))
    colours = ["tab:red", "tab:green", "tab:blue"]
    mm, sem = mean_se(mit["windows"])
    if neu is not None:
        nm, sen = mean_se(neu["windows"])
    x = np.arange(nwin)
    for k in range(K + 1):
        ax = axes.flat[k]
        for c in range(3):
            ax.errorbar(x + (c - 1) * 0.22 - 0.05, mm[k, ..., c].ravel(), yerr=sem[k, ..., c].ravel(), fmt="s",
                        mfc="none", ms=4, color=colours[c], lw=0.8, label="Mitsuba 3" if c == 0 else None)
            if neu is not None:
                ax.errorbar(x + (c - 1) * 0.22 + 0.05, nm[k, ..., c].ravel(), yerr=sen[k, ..., c].ravel(),
                            fmt="o", ms=3, color=colours[c], lw=0.8, label="neumann" if c == 0 else None)
        ax.set_title(f"bounce {k}: window means (±1 se)", fontsize=9)
        ax.set_xticks(x[::gx])
        ax.set_xlabel("window (row-major, 4 per image row)", fontsize=8)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=7)
    ax = axes.flat[K + 1]
    if cmp_ is not None:
        z = cmp_["z"][~cmp_["empty"]]
        z = z[np.isfinite(z)]
        ax.hist(np.clip(z, -6, 6), bins=np.linspace(-6, 6, 49), density=True, color="0.6")
        g = np.linspace(-6, 6, 200)
        ax.plot(g, np.exp(-g * g / 2) / np.sqrt(2 * np.pi), "k", lw=1, label="N(0, 1)")
        for lim in (-Z_LIMIT, Z_LIMIT):
            ax.axvline(lim, color="tab:red", lw=0.8, ls="--")
        ax.set_title(f"z over windows, channels, bounces (n = {z.size}; clipped to ±6)", fontsize=9)
        ax.legend(fontsize=7)
        ax = axes.flat[K + 2]
        rng = np.random.default_rng(0)
        for k in range(K + 1):
            zk = cmp_["z"][k][~cmp_["empty"][k]]
            ax.plot(k + rng.uniform(-0.25, 0.25, zk.size), np.clip(zk, -8, 8), ".", ms=3, color="0.3")
        for lim in (-Z_LIMIT, Z_LIMIT):
            ax.axhline(lim, color="tab:red", lw=0.8, ls="--")
        ax.set_xticks(range(K + 1))
        ax.set_xlabel("bounce k", fontsize=8)
        ax.set_title("z per window and channel, by bounce (clipped to ±8)", fontsize=9)
    else:
        ax.text(0.5, 0.5, "neumann could not render the scene:\nMitsuba side only", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_axis_off()
        axes.flat[K + 2].set_axis_off()
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_images(folder, images, prefix):
    """Seed-averaged bounce images as a PNG strip (for looking, not for numbers)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    K = images.shape[0]
    fig, axes = plt.subplots(1, K, figsize=(2.2 * K, 2.4))
    for k in range(K):
        img = images[k]
        peak = max(float(np.percentile(img, 99.5)), 1e-12)
        axes[k].imshow(np.clip(img / peak, 0, 1) ** (1 / 2.2))
        axes[k].set_title(f"{prefix} bounce {k}", fontsize=8)
        axes[k].set_axis_off()
    fig.tight_layout()
    fig.savefig(os.path.join(folder, f"{prefix.lower().replace(' ', '_')}_bounces.png"), dpi=100)
    plt.close(fig)


def as_lists(d):
    import numpy as np
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def print_table(mit, neu, cmp_, settings):
    import numpy as np
    K = settings["max_bounces"]
    print(f"\n{'k':>2} {'neumann mean':>13} {'mitsuba mean':>13} {'image z (rgb)':>22} "
          f"{'max|z| window':>14} {'|z|>4':>6} {'agree':>7}")
    nz = np.asarray(neu["image_means"])
    mz = np.asarray(mit["image_means"])
    rows = []
    for k in range(K + 1):
        a, sa = mean_se(nz[:, k])
        b, sb = mean_se(mz[:, k])
        se = np.sqrt(sa ** 2 + sb ** 2)
        zi = np.where(se > 0, (a - b) / np.where(se > 0, se, 1), 0.0)
        z = cmp_["z"][k]
        ok = cmp_["agree"][k]
        worst = float(np.abs(z[np.isfinite(z)]).max()) if np.isfinite(z).any() else float("inf")
        over = int((np.abs(z) > Z_LIMIT).sum())
        print(f"{k:>2} {a.mean():>13.6f} {b.mean():>13.6f} {' '.join(f'{v:+6.2f}' for v in zi):>22} "
              f"{worst:>14.2f} {over:>6} {int(ok.sum()):>3}/{ok.size:<3}")
        rows.append({"k": k, "neumann_image_mean": a.tolist(), "mitsuba_image_mean": b.tolist(),
                     "image_z": zi.tolist(), "max_abs_z_window": worst, "windows_over_z_limit": over,
                     "windows_agree": int(ok.sum()), "windows": int(ok.size)})
    return rows


def scene_main(args):
    import numpy as np
    import mitsuba_scene as ms
    # 16 seeds: the standard errors come from the seed-to-seed spread, and with
    # 8 seeds (7 degrees of freedom a side) |z| > 4 happens by chance about
    # once in 200 window means, i.e. about once per scene; with 16, once in
    # 2500.
    args.spp = args.spp or (16 if args.quick else 64)
    args.seeds = args.seeds or 16
    if args.seeds < 2:
        sys.exit("compare_mitsuba: --seeds must be at least 2 (the standard error is over seeds)")
    scene_path = os.path.relpath(os.path.abspath(args.scene), ROOT) if os.path.abspath(args.scene).startswith(ROOT) \
        else os.path.abspath(args.scene)
    abs_scene = os.path.abspath(args.scene)
    try:
        desc = ms.describe(abs_scene, resolution=args.res)
    except (OSError, ValueError, KeyError) as e:
        print(f"compare_mitsuba: cannot read {args.scene}: {e}", file=sys.stderr)
        return 2
    if desc["camera"] is None:
        print(f"compare_mitsuba: {args.scene} has no [camera]; add one (or a copy with one)", file=sys.stderr)
        return 2
    settings = scene_settings(args, desc)
    stem = os.path.splitext(os.path.basename(abs_scene))[0]
    out = args.out or os.path.join(ROOT, "results", "mitsuba", f"{stem}{'-quick' if args.quick else ''}")
    os.makedirs(out, exist_ok=True)
    t_start = time.perf_counter()
    print(f"{scene_path}: {settings['resolution'][0]}x{settings['resolution'][1]}, {args.spp} spp x "
          f"{args.seeds} seeds each side, bounces 0..{MAX_BOUNCES}, {GRID[0]}x{GRID[1]} windows", flush=True)
    cpath, digest, key = cache_path(abs_scene, desc, settings)
    mit = None
    if os.path.exists(cpath) and not args.no_cache:
        with open(cpath) as f:
            mit = json.load(f)
        print(f"Mitsuba side from the cache {os.path.relpath(cpath, ROOT)} "
              f"({mit['variant']}, rendered in {mit['seconds']:.1f} s)", flush=True)
    else:
        variant, llvm = pick_variant(args.variant)
        import mitsuba as mi
        print(f"Mitsuba {mi.__version__} {variant}{' (' + os.path.basename(llvm) + ')' if llvm else ''}, "
              f"{args.threads} threads:", flush=True)
        side, images = mitsuba_side(desc, settings, variant, args.threads)
        mit = {"scene": scene_path, "scene_sha256": digest, "key": key, "settings": settings,
               "mitsuba_version": mi.__version__, "variant": variant, "threads": args.threads,
               "definition": "windows[seed][k][row][col][rgb]: mean over the window's pixels of "
                             "image(max_depth k+1) - image(max_depth k), path integrator, rr_depth "
                             f"{RR_DEPTH}, hide_emitters false, box filter, independent sampler with seed = "
                             "mitsuba_seeds[seed]; k counts every scattering event (specular included); "
                             "rows top to bottom, columns left to right",
               "translation": "scripts/mitsuba_scene.py", "written": time.strftime("%Y-%m-%dT%H:%M:%S"),
               **side}
        os.makedirs(CACHE_DIR, exist_ok=True)
        write_cache(cpath, mit)
        save_images(out, images, "Mitsuba")
        print(f"  cached in {os.path.relpath(cpath, ROOT)}", flush=True)
    neu, failure = None, None
    if not args.mitsuba_only:
        binary = neumann_bin()
        neu, images, failure = neumann_side(binary, abs_scene, desc, settings, args.threads)
        if images is not None:
            save_images(out, images, "neumann")
    record = {"scene": scene_path, "scene_sha256": digest, "settings": settings,
              "rule": {"z_limit": Z_LIMIT, "relative_limit": REL_LIMIT,
                       "agree": "|z| <= z_limit or |neumann - mitsuba| <= relative_limit * (|n| + |m|) / 2; "
                                "z = (n - m) / sqrt(se_n^2 + se_m^2), se over seeds"},
              "mitsuba_cache": os.path.relpath(cpath, ROOT), "mitsuba_variant": mit["variant"],
              "mitsuba_version": mit["mitsuba_version"],
              "mitsuba": {k: mit[k] for k in ("windows", "image_means", "lowest_pixel", "seconds", "mitsuba_seeds")}}
    status = 0
    cmp_ = None
    if neu is None:
        why = failure["stderr"] if failure else "--mitsuba-only"
        print(f"\nneumann side not rendered: {why}")
        record["neumann"] = None
        record["neumann_failure"] = failure
        status = 3
        mm, sem = mean_se(mit["image_means"])
        print(f"\nMitsuba per-bounce image means ({args.seeds} seeds x {args.spp} spp), ± se:")
        for k in range(MAX_BOUNCES + 1):
            print(f"{k:>2} " + "  ".join(f"{a:.6f} ± {b:.6f}" for a, b in zip(mm[k], sem[k])))
    else:
        cmp_ = compare(neu["windows"], mit["windows"])
        rows = print_table(mit, neu, cmp_, settings)
        z = cmp_["z"][~cmp_["empty"]]
        finite = z[np.isfinite(z)]
        worst = float(np.abs(z).max()) if z.size else 0.0
        fails = int((~cmp_["agree"]).sum())
        summary = {"largest_abs_z": worst, "windows_compared": int(cmp_["z"].size),
                   "windows_empty": int(cmp_["empty"].sum()),
                   "over_z_limit": int((np.abs(cmp_["z"]) > Z_LIMIT).sum()),
                   "disagree": fails, "mean_z2": float(np.mean(finite ** 2)) if finite.size else None,
                   "share_abs_z_over_3": float(np.mean(np.abs(finite) > 3)) if finite.size else None,
                   "agree": fails == 0}
        record.update({"neumann": neu, "compare": as_lists(cmp_), "bounces": rows, "summary": summary})
        if not finite.size:
            print(f"\nevery window is black on both sides: nothing to compare (does the camera see the "
                  f"front sides of the scene's surfaces?)")
            summary["agree"] = None
            status = 3
        else:
            print(f"\nlargest |z| {worst:.2f} over {summary['windows_compared']} window-channel-bounce means "
                  f"({summary['windows_empty']} empty on both sides); mean z^2 {summary['mean_z2']:.3f}; "
                  f"|z| > 3: {100 * summary['share_abs_z_over_3']:.1f}%; |z| > {Z_LIMIT:g}: "
                  f"{summary['over_z_limit']}, of which outside {100 * REL_LIMIT:g}%: {fails} -> "
                  f"{'AGREE' if fails == 0 else 'DISAGREE'}")
            status = 0 if fails == 0 else 1
    record["seconds_total"] = time.perf_counter() - t_start
    with open(os.path.join(out, "compare.json"), "w") as f:
        json.dump(record, f, indent=1)
    title = (f"{scene_path}: neumann vs Mitsuba 3 ({mit['variant']}), {settings['resolution'][0]}x"
             f"{settings['resolution'][1]}, {args.spp} spp x {args.seeds} seeds each")
    plot(os.path.join(out, "compare.png"), title, mit, neu, cmp_, settings)
    print(f"wrote {os.path.relpath(out, ROOT)}/compare.json, compare.png ({record['seconds_total']:.1f} s)")
    return status


def main():
    ap = argparse.ArgumentParser(description="neumann's path tracer against Mitsuba 3 (see the module docstring)")
    ap.add_argument("--scene", help="a TOML scene file: per-bounce, per-window comparison")
    ap.add_argument("--quick", action="store_true", help="fewer samples (Cornell mode too)")
    ap.add_argument("--spp", type=int, help="samples per pixel per seed [64; --quick 16]")
    ap.add_argument("--seeds", type=int, help="independent seeds per renderer [16]")
    ap.add_argument("--first-seed", type=int, default=0,
                    help="Mitsuba seeds F..F+N-1, neumann seeds F+1..F+N [0]: another independent sample")
    ap.add_argument("--res", type=int, nargs=2, metavar=("W", "H"), help="override the camera resolution")
    ap.add_argument("--out", help="output folder [results/mitsuba/STEM]")
    ap.add_argument("--threads", type=int, default=2, help="threads per renderer [2]")
    ap.add_argument("--variant", choices=["scalar_rgb", "llvm_ad_rgb"], help="Mitsuba variant [llvm if it works]")
    ap.add_argument("--no-cache", action="store_true", help="render Mitsuba again and overwrite its cache")
    ap.add_argument("--mitsuba-only", action="store_true", help="render and cache the Mitsuba side only")
    ap.add_argument("--speed", action="store_true",
                    help="paths/s only: neumann, Mitsuba scalar_rgb and llvm_ad_rgb in alternating rounds "
                         "(the Cornell box, or --scene)")
    ap.add_argument("--rounds", type=int, default=7, help="--speed: alternating rounds [7]")
    ap.add_argument("--no-build", action="store_true", help="use target/release/neumann as it is (no cargo build)")
    ap.add_argument("--baseline-bin", action="append", default=[], metavar="PATH",
                    help="--speed: another neumann binary in the same rounds (e.g. a copy of the old build)")
    args = ap.parse_args()
    ensure_packages()
    if args.speed:
        speed_main(args)
        return 0
    if args.scene is None:
        cornell_main()
        return 0
    return scene_main(args)


if __name__ == "__main__":
    sys.exit(main())
