#!/usr/bin/env bash
# T side by side (README "T against commit 24c98fd, side by side"):
# `neumann solve cornell --patches N --solver neumann` with several
# binaries, interleaved round by round so all see the same machine load;
# prints per binary the median of timings_s.form_factors (building T),
# the per-round ratio against the first binary, and — with REF, a solve
# JSON of the same patches built with more shadow segments — the
# area-weighted relative L2 error of bounces 1..5 against it
# (‖Lₖ − Lₖ_ref‖ / ‖Lₖ_ref‖, ‖x‖² = Σᵢ Aᵢ Σ_c x²ᵢc; bounce k is
# deterministic per seed, so one round's JSON gives it).
# Usage: REF=ref.json N=4000 ROUNDS=3 scripts/t_compare.sh BIN1 BIN2 ...
# (each BIN may be NAME=PATH; the JSONs are kept in $KEEP if set).
set -euo pipefail
n=${N:-4000} rounds=${ROUNDS:-3}
tmp=${KEEP:-$(mktemp -d)}
mkdir -p "$tmp"
names=()
for spec in "$@"; do
  names+=("${spec%%=*}")
done
for r in $(seq "$rounds"); do
  for spec in "$@"; do
    name=${spec%%=*} bin=${spec#*=}
    "$bin" solve cornell --patches "$n" --solver neumann --bounces 5 --quiet \
      --json "$tmp/$name.$r.json" >/dev/null
    echo "round $r $name: $(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['timings_s']['form_factors'])" "$tmp/$name.$r.json") s" >&2
  done
done
python3 - "$tmp" "$rounds" "${REF:-}" "${names[@]}" <<'PY'
import json, math, statistics, sys
tmp, rounds, ref, names = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4:]
load = lambda w, r: json.load(open(f"{tmp}/{w}.{r}.json"))
t = {w: [load(w, r)["timings_s"]["form_factors"] for r in range(1, rounds + 1)] for w in names}
first = names[0]
p = len(load(first, 1)["patches"])
print(f"{p} patches, {rounds} rounds; T seconds (timings_s.form_factors):")
for w in names:
    ratios = [a / b for a, b in zip(t[first], t[w])]
    print(f"  {w:>10}: median {statistics.median(t[w]):8.2f} s  rounds "
          + " ".join(f"{x:.2f}" for x in t[w])
          + f"  ratio {first}/{w} per round " + " ".join(f"{x:.2f}" for x in ratios)
          + f" (median {statistics.median(ratios):.2f})")
if ref:
    rj = json.load(open(ref))
    area = [q["area"] for q in rj["patches"]]
    def err(b, rb):
        num = sum(a * sum((x - y) ** 2 for x, y in zip(u, v)) for a, u, v in zip(area, b, rb))
        den = sum(a * sum(y * y for y in v) for a, v in zip(area, rb))
        return math.sqrt(num / den)
    print(f"bounce errors against {ref} (area-weighted relative L2):")
    for w in names:
        j = load(w, 1)
        assert len(j["patches"]) == len(area), "different patches"
        es = [err(j["bounces"][k], rj["bounces"][k]) for k in range(1, 6)]
        print(f"  {w:>10}: " + " ".join(f"b{k}={e:.3e}" for k, e in zip(range(1, 6), es)))
PY
