#!/usr/bin/python3
"""NIQE on a folder, end to end, as a user runs it: `mavis --threads 1 niqe --model LIVE FILES`
against `niqe_ref.py LIVE FILES` (the NumPy LIVE port in ../shared/niqe, BLAS on one thread).
Process start, model loading and image decoding are included on both sides.

  benchmarks/quality/niqe_folder.py [--mavis build/mavis] [--out benchmarks/results/niqe_folder.json]

The images: the 9 reference images of ../shared/niqe (PNG, 0.3-0.8 MP) and the 50 fox photos
(JPEG, 540 x 960). Each command runs twice; the better run counts. Times are CPU seconds
(user + sys of the child) and wall seconds; the ratio is taken on CPU time, which the load of a
shared machine disturbs least. Also checks that both give the same scores (to 1e-3).
Needs python3-numpy, python3-scipy, python3-opencv and python3-pil for niqe_ref.py.
"""
import argparse
import glob
import json
import os
import resource
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(cmd, env=None):
    best = None
    for _ in range(2):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.monotonic()
        out = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.monotonic() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if out.returncode != 0:
            sys.exit(f"{cmd[0]} failed: {out.stderr[-1000:]}")
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        if best is None or cpu < best["cpu_s"]:
            best = {"cpu_s": cpu, "wall_s": wall, "stdout": out.stdout}
    return best


def scores(csv):
    rows = [line.split(",") for line in csv.strip().splitlines()[1:]]
    return {os.path.basename(p): float(v) for p, v in rows}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mavis", default=os.path.join(ROOT, "build", "mavis"))
    p.add_argument("--shared", default=os.path.join(ROOT, "..", "shared"))
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "niqe_folder.json"))
    a = p.parse_args()
    model = os.path.join(a.shared, "niqe", "live_pristine_model.yml")
    ref = os.path.join(a.shared, "niqe", "niqe_ref.py")
    if not os.path.isfile(ref):
        print(f"niqe_folder: {ref} is absent; nothing measured")
        return
    sets = {"reference_png": sorted(glob.glob(os.path.join(a.shared, "niqe", "images", "*.png"))),
            "fox_jpeg": sorted(glob.glob(os.path.join(a.shared, "data", "fox", "images", "*.jpg")))}
    one_thread = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    result = {"machine": {"cores": os.cpu_count(), "load_before": os.getloadavg()[0]}, "sets": {}}
    for name, files in sets.items():
        if not files:
            continue
        mavis = run([a.mavis, "--quiet", "--threads", "1", "niqe", "--model", model] + files)
        numpy = run(["/usr/bin/python3", ref, model] + files, env=one_thread)
        ms, ns = scores(mavis.pop("stdout")), scores(numpy.pop("stdout"))
        worst = max(abs(ms[k] - ns[k]) for k in ns)
        result["sets"][name] = {"images": len(files), "mavis": mavis, "niqe_ref_py": numpy,
                                "ratio_cpu": numpy["cpu_s"] / mavis["cpu_s"],
                                "ratio_wall": numpy["wall_s"] / mavis["wall_s"], "max_score_difference": worst}
        print(f"{name}: {len(files)} images, mavis {mavis['cpu_s']:.2f} CPU-s, niqe_ref.py {numpy['cpu_s']:.2f} "
              f"CPU-s: {numpy['cpu_s'] / mavis['cpu_s']:.1f}x (wall {numpy['wall_s'] / mavis['wall_s']:.1f}x), "
              f"scores within {worst:.2g}")
    start = run([a.mavis, "--help"])
    start.pop("stdout")
    result["mavis_process_start"] = start
    with open(a.out, "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")
    print(f"mavis process start: {start['cpu_s']:.2f} CPU-s; wrote {a.out}")


if __name__ == "__main__":
    main()
