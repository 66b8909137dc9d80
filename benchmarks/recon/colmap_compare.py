#!/usr/bin/env python3
"""COLMAP beside mavis refine on one capture log: COLMAP's own SIFT features, sequential
matching, point_triangulator from the prior poses (poses.tum), bundle_adjuster, then a
similarity alignment to the prior camera centres (COLMAP 3.8's bundle_adjuster has no pose
prior, so the priors fix its gauge this way). Accuracy against poses_gt.tum and wall times go
into the benchmark JSON as row NAME (rows of other names are kept).

  benchmarks/recon/colmap_compare.py --log LOG --work /tmp/colmap_small \
      --json benchmarks/results/recon.json --name colmap_small
"""
import argparse
import csv
import json
import math
import os
import shutil
import sqlite3
import subprocess
import time


def read_tum(path):
    poses = {}
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        v = [float(x) for x in line.split()]
        poses[round(v[0], 6)] = (v[1:4], [v[7], v[4], v[5], v[6]])  # centre, q (w x y z) world_from_cam
    return poses


def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return [w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2]


def qconj(q):
    return [q[0], -q[1], -q[2], -q[3]]


def qrot(q, v):
    return qmul(qmul(q, [0.0] + list(v)), qconj(q))[1:]


def angle_deg(qa, qb):
    d = abs(sum(x * y for x, y in zip(qa, qb))) / math.sqrt(sum(x * x for x in qa) * sum(x * x for x in qb))
    return math.degrees(2 * math.acos(min(1.0, d)))


def percentile(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * len(v)))] if v else 0.0


def stats(metres, degrees):
    return {"median_m": percentile(metres, 0.5), "p95_m": percentile(metres, 0.95),
            "median_deg": percentile(degrees, 0.5), "p95_deg": percentile(degrees, 0.95)}


