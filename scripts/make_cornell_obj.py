#!/usr/bin/env python3
"""Writes the built-in Cornell box (src/scene/builtin.rs, Mitsuba 3's
cornell_box()) as OBJ files, one per material, triangles only:
scenes/cornell_obj/{white,red,green,light}.obj. scenes/cornell_obj.toml
reads them; tests/mesh.rs checks the result against the built-in.

Every quad (origin, u, v) of the built-in is cut along its diagonal
origin → origin+u+v into two triangles that keep its front side (u × v,
counter-clockwise corners). The boxes are the built-in's 3×4 matrices
applied to the unit cube [-1,1]³ exactly as `box_quads` (src/scene/mod.rs)
applies them, in the same operation order, so every corner is the same
double. Each surface of the built-in is a group (`g floor`, ...).

Standard library only. Usage: python3 scripts/make_cornell_obj.py [OUT_DIR]
"""

import os
import sys

# (name, material, origin, u, v) from builtin.rs `cornell()`.
QUADS = [
    ("floor", "white", (-1.0, -1.0, 1.0), (2.0, 0.0, 0.0), (0.0, 0.0, -2.0)),
    ("ceiling", "white", (-1.0, 1.0, -1.0), (2.0, 0.0, 0.0), (0.0, 0.0, 2.0)),
    ("back", "white", (-1.0, -1.0, -1.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0)),
    ("green_wall", "green", (1.0, -1.0, -1.0), (0.0, 0.0, 2.0), (0.0, 2.0, 0.0)),
    ("red_wall", "red", (-1.0, -1.0, 1.0), (0.0, 0.0, -2.0), (0.0, 2.0, 0.0)),
    ("light", "light", (-0.23, 0.99, -0.18), (0.46, 0.0, 0.0), (0.0, 0.0, 0.38)),
]

# The cube transforms of builtin.rs (rows; last column the translation).
BOXES = [
    (
        "small_box",
        [
            [0.2868914, 0.0, -0.0877115, 0.335],
            [0.0, 0.3, 0.0, -0.7],
            [0.0877115, 0.0, 0.2868914, 0.38],
        ],
    ),
    (
        "large_box",
        [
            [0.2849098, 0.0, 0.0939491, -0.33],
            [0.0, 0.61, 0.0, -0.4],
            [-0.0939491, 0.0, 0.2849098, -0.28],
        ],
    ),
]

# box_quads' faces of the unit cube: (origin, u, v), u × v outward.
CUBE_FACES = [
    ("front", (-1.0, -1.0, 1.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0)),
    ("back", (1.0, -1.0, -1.0), (-2.0, 0.0, 0.0), (0.0, 2.0, 0.0)),
    ("right", (1.0, -1.0, 1.0), (0.0, 0.0, -2.0), (0.0, 2.0, 0.0)),
    ("left", (-1.0, -1.0, -1.0), (0.0, 0.0, 2.0), (0.0, 2.0, 0.0)),
    ("top", (-1.0, 1.0, 1.0), (2.0, 0.0, 0.0), (0.0, 0.0, -2.0)),
    ("bottom", (-1.0, -1.0, -1.0), (2.0, 0.0, 0.0), (0.0, 0.0, 2.0)),
]


def affine(m, p):
    """box_quads' `map`: m·p + t, summed left to right like the Rust."""
    return tuple(m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3] for r in range(3))


def add(a, b):
    return tuple(x + y for x, y in zip(a, b))


def sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def corners(o, u, v):
    """Shape::corners of a quad: origin, origin+u, origin+u+v, origin+v."""
    return [o, add(o, u), add(add(o, u), v), add(o, v)]


def surfaces():
    """(group, material, four corners) for every surface, built-in order."""
    out = [(name, mat, corners(o, u, v)) for name, mat, o, u, v in QUADS]
    for box, m in BOXES:
        zero = affine(m, (0.0, 0.0, 0.0))
        for face, o, u, v in CUBE_FACES:
            # box_quads: origin = map(o), u = map(u) − map(0), v likewise.
            ou, uu, vu = affine(m, o), sub(affine(m, u), zero), sub(affine(m, v), zero)
            out.append((f"{box}_{face}", "white", corners(ou, uu, vu)))
    return out


def write(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    by_material = {}
    for group, mat, c in surfaces():
        by_material.setdefault(mat, []).append((group, c))
    for mat, groups in by_material.items():
        lines = [
            "# The built-in Cornell box's `%s` surfaces as triangles." % mat,
            "# Written by scripts/make_cornell_obj.py; do not edit by hand.",
        ]
        n = 0
        for group, c in groups:
            lines.append(f"g {group}")
            for p in c:
                lines.append("v %r %r %r" % p)
            # Two triangles along the diagonal corner 0 → corner 2, each
            # counter-clockwise like the quad (front u × v).
            lines.append(f"f {n + 1} {n + 2} {n + 3}")
            lines.append(f"f {n + 1} {n + 3} {n + 4}")
            n += 4
        path = os.path.join(out_dir, f"{mat}.obj")
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
        print(f"{path}: {len(groups)} surfaces, {2 * len(groups)} triangles")


if __name__ == "__main__":
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    write(sys.argv[1] if len(sys.argv) > 1 else os.path.join(root, "scenes", "cornell_obj"))
