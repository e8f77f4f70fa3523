#!/usr/bin/env python3
"""A neumann TOML scene (docs/contract.md "Scene files", shared CONTRACT.md
"Materials and lights (beyond diffuse)") as a Mitsuba 3 scene dictionary.

Our own translation, read with Python's tomllib; nothing here calls neumann.
The one converter is `neumann export --format mitsuba` (src/export/, the
same mapping); scripts/test_export_mitsuba.py loads both into Mitsuba and
checks they are the same scene, shape by shape and parameter by parameter,
so the two cannot drift apart.

  quad          -> `rectangle` whose to_world maps Mitsuba's [-1, 1]^2 (z = 0,
                   normal +z) onto origin + s u + t v, s, t in [0, 1], with the
                   rectangle's +z column normalize(u x v): the front side (the
                   side that reflects and emits) is the same in both renderers.
  triangle      -> a one-triangle `obj` mesh, vertices in file order (Mitsuba's
                   face normal is (b - a) x (c - a), our right-hand rule).
  box           -> the six rectangles of src/scene box_quads(box_matrix(...)).
  material      -> `diffuse` (reflectance = albedo) without `bsdf`; otherwise
                   the named plugin with the file's parameters (3-lists as `rgb`).
  emission      -> an `area` emitter with `radiance` rgb on every shape of it.
  point_light   -> `point` with `position` and `intensity` rgb.
  [environment] -> `constant` (radiance) or `envmap` (map, scale; identity
                   to_world: docs/environment.md is Mitsuba's orientation).
  camera        -> `perspective`, fov_axis "smaller", look_at to_world, an
                   `hdrfilm` (rgb, box filter), an `independent` sampler.

Mitsuba's diffuse, conductors and plastic are one-sided like ours: a ray
that meets the back of a shape sees black and scatters nothing there; the
area emitter radiates from the front only. The dielectric is two-sided.

`describe(path)` gives a plain description (lists, no Mitsuba objects) that
the tests read without Mitsuba; `to_dict(desc, mi, ...)` turns it into the
dictionary for `mitsuba.load_dict`.
"""
import hashlib
import math
import os
import tomllib

# The keys each section may have (neumann's src/scene/file.rs, plus the keys
# of the beyond-diffuse contract that neumann's reader does not know yet).
MATERIAL_KEYS = {"albedo", "emission", "bsdf"}
BSDF_PLUGINS = {"diffuse", "conductor", "roughconductor", "plastic", "roughplastic",
                "dielectric", "roughdielectric", "thindielectric"}


def _vec(x, what):
    if not (isinstance(x, list) and len(x) == 3 and all(isinstance(c, (int, float)) for c in x)):
        raise ValueError(f"{what}: expected [x, y, z], got {x!r}")
    return [float(c) for c in x]


def sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def add(a, b):
    return [a[i] + b[i] for i in range(3)]


def scale(a, s):
    return [c * s for c in a]


def dot(a, b):
    return sum(a[i] * b[i] for i in range(3))


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def normalize(a):
    n = math.sqrt(dot(a, a))
    if n == 0.0:
        raise ValueError("zero-length vector")
    return scale(a, 1.0 / n)


def rectangle_matrix(origin, u, v):
    """4x4 row-major to_world of Mitsuba's rectangle for the quad (origin, u, v).

    Mitsuba's rectangle is [-1, 1]^2 in the local xy-plane with normal +z, and
    its world normal is the inverse transpose of to_world applied to +z. With
    columns (u/2, v/2, n) and n = normalize(u x v), that is
    cof(A) e_z / det A = (u/2 x v/2) / det A, and det A = (u/2 x v/2) . n > 0:
    the normal is +normalize(u x v), our front side. Local (s, t) in [-1, 1]^2
    lands on origin + (s+1)/2 u + (t+1)/2 v, so shears (parallelograms) are
    exact too."""
    n = normalize(cross(u, v))
    c = add(origin, scale(add(u, v), 0.5))
    cols = [scale(u, 0.5), scale(v, 0.5), n, c]
    return [[cols[j][i] for j in range(4)] for i in range(3)] + [[0.0, 0.0, 0.0, 1.0]]


def box_matrix(center, size, rotate_y_deg):
    """src/scene/mod.rs box_matrix: R_y(angle) . diag(size / 2), then center."""
    a = math.radians(rotate_y_deg)
    s, c = math.sin(a), math.cos(a)
    h = scale(size, 0.5)
    return [[c * h[0], 0.0, s * h[2], center[0]],
            [0.0, h[1], 0.0, center[1]],
            [-s * h[0], 0.0, c * h[2], center[2]]]


