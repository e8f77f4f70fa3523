"""Renders, the patch probe and the cross-check against the commands."""

import numpy as np
import pytest

import neumann


def test_render_shapes_and_the_commands_numbers(cli_json, tmp_path):
    r = neumann.render("cornell", spp=1, max_bounces=3, patches=100)
    h, w = 256, 256  # the Cornell box camera's resolution
    assert r["bounces"].shape == (4, h, w, 3) and r["bounces"].dtype == np.float32
    for key in ("rest", "total", "stderr_total"):
        assert r[key].shape == (h, w, 3) and r[key].dtype == np.float32, key
    _, d = cli_json("render", "cornell", "--spp", 1, "--max-bounces", 3, "--patches", 100,
                    "--out", tmp_path)
    # mean_total is the same f64 sum over the same f32 pixels in the same order.
    assert r["mean_total"] == d["mean_total"]
    assert r["paths"] == d["paths"] and r["rays"] == d["rays"]
    # The bins add up to the total (float32: each pixel a sum of 5 bins).
    parts = r["bounces"].sum(axis=0) + r["rest"]
    assert np.allclose(parts, r["total"], rtol=1e-5, atol=1e-6)
    # Bounce 0 is the light seen directly: only on the pixels that see it.
    lit = r["bounces"][0].max(axis=2) > 0
    assert 0 < lit.mean() < 0.1


def test_probe_in_discrete_mode_agrees_with_the_operator():
    # DESIGN (6): in discrete mode E[probe bounce k on patch i] = (Kᵏ Le)ᵢ.
    p = neumann.probe("corner", samples=4000, max_bounces=3, mode="discrete", patches=8,
                      set={"emission": 1.0})
    s = neumann.solve("corner", patches=8, bounces=3, set={"emission": 1.0})
    assert p["mean"].shape == p["stderr"].shape == (4, 8, 3)
    assert p["rest_mean"].shape == (8, 3) and p["nonzero"].shape == (5, 8)
    tested = p["stderr"] > 0
    z = np.abs(p["mean"] - s.bounces)[tested] / p["stderr"][tested]
    # Fixed seed, so deterministic; 6σ over ≤ 96 comparisons has a false-alarm
    # probability below 1e-7 for a correct tracer.
    assert tested.sum() > 24 and z.max() < 6, z.max()
    # Bounce 0 is exact: every path starts on its own patch's emission.
    assert np.allclose(p["mean"][0], s.bounces[0], rtol=1e-12)


def test_crosscheck_equals_the_commands_json(cli_json):
    args = dict(samples=2000, bounces=3, patches=20, seed=3)
    mine = neumann.crosscheck("cornell", **args)
    code, d = cli_json("crosscheck", "cornell", "--samples", 2000, "--bounces", 3,
                       "--patches", 20, "--seed", 3)
    assert mine.pop("exit_code") == code
    d.pop("run")
    assert mine == d
    assert mine["mode"] == "discrete" and isinstance(mine["pass"], bool)
    assert len(mine["patches"]) == len(neumann.discretise("cornell", patches=20))


def test_crosscheck_settings_are_checked_as_by_the_command(cli_error):
    with pytest.raises(neumann.ConfigError) as e:
        neumann.crosscheck("cornell", samples=1)
    assert str(e.value) == cli_error("crosscheck", "cornell", "--samples", "1")
    with pytest.raises(neumann.ConfigError) as e:
        neumann.crosscheck("cornell", mode="continuous", levels=9)
    assert str(e.value) == cli_error(
        "crosscheck", "cornell", "--mode", "continuous", "--levels", "9"
    )
