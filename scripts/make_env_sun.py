#!/usr/bin/env python3
"""Writes scenes/env_sun.exr: a latitude-longitude sky with a sun disc, for
scenes/env_sun.toml (the environment-light comparison with Mitsuba 3).

Orientation (docs/environment.md E1-E3, which is Mitsuba 3's `envmap` with
its default to_world): a direction d (+y up) sits at
u = atan2(d_x, -d_z) / 2pi wrapped into [0, 1) and v = acos(d_y) / pi;
column i is at u = (i + 1/2) / W, row j (row 0 the first row of the file) at
v = j / (H - 1), so the first row is the north pole and the last the south
pole. From (u, v): theta = pi v, phi = 2 pi u,
d = (sin phi sin theta, cos theta, -cos phi sin theta).

The sky is the model of neumann's `SunSky` (src/trace/environment.rs):
horizon + (zenith - horizon) d_y above the horizon, a constant ground below,
plus the sun radiance times the fraction of each pixel's footprint (its
column's u range and half a row spacing either side in theta, clipped at the
poles) that lies inside the disc, from a 32 x 32 grid uniform in (u, cos
theta), i.e. in solid angle. So a disc of a few pixels keeps its power.

Usage: python3 scripts/make_env_sun.py [--out scenes/env_sun.exr] [--check]
  (needs numpy and openexr: .venv-mitsuba/bin/python, which
  scripts/compare_mitsuba.py creates, has both). --check prints the sun's
  centroid direction and solid angle as the map holds them and exits 1 if
  the map on disk differs from the one this script makes.
"""
import argparse
import math
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

WIDTH, HEIGHT = 256, 128
SUN_ELEVATION_DEG = 40.0          # above the horizon
SUN_PHI_DEG = 60.0                # phi = 2 pi u: 0 looks along -z, 90 along +x
SUN_HALF_ANGLE_DEG = 2.5          # angular radius of the disc (5 degrees across)
SUN_RADIANCE = (1200.0, 1100.0, 950.0)
ZENITH = (0.20, 0.35, 0.80)
HORIZON = (0.80, 0.85, 0.95)
GROUND = (0.30, 0.27, 0.24)
SUPERSAMPLE = 32


def uv_to_dir(u, v):
    theta, phi = np.pi * v, 2.0 * np.pi * u
    return np.stack([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)], axis=-1)


def dir_to_uv(d):
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    u = np.arctan2(d[..., 0], -d[..., 2]) / (2.0 * np.pi)
    return np.mod(u, 1.0), np.arccos(np.clip(d[..., 1], -1.0, 1.0)) / np.pi


def sun_direction():
    el, phi = math.radians(SUN_ELEVATION_DEG), math.radians(SUN_PHI_DEG)
    return np.array([math.sin(phi) * math.cos(el), math.sin(el), -math.cos(phi) * math.cos(el)])


def sky(d):
    zen, hor, gnd = (np.array(c) for c in (ZENITH, HORIZON, GROUND))
    y = d[..., 1:2]
    return np.where(y >= 0.0, hor + (zen - hor) * y, gnd)


