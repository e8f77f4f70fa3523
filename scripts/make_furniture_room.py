#!/usr/bin/env python3
"""Writes scenes/furniture_room/room.obj: a closed room with a table, four
chairs, a bookshelf with books, a sofa, a round rug, a floor lamp and a
ceiling light panel — the project's own small OBJ test scene
(scenes/furniture_room.toml; README "Meshes").

Procedural and seeded, so the file is reproducible byte for byte. Boxes
are written as quads, round things as n-gons (the loader fans both into
triangles); every face is counter-clockwise seen from its front, the side
that reflects (walls face into the room, furniture faces out). Faces
resting on the floor, a shelf or the table, or against another part, are
left out (no ray reaches them). Parts that meet touch exactly (a leg and
the table top, two books, a leg and the rug's top), where a gap of a few
mm would make thin, nearly singular slits; and no two faces coincide:
where two parts touch side face against side face (neighbouring books,
the sofa's arms, cushions and back), only the part of each face that the
other leaves uncovered is written. Until 2026-12-16 both faces were
written whole, coincident with opposite fronts (124 such pairs), which is
not harmless here: the books and the sofa's parts are open boxes (no
bottom, no back), so the board and panel triangles they stand on reach
the covered part from inside, and there the operator (which drops a
coplanar face as an occluder) and the tracer's rays (which meet one of
the two coincident faces by rounding) disagree — the discrete
cross-check failed bounce 3 on the book faces (README "Meshes"). No part
passes through another: legs on the rug stand on its top, and no leg or
the sofa crosses its rim (`on_rug`; until 2026-12-16 legs stood 8 mm deep
in it, some across its rim, and the sofa stood on it).

Groups (`g`) name the pieces, `usemtl` names the finishes; the scene file
maps the usemtl names to its materials.

Standard library only. Usage: python3 scripts/make_furniture_room.py [OUT]
"""

import math
import os
import random
import sys

# The room: x in [-W, W], y in [0, H], z in [-D, D] (metres).
W, H, D = 2.0, 2.5, 2.5

# The round rug under the table: centre (x, z), radius, thickness, sides.
# Legs standing on it start on its top (RUG_T up), never inside it; no leg
# may cross its rim (a leg half on the rug would pass through its side) and
# nothing else overlaps it (`on_rug` checks both).
RUG_C, RUG_R, RUG_T, RUG_N = (0.0, 0.2), 0.95, 0.008, 48


def on_rug(corners, margin=0.01):
    """The height a part with these floor corners stands at: RUG_T when it
    lies wholly on the rug (inside its inscribed circle), 0 when wholly off
    it (outside its circumscribed circle), each by `margin`; else an error
    (the part would pass through the rug's rim)."""
    inner = RUG_R * math.cos(math.pi / RUG_N)
    d = [math.hypot(p[0] - RUG_C[0], p[2] - RUG_C[1]) for p in corners]
    if max(d) <= inner - margin:
        return RUG_T
    if min(d) >= RUG_R + margin:
        return 0.0
    raise ValueError(f"a part with floor corners {corners} crosses the rug's rim")


class Obj:
    def __init__(self):
        self.lines = []
        self.nv = 0
        self.faces = 0
        self.triangles = 0
        self.group = None
        self.mtl = None

    def use(self, group, mtl):
        if group != self.group:
            self.lines.append(f"g {group}")
            self.group = group
        if mtl != self.mtl:
            self.lines.append(f"usemtl {mtl}")
            self.mtl = mtl

    def face(self, pts):
        """A convex planar polygon, counter-clockwise seen from its front."""
        for p in pts:
            self.lines.append("v %.6f %.6f %.6f" % p)
        idx = " ".join(str(self.nv + 1 + k) for k in range(len(pts)))
        self.lines.append(f"f {idx}")
        self.nv += len(pts)
        self.faces += 1
        self.triangles += len(pts) - 2


def add(a, b):
    return tuple(x + y for x, y in zip(a, b))


def scale(a, s):
    return tuple(x * s for x in a)


def rot_y(p, c, deg):
    """p rotated by `deg` about the vertical axis through c."""
    t = math.radians(deg)
    x, z = p[0] - c[0], p[2] - c[2]
    return (c[0] + math.cos(t) * x + math.sin(t) * z, p[1], c[2] - math.sin(t) * x + math.cos(t) * z)


def quad(o, u, v):
    """Corners o, o+u, o+u+v, o+v: front u × v."""
    return [o, add(o, u), add(add(o, u), v), add(o, v)]


