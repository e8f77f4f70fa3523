#!/usr/bin/env bash
# LU side by side (README "Measured figures"): `neumann solve cornell
# --patches N --solver lu` with two binaries, interleaved run by run so
# both see the same machine load; prints the median of timings_s.solve
# (the LU solve of the three channels, the residual check and the bounce
# terms) per binary and patch count.
# Usage: scripts/lu_compare.sh OLD_BINARY NEW_BINARY [RUNS] [N ...]
set -euo pipefail
old=$1 new=$2 runs=${3:-3}
shift $(( $# >= 3 ? 3 : $# ))
sizes=${*:-1000 2000 4000}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for n in $sizes; do
  for r in $(seq "$runs"); do
    for which in old new; do
      bin=${!which}
      "$bin" solve cornell --patches "$n" --solver lu --quiet --json "$tmp/$which.$n.$r.json" >/dev/null
    done
  done
done
python3 - "$tmp" "$runs" $sizes <<'PY'
import json, statistics, sys
tmp, runs, sizes = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
print(f"{'patches':>8} {'old LU s':>10} {'new LU s':>10} {'ratio':>7}  (median of {runs})")
for n in sizes:
    t = {w: statistics.median(json.load(open(f"{tmp}/{w}.{n}.{r}.json"))["timings_s"]["solve"]
                              for r in range(1, runs + 1)) for w in ("old", "new")}
    p = len(json.load(open(f"{tmp}/new.{n}.1.json"))["patches"])
    print(f"{p:>8} {t['old']:>10.3f} {t['new']:>10.3f} {t['old'] / t['new']:>6.1f}x")
PY
