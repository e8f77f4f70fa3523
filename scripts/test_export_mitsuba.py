#!/usr/bin/env python3
"""Tests of `neumann export --format mitsuba` (issue 12) with Mitsuba 3.

  .venv-mitsuba/bin/python -m unittest scripts/test_export_mitsuba.py   (or run the file)

Skipped, with a message, when `import mitsuba` fails. They need the neumann
binary (built as compare_mitsuba.neumann_bin builds it, when missing).

- The export loads with `mitsuba.load_file` and is the same scene as
  scripts/mitsuba_scene.py's dictionary (the Python converter the
  comparison script uses): per shape its bounding box, area, BSDF
  parameters and emitter; the sensor's transform and field of view. The
  Rust export is the one converter; this test keeps the script's
  dictionaries checked against it.
- Camera rays: Mitsuba's sensor ray through film position (x, y) equals
  src/camera.rs RayGen::ray (replicated below) to 1e-5.
- Bounce 0: Mitsuba's image at max_depth 1 has the image mean of neumann's
  bounce_0.exr within 4 standard errors (both sides' errors from seeds).
"""
import math
import os
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import mitsuba_scene as ms  # noqa: E402

try:
    import mitsuba as mi
    import numpy as np
    mi.set_variant("scalar_rgb")
except ImportError:
    mi = None
    print("test_export_mitsuba: `mitsuba` is not installed (pip install mitsuba); skipping", file=sys.stderr)

NEUMANN = os.path.join(ROOT, "target", "release", "neumann")


def neumann(*args):
    if not os.path.exists(NEUMANN):
        from compare_mitsuba import neumann_bin
        neumann_bin()  # the test command's build
    return subprocess.run([NEUMANN, *args], check=True, capture_output=True, text=True)


def export(tmp, scene, max_bounces=5, spp=16):
    xml = os.path.join(tmp, "scene.xml")
    neumann("export", scene, "--format", "mitsuba", "--out", xml, "--max-bounces", str(max_bounces),
            "--spp", str(spp))
    return xml


def shapes_of(scene):
    """Per shape: its geometry (to_world of a rectangle, vertex positions of
    a mesh), area, BSDF parameters, emitter radiance; sorted."""
    out = []
    for s in scene.shapes():
        sp = mi.traverse(s)
        geo = [k for k in sp.keys() if k.endswith("to_world") or k.endswith("vertex_positions")]
        geom = np.array(sp[geo[0]].matrix if geo[0].endswith("to_world") else sp[geo[0]]).ravel().tolist()
        params = mi.traverse(s.bsdf())
        bsdf = {k.split(".")[0] + "." + k.split(".")[-1]: np.array(params[k]).ravel().tolist()
                for k in params.keys() if not k.endswith("to_world")}
        em = None
        if s.emitter() is not None:
            ep = mi.traverse(s.emitter())
            em = [np.array(ep[k]).ravel().tolist() for k in ep.keys() if "radiance" in k]
        out.append((tuple(round(c, 5) for c in geom), round(s.surface_area(), 6),
                    sorted(bsdf.items()), em, type(s.bsdf()).__name__))
    return sorted(out, key=lambda r: r[0])


