#!/usr/bin/env python3
"""Render a Mitsuba 3 XML scene (as `neumann export --format mitsuba`
writes it) in the image protocol of docs/contract.md:
OUT/maxbounces_K_seed_S.exr for K = 0..KMAX and S = 1..SEEDS, each an RGB
float32 image rendered with max_depth K + 1 (Mitsuba counts vertices: paths
of at most K scattering events), sampler seed FIRST + S - 1, SPP samples
per pixel.

  python3 scripts/mitsuba_protocol.py SCENE.xml OUT [--kmax 5] [--seeds 8] [--spp 64] [--first-seed 1]
      [--variant llvm_ad_rgb|scalar_rgb]

The variant defaults to llvm_ad_rgb when DRJIT_LIBLLVM_PATH names a libLLVM
(scripts/e12_verify_mitsuba.py sets it after probing one in a child
process), scalar_rgb otherwise (slower, the same images in distribution).
"""
import argparse
import os
import sys
import time


def render_protocol(xml, out, kmax, seeds, spp, variant, first_seed=1):
    import mitsuba as mi
    mi.set_variant(variant)
    os.makedirs(out, exist_ok=True)
    t0 = time.time()
    for s in range(1, seeds + 1):
        seed = first_seed + s - 1
        for k in range(kmax + 1):
            scene = mi.load_file(xml, max_depth=k + 1, seed=seed, spp=spp)
            img = mi.render(scene, seed=seed)
            bmp = mi.Bitmap(img, pixel_format=mi.Bitmap.PixelFormat.RGB)
            path = os.path.join(out, f"maxbounces_{k}_seed_{s}.exr")
            tmp = path + ".tmp.exr"
            bmp.write(tmp)
            os.replace(tmp, path)
    return time.time() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("xml")
    ap.add_argument("out")
    ap.add_argument("--kmax", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--variant", default=None)
    ap.add_argument("--first-seed", type=int, default=1, help="sampler seed of file S=1 (S=2 gets the next, ...)")
    a = ap.parse_args()
    variant = a.variant or ("llvm_ad_rgb" if os.environ.get("DRJIT_LIBLLVM_PATH") else "scalar_rgb")
    secs = render_protocol(a.xml, a.out, a.kmax, a.seeds, a.spp, variant, a.first_seed)
    print(f"{a.xml}: {a.seeds} seeds x K = 0..{a.kmax} at {a.spp} spp ({variant}) in {secs:.1f} s -> {a.out}")


if __name__ == "__main__":
    sys.exit(main())