# src/scene/mod.rs box_quads: per face of [-1, 1]^3 an origin corner and two
# edges with u x v outward; order front (+z), back, right (+x), left, top, bottom.
_CUBE_FACES = [
    ([-1, -1, 1], [2, 0, 0], [0, 2, 0]),
    ([1, -1, -1], [-2, 0, 0], [0, 2, 0]),
    ([1, -1, 1], [0, 0, -2], [0, 2, 0]),
    ([-1, -1, -1], [0, 0, 2], [0, 2, 0]),
    ([-1, 1, 1], [2, 0, 0], [0, 0, -2]),
    ([-1, -1, -1], [2, 0, 0], [0, 0, 2]),
]
BOX_FACE_NAMES = ["front", "back", "right", "left", "top", "bottom"]


def box_quads(m):
    def apply(p):
        return [sum(m[i][j] * p[j] for j in range(3)) + m[i][3] for i in range(3)]

    def lin(p):
        return [sum(m[i][j] * p[j] for j in range(3)) for i in range(3)]
    return [(apply(o), lin(u), lin(v)) for o, u, v in _CUBE_FACES]


def look_at_matrix(eye, target, up):
    """Mitsuba's Transform4f.look_at: columns (left, up', dir, eye) with
    dir = normalize(target - eye), left = normalize(up x dir), up' = dir x left.
    Its perspective camera flips x from film to camera space, so film x grows
    toward -left = dir x up, neumann's `right` (src/camera.rs)."""
    d = normalize(sub(target, eye))
    left = normalize(cross(up, d))
    new_up = cross(d, left)
    cols = [left, new_up, d, eye]
    return [[cols[j][i] for j in range(4)] for i in range(3)] + [[0.0, 0.0, 0.0, 1.0]]


def file_digest(path, extra_files=()):
    """sha256 of the scene file and of the files it refers to (an env map)."""
    h = hashlib.sha256()
    for p in [path, *extra_files]:
        with open(p, "rb") as f:
            h.update(hashlib.sha256(f.read()).digest())
    return h.hexdigest()


def describe(path, resolution=None):
    """The scene file as a plain description: materials, shapes (each with a
    kind, its geometry and a material name), point lights, environment,
    camera. `resolution` = [w, h] overrides the camera's."""
    with open(path, "rb") as f:
        t = tomllib.load(f)
    base = os.path.dirname(os.path.abspath(path))
    materials = {}
    for name, m in (t.get("materials") or {}).items():
        bsdf = m.get("bsdf", "diffuse")
        if bsdf not in BSDF_PLUGINS:
            raise ValueError(f"materials.{name}.bsdf: `{bsdf}` is not one of {sorted(BSDF_PLUGINS)}")
        params = {k: v for k, v in m.items() if k not in MATERIAL_KEYS}
        if bsdf == "diffuse" and "reflectance" not in params:
            params["reflectance"] = _vec(m.get("albedo", [0.5, 0.5, 0.5]), f"materials.{name}.albedo")
        materials[name] = {"bsdf": bsdf, "params": params,
                           "emission": _vec(m.get("emission", [0.0, 0.0, 0.0]), f"materials.{name}.emission")}
    shapes = []

    def material_of(sec, at):
        name = sec.get("material")
        if name not in materials:
            raise ValueError(f"{at}.material: `{name}` is not defined")
        return name
    for k, q in enumerate(t.get("quad", [])):
        at = f"quad[{k}]"
        o, u, v = (_vec(q[key], f"{at}.{key}") for key in ("origin", "u", "v"))
        shapes.append({"kind": "quad", "name": q.get("name", at), "material": material_of(q, at),
                       "origin": o, "u": u, "v": v})
    for k, tri in enumerate(t.get("triangle", [])):
        at = f"triangle[{k}]"
        vs = tri["vertices"]
        if len(vs) != 3:
            raise ValueError(f"{at}.vertices: three points")
        shapes.append({"kind": "triangle", "name": tri.get("name", at), "material": material_of(tri, at),
                       "vertices": [_vec(p, f"{at}.vertices") for p in vs]})
    for k, b in enumerate(t.get("box", [])):
        at = f"box[{k}]"
        m = box_matrix(_vec(b.get("center", [0, 0, 0]), f"{at}.center"),
                       _vec(b.get("size", [1, 1, 1]), f"{at}.size"), float(b.get("rotate_y_deg", 0.0)))
        name = b.get("name", at)
        for face, (o, u, v) in zip(BOX_FACE_NAMES, box_quads(m)):
            shapes.append({"kind": "quad", "name": f"{name}_{face}", "material": material_of(b, at),
                           "origin": o, "u": u, "v": v})
    lights = [{"position": _vec(p["position"], f"point_light[{k}].position"),
               "intensity": _vec(p["intensity"], f"point_light[{k}].intensity")}
              for k, p in enumerate(t.get("point_light", []))]
    env = None
    if "environment" in t:
        e = t["environment"]
        if "map" in e:
            env = {"map": os.path.join(base, e["map"]), "scale": float(e.get("scale", 1.0))}
        else:
            env = {"radiance": _vec(e["radiance"], "environment.radiance")}
    cam = None
    if "camera" in t:
        c = t["camera"]
        cam = {"eye": _vec(c.get("eye", [0.0, 0.0, 3.9]), "camera.eye"),
               "look_at": _vec(c.get("look_at", [0.0, 0.0, 0.0]), "camera.look_at"),
               "up": _vec(c.get("up", [0.0, 1.0, 0.0]), "camera.up"),
               "fov_deg": float(c.get("fov_deg", 39.3077)),
               "resolution": list(c.get("resolution", [256, 256]))}
        if resolution is not None:
            cam["resolution"] = list(resolution)
    return {"source": os.path.abspath(path), "materials": materials, "shapes": shapes,
            "point_lights": lights, "environment": env, "camera": cam}


