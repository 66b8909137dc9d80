#!/usr/bin/python3
"""How `mavis refine` grows with the frame count (docs/recon.md, "Scaling").

  benchmarks/recon/refine_scaling.py [--mavis build/mavis] [--frames 100 300 1000]
      [--work /tmp/mavis_refine_scaling] [--out benchmarks/results/refine_scaling.json]
      [--label mavis] [--timeout 3600]

Orbits of one column (instance 101 of the `small` preset, seed 1), captured with
`mavis capture --orbit 101 --pose-noise 0.05,1 --seed 1 --no-lidar --no-imu` at the frame rate
that gives each frame count (the orbit takes 90.6 s at 0.5 m/s; the default 10 Hz gives 906
frames), then `mavis refine --log LOG --out OUT` with default options on every frame, timed
around the process. Captures are cached in WORK (keyed by their command line). Per frame
count the JSON row has frames, candidate and verified pairs, the stage's seconds per phase,
the process's wall time, frames refined, bundle-adjustment rounds (iterations, seconds,
solver), and the accuracy against poses_gt.tum: median / p95 in metres and degrees, raw and
after the similarity alignment (`refined_aligned`). Rows are merged by (label, frames), so a
run with `--mavis OLD_BINARY --label before` sits beside the current one. The machine entry
records the CPU model (lscpu), cores and the load average at start, end and sampled every
10 s during each refine.
"""
import argparse
import json
import math
import os
import shlex
import subprocess
import sys
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ORBIT_SECONDS = 90.605  # the orbit of column 101 of small/seed 1 at the default 0.5 m/s
INSTANCE = 101


def load():
    return list(os.getloadavg())


def cpu_model():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return "unknown"


def run(cmd, log_path=None, timeout=None):
    print("+", " ".join(shlex.quote(c) for c in cmd), flush=True)
    if log_path:
        with open(log_path, "w") as log:
            return subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, timeout=timeout).returncode
    return subprocess.run(cmd, timeout=timeout).returncode


def ensure_capture(mavis, work, site, frames):
    # ceil(ORBIT_SECONDS * fps) frames are taken; aim half a frame below the count.
    fps = round((frames - 0.5) / ORBIT_SECONDS, 6)
    log = os.path.join(work, "cap%d" % frames)
    cmd = [mavis, "--quiet", "capture", "--site", site, "--orbit", str(INSTANCE), "--out", log, "--pose-noise",
           "0.05,1", "--fps", str(fps), "--seed", "1", "--no-lidar", "--no-imu"]
    recipe = " ".join(cmd[2:])
    recipe_file = os.path.join(work, "cap%d.recipe" % frames)
    if not (os.path.isfile(os.path.join(log, "poses_gt.tum")) and os.path.isfile(recipe_file)
            and open(recipe_file).read() == recipe):
        subprocess.run(["rm", "-rf", log], check=True)
        if run(cmd) != 0:
            sys.exit("capture of %d frames failed" % frames)
        with open(recipe_file, "w") as f:
            f.write(recipe)
    return log, fps, recipe


def accuracy(a):
    return {k: a[k] for k in ("median_m", "p95_m", "median_deg", "p95_deg")}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mavis", default=os.path.join(ROOT, "build", "mavis"))
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 300, 1000])
    ap.add_argument("--work", default="/tmp/mavis_refine_scaling")
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "refine_scaling.json"))
    ap.add_argument("--label", default="mavis")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per refine before it is stopped")
    args = ap.parse_args()
    mavis = os.path.abspath(args.mavis)
    os.makedirs(args.work, exist_ok=True)
    site = os.path.join(args.work, "site")
    if not os.path.isfile(os.path.join(site, "site.json")):
        if run([mavis, "--quiet", "site", "generate", "--preset", "small", "--seed", "1", "--out", site]) != 0:
            sys.exit("site generation failed")

    doc = {}
    if os.path.isfile(args.out):
        try:
            doc = json.load(open(args.out))
        except ValueError:
            doc = {}
    rows = [r for r in doc.get("results", []) if not (r.get("label") == args.label and r.get("frames") in args.frames)]
    for frames in args.frames:
        log, fps, recipe = ensure_capture(mavis, args.work, site, frames)
        out = os.path.join(args.work, "%s_refine%d" % (args.label, frames))
        subprocess.run(["rm", "-rf", out], check=True)
        samples, stop = [], threading.Event()

        def sample():
            while not stop.wait(10.0):
                samples.append(os.getloadavg()[0])

        sampler = threading.Thread(target=sample, daemon=True)
        load_start = load()
        sampler.start()
        start = time.monotonic()
        cmd = [mavis, "refine", "--log", log, "--out", out]
        try:
            rc = run(cmd, os.path.join(args.work, "%s_refine%d.log" % (args.label, frames)), args.timeout)
        except subprocess.TimeoutExpired:
            rc = "timeout"
        wall = time.monotonic() - start
        stop.set()
        sampler.join()
        row = {"label": args.label, "frames": frames, "fps": fps, "capture": "mavis " + recipe,
               "command": "mavis refine --log LOG --out OUT", "wall_seconds": round(wall, 2),
               "load_start": load_start, "load_end": load(),
               "load_1min_mean": round(sum(samples) / len(samples), 2) if samples else None}
        if rc != 0:
            row["failed"] = rc
            print("refine of %d frames: %s after %.0f s" % (frames, rc, wall))
        else:
            m = json.load(open(os.path.join(out, "metrics.json")))
            acc = m["accuracy"]
            row.update({
                "frames": m["kept_by_triage"],
                "candidate_pairs": m["candidate_pairs"],
                "verified_pairs": m["verified_pairs"],
                "prior_conflict_pairs": m["prior_conflict_pairs"],
                "tracks": m["tracks"],
                "points": m["points"],
                "refined": m["refined"],
                "unrefined": len(m["unrefined"]),
                "seconds": m["seconds"],
                "bundle_adjustment_rounds": [{k: r[k] for k in ("iterations", "seconds", "solver", "points",
                                                                "residuals", "termination") if k in r}
                                             for r in m["refinement"]["rounds"]],
                "reprojection_mean_px": m["reprojection"]["mean_px"],
                "observations": m["reprojection"]["observations"],
                "prior": accuracy(acc["prior"]),
                "refined_error": accuracy(acc["refined"]),
                "refined_aligned_error": accuracy(acc["refined_aligned"]),
            })
            if row["frames"] != frames:
                print("note: asked for %d frames, the capture has %d" % (frames, row["frames"]))
            s = m["seconds"]
            print("%5d frames: %6.1f s (features %.1f, matching %.1f, adjustment %.1f), %d pairs, refined %d, "
                  "median %.4f m %.4f deg (aligned %.4f m %.4f deg), load %.2f -> %.2f" % (
                      row["frames"], wall, s["features"], s["matching"], s["bundle_adjustment"],
                      m["candidate_pairs"], m["refined"], acc["refined"]["median_m"], acc["refined"]["median_deg"],
                      acc["refined_aligned"]["median_m"], acc["refined_aligned"]["median_deg"], load_start[0],
                      row["load_end"][0]))
        rows.append(row)
        rows.sort(key=lambda r: (r.get("label", ""), r.get("frames", 0)))
        doc = {"machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "load_at_write": load()},
               "description": "mavis refine on orbits of column 101 (small preset, seed 1), pose noise 5 cm / 1 deg "
                              "RMS, default options, all frames; wall_seconds measured around the process",
               "results": rows}
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
