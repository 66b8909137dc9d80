#!/usr/bin/env bash
# Times `mavis demo` cold and again warm (every stage cached) and writes
# benchmarks/results/pipeline_demo.json. Usage: benchmarks/pipeline/demo_cache.sh [build dir] [work dir]
# (a given work dir must be new or empty and is kept, with every stage's outputs; else a temporary one).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$root/build}
work=${2:-}
keep=${work:+1}
if [ -n "$keep" ] && [ -n "$(ls -A "$work" 2>/dev/null)" ]; then
  echo "demo_cache.sh: $work is not empty (cached stages would make the cold run warm)" >&2
  exit 2
fi
work=${work:-$(mktemp -d /tmp/mavis_demo_bench.XXXXXX)}
t0=$(date +%s.%N)
"$build/mavis" --quiet demo --work "$work" > /dev/null
t1=$(date +%s.%N)
"$build/mavis" --quiet demo --work "$work" > /dev/null
t2=$(date +%s.%N)
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -1)
python3 - "$t0" "$t1" "$t2" "$cpu" "$(nproc)" > "$root/benchmarks/results/pipeline_demo.json" <<'PY'
import json, sys
t0, t1, t2 = map(float, sys.argv[1:4])
print(json.dumps({"benchmark": "mavis demo, cold then cached",
                  "machine": {"cpu": sys.argv[4], "cores": int(sys.argv[5])},
                  "first_seconds": round(t1 - t0, 2), "second_seconds": round(t2 - t1, 2),
                  "ratio": round((t2 - t1) / (t1 - t0), 4)}, indent=2))
PY
cat "$root/benchmarks/results/pipeline_demo.json"
[ -n "$keep" ] || rm -rf "$work"
