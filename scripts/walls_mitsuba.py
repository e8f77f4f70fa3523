#!/usr/bin/env python3
"""Per-wall area averages of the total radiance: neumann's solve JSON against
Mitsuba 3's irradiance meters (issue 11's check of the hierarchical operator).

Mitsuba's side: scenes/cornell.toml translated by scripts/mitsuba_scene.py,
the camera replaced by an `irradiancemeter` on each of the five walls (floor,
ceiling, back, green_wall, red_wall), `path` integrator with max_depth 65 and
Russian roulette from depth 5. A meter estimates the wall's area-averaged
irradiance E; a diffuse wall's outgoing radiance is rho E / pi. Several seeds
give the mean and its standard error.

The meter finds the direct light only where a cosine-sampled ray happens to
hit the small light, so its estimate is heavy-tailed, and with llvm_ad_rgb
the seeds must be far apart. Measured on 2026-12-16 on the floor and the
light alone (closed form 0.17027 red): 4 consecutive seeds 0..3 at 65,536
samples read 0.1802 +- 0.0020 (+5.8%, the "floor 4% darker" of an earlier
run), at 262,144 0.1740 (+2.2%); seeds spaced by SEED_STRIDE read 0.1727 +-
0.0018 at 65,536 (16 seeds); at 2,097,152 samples 4 consecutive seeds read
0.17025 +- 0.00047 and 4 spaced ones 0.17061 +- 0.00061 (+0.2%). scalar_rgb
read 0.1708 +- 0.0018 at 65,536. Hence the defaults: 2,097,152 samples,
seeds SEED_STRIDE apart.

neumann's side: the area average over each wall's patches of `total` from
one or more `neumann solve --json` files.

Usage:
  .venv-mitsuba/bin/python scripts/walls_mitsuba.py SOLVE.json [SOLVE2.json ...]
      [--spp 2097152] [--seeds 4] [--out walls.json] [--scene scenes/cornell.toml]
Prints, per wall and channel, Mitsuba's mean and standard error and each
JSON's relative difference; exits 0.
"""
import argparse
import json
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import mitsuba_scene  # noqa: E402

WALLS = ["floor", "ceiling", "back", "green_wall", "red_wall"]
# Seeds this far apart: consecutive seeds of llvm_ad_rgb's independent
# sampler gave correlated meter readings (see the docstring).
SEED_STRIDE = 7919


def mitsuba_walls(spp, seeds, scene_path):
    import mitsuba as mi
    import numpy as np
    sys.path.insert(0, os.path.join(ROOT, "scripts"))
    from compare_mitsuba import pick_variant
    variant, _ = pick_variant()
    mi.set_variant(variant)
    desc = mitsuba_scene.describe(scene_path)
    names = [s["name"] for s in desc["shapes"]]
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for wall in WALLS:
            k = names.index(wall)
            rho = desc["materials"][desc["shapes"][k]["material"]]["params"]["reflectance"]
            vals = []
            for k_seed in range(seeds):
                seed = 12345 + SEED_STRIDE * k_seed
                d = mitsuba_scene.to_dict(desc, mi, tmp, max_depth=65, rr_depth=5, spp=spp, seed=seed)
                del d["sensor"]
                d[f"shape_{k}"]["sensor"] = {
                    "type": "irradiancemeter",
                    "film": {"type": "hdrfilm", "width": 1, "height": 1,
                             "rfilter": {"type": "box"}, "pixel_format": "rgb"},
                    "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
                }
                scene = mi.load_dict(d)
                e = np.array(mi.render(scene, spp=spp, seed=seed)).reshape(-1)[:3]
                vals.append([rho[c] * e[c] / np.pi for c in range(3)])
            v = np.array(vals)
            out[wall] = {"mean": v.mean(axis=0).tolist(),
                         "se": (v.std(axis=0, ddof=1) / np.sqrt(len(v))).tolist()}
            print(f"mitsuba {wall}: {out[wall]['mean']} ± {out[wall]['se']}", flush=True)
    return out, variant


def neumann_walls(path):
    j = json.load(open(path))
    acc = {w: [0.0, 0.0, 0.0] for w in WALLS}
    area = {w: 0.0 for w in WALLS}
    for p, t in zip(j["patches"], j["total"]):
        if p["surface"] in acc:
            area[p["surface"]] += p["area"]
            for c in range(3):
                acc[p["surface"]][c] += p["area"] * t[c]
    info = {"patches": len(j["patches"]), "operator": j.get("operator", "dense"),
            "hierarchical": j.get("hierarchical")}
    return {w: [x / area[w] for x in acc[w]] for w in WALLS}, info


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("solve_json", nargs="+")
    ap.add_argument("--spp", type=int, default=2097152)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--out")
    ap.add_argument("--scene", default=os.path.join(ROOT, "scenes", "cornell.toml"),
                    help="the TOML scene the solve JSONs were made from (default scenes/cornell.toml)")
    a = ap.parse_args()
    ref, variant = mitsuba_walls(a.spp, a.seeds, a.scene)
    result = {"mitsuba": ref, "variant": variant, "spp": a.spp, "seeds": a.seeds, "neumann": {}}
    for path in a.solve_json:
        walls, info = neumann_walls(path)
        rel = {w: [(walls[w][c] - ref[w]["mean"][c]) / ref[w]["mean"][c] for c in range(3)] for w in WALLS}
        result["neumann"][path] = {"walls": walls, "relative_difference": rel, **info}
        worst = max(abs(x) for w in WALLS for x in rel[w])
        print(f"{path} ({info['operator']}, {info['patches']} patches): largest |relative difference| {worst:.4f}")
        for w in WALLS:
            print(f"  {w:11s} " + " ".join(f"{walls[w][c]:.5f} ({rel[w][c]:+.4f})" for c in range(3)))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
