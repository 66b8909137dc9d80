#!/usr/bin/env bash
# NIQE speed, side by side in one run: niqe_ref.py (NumPy statement of the LIVE code, one
# thread) and mavis on the nine reference images, plus 640x480 frames/s on 1 and 2 threads.
# Writes the speed entries of benchmarks/results/quality.json (triage_blur.sh writes the
# accuracy one). Usage: benchmarks/quality/run.sh [BUILD_DIR]
# Needs /usr/bin/python3 with python3-numpy python3-scipy python3-opencv python3-pil.
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD=${1:-build}
SHARED=../shared/niqe
OUT=benchmarks/results/quality.json
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# The reference on one thread (BLAS threads off), timed inside Python, best of 2 runs.
OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 /usr/bin/python3 - "$SHARED" > "$tmp/ref.json" <<'PY'
import json, sys, time, glob, os
sys.path.insert(0, sys.argv[1])
import niqe_ref as R
mu, cov = R.load_model(os.path.join(sys.argv[1], 'live_pristine_model.yml'))
files = sorted(glob.glob(os.path.join(sys.argv[1], 'images', '*.png')))
imgs = [R.load_gray(f) for f in files]
best, best_cpu = None, None
for _ in range(2):
    t, c = time.perf_counter(), time.process_time()
    for g in imgs:
        R.niqe(g, mu, cov)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    best = dt if best is None else min(best, dt)
    best_cpu = dc if best_cpu is None else min(best_cpu, dc)
px = sum(g.size for g in imgs)
print(json.dumps({'images': len(imgs), 'seconds': best, 'cpu_seconds': best_cpu,
                  'megapixels_per_s': px / best / 1e6, 'megapixels_per_cpu_s': px / best_cpu / 1e6}))
PY

"$BUILD/benchmarks/quality/quality_bench" --benchmark_out="$tmp/bench.json" --benchmark_out_format=json \
  --benchmark_min_time=1 > /dev/null

/usr/bin/python3 - "$tmp/ref.json" "$tmp/bench.json" "$OUT" <<'PY'
import json, os, sys, subprocess
ref = json.load(open(sys.argv[1]))
bench = json.load(open(sys.argv[2]))
runs = {b['name']: b for b in bench['benchmarks']}
ours = runs['BM_NiqeReferenceImagesOneThread/real_time']
# Google Benchmark times in ms; the one-thread runs do all work on the timed thread.
ours_cpu_mpps = ours['megapixels_per_s'] * ours['real_time'] / ours['cpu_time']
frame = runs['BM_Niqe640x480OneThread/real_time']
model = subprocess.run(['sh', '-c', "lscpu | sed -n 's/^Model name: *//p' | head -1"], capture_output=True, text=True).stdout.strip()
result = {
    'benchmark': 'quality',
    'machine': {'cpu': model, 'cores': bench['context']['num_cpus']},
    'niqe_reference_images_one_thread': {
        'niqe_ref_py_megapixels_per_s': ref['megapixels_per_s'],
        'mavis_megapixels_per_s': ours['megapixels_per_s'],
        'speedup_wall': ours['megapixels_per_s'] / ref['megapixels_per_s'],
        'niqe_ref_py_megapixels_per_cpu_s': ref['megapixels_per_cpu_s'],
        'mavis_megapixels_per_cpu_s': ours_cpu_mpps,
        'speedup_cpu': ours_cpu_mpps / ref['megapixels_per_cpu_s'],
        'target_speedup': 20,
    },
    'niqe_640x480_frames_per_s': {
        'one_thread_single_frame': frame['frames_per_s'],
        'one_thread_per_cpu_s': 1000.0 / frame['cpu_time'],
        'batch_1_thread': runs['BM_Niqe640x480Batch/1/real_time']['frames_per_s'],
        'batch_2_threads': runs['BM_Niqe640x480Batch/2/real_time']['frames_per_s'],
        'target_2_threads': 100,
    },
    'load_average_at_start': bench['context'].get('load_avg'),
    'note': 'in-memory images (decoding excluded); wall figures depend on the load of the shared machine, cpu figures much less',
}
# Keep the entries other scripts write (triage_blur.sh: "triage_blur").
try:
    merged = json.load(open(sys.argv[3]))
except (OSError, ValueError):
    merged = {}
merged.update(result)
json.dump(merged, open(sys.argv[3] + '.tmp', 'w'), indent=2)
os.replace(sys.argv[3] + '.tmp', sys.argv[3])
print(json.dumps(result, indent=2))
PY
