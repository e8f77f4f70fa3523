#!/usr/bin/env bash
# Regenerates the --quick results the notebooks read and executes every
# notebook top to bottom (nbclient, kernel python3, 300 s per cell).
# Fails (non-zero exit) when an experiment or a notebook fails.
#
#   notebooks/run_notebooks.sh                 # install, build, run e01..e11 and e12 --quick, execute
#   SKIP_EXPERIMENTS=1 notebooks/run_notebooks.sh   # only execute, on the results there are
#   SKIP_INSTALL=1 ...                              # do not pip install
#
# 01-03 read results/; 04 computes live through the Python bindings, which
# the install step builds and installs (pip install ./python).
#
# Executed copies (with outputs) go to results/notebooks/; the notebooks in
# notebooks/ stay as committed, outputs cleared.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
cd "$root"
python="${PYTHON:-python3}"

if [[ -z "${SKIP_INSTALL:-}" ]]; then
    echo "== pip install -r notebooks/requirements.txt"
    "$python" -m pip install --quiet -r "$here/requirements.txt"
    echo "== pip install ./python (the bindings, for 04)"
    "$python" -m pip install --quiet "$root/python"
fi

if [[ -z "${SKIP_EXPERIMENTS:-}" ]]; then
    # One build for every experiment and script below, with the test
    # command's features and targets (the binary and the examples, dev-
    # dependencies included), so that after `cargo test --release --features
    # faults` (.ci/run) it compiles nothing. The `faults` feature only adds
    # the planted tracer faults, which e08 asks for; no other experiment
    # plants one, and without one the tracer is the default build's.
    echo "== cargo build --release --features faults --bins --examples"
    cargo build --release --quiet --features faults --bins --examples
    for name in e01_bounce_decomposition e02_neumann_convergence e03_speed_vs_accuracy \
        e04_stability e05_mesh_refinement e06_direct_lighting_strategies e07_spp_convergence \
        e08_verdict_power e09_materials e10_directional e11_scaling; do
        echo "== target/release/examples/$name --quick"
        "$root/target/release/examples/$name" --quick
    done
    # e12 checks Mitsuba 3 against the operator's per-pixel reference; it
    # skips the Mitsuba part with a message when the package is missing.
    if [[ -z "${SKIP_INSTALL:-}" ]]; then
        "$python" -m pip install --quiet "mitsuba>=3.5,<4" \
            || echo "note: pip could not install mitsuba; e12 checks neumann's tracer only"
    fi
    echo "== $python -m unittest scripts/test_export_mitsuba.py scripts/test_mitsuba_scene.py"
    "$python" -m unittest scripts/test_export_mitsuba.py scripts/test_mitsuba_scene.py
    echo "== $python scripts/e12_verify_mitsuba.py --quick --no-build"
    "$python" scripts/e12_verify_mitsuba.py --quick --no-build
fi

echo "== executing notebooks"
mkdir -p results/notebooks
"$python" - "$here" "$root/results/notebooks" <<'PY'
import sys, time
from pathlib import Path
import nbformat
from nbclient import NotebookClient

src, dst = Path(sys.argv[1]), Path(sys.argv[2])
failed = []
for path in sorted(src.glob("[0-9][0-9]_*.ipynb")):
    nb = nbformat.read(path, as_version=4)
    t0 = time.time()
    try:
        NotebookClient(nb, timeout=300, kernel_name="python3",
                       resources={"metadata": {"path": str(src)}}).execute()
        status = "ok"
    except Exception as e:  # CellExecutionError, timeouts, a dead kernel
        status = "FAILED"
        failed.append(path.name)
        print(f"{path.name}: {type(e).__name__}: {str(e)[-2000:]}", file=sys.stderr)
    nbformat.write(nb, dst / path.name)
    notes = sum(o.get("text", "").count("NOTE:") for c in nb.cells if c.cell_type == "code"
                for o in c.get("outputs", []) if o.get("output_type") == "stream")
    print(f"{path.name}: {status} in {time.time() - t0:.1f} s ({notes} notes) -> {dst / path.name}")
if failed:
    sys.exit(f"notebooks failed: {', '.join(failed)}")
PY