def close(a, b, tol=1e-5):
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(close(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, (int, float)):
        return abs(a - b) <= tol * max(1.0, abs(a), abs(b))
    return a == b


def raygen(cam, x, y):
    """src/camera.rs RayGen::ray: the direction through image position (x, y)."""
    eye, at, up = (np.array(cam[k], dtype=float) for k in ("eye", "look_at", "up"))
    w, h = cam["resolution"]
    fwd = (at - eye) / np.linalg.norm(at - eye)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    up2 = np.cross(right, fwd)
    s = min(w, h)
    t = math.tan(math.radians(cam["fov_deg"]) / 2)
    d = fwd + right * ((2 * x - w) / s * t) + up2 * ((h - 2 * y) / s * t)
    return eye, d / np.linalg.norm(d)


@unittest.skipIf(mi is None, "mitsuba is not installed")
class Export(unittest.TestCase):
    def test_export_is_the_scene_of_mitsuba_scene_py(self):
        for name in ["cornell.toml", "cornell_materials.toml"]:
            path = os.path.join(ROOT, "scenes", name)
            with tempfile.TemporaryDirectory() as tmp:
                rust = mi.load_file(export(tmp, path))
                desc = ms.describe(path)
                py = mi.load_dict(ms.to_dict(desc, mi, tmp, max_depth=6, spp=16))
                a, b = shapes_of(rust), shapes_of(py)
                self.assertEqual(len(a), len(b), name)
                for ra, rb in zip(a, b):
                    self.assertTrue(close(list(ra[0]), list(rb[0])), (name, ra[0], rb[0]))
                    self.assertTrue(close(ra[1], rb[1]), (name, ra[1], rb[1]))
                    self.assertEqual(ra[4], rb[4], name)
                    self.assertEqual([k for k, _ in ra[2]], [k for k, _ in rb[2]], name)
                    self.assertTrue(close([v for _, v in ra[2]], [v for _, v in rb[2]]), (name, ra[2], rb[2]))
                    self.assertTrue(close(ra[3], rb[3]) if ra[3] else rb[3] is None, name)
                sa, sb = mi.traverse(rust.sensors()[0]), mi.traverse(py.sensors()[0])
                self.assertTrue(close(np.array(sa["to_world"].matrix).ravel().tolist(),
                                      np.array(sb["to_world"].matrix).ravel().tolist()))
                self.assertTrue(close(float(np.array(sa["x_fov"]).ravel()[0]), float(np.array(sb["x_fov"]).ravel()[0])))

    def test_camera_rays_match_neumann(self):
        path = os.path.join(ROOT, "scenes", "cornell.toml")
        cam = ms.describe(path)["camera"]
        w, h = cam["resolution"]
        with tempfile.TemporaryDirectory() as tmp:
            sensor = mi.load_file(export(tmp, path)).sensors()[0]
            for x, y in [(0.5, 0.5), (w / 2, h / 2), (w - 0.25, 3.0), (10.0, h - 1.0)]:
                ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(x / w, y / h), mi.Point2f(0.5, 0.5))
                o, d = raygen(cam, x, y)
                # Mitsuba starts the ray on the near plane (near_clip 1e-4 in front of the eye).
                self.assertTrue(close(list(ray.o), o.tolist(), 1e-3), (x, y, ray.o, o))
                self.assertTrue(close(list(ray.d), d.tolist()), (x, y, list(ray.d), d))

    def test_bounce_0_image_mean_matches_neumann(self):
        path = os.path.join(ROOT, "scenes", "cornell.toml")
        seeds, spp = 4, 16
        with tempfile.TemporaryDirectory() as tmp:
            scene = mi.load_file(export(tmp, path, max_bounces=0, spp=spp))
            m = [float(np.array(mi.render(scene, seed=s)).mean()) for s in range(1, seeds + 1)]
            n = []
            for s in range(1, seeds + 1):
                out = os.path.join(tmp, f"n{s}")
                neumann("render", path, "--spp", str(spp), "--max-bounces", "0", "--seed", str(s),
                        "--out", out, "--quiet")
                n.append(float(np.array(mi.Bitmap(os.path.join(out, "bounce_0.exr"))).mean()))
        mm, nm = np.mean(m), np.mean(n)
        se = math.sqrt(np.var(m, ddof=1) / seeds + np.var(n, ddof=1) / seeds)
        # 4 standard errors of the difference (t with ~6 dof: p ≈ 0.007).
        self.assertLessEqual(abs(mm - nm), 4 * se + 1e-6, (mm, nm, se))
        self.assertGreater(mm, 0.0)


if __name__ == "__main__":
    unittest.main()