def axis_rect(obj, normal, lo, hi, turn=None):
    """The axis-aligned rectangle with opposite corners lo and hi (equal in
    the coordinate along `normal`, a ±unit axis), wound so that its front
    is `normal`; optionally turned about the vertical axis."""
    a = [i for i in range(3) if normal[i] == 0]
    c = list(lo)
    pts = []
    for u, v in ((0, 0), (1, 0), (1, 1), (0, 1)):
        c[a[0]] = (lo, hi)[u][a[0]]
        c[a[1]] = (lo, hi)[v][a[1]]
        pts.append(tuple(c))
    e1 = [pts[1][i] - pts[0][i] for i in range(3)]
    e2 = [pts[2][i] - pts[1][i] for i in range(3)]
    cross = (e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0])
    if sum(cross[i] * normal[i] for i in range(3)) < 0:
        pts.reverse()
    if turn:
        pts = [rot_y(p, *turn) for p in pts]
    obj.face(pts)


def box(obj, lo, hi, skip=(), turn=None):
    """An axis-aligned box [lo, hi] with outward faces, optionally turned
    about the vertical axis (`turn` = (centre, degrees)); faces named in
    `skip` (bottom, top, ...) are left out."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
    faces = {
        "front": quad((x0, y0, z1), (dx, 0, 0), (0, dy, 0)),
        "back": quad((x1, y0, z0), (-dx, 0, 0), (0, dy, 0)),
        "right": quad((x1, y0, z1), (0, 0, -dz), (0, dy, 0)),
        "left": quad((x0, y0, z0), (0, 0, dz), (0, dy, 0)),
        "top": quad((x0, y1, z1), (dx, 0, 0), (0, 0, -dz)),
        "bottom": quad((x0, y0, z0), (dx, 0, 0), (0, 0, dz)),
    }
    for name, pts in faces.items():
        if name in skip:
            continue
        if turn:
            pts = [rot_y(p, *turn) for p in pts]
        obj.face(pts)


def cylinder(obj, c, r, y0, y1, n, top=True, bottom=False, r_top=None):
    """A vertical (truncated) cone: side quads, n-gon caps."""
    r_top = r if r_top is None else r_top
    ring = lambda y, rr: [(c[0] + rr * math.cos(2 * math.pi * k / n), y, c[2] - rr * math.sin(2 * math.pi * k / n)) for k in range(n)]
    lo, hi = ring(y0, r), ring(y1, r_top)
    for k in range(n):
        j = (k + 1) % n
        obj.face([lo[k], lo[j], hi[j], hi[k]])
    if top:
        obj.face(hi)
    if bottom:
        obj.face(lo[::-1])


def room(obj):
    obj.use("walls", "wall")
    # Inward faces (front = into the room).
    obj.face(quad((-W, 0, -D), (0, H, 0), (0, 0, 2 * D)))  # left wall, faces +x
    obj.face(quad((W, 0, D), (0, H, 0), (0, 0, -2 * D)))  # right wall, faces -x
    obj.face(quad((W, 0, -D), (0, H, 0), (-2 * W, 0, 0)))  # back wall, faces +z
    obj.face(quad((-W, 0, D), (0, H, 0), (2 * W, 0, 0)))  # front wall, faces -z
    obj.use("ceiling", "wall")
    obj.face(quad((-W, H, -D), (2 * W, 0, 0), (0, 0, 2 * D)))  # faces -y
    obj.use("floor", "floor")
    obj.face(quad((-W, 0, D), (2 * W, 0, 0), (0, 0, -2 * D)))  # faces +y
    # The light panel, 1 cm below the ceiling, facing down.
    obj.use("light_panel", "lamp")
    obj.face(quad((-0.5, H - 0.01, -0.6), (1.0, 0, 0), (0, 0, 0.8)))
    obj.use("light_frame", "metal")
    box(obj, (-0.53, H - 0.008, -0.63), (0.53, H, 0.23), skip=("top",))


def table(obj, cx, cz):
    obj.use("table", "wood")
    top_y, thick, hw, hd, leg = 0.74, 0.04, 0.7, 0.45, 0.05
    box(obj, (cx - hw, top_y - thick, cz - hd), (cx + hw, top_y, cz + hd))
    for sx in (-1, 1):
        for sz in (-1, 1):
            x = cx + sx * (hw - 0.08)
            z = cz + sz * (hd - 0.08)
            foot = [(x + a * leg / 2, 0, z + b * leg / 2) for a in (-1, 1) for b in (-1, 1)]
            y0 = on_rug(foot)
            box(obj, (x - leg / 2, y0, z - leg / 2), (x + leg / 2, top_y - thick, z + leg / 2), skip=("bottom", "top"))
    # A bowl (cone) standing on the table.
    obj.use("bowl", "fabric_blue")
    cylinder(obj, (cx + 0.25, 0, cz - 0.05), 0.07, top_y, top_y + 0.09, 24, top=True, r_top=0.13)


def chair(obj, name, c, deg):
    obj.use(name, "fabric_red")
    seat_y, hs, leg = 0.45, 0.21, 0.04
    turn = (c, deg)
    box(obj, (c[0] - hs, seat_y - 0.05, c[2] - hs), (c[0] + hs, seat_y, c[2] + hs), turn=turn)
    obj.use(name, "wood")
    for sx in (-1, 1):
        for sz in (-1, 1):
            x, z = c[0] + sx * (hs - 0.04), c[2] + sz * (hs - 0.04)
            foot = [rot_y((x + a * leg / 2, 0, z + b * leg / 2), *turn) for a in (-1, 1) for b in (-1, 1)]
            y0 = on_rug(foot)
            box(obj, (x - leg / 2, y0, z - leg / 2), (x + leg / 2, seat_y - 0.05, z + leg / 2), skip=("bottom", "top"), turn=turn)
    # The back: two posts and four slats, on the chair's -z side.
    z0 = c[2] - hs
    for sx in (-1, 1):
        x = c[0] + sx * (hs - 0.02)
        box(obj, (x - 0.02, seat_y, z0), (x + 0.02, seat_y + 0.45, z0 + 0.04), skip=("bottom",), turn=turn)
    for k in range(4):
        y = seat_y + 0.08 + 0.09 * k
        box(obj, (c[0] - hs + 0.04, y, z0 + 0.01), (c[0] + hs - 0.04, y + 0.04, z0 + 0.03), skip=("left", "right"), turn=turn)


def shelf(obj, rng):
    # Against the back wall (z = -D), 5 cm off it.
    x0, x1, z0, z1, top = -1.9, -0.7, -D + 0.05, -D + 0.40, 1.9
    obj.use("shelf", "wood")
    for x in (x0, x1 - 0.03):
        box(obj, (x, 0, z0), (x + 0.03, top, z1), skip=("bottom",))
    box(obj, (x0 + 0.03, 0.0, z0 - 0.008), (x1 - 0.03, top, z0), skip=("bottom", "left", "right"))  # back panel
    boards = [0.05, 0.45, 0.85, 1.25, 1.65]
    for y in boards:
        box(obj, (x0 + 0.03, y, z0), (x1 - 0.03, y + 0.025, z1), skip=("left", "right", "back"))
    # Books on the four lower boards, pushed against the back panel (their
    # backs, resting on it, are left out: kept, they saw the floor through
    # the 8 mm panel's open bottom), their fronts ragged. Backs left 1–10 cm
    # off the panel made narrow slots between deeper neighbours whose huge,
    # near panel and board T could only sample (rows of T up to 1.43 at 64
    # segments, 1.09 at 1024).
    colours = ["fabric_red", "fabric_blue", "paper", "fabric_green"]
    for b, y in enumerate(boards[:4]):
        y0, x, row = y + 0.025, x0 + 0.04, []
        while True:
            w = rng.uniform(0.025, 0.05)
            h = rng.uniform(0.2, 0.33)
            d = rng.uniform(0.2, 0.3)
            if x + w > x1 - 0.05:
                break
            row.append((x, w, h, d))
            x += w
        # Neighbours touch side face against side face. Only the part of a
        # side face that its neighbour leaves uncovered is written: the
        # covered part would be coincident with the neighbour's, fronts
        # opposite, inside the books' open bodies (no bottom, no back),
        # which the board and panel triangles under and behind them reach.
        for k, (x, w, h, d) in enumerate(row):
            obj.use(f"books_{b + 1}", colours[(b + k) % 4])
            box(obj, (x, y0, z0), (x + w, y0 + h, z0 + d), skip=("bottom", "back", "left", "right"))
            for side, xs, n in (("left", x, k - 1), ("right", x + w, k + 1)):
                sign = -1 if side == "left" else 1
                cover = (row[n][2], row[n][3]) if 0 <= n < len(row) else (0.0, 0.0)
                exposed_side(obj, (sign, 0, 0), xs, y0, z0, (h, d), cover)


def exposed_side(obj, normal, xs, y0, z0, size, cover):
    """The part of the side face x = xs, y in [y0, y0 + h], z in [z0, z0 + d]
    (facing `normal`) that a neighbour anchored at the same corner (y0, z0),
    of height and depth `cover`, leaves uncovered: at most two rectangles,
    the strip above the neighbour and the strip in front of it."""
    (h, d), (hc, dc) = size, cover
    if hc <= 0.0:
        axis_rect(obj, normal, (xs, y0, z0), (xs, y0 + h, z0 + d))
        return
    if h > hc:
        axis_rect(obj, normal, (xs, y0 + hc, z0), (xs, y0 + h, z0 + d))
    if d > dc:
        axis_rect(obj, normal, (xs, y0, z0 + dc), (xs, y0 + min(h, hc), z0 + d))


def sofa(obj):
    # Along the right wall, facing -x. Its parts touch face against face;
    # as with the books, only the uncovered part of a touching face is
    # written (the back's front, the arms' inner faces), and faces that
    # another part covers entirely are left out.
    x0, x1, z0, z1 = 1.05, 1.9, -1.2, 1.2
    xb, seat, cushion, arm = x1 - 0.22, 0.42, 0.52, 0.62
    obj.use("sofa", "fabric_green")
    assert on_rug([(x, 0, z) for x in (x0, x1) for z in (z0, z1)]) == 0.0
    box(obj, (x0, 0.0, z0), (x1, seat, z1), skip=("bottom",))  # base
    box(obj, (xb, seat, z0), (x1, 0.85, z1), skip=("bottom", "left"))  # back
    axis_rect(obj, (-1, 0, 0), (xb, arm, z0), (xb, 0.85, z1))
    axis_rect(obj, (-1, 0, 0), (xb, cushion, z0 + 0.2), (xb, arm, z1 - 0.2))
    for z, inner, sign in ((z0, "front", 1), (z1 - 0.2, "back", -1)):
        box(obj, (x0, seat, z), (xb, arm, z + 0.2), skip=("bottom", "right", inner))  # arms
        zi = z + 0.2 if sign > 0 else z
        axis_rect(obj, (0, 0, sign), (x0, cushion, zi), (xb, arm, zi))
        axis_rect(obj, (0, 0, sign), (x0, seat, zi), (x0 + 0.02, cushion, zi))
    width = (z1 - z0 - 0.4) / 3
    for k in range(3):
        za = z0 + 0.2 + k * width
        box(obj, (x0 + 0.02, seat, za), (xb, cushion, za + width), skip=("bottom", "right", "back", "front"))  # cushions


def rug(obj):
    obj.use("rug", "fabric_blue")
    cylinder(obj, (RUG_C[0], 0, RUG_C[1]), RUG_R, 0.0, RUG_T, RUG_N, top=True)


def lamp(obj):
    c = (-1.5, 0, 1.6)
    assert on_rug([(c[0] + a * 0.16, 0, c[2] + b * 0.16) for a in (-1, 1) for b in (-1, 1)]) == 0.0
    obj.use("floor_lamp", "metal")
    cylinder(obj, c, 0.16, 0.0, 0.03, 24, top=True)  # foot
    cylinder(obj, c, 0.015, 0.03, 1.45, 12, top=False)  # pole
    obj.use("floor_lamp", "paper")
    cylinder(obj, c, 0.22, 1.45, 1.75, 24, top=True, r_top=0.13)  # shade


def build(seed=14):
    rng = random.Random(seed)
    obj = Obj()
    room(obj)
    table(obj, 0.0, 0.2)
    for k, (c, deg) in enumerate(
        [((-0.45, 0, -0.45), 0.0), ((0.45, 0, -0.45), 6.0), ((-0.45, 0, 0.85), 180.0), ((0.45, 0, 0.85), 172.0)]
    ):
        chair(obj, f"chair_{k + 1}", c, deg)
    shelf(obj, rng)
    sofa(obj)
    rug(obj)
    lamp(obj)
    return obj


def write(path):
    obj = build()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    head = [
        "# A furnished room for neumann's mesh support (README \"Meshes\").",
        "# Written by scripts/make_furniture_room.py (seed 14); do not edit by hand.",
        f"# {obj.faces} faces, {obj.triangles} triangles once fanned.",
    ]
    with open(path, "w") as f:
        f.write("\n".join(head + obj.lines) + "\n")
    print(f"{path}: {obj.faces} faces, {obj.triangles} triangles")


if __name__ == "__main__":
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    write(sys.argv[1] if len(sys.argv) > 1 else os.path.join(root, "scenes", "furniture_room", "room.obj"))
