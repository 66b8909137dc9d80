#!/usr/bin/env bash
# The inspection flight over the `small` site from its LiDAR survey map: site, survey, plan and fly,
# then flight.json with the plan's summary, the wall-clock time and the machine, written to
# benchmarks/results/fly_small.json. Usage: benchmarks/flight/fly_small.sh [build dir] [work dir]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=$(cd "${1:-$root/build}" && pwd)
work=${2:-$(mktemp -d /tmp/mavis_fly_small.XXXXXX)}
mavis="$build/mavis"
mkdir -p "$work"
cd "$work"
load_start=$(cut -d' ' -f1 /proc/loadavg)
"$mavis" --quiet site generate --preset small --out site
"$mavis" --quiet survey --site site --out survey
t0=$(date +%s.%N)
"$mavis" --quiet plan --site site --out plan
t1=$(date +%s.%N)
"$mavis" --quiet fly --site site --plan plan --out log --camera-scale 0.25 --fps 1 --subframes 2
t2=$(date +%s.%N)
load_end=$(cut -d' ' -f1 /proc/loadavg)
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -1)
python3 - "$t0" "$t1" "$t2" "$cpu" "$(nproc)" "$load_start" "$load_end" > "$root/benchmarks/results/fly_small.json" <<'PY'
import json, sys
t0, t1, t2 = map(float, sys.argv[1:4])
flight = json.load(open("log/flight.json"))
plan = json.load(open("plan/plan.json"))
flight["plan_summary"] = {
    "safe_band": plan["safe_band"],
    "per_instance": [{"id": p["id"], "waypoints": p["waypoints"], "scan_length": p["scan_length"],
                      "check_and_replan": p["check_and_replan"], "hidden_views": p["hidden_views"]}
                     for p in plan["order"]]}
flight["plan_seconds"] = round(t1 - t0, 2)
flight["fly_seconds"] = round(t2 - t1, 2)
flight["machine"] = {"cpu": sys.argv[4], "cores": int(sys.argv[5]),
                     "load_start": float(sys.argv[6]), "load_end": float(sys.argv[7])}
flight["command"] = ("mavis site generate --preset small --out site && mavis survey --site site --out survey && "
                     "mavis plan --site site --out plan && "
                     "mavis fly --site site --plan plan --out log --camera-scale 0.25 --fps 1 --subframes 2")
print(json.dumps(flight, indent=2))
PY
python3 - "$root/benchmarks/results/fly_small.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
print(f"plan {j['plan_seconds']} s, fly {j['fly_seconds']} s, collisions {j['collisions']}, "
      f"min coverage {100 * j['coverage']['min']:.1f} %")
for i in j["instances"]:
    print(f"  {i['id']} {i['class']}: coverage {100 * i['coverage']:.1f} %, observable {100 * i['observable']:.1f} %")
PY