def run(args, timings, key):
    start = time.monotonic()
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    timings[key] = timings.get(key, 0.0) + time.monotonic() - start


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", required=True)
    ap.add_argument("--work", required=True, help="scratch folder (replaced)")
    ap.add_argument("--json", required=True)
    ap.add_argument("--name", required=True)
    ap.add_argument("--overlap", type=int, default=10, help="sequential matching overlap")
    ap.add_argument("--max-features", type=int, default=4000)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()

    log = os.path.abspath(a.log)
    capture = json.load(open(os.path.join(log, "capture.json")))
    cam = capture["camera"]
    if cam["model"] not in ("OPENCV", "PINHOLE"):
        raise SystemExit(f"{log}: camera model {cam['model']} not handled here")
    params = list(cam["params"])
    # Our pixel centres are at integers (OpenCV), COLMAP's at .5.
    params[2] += 0.5
    params[3] += 0.5
    frames = list(csv.DictReader(open(os.path.join(log, "frames.csv"))))
    prior = read_tum(os.path.join(log, "poses.tum"))
    truth = read_tum(os.path.join(log, "poses_gt.tum"))
    by_name = {f["image"]: round(float(f["timestamp"]), 6) for f in frames}

    shutil.rmtree(a.work, ignore_errors=True)
    os.makedirs(a.work)
    db = os.path.join(a.work, "database.db")
    with open(os.path.join(a.work, "images.txt"), "w") as f:
        f.write("\n".join(fr["image"] for fr in frames) + "\n")
    timings = {}
    load_start = " ".join(f"{x:.2f}" for x in os.getloadavg())
    threads = str(a.threads)
    run(["colmap", "feature_extractor", "--database_path", db, "--image_path", log,
         "--image_list_path", os.path.join(a.work, "images.txt"), "--ImageReader.camera_model", cam["model"],
         "--ImageReader.single_camera", "1", "--ImageReader.camera_params", ",".join(repr(p) for p in params),
         "--SiftExtraction.use_gpu", "0", "--SiftExtraction.num_threads", threads,
         "--SiftExtraction.max_num_features", str(a.max_features)], timings, "features")
    run(["colmap", "sequential_matcher", "--database_path", db, "--SiftMatching.use_gpu", "0",
         "--SiftMatching.num_threads", threads, "--SequentialMatching.overlap", str(a.overlap)], timings, "matching")

    # The prior model: every image at its poses.tum pose, no points.
    ids = {name: image_id for image_id, name in sqlite3.connect(db).execute("SELECT image_id, name FROM images")}
    prior_dir = os.path.join(a.work, "prior")
    os.makedirs(prior_dir)
    with open(os.path.join(prior_dir, "cameras.txt"), "w") as f:
        f.write(f"1 {cam['model']} {cam['width']} {cam['height']} {' '.join(repr(p) for p in params)}\n")
    with open(os.path.join(prior_dir, "images.txt"), "w") as f, open(os.path.join(a.work, "ref.txt"), "w") as ref:
        for name, image_id in sorted(ids.items(), key=lambda kv: kv[1]):
            centre, q = prior[by_name[name]]
            qc = qconj(q)
            t = [-x for x in qrot(qc, centre)]
            f.write(f"{image_id} {' '.join(repr(x) for x in qc)} {' '.join(repr(x) for x in t)} 1 {name}\n\n")
            ref.write(f"{name} {' '.join(repr(x) for x in centre)}\n")
    open(os.path.join(prior_dir, "points3D.txt"), "w").close()
    fixed_camera = ["--BundleAdjustment.refine_focal_length", "0", "--BundleAdjustment.refine_principal_point", "0",
                    "--BundleAdjustment.refine_extra_params", "0"]
    for d in ("tri", "ba", "aligned", "txt"):
        os.makedirs(os.path.join(a.work, d))
    run(["colmap", "point_triangulator", "--database_path", db, "--image_path", log, "--input_path", prior_dir,
         "--output_path", os.path.join(a.work, "tri"), "--Mapper.ba_refine_focal_length", "0",
         "--Mapper.ba_refine_principal_point", "0", "--Mapper.ba_refine_extra_params", "0",
         "--Mapper.num_threads", threads], timings, "point_triangulator")
    run(["colmap", "bundle_adjuster", "--input_path", os.path.join(a.work, "tri"), "--output_path",
         os.path.join(a.work, "ba")] + fixed_camera, timings, "bundle_adjuster")
    run(["colmap", "model_aligner", "--input_path", os.path.join(a.work, "ba"), "--output_path",
         os.path.join(a.work, "aligned"), "--ref_images_path", os.path.join(a.work, "ref.txt"), "--ref_is_gps", "0",
         "--alignment_type", "custom", "--robust_alignment", "1", "--robust_alignment_max_error", "0.2"],
        timings, "align_to_priors")
    subprocess.run(["colmap", "model_converter", "--input_path", os.path.join(a.work, "aligned"), "--output_path",
                    os.path.join(a.work, "txt"), "--output_type", "TXT"], check=True, stdout=subprocess.DEVNULL)

    pm, pd, rm, rd = [], [], [], []
    lines = [l for l in open(os.path.join(a.work, "txt", "images.txt")) if not l.startswith("#")]
    registered = 0
    for line in lines[0::2]:
        v = line.split()
        if len(v) < 10:
            continue
        registered += 1
        q = [float(x) for x in v[1:5]]
        t = [float(x) for x in v[5:8]]
        ts = by_name[v[9]]
        wq = qconj(q)
        centre = [-x for x in qrot(wq, t)]
        gc, gq = truth[ts]
        pc, pq = prior[ts]
        rm.append(math.dist(centre, gc))
        rd.append(angle_deg(wq, gq))
        pm.append(math.dist(pc, gc))
        pd.append(angle_deg(pq, gq))
    errors = []
    for line in open(os.path.join(a.work, "txt", "points3D.txt")):
        if line.startswith("#"):
            continue
        v = line.split()
        errors += [float(v[7])] * ((len(v) - 8) // 2)  # the point's mean error, once per observation
    row = {"name": a.name, "log": log, "tool": "COLMAP 3.8 (CPU)", "images": len(frames), "refined_images": registered,
           "points": sum(1 for l in open(os.path.join(a.work, "txt", "points3D.txt")) if not l.startswith("#")),
           "prior": stats(pm, pd), "refined": stats(rm, rd),
           "reprojection": {"mean_px": sum(errors) / len(errors) if errors else 0.0, "observations": len(errors)},
           "stage_seconds": timings, "wall_seconds": sum(timings.values()),
           "load_average_start": load_start, "load_average": " ".join(f"{x:.2f}" for x in os.getloadavg()),
           "settings": f"own SIFT (max {a.max_features}), sequential matcher overlap {a.overlap}, point_triangulator "
                       "from poses.tum, bundle_adjuster with the camera fixed, model_aligner to the prior centres"}
    doc = {"results": []}
    if os.path.exists(a.json):
        doc = json.load(open(a.json))
    doc["results"] = [r for r in doc.get("results", []) if r.get("name") != a.name] + [row]
    tmp = a.json + ".tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")
    os.replace(tmp, a.json)
    print(json.dumps(row, indent=2))


if __name__ == "__main__":
    main()
