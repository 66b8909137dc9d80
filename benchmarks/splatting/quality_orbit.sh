#!/bin/bash
# Quality of the splat trainer on an orbit of a `paper` column (docs/splatting.md, "Quality"):
# one 6000-iteration run, trained progressively (160x120 -> 320x240 -> 640x480), evaluated at
# 640x480 after each segment. The segments are halted runs resumed from their checkpoint, which
# gives the same model bit for bit as an uninterrupted run (tests/splatting), so the metrics at
# 1500/3000/4500/5400 are those of the one run on its way. Writes W/segments.json with PSNR, CPU
# seconds and load average per segment; the last segment adds test-pose alignment.
# Usage: quality_orbit.sh MAVIS_BINARY WORK_DIR
set -euo pipefail
mavis=$1 w=$2
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$w"
[ -d "$w/site" ] || "$mavis" site generate --preset paper --seed 1 --out "$w/site"
[ -d "$w/orbit" ] || "$mavis" capture --site "$w/site" --orbit 101 --out "$w/orbit" --fps 1 --subframes 1 \
  --no-lidar --no-imu --height-max 5.5 --ground-truth
[ -f "$w/init101b.ply" ] || python3 "$here/site_points.py" "$w/site" 101 40 10000 120000 "$w/init101b.ply" 6
cat > "$w/config.json" <<'EOF'
{"iterations": 6000, "max_gaussians": 200000, "opacity_reset_every": 0, "densify_until": 5500,
 "resolution_levels": 2, "resolution_until": 0.8, "sh_rest_every": 1, "checkpoint_every": 500}
EOF
prev=0
echo '[]' > "$w/segments.json"
for stop in 1500 3000 4500 5400 6000; do
  python3 - "$w" $prev $stop <<'EOF'
import json, sys
w, prev, stop = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
c = json.load(open(w + '/config.json'))
c['halt_after'] = 0 if stop == 6000 else stop - prev
c['resume'] = prev > 0
if stop == 6000: c['align_steps'] = 50
json.dump(c, open(w + '/config_seg.json', 'w'))
EOF
  load0=$(cut -d' ' -f1 /proc/loadavg)
  /usr/bin/time -f "%e %U %S" -o "$w/time_$stop.txt" "$mavis" --threads 2 splat train --data "$w/orbit" --instance 101 \
    --points "$w/init101b.ply" --config "$w/config_seg.json" --out "$w/out" --cache "$w/cache1" > "$w/seg_$stop.log" 2>&1
  load1=$(cut -d' ' -f1 /proc/loadavg)
  cp "$w/out/metrics.json" "$w/metrics_$stop.json"
  python3 - "$w" $stop "$load0" "$load1" <<'EOF'
import json, sys
w, stop, load0, load1 = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
wall, user, sys_ = map(float, open('%s/time_%d.txt' % (w, stop)).read().split()[-3:])
m = json.load(open('%s/metrics_%d.json' % (w, stop)))
segs = json.load(open(w + '/segments.json'))
cpu = user + sys_ + (segs[-1]['cpu_s_total'] if segs else 0)
entry = {'iterations': stop, 'psnr': m['psnr'], 'psnr_masked': m.get('psnr_masked'), 'ssim': m['ssim'],
         'ssim_masked': m.get('ssim_masked'), 'gaussians': m['gaussians'], 'wall_s': wall, 'cpu_s': user + sys_,
         'cpu_s_total': cpu, 'load_start': load0, 'load_end': load1}
if 'aligned' in m:
    a = m['aligned']
    entry['aligned'] = {k: a[k] for k in ('psnr', 'psnr_masked', 'ssim', 'ssim_masked', 'mean_translation_m',
                                          'mean_rotation_deg', 'seconds') if k in a}
segs.append(entry)
json.dump(segs, open(w + '/segments.json', 'w'), indent=1)
EOF
  prev=$stop
done
