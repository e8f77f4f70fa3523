"""neumann.solve and the operator against `neumann solve` / `neumann operator`.

Equality here is exact (np.array_equal, ==): the bindings call the
library functions the command calls, and the command's JSON writes every
float as the shortest text that reads back to the same bits.
"""

import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse

import neumann

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cornell_1000():
    return neumann.solve("cornell", patches=1000)


def test_solve_cornell_1000_equals_cli_json_bit_for_bit(cornell_1000, cli_json):
    code, d = cli_json("solve", "cornell", "--patches", 1000)
    assert code == 0
    s = cornell_1000
    assert np.array_equal(s.bounces, np.array(d["bounces"]))
    assert np.array_equal(s.total, np.array(d["total"]))
    p = s.patches
    assert np.array_equal(p.areas, [q["area"] for q in d["patches"]])
    assert np.array_equal(p.centroids, [q["centroid"] for q in d["patches"]])
    assert np.array_equal(p.normals, [q["normal"] for q in d["patches"]])
    assert np.array_equal(p.albedo, [q["albedo"] for q in d["patches"]])
    assert np.array_equal(p.emission, [q["emission"] for q in d["patches"]])
    assert p.surfaces == [q["surface"] for q in d["patches"]]
    assert s.spectral_radius == d["spectral_radius"]
    assert s.iterations == d["iterations"] and s.converged == d["converged"]
    assert np.array_equal(s.residual_history, d["residual_history"])
    # The whole JSON body, apart from the wall times and the run record.
    mine = s.to_dict()
    for body in (mine, d):
        body.pop("timings_s")
        body.pop("run", None)
        body["assembly"].pop("seconds")
    assert mine == d


def test_solve_shapes_follow_bounces_and_patches(cornell_1000):
    s = cornell_1000
    n = len(s.patches)
    assert n == 982  # the command's count for --patches 1000 (the JSON above)
    assert s.bounces.shape == (9, n, 3) and s.bounces.dtype == np.float64
    assert s.total.shape == (n, 3) and s.total.dtype == np.float64
    few = neumann.solve("cornell", patches=50, bounces=3)
    assert few.bounces.shape == (4, len(few.patches), 3)
    # Bounce 0 is the emission; the light is the only emitter.
    assert np.array_equal(few.bounces[0], few.patches.emission)


def test_dict_scene_equals_its_toml_file(cli_json):
    path = ROOT / "scenes" / "cornell.toml"
    scene = tomllib.loads(path.read_text())
    s = neumann.solve(scene, patches=300, bounces=4)
    _, d = cli_json("solve", path, "--patches", 300, "--bounces", 4)
    assert np.array_equal(s.bounces, np.array(d["bounces"]))
    assert np.array_equal(s.total, np.array(d["total"]))
    assert s.patches.scene.source == "<dict>"


def test_furnace_bounces_are_powers_of_the_albedo():
    # Closed cube, ρ = 0.5, Le = 1: Lₖ = ρᵏ and L = 1/(1 − ρ) = 2, exact up
    # to the row sums of T (1 within the quadrature's ~1e-3, hence 1e-2 on
    # bounce 5, which compounds five of them, and 1e-4 on the total as in the
    # library's own example).
    s = neumann.solve("furnace", patches=96, bounces=5, set={"albedo": 0.5})
    for k in range(6):
        assert np.allclose(s.bounces[k], 0.5**k, rtol=1e-2, atol=0), k
    assert np.allclose(s.total, 2.0, atol=1e-4)


def test_lu_and_neumann_agree(cornell_1000):
    lu = cornell_1000.operator.solve(solver="lu")
    # Neumann stops at relative residual 1e-10 and cond(I − K) ≈ 1/(1 − ρ(K))
    # ≈ 3, so the two agree to ~3e-10 in norm (measured 1.8e-10).
    diff = np.linalg.norm(lu.total - cornell_1000.total) / np.linalg.norm(lu.total)
    assert diff < 1e-9, diff
    assert lu.solver == "lu"