def referenced_files(desc):
    return [desc["environment"]["map"]] if desc["environment"] and "map" in desc["environment"] else []


def _param(mi, value):
    """A 3-list is an rgb colour; other values (numbers, strings, bools) pass as they are."""
    if isinstance(value, list) and len(value) == 3:
        return {"type": "rgb", "value": [float(c) for c in value]}
    return value


def _obj_file(tmpdir, name, vertices):
    path = os.path.join(tmpdir, f"{name}.obj".replace("/", "_").replace("[", "_").replace("]", "_"))
    with open(path, "w") as f:
        for p in vertices:
            f.write("v {:.9g} {:.9g} {:.9g}\n".format(*p))
        f.write("f 1 2 3\n")
    return path


def to_dict(desc, mi, tmpdir, max_depth, rr_depth=100, spp=16, seed=0, hide_emitters=False):
    """The Mitsuba 3 scene dictionary of a description. Triangles are written
    as .obj files into `tmpdir`, which must exist until `load_dict` returns."""
    if desc["camera"] is None:
        raise ValueError(f"{desc['source']} has no [camera]; add one to render it")
    d = {"type": "scene",
         "integrator": {"type": "path", "max_depth": int(max_depth), "rr_depth": int(rr_depth),
                        "hide_emitters": hide_emitters}}
    for name, m in desc["materials"].items():
        bsdf = {"type": m["bsdf"]}
        bsdf.update({k: _param(mi, v) for k, v in m["params"].items()})
        d[f"mat_{name}"] = bsdf
    T = mi.ScalarTransform4f
    for k, s in enumerate(desc["shapes"]):
        m = desc["materials"][s["material"]]
        if s["kind"] == "quad":
            shape = {"type": "rectangle", "to_world": T(rectangle_matrix(s["origin"], s["u"], s["v"]))}
        else:
            shape = {"type": "obj", "filename": _obj_file(tmpdir, f"tri{k}", s["vertices"]),
                     "face_normals": True}
        shape["bsdf"] = {"type": "ref", "id": f"mat_{s['material']}"}
        if any(c > 0.0 for c in m["emission"]):
            shape["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": m["emission"]}}
        d[f"shape_{k}"] = shape
    for k, l in enumerate(desc["point_lights"]):
        d[f"point_{k}"] = {"type": "point", "position": l["position"],
                           "intensity": {"type": "rgb", "value": l["intensity"]}}
    env = desc["environment"]
    if env is not None:
        if "map" in env:
            d["environment"] = {"type": "envmap", "filename": env["map"], "scale": env["scale"]}
        else:
            d["environment"] = {"type": "constant", "radiance": {"type": "rgb", "value": env["radiance"]}}
    c = desc["camera"]
    w, h = c["resolution"]
    d["sensor"] = {"type": "perspective", "fov_axis": "smaller", "fov": c["fov_deg"],
                   "near_clip": 1e-4, "far_clip": 1e5,
                   "to_world": T(look_at_matrix(c["eye"], c["look_at"], c["up"])),
                   "film": {"type": "hdrfilm", "width": int(w), "height": int(h),
                            "rfilter": {"type": "box"}, "pixel_format": "rgb",
                            "component_format": "float32"},
                   "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(seed)}}
    return d


if __name__ == "__main__":
    import json
    import sys
    print(json.dumps(describe(sys.argv[1]), indent=1))
