#!/usr/bin/env bash
# `lmkf-gym bench all --markdown` in parts: each benchmark of `bench all` in a quiet run of its own
# (/work/tools/quiet.sh pauses the machine's background jobs; one call must stay under 6 minutes),
# its JSON line, wall time and load average kept in docs/results/benchmarks/parts/, then the one
# table of docs/benchmarks.md assembled from them (assemble.py: the same checks and table as
# `bench all --markdown`, whose total is the sum of the parts' wall times).
# Usage (from the checkout's root): bash docs/results/benchmarks/parts.sh [benchmark...]
set -u
OUT=docs/results/benchmarks/parts
mkdir -p "$OUT"
export LMKF_VICTORIA_PARK=${LMKF_VICTORIA_PARK:-/work/shared/data/victoria_park}
for b in ${*:-sim filters env victoria-park perception}; do
  # the wall time of the benchmark alone (not the wait for quiet.sh's lock)
  /work/tools/quiet.sh /usr/bin/time -f %e -o "$OUT/$b.wall" timeout 355 lmkf-gym bench "$b" --json \
    > "$OUT/$b.jsonl" 2> "$OUT/$b.err"
  rc=$?
  echo "{\"benchmark\": \"$b\", \"rc\": $rc, \"wall_s\": $(tail -1 "$OUT/$b.wall"), \"load\": \"$(cut -d' ' -f1-3 /proc/loadavg)\", \"at\": \"$(date -u +%FT%TZ)\"}" > "$OUT/$b.time"
  cat "$OUT/$b.time"
done
python docs/results/benchmarks/assemble.py "$OUT" > docs/results/benchmarks/table.md