def make_map(width=WIDTH, height=HEIGHT):
    """float32 array [height, width, 3], row 0 at +y."""
    j, i = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    u, v = (i + 0.5) / width, j / (height - 1)
    img = sky(uv_to_dir(u, v))
    # Sun coverage of each pixel's footprint, stratified in (u, cos theta).
    sun, cos_a = sun_direction(), math.cos(math.radians(SUN_HALF_ANGLE_DEG))
    dtheta = math.pi / (height - 1)
    theta = np.pi * v
    ta, tb = np.clip(theta - 0.5 * dtheta, 0, np.pi), np.clip(theta + 0.5 * dtheta, 0, np.pi)
    ca, cb = np.cos(ta), np.cos(tb)
    # Only pixels whose footprint can reach the disc are integrated (the
    # farthest footprint point is within half a row plus half a column of
    # its centre), the others are 0 or, well inside, 1.
    angle = np.arccos(np.clip(uv_to_dir(u, v) @ sun, -1.0, 1.0))
    reach = 0.5 * dtheta + math.pi / width
    half = math.radians(SUN_HALF_ANGLE_DEG)
    cover = (angle + reach < half).astype(np.float64)
    k = SUPERSAMPLE
    a = (np.arange(k) + 0.5) / k
    for jj, ii in zip(*np.nonzero((angle <= half + reach) & (angle + reach >= half))):
        uu = (ii + a[:, None] + 0.0 * a[None, :]) / width
        cc = ca[jj, ii] + (cb[jj, ii] - ca[jj, ii]) * a[None, :] + 0.0 * a[:, None]
        dd = uv_to_dir(uu, np.arccos(np.clip(cc, -1.0, 1.0)) / np.pi)
        cover[jj, ii] = np.mean(dd @ sun >= cos_a)
    img = img + cover[..., None] * np.array(SUN_RADIANCE)
    return img.astype(np.float32)


def write_exr(path, img):
    import OpenEXR
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    tmp = path + ".tmp.exr"
    with OpenEXR.File(header, {"RGB": np.ascontiguousarray(img, dtype=np.float32)}) as f:
        f.write(tmp)
    os.replace(tmp, path)


def read_exr(path):
    import OpenEXR
    with OpenEXR.File(path) as f:
        ch = f.channels()
        if "RGB" in ch:
            return np.array(ch["RGB"].pixels, dtype=np.float32)
        return np.stack([np.array(ch[c].pixels, dtype=np.float32) for c in "RGB"], axis=-1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "scenes", "env_sun.exr"))
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    img = make_map()
    if args.check:
        on_disk = read_exr(args.out)
        # The sun's part of each pixel, weighted by the pixel's footprint
        # solid angle (2 pi / W) (cos theta_a - cos theta_b): its centroid
        # direction and total solid angle.
        j, i = np.meshgrid(np.arange(HEIGHT), np.arange(WIDTH), indexing="ij")
        u, v = (i + 0.5) / WIDTH, j / (HEIGHT - 1)
        d = uv_to_dir(u, v)
        cover = (img[..., 0] - sky(d)[..., 0]) / SUN_RADIANCE[0]
        dt = math.pi / (HEIGHT - 1)
        ta, tb = np.clip(np.pi * v - dt / 2, 0, np.pi), np.clip(np.pi * v + dt / 2, 0, np.pi)
        w = cover * (2 * math.pi / WIDTH) * (np.cos(ta) - np.cos(tb))
        c = (w[..., None] * d).sum(axis=(0, 1))
        c /= np.linalg.norm(c)
        omega = 2 * math.pi * (1 - math.cos(math.radians(SUN_HALF_ANGLE_DEG)))
        print(f"sun centroid {np.round(c, 4)}, sun {np.round(sun_direction(), 4)}: "
              f"{math.degrees(math.acos(min(1.0, c @ sun_direction()))):.3f} deg apart; "
              f"elevation {math.degrees(math.asin(c[1])):.2f} deg")
        print(f"sun solid angle in the map {w.sum():.6f} sr, disc {omega:.6f} sr; horizontal irradiance "
              f"from the sun {np.round(omega * math.sin(math.radians(SUN_ELEVATION_DEG)) * np.array(SUN_RADIANCE), 3)}")
        same = on_disk.shape == img.shape and np.array_equal(on_disk, img)
        print(f"{args.out}: {'matches' if same else 'DIFFERS from'} this script's map")
        sys.exit(0 if same else 1)
    write_exr(args.out, img)
    print(f"wrote {args.out}: {WIDTH}x{HEIGHT} f32 RGB, sun at elevation {SUN_ELEVATION_DEG} deg, "
          f"phi {SUN_PHI_DEG} deg, radius {SUN_HALF_ANGLE_DEG} deg")


if __name__ == "__main__":
    main()