def test_operator_t_equals_cli_matrix_market(cli, tmp_path):
    op = neumann.build_operator("cornell", patches=200)
    code, _, err = cli("operator", "cornell", "--patches", 200, "--out", tmp_path, "--quiet")
    assert code == 0, err
    lines = (tmp_path / "T.mtx").read_text().splitlines()
    n, _, nnz = map(int, lines[2].split())
    ijv = np.array([l.split() for l in lines[3:]], dtype=float)
    t = op.t()
    assert isinstance(t, scipy.sparse.csr_array)
    assert t.shape == (n, n) == (len(op), len(op)) and t.nnz == nnz
    coo = t.tocoo()
    # Matrix Market lists row-major, 1-based, 17 digits after the point:
    # enough to read back every bit.
    assert np.array_equal(coo.row + 1, ijv[:, 0]) and np.array_equal(coo.col + 1, ijv[:, 1])
    assert np.array_equal(coo.data, ijv[:, 2])
    dense = op.t(dense=True)
    assert dense.shape == (n, n) and np.array_equal(dense, t.toarray())
    # Row sums in another summation order: n roundings of 1e-16 each.
    assert np.allclose(op.row_sums, dense.sum(axis=1), rtol=1e-13, atol=0)


def test_t_is_reciprocal_and_k_is_r_times_t():
    op = neumann.build_operator("cornell", patches=200)
    t = op.t(dense=True)
    a = op.patches.areas
    g = a[:, None] * t
    # Gᵢⱼ = AᵢFᵢⱼ is integrated once per pair, so reciprocity holds to
    # rounding (two divisions: a few ulps).
    assert np.allclose(g, g.T, rtol=1e-13, atol=1e-16)
    s = op.solve(bounces=2)
    # L₁ = ρ ∘ (T Le), DESIGN (3).
    assert np.allclose(s.bounces[1], op.albedo * (t @ op.emission), rtol=1e-12, atol=1e-15)


def test_with_albedo_keeps_t_and_equals_a_rebuilt_scene():
    op = neumann.build_operator("cornell", patches=300)
    scene = op.scene
    red = [i for i, m in enumerate(scene.surface_materials) if m == "red"]
    on_red = np.isin(op.patches.surface_index, red)
    rho = op.albedo.copy()
    rho[on_red] = [0.2, 0.7, 0.2]
    swapped = op.with_albedo(rho).solve()
    rebuilt = neumann.solve(scene.with_material("red", albedo=[0.2, 0.7, 0.2]), patches=300)
    # Same geometry and seed: the same T, so the same bits.
    assert np.array_equal(op.with_albedo(rho).t(dense=True), op.t(dense=True))
    assert np.array_equal(swapped.bounces, rebuilt.bounces)
    assert np.array_equal(swapped.total, rebuilt.total)
    before = op.solve()
    # L₁ = ρ ∘ (T Le) is linear in each patch's own ρ: the red wall's direct
    # light scales by the albedo ratio, every other patch's is unchanged.
    ratio = np.array([0.2, 0.7, 0.2]) / np.array(scene.materials["red"]["albedo"])
    assert np.allclose(swapped.bounces[1][on_red], before.bounces[1][on_red] * ratio, rtol=1e-12)
    assert np.array_equal(swapped.bounces[1][~on_red], before.bounces[1][~on_red])
    # Bounce 2 on the floor responds: more green, less red.
    floor = np.array(op.patches.surfaces) == "floor"
    b2_new, b2_old = swapped.bounces[2][floor].mean(0), before.bounces[2][floor].mean(0)
    assert b2_new[1] > b2_old[1] and b2_new[0] < b2_old[0]


def test_solve_releases_the_gil():
    # While a solve runs in another thread, this thread keeps running Python:
    # with the GIL held it could not count at all until the solve returned.
    done, counted = threading.Event(), [0]

    def work():
        neumann.solve("cornell", patches=600)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    time.sleep(0.05)
    start = counted[0]
    while not done.is_set():
        counted[0] += 1
    t.join()
    assert counted[0] - start > 10_000
