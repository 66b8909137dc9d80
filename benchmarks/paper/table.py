#!/usr/bin/python3
"""The paper-style table of a batch's models (issue 18): per instance PSNR and SSIM, full frame
and inside the instance's mask, Gaussians, iterations and the splat stage's time; then the mean
and the best, and the time of every stage of the batch.

  benchmarks/paper/table.py --work WORK [--out benchmarks/results/paper.json] [--cores N]

Reads WORK/run.json and, per stage, the newest result (WORK/<stage>/<key>/manifest.json by its
start time), so it works on any batch's work folder (the demo's too) on the local executor or
Slurm. CPU-hours are stage wall time x the cores each stage had (--cores, default this
machine's); the stages do not record their own CPU time.
"""
import argparse
import glob
import json
import os
import sys


def newest(work, stage):
    found = []
    for path in glob.glob(os.path.join(work, stage, "*", "manifest.json")):
        with open(path) as f:
            m = json.load(f)
        found.append((m.get("timings", {}).get("started", ""), m))
    return max(found, key=lambda t: t[0])[1] if found else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", required=True)
    ap.add_argument("--out", help="JSON file to write the table to")
    ap.add_argument("--cores", type=int, default=os.cpu_count())
    a = ap.parse_args()
    run = os.path.join(a.work, "run.json")
    if not os.path.isfile(run):
        sys.exit(f"table.py: {run}: no run recorded (run `mavis run` first)")
    with open(run) as f:
        stages = json.load(f)["stages"]
    rows, seconds = [], {}
    for stage in sorted(stages, key=lambda s: (len(s), s)):
        m = newest(a.work, stage)
        if m is None:
            print(f"table.py: stage {stage} has no result yet", file=sys.stderr)
            continue
        seconds[stage] = m.get("timings", {}).get("seconds", 0.0)
        if m.get("type") != "splat":
            continue
        inst = m.get("parameters", {}).get("instance", {})
        met = m.get("metrics", {})
        rows.append({"stage": stage, "instance": inst.get("id"), "class": inst.get("class", "scene"),
                     "psnr": met.get("psnr"), "ssim": met.get("ssim"), "psnr_masked": met.get("psnr_masked"),
                     "ssim_masked": met.get("ssim_masked"), "gaussians": met.get("gaussians"),
                     "iterations": met.get("iterations"), "test_views": met.get("test_views"),
                     "seconds": seconds[stage]})
    if not rows:
        sys.exit(f"table.py: {a.work} has no splat results")
    fmt = lambda v, spec: "—" if v is None else format(v, spec)
    print("| instance | class | PSNR | SSIM | PSNR masked | SSIM masked | Gaussians | iterations | test views | splat s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['instance']} | {r['class']} | {fmt(r['psnr'], '.2f')} | {fmt(r['ssim'], '.3f')} | "
              f"{fmt(r['psnr_masked'], '.2f')} | {fmt(r['ssim_masked'], '.3f')} | {r['gaussians']} | "
              f"{r['iterations']} | {r['test_views']} | {r['seconds']:.0f} |")
    summary = {}
    for key in ("psnr", "psnr_masked", "ssim", "ssim_masked"):
        values = [r[key] for r in rows if r[key] is not None]
        if values:
            summary[key] = {"mean": sum(values) / len(values), "best": max(values), "n": len(values)}
    total = sum(seconds.values())
    summary["stage_seconds"] = total
    summary["cpu_hours"] = total * a.cores / 3600
    summary["cores"] = a.cores
    for key in ("psnr", "psnr_masked"):
        if key in summary:
            s = summary[key]
            print(f"\n{key}: mean {s['mean']:.2f} dB, best {s['best']:.2f} dB over {s['n']} models", end="")
    print(f"\nstages: {total:.0f} s of stage time, {summary['cpu_hours']:.2f} CPU-hours at {a.cores} cores")
    if a.out:
        doc = {"work": os.path.abspath(a.work), "rows": rows, "summary": summary, "stage_seconds": seconds}
        tmp = a.out + ".tmp"
        with open(tmp, "w") as f:
            json.dump(doc, f, indent=1)
        os.replace(tmp, a.out)


if __name__ == "__main__":
    main()
