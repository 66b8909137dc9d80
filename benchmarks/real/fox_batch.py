#!/usr/bin/python3
"""fox end to end as a user runs it: real photos through the post-flight batch (docs/pipeline.md).

  benchmarks/real/fox_batch.py [--mavis build/mavis] [--data ../shared/data/fox]
      [--out benchmarks/results/fox_batch.json] [--work DIR] [--iterations 2000]

1. `mavis import --from nerfstudio --perturb 2%,1`: the 50 photos undistorted into the log, COLMAP's
   poses moved by 2 % of the camera positions' RMS radius and turned by 1 degree (seeded); the
   COLMAP poses become the log's ground truth.
2. `mavis run` of a batch with only `log: {path}` (no instances: the whole scene) and the splat
   iterations: triage -> refine -> splat/0 -> report, cold; then the same command again (cached).
3. Reads refine's and splat's metrics.json: poses against COLMAP's (raw, and after the Umeyama
   similarity that fixes the gauge), reprojection error, frames refined, held-out PSNR/SSIM.

Every time is of the whole process (start, image decoding, writing). Writes the JSON with the
machine and prints a summary. Exits 0 with a note when the dataset is absent.
"""
import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def machine():
    model = ""
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "load_before": os.getloadavg()[0], "system": platform.platform()}


def timed(cmd):
    start = time.monotonic()
    run = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.monotonic() - start
    if run.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({run.returncode}):\n{run.stderr[-2000:]}")
    return seconds, run.stdout


def stage_metrics(work, stage):
    folder = os.path.join(work, stage)
    keys = [k for k in os.listdir(folder) if not k.startswith(".")]
    if len(keys) != 1:
        sys.exit(f"{folder}: expected one result, found {keys}")
    with open(os.path.join(folder, keys[0], "metrics.json")) as f:
        return json.load(f)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mavis", default=os.path.join(ROOT, "build", "mavis"))
    p.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data", "fox"))
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "fox_batch.json"))
    p.add_argument("--work", help="keep the log and work folder here (default: a temporary folder)")
    p.add_argument("--iterations", type=int, default=2000)
    a = p.parse_args()
    if not os.path.isfile(os.path.join(a.data, "transforms.json")):
        print(f"fox_batch: {a.data} is absent; nothing measured")
        return
    temp = None if a.work else tempfile.TemporaryDirectory(prefix="fox_batch_")
    work = a.work or temp.name
    os.makedirs(work, exist_ok=True)
    log, runs = os.path.join(work, "log"), os.path.join(work, "work")
    info = {"machine": machine(), "data": os.path.abspath(a.data)}

    import_cmd = [a.mavis, "--quiet", "import", "--from", "nerfstudio", "--in", a.data, "--out", log,
                  "--perturb", "2%,1", "--seed", "1", "--force"]
    import_s, _ = timed(import_cmd)
    with open(os.path.join(log, "capture.json")) as f:
        capture = json.load(f)
    config = os.path.join(work, "fox.yaml")
    with open(config, "w") as f:
        f.write(f"name: fox\nlog: {{path: {log}}}\nsplat: {{iterations: {a.iterations}}}\n")
    run_cmd = [a.mavis, "--quiet", "run", config, "--work", runs]
    cold_s, _ = timed(run_cmd)
    cached_s, out = timed(run_cmd)
    if "(4 cached, 0 run)" not in out:
        sys.exit(f"the rerun was not fully cached:\n{out}")

    triage = stage_metrics(runs, "triage")
    refine = stage_metrics(runs, "refine")
    splat = stage_metrics(runs, "splat/0")
    radius = capture["import"]["perturbed"]["camera_radius"]
    acc = refine["accuracy"]
    summary = {
        "frames": refine["frames"],
        "kept_by_triage": triage["kept"],
        "refined": refine["refined"],
        "unrefined": refine["unrefined"],
        "mean_reprojection_px": refine["reprojection"]["mean_px"],
        "camera_radius": radius,
        "scene": refine["scene"],
        "prior_median_m": acc["prior"]["median_m"],
        "raw_median_m": acc["refined"]["median_m"],
        "raw_median_pct_radius": 100 * acc["refined"]["median_m"] / radius,
        "raw_median_deg": acc["refined"]["median_deg"],
        "aligned_median_m": acc["refined_aligned"]["median_m"],
        "aligned_median_pct_radius": 100 * acc["refined_aligned"]["median_m"] / radius,
        "aligned_median_deg": acc["refined_aligned"]["median_deg"],
        "gauge": acc["refined_aligned"]["alignment"],
        "splat_iterations": splat["iterations"],
        "splat_psnr": splat["psnr"],
        "splat_ssim": splat["ssim"],
        "splat_test_views": splat["test_views"],
        "splat_train_views": splat["train_views"],
        "splat_gaussians": splat["gaussians"],
        "splat_resolution": [capture["camera"]["width"], capture["camera"]["height"]],
    }
    info.update({
        "commands": [" ".join(import_cmd), " ".join(run_cmd) + "   (twice: cold, then cached)"],
        "seconds": {"import": import_s, "batch_cold": cold_s, "batch_cached": cached_s,
                    "triage": triage.get("seconds"), "refine": refine["seconds"], "splat": splat["seconds"]},
        "summary": summary,
        "leaves_out": "half-size photos (540 x 960); the perturbation is synthetic (COLMAP's poses are the truth); "
                      "one held-out view in eight; the machine's other load is in machine.load_before",
    })
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(info, f, indent=2)
        f.write("\n")
    print(f"fox: import {import_s:.1f} s, batch {cold_s:.1f} s cold, {cached_s:.2f} s cached")
    print(f"  triage kept {triage['kept']} of {refine['frames']}; refined {refine['refined']}, "
          f"{summary['mean_reprojection_px']:.3f} px mean reprojection")
    print(f"  poses vs COLMAP: raw {summary['raw_median_pct_radius']:.3f} % of the radius / "
          f"{summary['raw_median_deg']:.3f} deg, aligned {summary['aligned_median_pct_radius']:.3f} % / "
          f"{summary['aligned_median_deg']:.3f} deg (median); prior 2 % / 1 deg")
    print(f"  splat {splat['iterations']} it.: {splat['psnr']:.2f} dB, SSIM {splat['ssim']:.3f} on "
          f"{splat['test_views']} held-out views; wrote {a.out}")


if __name__ == "__main__":
    main()
