#!/usr/bin/env bash
# The inspection flight over a generated site (preset small or paper, seed 1) from its LiDAR survey
# map: site, survey, plan and fly, then flight.json with the plan's summary, the wall-clock times
# and the machine, written to benchmarks/results/fly_<preset>.json. ESTIMATOR=eskf flies on the
# ESKF's estimate instead of the truth and writes fly_<preset>_eskf.json.
# Usage: [ESTIMATOR=truth|eskf] benchmarks/flight/fly_site.sh [preset] [build dir] [work dir]
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
preset=${1:-small}
build=$(cd "${2:-$root/build}" && pwd)
work=${3:-$(mktemp -d "/tmp/mavis_fly_$preset.XXXXXX")}
mavis="$build/mavis"
estimator=${ESTIMATOR:-truth}
mkdir -p "$work"
cd "$work"
load_start=$(cut -d' ' -f1 /proc/loadavg)
"$mavis" --quiet site generate --preset "$preset" --out site
ts=$(date +%s.%N)
"$mavis" --quiet survey --site site --out survey
t0=$(date +%s.%N)
"$mavis" --quiet plan --site site --out plan
t1=$(date +%s.%N)
"$mavis" --quiet fly --site site --plan plan --out log --camera-scale 0.25 --fps 1 --subframes 2 --estimator "$estimator"
t2=$(date +%s.%N)
load_end=$(cut -d' ' -f1 /proc/loadavg)
cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -1)
out="$root/benchmarks/results/fly_$preset$([ "$estimator" = truth ] || echo "_$estimator").json"
python3 - "$ts" "$t0" "$t1" "$t2" "$cpu" "$(nproc)" "$load_start" "$load_end" "$preset" > "$out.tmp" <<'PY'
import json, sys
ts, t0, t1, t2 = map(float, sys.argv[1:5])
flight = json.load(open("log/flight.json"))
plan = json.load(open("plan/plan.json"))
flight["plan_summary"] = {
    "safe_band": plan["safe_band"],
    "per_instance": [{"id": p["id"], "waypoints": p["waypoints"], "scan_length": p["scan_length"],
                      "check_and_replan": p["check_and_replan"], "hidden_views": p["hidden_views"]}
                     for p in plan["order"]]}
flight["survey_seconds"] = round(t0 - ts, 2)
flight["plan_seconds"] = round(t1 - t0, 2)
flight["fly_seconds"] = round(t2 - t1, 2)
flight["machine"] = {"cpu": sys.argv[5], "cores": int(sys.argv[6]),
                     "load_start": float(sys.argv[7]), "load_end": float(sys.argv[8])}
flight["command"] = (f"mavis site generate --preset {sys.argv[9]} --out site && mavis survey --site site --out survey && "
                     "mavis plan --site site --out plan && "
                     "mavis fly --site site --plan plan --out log --camera-scale 0.25 --fps 1 --subframes 2")
print(json.dumps(flight, indent=2))
PY
mv "$out.tmp" "$out"
python3 - "$out" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
print(f"plan {j['plan_seconds']} s, fly {j['fly_seconds']} s, collisions {j['collisions']}, "
      f"min coverage {100 * j['coverage']['min']:.1f} %")
for i in j["instances"]:
    print(f"  {i['id']} {i['class']}: coverage {100 * i['coverage']:.1f} %, observable {100 * i['observable']:.1f} %")
PY
