"""Fixtures: the `neumann` command line the bindings are compared against."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli():
    """Runs `neumann ARGS…` (NEUMANN_BIN, else target/release/neumann, built
    with cargo if missing); returns (exit status, stdout, stderr)."""
    exe = Path(os.environ.get("NEUMANN_BIN", ROOT / "target" / "release" / "neumann"))
    if not exe.exists():
        subprocess.run(
            ["cargo", "build", "--release", "--quiet", "--bin", "neumann"], cwd=ROOT, check=True
        )

    def run(*args):
        p = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, cwd=ROOT)
        return p.returncode, p.stdout, p.stderr

    return run


@pytest.fixture(scope="session")
def cli_json(cli, tmp_path_factory):
    """Runs `neumann ARGS… --json F --quiet` and returns F's contents."""

    def run(*args):
        path = tmp_path_factory.mktemp("cli") / "out.json"
        code, out, err = cli(*args, "--json", path, "--quiet")
        assert path.exists(), f"neumann {args} wrote no JSON (exit {code}): {err}"
        return code, json.loads(path.read_text())

    return run


@pytest.fixture(scope="session")
def cli_error(cli):
    """The message of a failing command: its stderr without `neumann: error: `."""

    def run(*args):
        code, _, err = cli(*args, "--quiet")
        assert code == 2, f"neumann {args} exited {code}, not 2: {err}"
        prefix = "neumann: error: "
        line = [l for l in err.splitlines() if l.startswith(prefix)]
        assert line, err
        return line[-1][len(prefix):]

    return run
