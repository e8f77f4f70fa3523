"""Bad input: the exception's type, and its text equal to the command's message."""

import re

import numpy as np
import pytest

import neumann


@pytest.mark.parametrize(
    "kwargs, flags, kind",
    [
        ({"patches": 0}, ["--patches", "0"], neumann.ConfigError),
        ({"patch_size": -1.0}, ["--patch-size=-1"], neumann.ConfigError),
        ({"tol": 0.0}, ["--tol", "0"], neumann.ConfigError),
        ({"max_iterations": 0}, ["--max-iterations", "0"], neumann.ConfigError),
        ({"visibility_rays": 0}, ["--visibility-rays", "0"], neumann.ConfigError),
        ({"exact_occluders": 65}, ["--exact-occluders", "65"], neumann.ConfigError),
    ],
)
def test_bad_settings_raise_the_commands_message(kwargs, flags, kind, cli_error):
    with pytest.raises(kind) as e:
        neumann.solve("cornell", **kwargs)
    assert str(e.value) == cli_error("solve", "cornell", *flags)


def test_too_many_patches_are_refused_with_the_commands_message(cli_error):
    with pytest.raises(neumann.RefusedError) as e:
        neumann.solve("cornell", patches=10**7)
    # The memory available (and so the patches that fit) changes between
    # the two calls on a busy machine: compare with those numbers masked.
    mask = lambda m: re.sub(r"only .* is available; at most \d+ patches fit — use --patches \d+", "…", m)
    assert mask(str(e.value)) == mask(cli_error("solve", "cornell", "--patches", "10000000"))
    assert str(e.value).startswith("refused: 10001153 patches need 745229.9 GiB")


def test_unknown_scene_raises_the_commands_message(cli_error):
    with pytest.raises(neumann.SceneError) as e:
        neumann.solve("no_such_scene.toml")
    assert str(e.value) == cli_error("solve", "no_such_scene.toml")
    assert "not a built-in scene: cornell, furnace, plates, corner" in str(e.value)


def test_bad_builtin_parameter_raises_the_commands_message(cli_error):
    with pytest.raises(neumann.SceneError) as e:
        neumann.solve("furnace", set={"albedo": 1.5})
    assert str(e.value) == cli_error("solve", "furnace", "--set", "albedo=1.5")


def test_bad_scene_file_raises_the_commands_message(cli_error, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[quad]]\nmaterial = "white"\norigin = [0, 0, 0]\nu = [1, 0, 0]\nvv = [0, 1, 0]\n')
    with pytest.raises(neumann.SceneError) as e:
        neumann.solve(bad)
    assert str(e.value) == cli_error("solve", bad)
    # The same scene as a dict says the same, with `<dict>` for the file.
    with pytest.raises(neumann.SceneError) as d:
        neumann.solve(
            {"quad": [{"material": "white", "origin": [0, 0, 0], "u": [1, 0, 0], "vv": [0, 1, 0]}]}
        )
    assert str(d.value) == str(e.value).replace(str(bad), "<dict>")


def test_non_diffuse_scene_is_refused_as_by_the_command(cli_error):
    scene = {
        "materials": {"mirror": {"bsdf": "conductor", "material": "none"}},
        "quad": [{"material": "mirror", "origin": [0, 0, 0], "u": [1, 0, 0], "v": [0, 1, 0]}],
    }
    # `solve` carries it on the directional operator, as `neumann solve`
    # does; the patch operator that build_operator exposes refuses it.
    with pytest.raises(neumann.SceneError, match="not diffuse"):
        neumann.build_operator(scene)


def test_wrong_types_raise_type_error():
    with pytest.raises(TypeError, match="scene must be"):
        neumann.solve(42)
    with pytest.raises(neumann.SceneError, match="has no TOML form"):
        neumann.solve({"quad": [{"origin": None}]})
    with pytest.raises(TypeError):
        neumann.solve("cornell", patches="many")


def test_both_discretisations_at_once_are_refused():
    with pytest.raises(neumann.ConfigError, match="--patches: cannot be used with --patch-size"):
        neumann.solve("cornell", patches=10, patch_size=0.5)


def test_unknown_solver_and_material():
    with pytest.raises(neumann.ConfigError, match="unknown solver `nope`; choose one of neumann"):
        neumann.solve("cornell", solver="nope")
    with pytest.raises(neumann.SceneError, match="no such material; the scene's materials are"):
        neumann.load_scene("cornell").with_material("chrome", albedo=0.5)
    with pytest.raises(neumann.SceneError, match="albedo must lie in"):
        neumann.load_scene("cornell").with_material("red", albedo=-0.1)


def test_with_albedo_checks_shape_and_range():
    op = neumann.build_operator("plates", patches=8)
    with pytest.raises(ValueError, match=r"takes \(8, 3\)"):
        op.with_albedo(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="albedo must be a finite number"):
        op.with_albedo(np.full((8, 3), 1.2))


def test_errors_are_value_errors():
    # Every neumann error is about its input: `except ValueError` catches them.
    for kind in (neumann.SceneError, neumann.ConfigError, neumann.RefusedError):
        assert issubclass(kind, neumann.NeumannError) and issubclass(kind, ValueError)


def test_render_needs_a_camera(cli_error):
    with pytest.raises(neumann.ConfigError) as e:
        neumann.render("plates", spp=1)
    assert str(e.value) == cli_error("render", "plates", "--spp", "1", "--out", "/tmp/unused")
