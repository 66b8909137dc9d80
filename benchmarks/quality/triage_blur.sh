#!/usr/bin/env bash
# Triage accuracy on simulated flights with known motion blur (docs/quality.md, "Accuracy on
# rendered flights"). Renders gusty orbits (benchmarks/quality/blur_flight.py) of the `small`
# and `paper` presets with `mavis capture`, runs `mavis triage` with the default (combined),
# relative and niqe policies on the same frames, and scores "blur_px > 3 is dropped" against
# frames.csv. Frames within 0.5 px of 3 px are reported apart (--blur-band-px).
# Writes the "triage_blur" entry of benchmarks/results/quality.json.
#
#   benchmarks/quality/triage_blur.sh [BUILD_DIR]        (default build)
#   FLY_LOG=LOG benchmarks/quality/triage_blur.sh ...    also score a `mavis fly` capture log
#                                                        (read in place; its "fly_log" row)
#
# Captures are cached in $CACHE (default /tmp/mavis_quality_blur), keyed by their parameters
# (delete the cache after changing blur_flight.py); rendering takes ~1 frame/s on llvmpipe.
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD=${1:-build}
MAVIS=$(realpath "$BUILD/mavis")
CACHE=${CACHE:-/tmp/mavis_quality_blur}
OUT=benchmarks/results/quality.json
LIVE=../shared/niqe/live_pristine_model.yml
mkdir -p "$CACHE"

# name preset instance frames fps exposure radius height base_speed blur_min seed
# (blur_min: least target blur of a disturbed frame, at the image centre; the recorded blur,
# the largest in the frame, comes out ~1.9x larger for a wobble: 1.3 px fills the 2.5-3.5 px band)
FLIGHTS=(
  "small small 101 90 10 0.02 1.8 1.5 0.2 4.5 1"
  "paper paper 110 60 5 0.03 2.0 2.0 0.12 4.5 2"
  "small_near small 103 60 10 0.01 1.8 1.5 0.2 2.0 3"
  "small_band small 104 60 10 0.015 1.8 1.5 0.2 1.3 4"
)

names=()
for f in "${FLIGHTS[@]}"; do
  read -r name preset instance frames fps exposure radius height base blur_min seed <<< "$f"
  names+=("$name")
  site="$CACHE/site_$preset"
  [[ -f "$site/site.json" ]] || "$MAVIS" --quiet site generate --preset "$preset" --seed 1 --out "$site"
  recipe="$preset $instance $frames $fps $exposure $radius $height $base $blur_min $seed"
  log="$CACHE/log_$name"
  if [[ ! -f "$log/recipe" || "$(cat "$log/recipe")" != "$recipe" ]]; then
    rm -rf "$log"
    /usr/bin/python3 benchmarks/quality/blur_flight.py "$site/site.json" "$instance" "$CACHE/$name.tum" --frames "$frames" \
      --fps "$fps" --exposure "$exposure" --radius "$radius" --height "$height" --base-speed "$base" --blur-min "$blur_min" --seed "$seed"
    "$MAVIS" --quiet capture --site "$site" --path "$CACHE/$name.tum" --out "$log" --fps "$fps" --exposure "$exposure" \
      --no-lidar --no-imu --seed "$seed"
    echo "$recipe" > "$log/recipe"
  fi
  for policy in combined relative niqe; do
    "$MAVIS" --quiet triage --log "$log" --out "$CACHE/triage_${name}_$policy" --policy "$policy" > /dev/null
  done
  if [[ -f "$LIVE" ]]; then
    "$MAVIS" --quiet triage --log "$log" --out "$CACHE/triage_${name}_niqe_live" --policy niqe --model "$LIVE" > /dev/null
  fi
done

FLY_LOG=${FLY_LOG:-}
if [[ -n "$FLY_LOG" ]]; then
  for policy in combined relative niqe; do
    "$MAVIS" --quiet triage --log "$FLY_LOG" --out "$CACHE/triage_fly_$policy" --policy "$policy" > /dev/null
  done
fi

/usr/bin/python3 - "$CACHE" "$OUT" "$FLY_LOG" "${names[@]}" <<'PY'
import csv, json, os, subprocess, sys
cache, out, fly_log, names = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
policies = ['combined', 'relative', 'niqe', 'niqe_live']
KEYS = ('labelled_frames', 'blurred', 'true_drops', 'false_drops', 'missed')

def pr(c):
    p = c['true_drops'] / (c['true_drops'] + c['false_drops']) if c['true_drops'] + c['false_drops'] else 1.0
    r = c['true_drops'] / c['blurred'] if c['blurred'] else 1.0
    return dict(c, precision=p, recall=r)

