#!/usr/bin/env python3
"""Equal-time error: neumann's path tracer against Mitsuba 3 `llvm_ad_rgb`
(issue 13's second figure, beside compare_mitsuba.py --speed's paths/s).

Per scene (the Cornell box, scenes/cornell.toml; the glossy box,
scenes/cornell_materials.toml), both renderers at the settings of
compare_mitsuba.py --speed: paths of at most 8 bounces (neumann
`--max-bounces 8 --max-depth 8`, Mitsuba `path` max_depth 9), Russian
roulette from bounce 5, box filter, independent sampler, 2 threads each.
Mitsuba's scene is our translation (scripts/mitsuba_scene.py), so the
resolution can be chosen (--res); it is loaded once in a child process that
stays warm, every spp of the run rendered once untimed first (llvm compiles
its kernels then).

1. Reference, per renderer: its own long render, CHUNKS renders of REF_SPP
   spp with seeds of their own, averaged. Each renderer's error is measured
   against its own reference, so the RMSE is its noise, not the small
   differences of convention between the two. The difference of the two
   references is reported separately: per channel over the whole image and
   per window of a 4x4 grid, the mean over chunks, its standard error over
   chunks and z = (n - m) / sqrt(se_n^2 + se_m^2) (compare_mitsuba.compare).
   The reference's own error is estimated from its two halves (even and odd
   chunks A, B: ref = (A + B) / 2, so its error has variance var(A - B) / 4
   per pixel).
2. Ladder: for each spp of --ladder and each of --seeds seeds, one render
   by each renderer, taking turns (the first alternates round by round), so
   a change of the machine's load hits both alike. Time: neumann's own
   render time (render.json `seconds`: the tracing, without process start,
   scene build or EXR writing; the process's wall time is kept too as
   `wall_s`), Mitsuba's `mi.render` until the image is in a numpy array
   (without `load_dict`). Error: relative RMSE of luminance
   Y = 0.2126 R + 0.7152 G + 0.0722 B over the pixels,
       rel_rmse = sqrt(mean_p (Y_p - Yref_p)^2) / mean_p Yref_p,
   with the reference's own mean square error subtracted
   (E[(Y - Yref)^2] = mse_image + mse_ref for independent renders); the
   per-channel relative RMSE (each channel over its own mean) is kept too.
3. Per spp: the median time over seeds and the RMSE from the mean square
   error over seeds. A line RMSE = a t^(-1/2) (Monte Carlo's rate) is
   fitted to the rungs with spp >= --fit-min-spp (below it fixed costs per
   render dominate); at equal time the RMSE ratio is a_neumann / a_mitsuba,
   and the time each needs for equal error goes as a^2, so the equivalent
   speed ratio (how many times faster neumann reaches an error) is
   (a_mitsuba / a_neumann)^2. Per rung the same ratio reads
   (rmse_n / rmse_m) * sqrt(t_n / t_m). The free-slope fit is reported to
   show the rate holds. neumann stratifies its samples' pixel positions on
   the sqrt(spp) grid when spp is a square (src/trace/render.rs), Mitsuba's
   independent sampler does not: neumann's square and non-square rungs are
   fitted apart, the non-square fit being the like-for-like ratio. A third
   estimate comes from the references: their own errors (4096 spp each)
   and the per-chunk paths/s ratio.

--neumann-max-depth 9: neumann at --max-depth 9, its image bounces 0..8
(total - rest): the last bounce with both halves of its MIS, as Mitsuba's
max_depth 9 (at --speed's 8 it lacks the BSDF-sampled half, 0.4-0.7% of the
glossy box's light). --from-json JSON...: no rendering, the rungs, fits,
chart and table again from saved records.

Writes results/mitsuba/equal_time_rmse_STEM.json (every render's numbers,
the settings, the load average per phase) and the log-log chart
docs/figures/equal_time_rmse_STEM.png (--quick: both under
results/mitsuba/equal_time_rmse-quick/).

  .venv-mitsuba/bin/python scripts/equal_time_rmse.py [--scene cornell|glossy|all] [--bin PATH]
      [--res N] [--ladder 1,2,4,8,16,32,64] [--seeds 5] [--ref-spp 64] [--chunks 64]
      [--fit-min-spp 8] [--threads 2] [--neumann-max-depth 8|9] [--quick] [--from-json JSON...]
--quick: the Cornell box at 32x32, ladder 1,2,4,8, 2 seeds, reference 16 x
16 spp: a smoke check of the whole chain in well under a minute.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_mitsuba as cm  # noqa: E402  (the shared export, worker, EXR and comparison pieces)

ROOT = cm.ROOT
SCENES = {"cornell": "scenes/cornell.toml", "glossy": "scenes/cornell_materials.toml"}
LUMA = (0.2126, 0.7152, 0.0722)      # Rec. 709 luminance weights
RR_DEPTH = 5


# --------------------------------------------------------------------------
# The two renderers, one render each call.


def mitsuba_worker(variant, scene_path, threads, res, spps):
    """Child process: the scene loaded once at res x res, each spp in `spps`
    rendered once untimed (kernel compilation), then for each stdin line
    `SPP SEED PATH` one render, saved to PATH (.npy, float32 H x W x 3), and
    its seconds printed."""
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    import mitsuba_scene as ms
    mi.set_variant(variant)
    dr.set_thread_count(threads)
    desc = ms.describe(scene_path, resolution=[res, res])
    with tempfile.TemporaryDirectory() as tmp:
        scene = mi.load_dict(ms.to_dict(desc, mi, tmp, max_depth=cm.BOUNCES + 1, rr_depth=RR_DEPTH,
                                        spp=max(spps)))
    for spp in spps:
        np.array(mi.render(scene, seed=0, spp=spp))
    print("ready", flush=True)
    for line in sys.stdin:
        spp, seed, path = line.split()
        t0 = time.perf_counter()
        img = np.array(mi.render(scene, seed=int(seed), spp=int(spp)))  # the copy forces evaluation
        seconds = time.perf_counter() - t0
        np.save(path, img)
        print(seconds, flush=True)


class Mitsuba:
    def __init__(self, scene_path, threads, res, spps):
        variant, llvm = cm.pick_variant("llvm_ad_rgb")
        self.variant, self.llvm = variant, llvm
        self.proc, err = cm.start_worker(variant, scene_path, threads, llvm,
                                         entry="equal_time_rmse.mitsuba_worker", extra=(res, sorted(set(spps))))
        if self.proc is None:
            sys.exit(f"equal_time_rmse: Mitsuba {variant} did not start on {scene_path}: {err}")
        self.tmp = tempfile.TemporaryDirectory(prefix="equal_time_rmse_m_")

    def render(self, spp, seed):
        import numpy as np
        path = os.path.join(self.tmp.name, "img.npy")
        self.proc.stdin.write(f"{spp} {seed} {path}\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            sys.exit(f"equal_time_rmse: the Mitsuba worker died: {self.proc.stderr.read()[-400:]}")
        return float(line), None, np.load(path).astype(np.float64)

    def close(self):
        self.proc.stdin.close()
        self.proc.wait()
        self.tmp.cleanup()


class Neumann:
    def __init__(self, binary, scene_file, threads, max_depth):
        self.binary, self.scene, self.threads, self.max_depth = binary, scene_file, threads, max_depth
        self.tmp = tempfile.TemporaryDirectory(prefix="equal_time_rmse_n_")
        self.commit = None

    def render(self, spp, seed):
        out = os.path.join(self.tmp.name, "r")
        cmd = cm.speed_command(self.binary, self.scene, spp, seed, out, self.max_depth)
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True,
                           env=dict(os.environ, RAYON_NUM_THREADS=str(self.threads)))
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            sys.exit(f"equal_time_rmse: `{' '.join(cmd)}` failed (exit {r.returncode}): {r.stderr.strip()[-400:]}")
        with open(os.path.join(out, "render.json")) as f:
            rj = json.load(f)
        self.commit = rj.get("run", {}).get("git_commit")
        img = cm.read_exr(os.path.join(out, "total.exr"))
        if self.max_depth > cm.BOUNCES:      # bounces 0..BOUNCES only, as Mitsuba's max_depth BOUNCES + 1
            img = img - cm.read_exr(os.path.join(out, "rest.exr"))
        return float(rj["seconds"]), wall, img

    def close(self):
        self.tmp.cleanup()


# --------------------------------------------------------------------------
# The error measure.


def luminance(img):
    import numpy as np
    return img @ np.array(LUMA)


def mse_parts(img, ref):
    """Mean square difference of luminance and of each channel, over pixels."""
    import numpy as np
    d = img - ref
    return float(np.mean(luminance(d) ** 2)), np.mean(d ** 2, axis=(0, 1))


def progress(i, n, what):
    """A text progress bar: one line rewritten in place on a terminal, a new
    line every tenth of the work into a log."""
    width = 30
    done = int(width * i / n)
    bar = f"  {what} [{'#' * done}{'.' * (width - done)}] {i}/{n}"
    if sys.stderr.isatty():
        sys.stderr.write("\r" + bar + ("\n" if i == n else ""))
    elif i == n or (10 * i) // n != (10 * (i - 1)) // n:
        sys.stderr.write(bar + "\n")
    sys.stderr.flush()


# --------------------------------------------------------------------------
# One scene: references, ladder, fit, chart.


def references(renderers, args, first_seed):
    """CHUNKS renders of REF_SPP each per renderer, in turn; the mean image,
    its halves, and per chunk the image and window means and the time."""
    import numpy as np
    acc = {name: {"sum": None, "half": [None, None], "image_means": [], "windows": [], "seconds": []}
           for name in renderers}
    for c in range(args.chunks):
        order = list(renderers.items()) if c % 2 == 0 else list(renderers.items())[::-1]
        for name, r in order:
            sec, _, img = r.render(args.ref_spp, first_seed + c)
            a = acc[name]
            a["sum"] = img if a["sum"] is None else a["sum"] + img
            h = c % 2
            a["half"][h] = img if a["half"][h] is None else a["half"][h] + img
            a["image_means"].append(img.reshape(-1, 3).mean(axis=0))
            a["windows"].append(cm.window_means(img))
            a["seconds"].append(sec)
        progress(c + 1, args.chunks, f"references, {args.ref_spp} spp per chunk")
    out = {}
    for name, a in acc.items():
        ref = a["sum"] / args.chunks
        A, B = a["half"][0] / ((args.chunks + 1) // 2), a["half"][1] / (args.chunks // 2)
        mse_l, mse_c = mse_parts(A, B)
        # error of the full mean: var(A - B) / 4 per pixel (equal halves)
        out[name] = {"image": ref, "mse_self": mse_l / 4.0, "mse_self_rgb": mse_c / 4.0,
                     "image_means": np.array(a["image_means"]), "windows": np.array(a["windows"]),
                     "seconds": a["seconds"]}
    return out


def reference_difference(refs):
    """neumann's reference against Mitsuba's: per channel and per window, the
    mean over chunks, its standard error and z."""
    import numpy as np
    n, m = refs["neumann"], refs["mitsuba"]
    img = cm.compare(n["image_means"], m["image_means"])
    win = cm.compare(n["windows"], m["windows"])
    rel_img = (img["neumann_mean"] - img["mitsuba_mean"]) / img["mitsuba_mean"]
    rel_win = (win["neumann_mean"] - win["mitsuba_mean"]) / np.where(win["mitsuba_mean"] > 0,
                                                                     win["mitsuba_mean"], np.inf)
    z = win["z"][np.isfinite(win["z"])]
    return {"image": {"neumann_mean": img["neumann_mean"].tolist(), "neumann_se": img["neumann_se"].tolist(),
                      "mitsuba_mean": img["mitsuba_mean"].tolist(), "mitsuba_se": img["mitsuba_se"].tolist(),
                      "relative_difference": rel_img.tolist(), "z": img["z"].tolist()},
            "windows": {"grid": list(cm.GRID), "z": win["z"].tolist(), "relative_difference": rel_win.tolist(),
                        "largest_abs_z": float(np.abs(z).max()), "mean_z2": float(np.mean(z ** 2)),
                        "over_4": int((np.abs(z) > 4).sum()), "count": int(z.size),
                        "largest_abs_relative_difference": float(np.abs(rel_win).max())}}


def ladder(renderers, refs, args, first_seed):
    """Each spp x seed: one render per renderer in turn, its time and error."""
    import numpy as np
    rows = []
    n_total = len(args.ladder) * args.seeds
    i = 0
    seed = first_seed
    for s in range(args.seeds):
        for spp in args.ladder:
            order = list(renderers.items()) if i % 2 == 0 else list(renderers.items())[::-1]
            for name, r in order:
                sec, wall, img = r.render(spp, seed)
                ref = refs[name]
                mean_y = float(luminance(ref["image"]).mean())
                mean_c = ref["image"].reshape(-1, 3).mean(axis=0)
                mse_l, mse_c = mse_parts(img, ref["image"])
                rows.append({"renderer": name, "spp": spp, "seed": seed, "seconds": sec, "wall_s": wall,
                             "rel_rmse_raw": float(np.sqrt(mse_l) / mean_y),
                             "rel_rmse": float(np.sqrt(max(mse_l - ref["mse_self"], 0.0)) / mean_y),
                             "rel_rmse_rgb": (np.sqrt(np.maximum(mse_c - ref["mse_self_rgb"], 0.0))
                                              / mean_c).tolist()})
            seed += 1
            i += 1
            progress(i, n_total, f"ladder {','.join(map(str, args.ladder))} spp x {args.seeds} seeds")
    return rows


def is_square(n):
    r = int(round(n ** 0.5))
    return r * r == n


def fit_line(rungs):
    """RMSE = a t^(-1/2) through the rungs (least squares in log), and the
    free slope of log RMSE against log t."""
    import numpy as np
    lt = np.log([r["median_seconds"] for r in rungs])
    le = np.log([r["rel_rmse"] for r in rungs])
    slope = float(np.polyfit(lt, le, 1)[0]) if len(rungs) > 1 else float("nan")
    return {"a": float(np.exp(np.mean(le + 0.5 * lt))), "free_slope": slope, "spp": [r["spp"] for r in rungs]}


def rungs_and_fit(rows, ref_rel_rmse, ref_speed, ladder_spp, fit_min_spp):
    """Per renderer and spp: the median time and the RMSE from the mean square
    error over seeds; the fitted lines; the equal-time ratios.

    neumann stratifies the pixel positions of its samples on the sqrt(spp)
    grid when spp is a square (src/trace/render.rs), Mitsuba's independent
    sampler never does: the like-for-like ratio fits neumann's non-square
    rungs, the square rungs are fitted apart (stratification lowers the
    error of pixels on edges, the light's above all)."""
    import numpy as np
    summary = {}
    for name in ("neumann", "mitsuba"):
        rs = []
        for spp in ladder_spp:
            sel = [r for r in rows if r["renderer"] == name and r["spp"] == spp]
            rs.append({"spp": spp, "median_seconds": float(np.median([r["seconds"] for r in sel])),
                       "min_seconds": float(min(r["seconds"] for r in sel)),
                       "max_seconds": float(max(r["seconds"] for r in sel)),
                       "rel_rmse": float(np.sqrt(np.mean([r["rel_rmse"] ** 2 for r in sel]))), "seeds": len(sel)})
        fit = [r for r in rs if r["spp"] >= fit_min_spp] or rs
        fits = {"all": fit_line(fit)}
        for key, want in (("square", True), ("non_square", False)):
            part = [r for r in fit if is_square(r["spp"]) == want]
            if part:
                fits[key] = fit_line(part)
        summary[name] = {"rungs": rs, "fits": fits, "reference_rel_rmse": ref_rel_rmse[name]}
    n, m = summary["neumann"], summary["mitsuba"]
    per_rung = []
    for rn, rm in zip(n["rungs"], m["rungs"]):
        q = (rn["rel_rmse"] / rm["rel_rmse"]) * np.sqrt(rn["median_seconds"] / rm["median_seconds"])
        per_rung.append({"spp": rn["spp"], "neumann_stratified": is_square(rn["spp"]),
                         "rmse_ratio_equal_spp": rn["rel_rmse"] / rm["rel_rmse"],
                         "time_ratio_equal_spp": rn["median_seconds"] / rm["median_seconds"],
                         "rmse_ratio_equal_time": float(q), "speed_ratio_equal_error": float(q ** -2)})
    ratios = {}
    for key in ("non_square", "square", "all"):
        if key in n["fits"]:
            r = n["fits"][key]["a"] / m["fits"]["all"]["a"]
            rungs = [p["rmse_ratio_equal_time"] for p in per_rung if p["spp"] in n["fits"][key]["spp"]]
            ratios[key] = {"rmse_ratio_equal_time": r, "speed_ratio_equal_error": r ** -2,
                           "per_rung_range": [min(rungs), max(rungs)], "neumann_spp": n["fits"][key]["spp"],
                           "mitsuba_spp": m["fits"]["all"]["spp"]}
    # The references: REF_SPP-spp chunks timed side by side, CHUNKS each,
    # and each reference's error from its halves (far more samples than a rung).
    q = (ref_rel_rmse["neumann"] / ref_rel_rmse["mitsuba"]) / np.sqrt(ref_speed["median"])
    ratios["references"] = {"rmse_ratio_equal_time": float(q), "speed_ratio_equal_error": float(q ** -2),
                            "rmse_ratio_equal_spp": ref_rel_rmse["neumann"] / ref_rel_rmse["mitsuba"],
                            "paths_per_s_ratio": ref_speed["median"]}
    return summary, {**ratios, "per_rung": per_rung,
                     "definition": "rmse_ratio_equal_time = a_neumann / a_mitsuba of the fits rel_rmse = a t^-1/2 "
                                   "(< 1: neumann's error is lower at equal wall time); speed_ratio_equal_error "
                                   "= (a_mitsuba / a_neumann)^2 (> 1: neumann reaches an error sooner). "
                                   "non_square: neumann's rungs without pixel stratification (like for like with "
                                   "Mitsuba's independent sampler); square: with it; references: the reference "
                                   "chunks' error (from halves) and per-chunk paths/s ratio"}


def chart(path, title, rows, summary, ratios, mitsuba_label):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig, ax = plt.subplots(figsize=(7.6, 5.8))
    colours = {"neumann": "tab:blue", "mitsuba": "tab:orange"}
    labels = {"neumann": "neumann", "mitsuba": mitsuba_label}
    for name, s in summary.items():
        pts = [r for r in rows if r["renderer"] == name]
        ax.loglog([r["seconds"] for r in pts], [r["rel_rmse"] for r in pts], ".", color=colours[name],
                  alpha=0.3, ms=4)
        t = np.array([r["median_seconds"] for r in s["rungs"]])
        e = np.array([r["rel_rmse"] for r in s["rungs"]])
        sq = np.array([is_square(r["spp"]) for r in s["rungs"]])
        if name == "neumann":
            ax.loglog(t[~sq], e[~sq], "o", color=colours[name], mfc="none", ms=8,
                      label="neumann, spp not a square (independent pixel samples)")
            ax.loglog(t[sq], e[sq], "s", color=colours[name], ms=6,
                      label="neumann, spp a square (pixel positions stratified)")
        else:
            ax.loglog(t, e, "o", color=colours[name], mfc="none", ms=8, label=f"{labels[name]} (independent sampler)")
        for spp, x, y in zip([r["spp"] for r in s["rungs"]], t, e):
            ax.annotate(str(spp), (x, y), textcoords="offset points", xytext=(5, 4), fontsize=7,
                        color=colours[name])
        g = np.geomspace(t.min() / 1.5, t.max() * 1.5, 50)
        fits = [("non_square", "-"), ("square", "--")] if name == "neumann" else [("all", "-")]
        for key, ls in fits:
            if key in s["fits"]:
                f = s["fits"][key]
                ax.loglog(g, f["a"] * g ** -0.5, ls, color=colours[name], lw=1,
                          label=f"fit {f['a']:.3g} t^-1/2 over spp {','.join(map(str, f['spp']))} "
                                f"(free slope {f['free_slope']:.2f})")
        ax.axhline(s["reference_rel_rmse"], color=colours[name], ls=":", lw=0.8)
    ax.set_xlabel("render wall time (s), 2 threads")
    ax.set_ylabel("relative RMSE of luminance against the renderer's own reference")
    ax.set_title(title, fontsize=8.5)
    lines = ["RMSE neumann / Mitsuba at equal time (and neumann's speed at equal error, (a_m / a_n)^2):"]
    for key, what in (("non_square", "spp not a square"), ("square", "spp a square"),
                      ("references", "reference chunks")):
        if key in ratios:
            r = ratios[key]
            lines.append(f"  {what}: {r['rmse_ratio_equal_time']:.2f} ({r['speed_ratio_equal_error']:.2f}x)")
    lines.append("dotted: each reference's own RMSE")
    ax.text(0.02, 0.03, "\n".join(lines), transform=ax.transAxes, fontsize=7, va="bottom",
            bbox={"fc": "white", "ec": "0.7"})
    ax.legend(fontsize=6.5, loc="upper right")
    ax.grid(True, which="both", alpha=0.25)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_scene(key, args, binary):
    import mitsuba as mi
    import mitsuba_scene as ms
    scene_file = os.path.join(ROOT, SCENES[key])
    stem = os.path.splitext(os.path.basename(scene_file))[0]
    desc = ms.describe(scene_file, resolution=[args.res, args.res])
    n_scene, tmpcopy = cm.neumann_scene_copy(scene_file, desc)
    print(f"{SCENES[key]} at {args.res}x{args.res}: reference {args.chunks} x {args.ref_spp} spp per renderer, "
          f"ladder {args.ladder} spp x {args.seeds} seeds, {args.threads} threads each", flush=True)
    t_start = time.perf_counter()
    try:
        mitsuba = Mitsuba(scene_file, args.threads, args.res, args.ladder + [args.ref_spp])
        neumann = Neumann(binary, n_scene, args.threads, args.neumann_max_depth)
        neumann.render(args.ladder[0], 999_999)      # warm: page cache, binary loaded
        renderers = {"neumann": neumann, "mitsuba": mitsuba}
        load = {"start": os.getloadavg()}
        refs = references(renderers, args, first_seed=100_000)
        load["after_references"] = os.getloadavg()
        rows = ladder(renderers, refs, args, first_seed=1)
        load["after_ladder"] = os.getloadavg()
        mitsuba.close()
        neumann.close()
    finally:
        if tmpcopy:
            os.remove(tmpcopy)
    import numpy as np
    diff = reference_difference(refs)
    ref_paths = args.res * args.res * args.ref_spp
    ref_speed = {name: {"median_M_paths_per_s": float(np.median(ref_paths / np.array(refs[name]["seconds"])) / 1e6)}
                 for name in refs}
    q = np.array(refs["neumann"]["seconds"]) / np.array(refs["mitsuba"]["seconds"])
    ref_speed["neumann / mitsuba paths/s, per chunk"] = {"median": float(np.median(1 / q)),
                                                         "min": float((1 / q).min()), "max": float((1 / q).max())}
    ref_rel = {name: float(np.sqrt(refs[name]["mse_self"]) / luminance(refs[name]["image"]).mean()) for name in refs}
    variant = f"{mitsuba.variant}" + (f" ({os.path.basename(mitsuba.llvm)})" if mitsuba.llvm else "")
    record = {"scene": SCENES[key], "key": key, "resolution": [args.res, args.res],
              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "settings": {"max_bounces": cm.BOUNCES,
                           "neumann": f"--max-bounces 8 --max-depth {args.neumann_max_depth} --rr-depth 5"
                                      + (", image total - rest" if args.neumann_max_depth > cm.BOUNCES else ""),
                           "mitsuba": "path max_depth 9 rr_depth 5, box filter, independent sampler",
                           "threads": args.threads, "ladder_spp": args.ladder, "seeds": args.seeds,
                           "reference": f"{args.chunks} x {args.ref_spp} spp per renderer",
                           "fit_min_spp": args.fit_min_spp},
              "neumann_binary": binary, "neumann_commit": neumann.commit,
              "mitsuba_version": mi.__version__, "mitsuba_variant": variant,
              "error_measure": "relative RMSE of luminance (0.2126 R + 0.7152 G + 0.0722 B) over pixels, "
                               "sqrt(mean (Y - Yref)^2 - mse_ref) / mean Yref, against the renderer's own reference",
              "time_measure": "neumann: render.json seconds (tracing only; wall_s: the process); Mitsuba: "
                              "mi.render until the numpy copy, kernels compiled beforehand",
              "loadavg": load, "seconds_total": time.perf_counter() - t_start,
              "reference": {"rel_rmse_self": ref_rel, "speed": ref_speed, "difference": diff},
              "renders": rows}
    record["title"] = (f"{SCENES[key]}, {args.res}x{args.res}, <= 8 bounces, rr from 5, {args.threads} threads "
                       f"each; reference {args.chunks}x{args.ref_spp} spp each\nneumann vs Mitsuba {mi.__version__} "
                       f"{variant}, {time.strftime('%Y-%m-%d', time.gmtime())}, load average "
                       f"{load['start'][0]:.1f}-{load['after_ladder'][0]:.1f}")
    out = args.out or os.path.join(ROOT, "results", "mitsuba", "equal_time_rmse-quick" if args.quick else "")
    return finish(record, os.path.join(out, f"equal_time_rmse_{stem}.json"),
                  os.path.join(out if args.quick else args.figure_dir, f"equal_time_rmse_{key}.png"))


def finish(record, jpath, fpath):
    """The rungs, fits and ratios from the record's renders; the JSON, the
    chart and the printed table."""
    rel = record["reference"]["rel_rmse_self"]
    st = record["settings"]
    summary, ratios = rungs_and_fit(record["renders"], rel,
                                    record["reference"]["speed"]["neumann / mitsuba paths/s, per chunk"],
                                    st["ladder_spp"], st["fit_min_spp"])
    smallest = {name: min(r["rel_rmse"] for r in summary[name]["rungs"]) for name in summary}
    record["reference"]["smallest_ladder_rmse_over_reference_rmse"] = {n: smallest[n] / rel[n] for n in summary}
    record["rungs"], record["equal_time"] = summary, ratios
    for path in (jpath, fpath):
        os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(jpath, "w") as f:
        json.dump(record, f, indent=1)
    chart(fpath, record["title"], record["renders"], summary, ratios, f"Mitsuba {record['mitsuba_variant']}")
    report(record)
    print(f"wrote {os.path.relpath(jpath, ROOT)}, {os.path.relpath(fpath, ROOT)}", flush=True)
    return record


def report(rec):
    eq = rec["equal_time"]
    print(f"\n{rec['scene']}:\n{'spp':>5} {'t neumann':>10} {'t mitsuba':>10} {'RMSE n':>9} {'RMSE m':>9} "
          f"{'RMSE ratio @ time':>18} {'speed ratio':>12}")
    for rn, rm, p in zip(rec["rungs"]["neumann"]["rungs"], rec["rungs"]["mitsuba"]["rungs"], eq["per_rung"]):
        print(f"{rn['spp']:>5} {rn['median_seconds']:>10.4f} {rm['median_seconds']:>10.4f} {rn['rel_rmse']:>9.4f} "
              f"{rm['rel_rmse']:>9.4f} {p['rmse_ratio_equal_time']:>18.3f} {p['speed_ratio_equal_error']:>12.3f}"
              f"{'  (neumann stratified)' if p['neumann_stratified'] else ''}")
    for key in ("non_square", "square", "all", "references"):
        if key in eq:
            r = eq[key]
            extra = (f" over neumann spp {r['neumann_spp']}, Mitsuba spp {r['mitsuba_spp']}, per rung "
                     f"{r['per_rung_range'][0]:.3f}-{r['per_rung_range'][1]:.3f}") if key != "references" else \
                (f": RMSE ratio at equal spp {r['rmse_ratio_equal_spp']:.3f}, paths/s ratio "
                 f"{r['paths_per_s_ratio']:.3f}")
            print(f"equal time ({key}): RMSE neumann / mitsuba {r['rmse_ratio_equal_time']:.3f}, equal error: "
                  f"neumann {r['speed_ratio_equal_error']:.3f}x as fast{extra}")
    for name in ("neumann", "mitsuba"):
        print(f"fits {name}: " + "; ".join(f"{k}: a {f['a']:.4g}, free slope {f['free_slope']:.3f}"
                                           for k, f in rec["rungs"][name]["fits"].items()))
    ref = rec["reference"]
    print(f"reference RMSE (own halves): neumann {ref['rel_rmse_self']['neumann']:.5f}, mitsuba "
          f"{ref['rel_rmse_self']['mitsuba']:.5f}; the smallest ladder RMSE is "
          f"{ref['smallest_ladder_rmse_over_reference_rmse']['neumann']:.1f}x and "
          f"{ref['smallest_ladder_rmse_over_reference_rmse']['mitsuba']:.1f}x these")
    d = ref["difference"]
    print("reference difference (neumann - mitsuba) / mitsuba, whole image, r g b: "
          + ", ".join(f"{x:+.4%} (z {z:+.2f})" for x, z in zip(d["image"]["relative_difference"], d["image"]["z"])))
    w = d["windows"]
    print(f"per window ({w['grid'][0]}x{w['grid'][1]} x rgb): largest |z| {w['largest_abs_z']:.2f}, mean z^2 "
          f"{w['mean_z2']:.2f}, |z| > 4: {w['over_4']} of {w['count']}, largest |relative difference| "
          f"{w['largest_abs_relative_difference']:.3%}")
    s = ref["speed"]
    print(f"reference chunks: neumann {s['neumann']['median_M_paths_per_s']:.3f}, mitsuba "
          f"{s['mitsuba']['median_M_paths_per_s']:.3f} M paths/s (median); per-chunk ratio "
          f"{s['neumann / mitsuba paths/s, per chunk']['median']:.3f}; load average {rec['loadavg']}")


def main():
    ap = argparse.ArgumentParser(description="equal-time error, neumann vs Mitsuba 3 llvm_ad_rgb "
                                             "(see the module docstring)")
    ap.add_argument("--scene", choices=["cornell", "glossy", "all"], default="all")
    ap.add_argument("--bin", help="the neumann binary [target/release/neumann, as it is]")
    ap.add_argument("--res", type=int, help="image width = height [256; --quick 32]")
    ap.add_argument("--ladder", help="comma-separated spp [1,2,4,8,16,32,64; --quick 1,2,4,8]")
    ap.add_argument("--seeds", type=int, help="seeds per spp [5; --quick 2]")
    ap.add_argument("--ref-spp", type=int, help="spp per reference chunk [64; --quick 16]")
    ap.add_argument("--chunks", type=int, help="reference chunks per renderer [64; --quick 16]")
    ap.add_argument("--fit-min-spp", type=int, help="fit the rungs with at least this spp [8; --quick 1]")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--neumann-max-depth", type=int, default=cm.BOUNCES, choices=[cm.BOUNCES, cm.BOUNCES + 1],
                    help="neumann's --max-depth [8, compare_mitsuba.py --speed's: bounce 8 without the "
                         "BSDF-sampled half of its MIS; 9: that half too, the image bounces 0..8 (total - rest), "
                         "Mitsuba's max_depth 9 exactly]")
    ap.add_argument("--out", help="folder of the JSON [results/mitsuba]")
    ap.add_argument("--figure-dir", default=os.path.join(ROOT, "docs", "figures"))
    ap.add_argument("--quick", action="store_true", help="the Cornell box at 32x32: a smoke check")
    ap.add_argument("--from-json", nargs="+", metavar="JSON",
                    help="no rendering: the rungs, fits, chart and table again from saved records")
    args = ap.parse_args()
    cm.ensure_packages(__file__)
    q = args.quick
    args.res = args.res or (32 if q else 256)
    args.ladder = [int(x) for x in (args.ladder or ("1,2,4,8" if q else "1,2,4,8,16,32,64")).split(",")]
    args.seeds = args.seeds or (2 if q else 5)
    args.ref_spp = args.ref_spp or (16 if q else 64)
    args.chunks = args.chunks or (16 if q else 64)
    args.fit_min_spp = args.fit_min_spp if args.fit_min_spp is not None else (1 if q else 8)
    if args.chunks < 2 or args.seeds < 1 or min(args.ladder) < 1:
        sys.exit("equal_time_rmse: --chunks must be at least 2 (the reference's error comes from its halves), "
                 "--seeds at least 1, every --ladder spp at least 1")
    if args.from_json:
        for path in args.from_json:
            with open(path) as f:
                record = json.load(f)
            record["settings"]["fit_min_spp"] = args.fit_min_spp
            finish(record, path, os.path.join(os.path.dirname(os.path.abspath(path)) if q else args.figure_dir,
                                              f"equal_time_rmse_{record['key']}.png"))
        return 0
    binary = os.path.abspath(args.bin) if args.bin else os.path.join(ROOT, "target", "release", "neumann")
    if not os.access(binary, os.X_OK):
        sys.exit(f"equal_time_rmse: --bin {binary} is not an executable neumann binary "
                 f"(build one: cargo build --release --features faults)")
    keys = ["cornell"] if q and args.scene == "all" else (["cornell", "glossy"] if args.scene == "all"
                                                          else [args.scene])
    for key in keys:
        run_scene(key, args, binary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
