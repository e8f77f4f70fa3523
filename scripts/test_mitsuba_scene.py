#!/usr/bin/env python3
"""Tests of scripts/mitsuba_scene.py (the TOML -> Mitsuba 3 translation) and
of scripts/make_env_sun.py.

  python3 -m unittest scripts/test_mitsuba_scene.py        (or run the file)

The geometry tests need only the standard library; the ones that load the
translation into Mitsuba 3 are skipped when `import mitsuba` fails (use
.venv-mitsuba/bin/python, which scripts/compare_mitsuba.py creates).
"""
import math
import os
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


def apply(m, p, w=1.0):
    return [sum(m[i][j] * p[j] for j in range(3)) + m[i][3] * w for i in range(3)]


def close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b))


# src/scene/builtin.rs cornell(): the box matrices of Mitsuba's cornell_box().
SMALL = [[0.2868914, 0.0, -0.0877115, 0.335], [0.0, 0.3, 0.0, -0.7], [0.0877115, 0.0, 0.2868914, 0.38]]
LARGE = [[0.2849098, 0.0, 0.0939491, -0.33], [0.0, 0.61, 0.0, -0.4], [-0.0939491, 0.0, 0.2849098, -0.28]]


class Geometry(unittest.TestCase):
    def test_rectangle_matrix_maps_the_corners_and_keeps_the_front(self):
        o, u, v = [0.3, -1.0, 2.0], [2.0, 0.5, 0.0], [0.2, 0.0, -1.5]     # a sheared quad
        m = ms.rectangle_matrix(o, u, v)
        for (s, t), want in {(-1, -1): o, (1, -1): ms.add(o, u), (-1, 1): ms.add(o, v),
                             (1, 1): ms.add(ms.add(o, u), v)}.items():
            self.assertTrue(close(apply(m, [s, t, 0]), want), (s, t))
        n = ms.normalize(ms.cross(u, v))
        self.assertTrue(close([m[i][2] for i in range(3)], n))
        # det > 0, so the inverse transpose maps +z to +n (the front side).
        a = [[m[i][j] for j in range(3)] for i in range(3)]
        det = ms.dot(ms.cross([r[0] for r in a], [r[1] for r in a]), [r[2] for r in a])
        self.assertGreater(det, 0.0)

    def test_box_quads_face_outward_as_in_src_scene(self):
        quads = ms.box_quads(ms.box_matrix([1.0, 2.0, 3.0], [2.0, 4.0, 6.0], 30.0))
        area = 0.0
        for o, u, v in quads:
            c = ms.add(o, ms.scale(ms.add(u, v), 0.5))
            self.assertGreater(ms.dot(ms.cross(u, v), ms.sub(c, [1.0, 2.0, 3.0])), 0.0)
            area += math.sqrt(ms.dot(ms.cross(u, v), ms.cross(u, v)))
        self.assertAlmostEqual(area, 88.0, places=9)   # the Rust test's number

    def test_cornell_toml_is_the_builtin(self):
        d = ms.describe(os.path.join(ROOT, "scenes", "cornell.toml"))
        shapes = {s["name"]: s for s in d["shapes"]}
        self.assertEqual(len(d["shapes"]), 18)
        light = shapes["light"]
        self.assertEqual((light["origin"], light["u"], light["v"]),
                         ([-0.23, 0.99, -0.18], [0.46, 0.0, 0.0], [0.0, 0.0, 0.38]))
        self.assertTrue(close(ms.normalize(ms.cross(light["u"], light["v"])), [0, -1, 0]))
        for name, m in (("small_box", SMALL), ("large_box", LARGE)):
            for face, (o, u, v) in zip(ms.BOX_FACE_NAMES, ms.box_quads(m)):
                s = shapes[f"{name}_{face}"]
                self.assertTrue(close(s["origin"], o, 2e-6) and close(s["u"], u, 2e-6) and close(s["v"], v, 2e-6),
                                f"{name}_{face}")
        self.assertEqual(d["materials"]["light"]["emission"], [18.387, 13.9873, 6.75357])
        self.assertEqual(d["camera"]["fov_deg"], 39.3077)

    def test_materials_pass_mitsubas_parameters(self):
        d = ms.describe(os.path.join(ROOT, "scenes", "cornell_materials.toml"))
        m = d["materials"]
        self.assertEqual(m["gold"]["bsdf"], "roughconductor")
        self.assertEqual(m["gold"]["params"]["distribution"], "ggx")
        self.assertEqual(m["glass"]["params"], {"int_ior": 1.5, "ext_ior": 1.0})
        self.assertEqual(m["plastic_floor"]["params"]["diffuse_reflectance"], [0.885809, 0.698859, 0.666422])
        self.assertEqual(m["white"]["params"], {"reflectance": [0.885809, 0.698859, 0.666422]})
        self.assertEqual(ms._param(None, [1, 2, 3]), {"type": "rgb", "value": [1.0, 2.0, 3.0]})
        self.assertEqual(ms._param(None, "ggx"), "ggx")

    def test_environment_map_path_is_relative_to_the_scene(self):
        d = ms.describe(os.path.join(ROOT, "scenes", "env_sun.toml"))
        self.assertEqual(d["environment"]["map"], os.path.join(ROOT, "scenes", "env_sun.exr"))
        self.assertEqual(d["environment"]["scale"], 0.4)
        self.assertEqual(ms.referenced_files(d), [d["environment"]["map"]])

    def test_look_at_is_right_handed_like_neumanns_camera(self):
        m = ms.look_at_matrix([0.0, 0.0, 3.9], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        left, up, fwd = ([m[i][j] for i in range(3)] for j in range(3))
        self.assertTrue(close(fwd, [0, 0, -1]) and close(up, [0, 1, 0]))
        # src/camera.rs: right = forward x up; Mitsuba's film x runs along -left.
        self.assertTrue(close(ms.scale(left, -1.0), ms.cross(fwd, up)))


@unittest.skipIf(mi is None, "mitsuba is not installed (use .venv-mitsuba/bin/python)")
class InMitsuba(unittest.TestCase):
    def load(self, name, **kw):
        d = ms.describe(os.path.join(ROOT, "scenes", name), resolution=kw.pop("resolution", None))
        with tempfile.TemporaryDirectory() as tmp:
            return mi.load_dict(ms.to_dict(d, mi, tmp, **kw)), d

    def test_look_at_matches_mitsubas(self):
        ours = ms.look_at_matrix([0.5, 1.6, 5.0], [0.0, 0.5, 0.0], [0.0, 1.0, 0.0])
        theirs = mi.ScalarTransform4f().look_at(origin=[0.5, 1.6, 5.0], target=[0.0, 0.5, 0.0], up=[0.0, 1.0, 0.0])
        self.assertTrue(np.allclose(np.array(theirs.matrix), np.array(ours), atol=1e-6))

    def test_rectangles_face_front_and_cover_the_quad(self):
        scene, d = self.load("cornell.toml", max_depth=2)
        by_name = {s["name"]: s for s in d["shapes"]}
        total = sum(s.surface_area() for s in scene.shapes())   # shapes of one BSDF are merged
        want = sum(math.sqrt(ms.dot(ms.cross(s["u"], s["v"]), ms.cross(s["u"], s["v"]))) for s in d["shapes"])
        self.assertAlmostEqual(total, want, places=4)
        for name in ("floor", "light", "green_wall", "small_box_top", "large_box_left"):
            s = by_name[name]
            n = ms.normalize(ms.cross(s["u"], s["v"]))
            # a point 3/4 along u, 1/4 along v (off-centre: checks the mapping, not only the centre)
            p = ms.add(s["origin"], ms.add(ms.scale(s["u"], 0.75), ms.scale(s["v"], 0.25)))
            o = ms.add(p, ms.scale(n, 1e-3))
            si = scene.ray_intersect(mi.Ray3f(o, [-c for c in n]))
            self.assertTrue(si.is_valid(), name)
            self.assertTrue(close(list(si.p), p, 1e-4), (name, list(si.p), p))
            self.assertGreater(ms.dot(list(si.n), n), 0.999, name)

    def test_back_side_is_black_for_diffuse(self):
        # The light seen from above (its back) emits nothing and reflects nothing.
        d = ms.describe(os.path.join(ROOT, "scenes", "cornell.toml"))
        d["shapes"] = [s for s in d["shapes"] if s["name"] == "light"]
        d["camera"].update(eye=[0.0, 3.0, 0.01], look_at=[0.0, 0.0, 0.01], up=[0.0, 0.0, -1.0],
                           resolution=[8, 8], fov_deg=5.0)
        with tempfile.TemporaryDirectory() as tmp:
            scene = mi.load_dict(ms.to_dict(d, mi, tmp, max_depth=3, spp=4))
        self.assertEqual(float(np.array(mi.render(scene)).max()), 0.0)
        d["camera"].update(eye=[0.0, -3.0, 0.01], up=[0.0, 0.0, 1.0])
        with tempfile.TemporaryDirectory() as tmp:
            scene = mi.load_dict(ms.to_dict(d, mi, tmp, max_depth=3, spp=4))
        self.assertAlmostEqual(float(np.array(mi.render(scene))[..., 0].mean()), 18.387, places=3)

    def test_triangles_become_meshes_facing_by_the_right_hand_rule(self):
        d = ms.describe(os.path.join(ROOT, "scenes", "cornell.toml"))
        d["shapes"] = [{"kind": "triangle", "name": "t", "material": "light",
                        "vertices": [[-1.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, -1.0]]}]  # front +y
        d["camera"].update(eye=[0.0, 3.0, 0.01], look_at=[0.0, 0.0, 0.01], up=[0.0, 0.0, -1.0],
                           resolution=[4, 4], fov_deg=2.0)
        with tempfile.TemporaryDirectory() as tmp:
            scene = mi.load_dict(ms.to_dict(d, mi, tmp, max_depth=1, spp=4))
        self.assertAlmostEqual(float(np.array(mi.render(scene))[..., 0].mean()), 18.387, places=3)
        self.assertAlmostEqual(scene.shapes()[0].surface_area(), 2.0, places=6)

    def test_cornell_toml_renders_like_mitsubas_cornell_box(self):
        scene, _ = self.load("cornell.toml", resolution=[48, 48], max_depth=4, spp=64)
        ref = mi.cornell_box()
        ref["sensor"]["film"].update(width=48, height=48, rfilter={"type": "box"})
        ref["integrator"] = {"type": "path", "max_depth": 4, "rr_depth": 100}
        ref = mi.load_dict(ref)
        means = {}
        for key, s in (("ours", scene), ("theirs", ref)):
            means[key] = np.array([np.array(mi.render(s, seed=seed, spp=64)).mean(axis=(0, 1)) for seed in range(6)])
        # Same geometry (Mitsuba merges shapes of one BSDF into one mesh either
        # way, so the random numbers go to different paths): the image means
        # agree within the Monte Carlo error over 6 seeds.
        a, b = means["ours"], means["theirs"]
        se = np.sqrt(a.var(axis=0, ddof=1) / 6 + b.var(axis=0, ddof=1) / 6)
        z = (a.mean(axis=0) - b.mean(axis=0)) / se
        self.assertLess(float(np.abs(z).max()), 4.0, (a.mean(axis=0), b.mean(axis=0), z))
        ours = np.array(mi.render(scene, seed=0, spp=64))
        self.assertGreater(ours[:, :12, 0].mean(), 2 * ours[:, -12:, 0].mean())   # red wall on the left
        self.assertGreater(ours[:, -12:, 1].mean(), 2 * ours[:, :12, 1].mean())   # green on the right

    def test_materials_load_as_mitsuba_plugins(self):
        scene, _ = self.load("cornell_materials.toml", max_depth=3)
        kinds = {s.bsdf().class_name() for s in scene.shapes()}
        self.assertTrue({"SmoothConductor", "RoughConductor", "SmoothPlastic", "SmoothDielectric",
                         "SmoothDiffuse"} <= kinds, kinds)

    def test_point_light_and_constant_sky(self):
        text = """
[materials.grey]
albedo = [0.5, 0.25, 0.125]
[[quad]]
material = "grey"
origin = [-1.0, 0.0, 1.0]
u = [2.0, 0.0, 0.0]
v = [0.0, 0.0, -2.0]
[[point_light]]
position = [0.0, 2.0, 0.0]
intensity = [4.0, 4.0, 4.0]
[environment]
radiance = [0.2, 0.3, 0.5]
[camera]
eye = [0.0, 1.0, 0.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 0.0, -1.0]
fov_deg = 0.5
resolution = [4, 4]
"""
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "s.toml")
            with open(path, "w") as f:
                f.write(text)
            d = ms.describe(path)
            # Bounce 1 straight below the light: rho / pi * I / h^2 from the
            # point light plus rho * E_sky / pi from the upper hemisphere of
            # sky (the plate does not shadow itself): E_sky = pi L.
            scene = mi.load_dict(ms.to_dict(d, mi, tmp, max_depth=2, spp=256))
            img = np.array(mi.render(scene, seed=1))
            rho = np.array([0.5, 0.25, 0.125])
            want = rho / np.pi * 4.0 / 4.0 + rho * np.array([0.2, 0.3, 0.5])
            self.assertTrue(np.allclose(img.mean(axis=(0, 1)), want, rtol=0.03), (img.mean(axis=(0, 1)), want))
            # Looking up: the sky itself (bounce 0).
            d["camera"].update(look_at=[0.0, 2.0, 0.0], up=[0.0, 0.0, 1.0])
            scene = mi.load_dict(ms.to_dict(d, mi, tmp, max_depth=1, spp=4))
            self.assertTrue(np.allclose(np.array(mi.render(scene)).mean(axis=(0, 1)), [0.2, 0.3, 0.5], rtol=1e-5))

    def test_envmap_reads_the_sun_where_make_env_sun_put_it(self):
        import make_env_sun as env
        scene, _ = self.load("env_sun.toml", max_depth=1)
        emitter = scene.environment()
        self.assertIsNotNone(emitter)

        def radiance(d):
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*[-c for c in d])       # eval() looks along -wi
            return np.array(emitter.eval(si))
        sun = env.sun_direction()
        self.assertTrue(np.allclose(radiance(sun), 0.4 * (np.array(env.SUN_RADIANCE) + env.sky(sun)), rtol=1e-3))
        up = np.array([0.0, 1.0, 0.0])
        self.assertTrue(np.allclose(radiance(up), 0.4 * np.array(env.ZENITH), rtol=1e-3))
        away = np.array([-sun[0], sun[1], -sun[2]])     # same elevation, opposite azimuth: no sun
        self.assertTrue(np.allclose(radiance(away), 0.4 * env.sky(away), rtol=1e-2))
        self.assertTrue(np.allclose(radiance([0.0, -1.0, 0.3]), 0.4 * np.array(env.GROUND), rtol=1e-3))


class EnvMap(unittest.TestCase):
    def test_uv_round_trip_and_axes(self):
        import make_env_sun as env
        d = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.3, 0.8, -0.5]])
        u, v = env.dir_to_uv(d)
        self.assertTrue(np.allclose(u[:3], [0.0, 0.25, 0.5]) and np.allclose(v[:3], 0.5))
        back = env.uv_to_dir(u, v)
        self.assertTrue(np.allclose(back, d / np.linalg.norm(d, axis=1, keepdims=True)))

    def test_committed_map_is_what_the_script_makes(self):
        import make_env_sun as env
        self.assertTrue(np.array_equal(env.read_exr(os.path.join(ROOT, "scenes", "env_sun.exr")), env.make_map()))


if mi is None:
    del EnvMap   # needs numpy and OpenEXR, which come with the Mitsuba venv

if __name__ == "__main__":
    unittest.main()