flights, results = [], {}
for name in names:
    log = os.path.join(cache, 'log_' + name)
    blur = [float(r['blur_px']) for r in csv.DictReader(open(os.path.join(log, 'frames.csv')))]
    rig = json.load(open(os.path.join(log, 'rig.json')))
    opts = rig.get('capture', rig.get('options', {}))
    flights.append({'name': name, 'recipe': dict(zip(['preset', 'instance', 'frames', 'fps', 'exposure_s', 'radius_m', 'height_m', 'base_speed_mps',
                                        'blur_min_px', 'seed'], open(os.path.join(log, 'recipe')).read().split())),
                    'frames': len(blur), 'fps': opts.get('fps'), 'exposure_s': opts.get('exposure'),
                    'blur_px_min': min(blur), 'blur_px_max': max(blur),
                    'above_3_5_px': sum(b > 3.5 for b in blur), 'below_2_5_px': sum(b < 2.5 for b in blur),
                    'within_2_5_3_5_px': sum(2.5 <= b <= 3.5 for b in blur)})
    for policy in policies:
        path = os.path.join(cache, f'triage_{name}_{policy}', 'metrics.json')
        if not os.path.exists(path):
            continue
        m = json.load(open(path))
        gt = m['ground_truth']
        results.setdefault(policy, {})[name] = {
            'outside_band': {k: gt[k] for k in KEYS + ('precision', 'recall')},
            'strict': gt['strict'], 'ambiguous': gt['ambiguous'], 'dropped_by_reason': m['dropped_by_reason'],
            'model': m['model']}
summary = {}
for policy, per in results.items():
    pooled = {}
    for part in ('outside_band', 'strict'):
        pooled[part] = pr({k: sum(f[part][k] for f in per.values()) for k in KEYS})
    pooled['ambiguous'] = {k: sum(f['ambiguous'][k] for f in per.values()) for k in ('frames', 'dropped')}
    summary[policy] = {'pooled': pooled, 'flights': per}
model = subprocess.run(['sh', '-c', "lscpu | sed -n 's/^Model name: *//p' | head -1"], capture_output=True, text=True).stdout.strip()
entry = {'machine': {'cpu': model, 'cores': os.cpu_count()},
         'rule': 'blur_px > 3 should be dropped; frames with |blur_px - 3| <= 0.5 are ambiguous and scored apart',
         'flights': flights, 'policies': summary,
         'command': 'benchmarks/quality/triage_blur.sh BUILD_DIR'}
data = json.load(open(out)) if os.path.exists(out) else {'benchmark': 'quality'}
if fly_log:
    # A spiral scan (`mavis fly`): hardly any frame beyond the band, so the figure that matters
    # is how many frames under 2.5 px are dropped.
    blur = {r['id']: float(r['blur_px']) for r in csv.DictReader(open(os.path.join(fly_log, 'frames.csv')))}
    fly = {'log': fly_log, 'frames': len(blur), 'blur_px_mean': sum(blur.values()) / len(blur),
           'blur_px_max': max(blur.values()), 'below_2_5_px': sum(b < 2.5 for b in blur.values()),
           'above_3_px': sum(b > 3 for b in blur.values()), 'above_3_5_px': sum(b > 3.5 for b in blur.values()),
           'policies': {}}
    for policy in ('combined', 'relative', 'niqe'):
        rows = list(csv.DictReader(open(os.path.join(cache, f'triage_fly_{policy}', 'quality.csv'))))
        fly['policies'][policy] = {
            'kept': sum(r['keep'] == '1' for r in rows),
            'dropped_below_2_5_px': sum(r['keep'] == '0' and blur[r['frame']] < 2.5 for r in rows),
            'dropped_above_3_px': sum(r['keep'] == '0' and blur[r['frame']] > 3 for r in rows)}
    entry['fly_log'] = fly
    for policy, f in fly['policies'].items():
        print(f"fly log {policy:9s}: kept {f['kept']} of {fly['frames']}, dropped {f['dropped_below_2_5_px']} of "
              f"{fly['below_2_5_px']} under 2.5 px, {f['dropped_above_3_px']} of {fly['above_3_px']} over 3 px")
data['triage_blur'] = entry
tmp = out + '.tmp'
json.dump(data, open(tmp, 'w'), indent=2)
os.replace(tmp, out)
for policy, s in summary.items():
    o, st, a = s['pooled']['outside_band'], s['pooled']['strict'], s['pooled']['ambiguous']
    print(f"{policy:10s} outside band: precision {o['precision']:.3f} recall {o['recall']:.3f} "
          f"({o['true_drops']}/{o['blurred']} blurred dropped, {o['false_drops']} false drops of {o['labelled_frames']}); "
          f"strict: P {st['precision']:.3f} R {st['recall']:.3f}; ambiguous {a['dropped']}/{a['frames']} dropped")
PY
