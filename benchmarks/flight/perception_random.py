#!/usr/bin/env python3
"""Segmentation on buildings it was not tuned on: the `random` preset over fixed seeds.

Per seed, as a user would run it: `mavis site generate --preset random`, `mavis survey` (the
LiDAR mapping flight: occlusion shadows, drift, range noise), `mavis segment --truth` on the
survey map (whose labels come from the mesh). Sites and maps are cached in --work; segment
always reruns. Writes per-seed metrics, the mean and the worst seed, and the recall per kind
of structure the generator built (site.json "features": pilaster, h_column, recess_wall, ...).

  python3 benchmarks/flight/perception_random.py [--mavis build/mavis] [--seeds 20]
      [--work /tmp/perception_random] [--out benchmarks/results/perception_random.json]
"""
import argparse
import collections
import json
import os
import platform
import subprocess
import sys
import time


def run(cmd):
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def cpu_model():
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mavis", default="build/mavis")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first", type=int, default=1)
    ap.add_argument("--work", default="/tmp/perception_random")
    ap.add_argument("--out", default="benchmarks/results/perception_random.json")
    ap.add_argument("--segment-args", default="", help="extra arguments for mavis segment")
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    keys = [("ground", "f1"), ("roof", "f1"), ("column", "f1"), ("wall", "f1"), ("wall_extraction_ratio", None)]
    runs, kinds = [], collections.defaultdict(lambda: [0, 0])
    for seed in range(args.first, args.first + args.seeds):
        site, survey, seg = (os.path.join(args.work, f"{name}{seed}") for name in ("site", "survey", "segment"))
        if not os.path.exists(os.path.join(site, "site.json")):
            run([args.mavis, "--quiet", "site", "generate", "--preset", "random", "--seed", str(seed),
                 "--texture-size", "64", "--out", site])
        if not os.path.exists(os.path.join(survey, "map.ply")):
            run([args.mavis, "--quiet", "survey", "--site", site, "--out", survey])
        start = time.time()
        run([args.mavis, "--quiet", "segment", "--map", os.path.join(survey, "map.ply"), "--truth",
             os.path.join(survey, "map.ply"), "--out", seg] + args.segment_args.split())
        seconds = time.time() - start
        with open(os.path.join(seg, "metrics.json")) as f:
            stage = json.load(f)
        m = stage["metrics"]
        with open(os.path.join(site, "site.json")) as f:
            s = json.load(f)
        missed = set(m["column"]["missed_truth_ids"]) | set(m["wall"]["missed_truth_ids"])
        unobserved = set(m["column"].get("unobserved_truth_ids", [])) | set(m["wall"].get("unobserved_truth_ids", []))
        found = {}
        for feature in s.get("features", []):
            if feature["instance"] < 0 or feature["instance"] in unobserved:
                continue
            ok = feature["instance"] not in missed
            kinds[feature["kind"]][0] += ok
            kinds[feature["kind"]][1] += 1
            found.setdefault(feature["kind"], []).append([feature["instance"], ok])
        row = {"seed": seed, "seconds": round(seconds, 2), "points": stage["points"],
               "size": [round(v, 2) for v in s["bounds_max"]],
               "instances": {c: sum(1 for i in s["instances"] if i["class"] == c) for c in ("column", "wall")},
               "features_found": found}
        for cls, k in keys:
            row[cls] = m[cls][k] if k else m[cls]
        row["wall_predicted"], row["column_predicted"] = m["wall"]["predicted"], m["column"]["predicted"]
        row["missed"] = sorted(missed)
        row["unobserved"] = sorted(unobserved)  # truth instances with < 200 map points: not scored
        runs.append(row)
        print(json.dumps({k: row[k] for k in ("seed", "ground", "roof", "column", "wall", "wall_extraction_ratio",
                                              "missed", "unobserved", "seconds")}), file=sys.stderr)
    summary = {}
    for cls, _ in keys:
        values = [r[cls] for r in runs]
        worst = min(runs, key=lambda r: r[cls])
        summary[cls] = {"mean": sum(values) / len(values), "worst": worst[cls], "worst_seed": worst["seed"]}
    result = {
        "command": " ".join([os.path.basename(sys.argv[0])] + sys.argv[1:]),
        "machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "load_average": os.getloadavg()[0]},
        "maps": "mavis site generate --preset random --seed N; mavis survey (defaults); labels from the mesh",
        "summary": summary,
        "recall_by_kind": {k: {"found": v[0], "of": v[1]} for k, v in sorted(kinds.items())},
        "runs": runs,
    }
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    os.replace(tmp, args.out)
    print(json.dumps({"summary": summary, "recall_by_kind": result["recall_by_kind"]}, indent=1))


if __name__ == "__main__":
    main()
