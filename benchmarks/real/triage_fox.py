#!/usr/bin/python3
"""Triage on real photos: the default (combined) policy of `mavis triage` on the fox dataset
(../shared/data/fox: 50 handheld phone photos, 540 x 960 JPEG, instant-ngp transforms.json with
a per-frame Laplacian-variance `sharpness`), checked against signals mavis did not compute
(docs/quality.md, "Triage on real photos").

  benchmarks/real/triage_fox.py [--mavis build/mavis] [--data ../shared/data/fox]
      [--out benchmarks/results/triage_fox.json] [--work DIR]

1. The originals: Spearman rank correlation of the dataset's `sharpness` with mavis's
   `sharpness` and `relative_sharpness` columns (and NIQE), and which frames the policy drops.
2. For each known kernel (Gaussian sigma 1, 2, 3 px; linear motion blur of 5, 9, 15 px at
   0, 30, 90 and 135 degrees), a copy of the dataset in which every 4th frame (index 1, 5,
   ..., 49: 13 of 50) is replaced by its blurred version, so every blurred frame has sharp
   neighbours. Blurred frames get seeded Gaussian noise of the originals' median noise level
   (Immerkaer's estimate) back, since the blur removes the sensor noise a real blurred photo
   keeps, and are stored as PNG (no second JPEG pass). Recall = blurred frames dropped /
   blurred frames; precision = dropped frames that are blurred / dropped frames.
3. NIQE's own rank correlation with blur strength (0 = the original) per kernel family, pooled
   over the blurred frames and within each frame, beside the same for relative sharpness.
4. The neighbour order: the originals and two blurred copies again with the files renamed in a
   seeded random order (the importer orders frames by file name, triage compares each frame
   with its neighbours in that order).

Each variant is imported with `mavis import --from nerfstudio` and scored with `mavis triage`
(default policy), both timed end to end. Writes the JSON (machine, commands, figures, timings)
and prints a table. If the dataset is absent it says so and exits 0 (like the tests that need
../shared). Needs python3-numpy and python3-opencv; the temporary folder is removed unless
--work is given.
"""
import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SEED = 1
BLUR_EVERY, BLUR_OFFSET = 4, 1
GAUSS_SIGMAS = [1.0, 2.0, 3.0]
MOTION_LENGTHS = [5, 9, 15]
MOTION_ANGLES = [0, 30, 90, 135]  # degrees, counter-clockwise from the image x axis
SHUFFLED = ["original", "gauss_s2", "motion_l9_a0"]  # also run with the files renamed in a seeded random order
LOAD_AT_START = os.getloadavg()[0]


# ---------------------------------------------------------------- statistics
def ranks(x):
    """Average ranks (ties share the mean rank), 1-based."""
    x = np.asarray(x, float)
    order = np.argsort(x, kind="mergesort")
    r = np.empty(len(x))
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and x[order[j + 1]] == x[order[i]]:
            j += 1
        r[order[i:j + 1]] = (i + j) / 2.0 + 1
        i = j + 1
    return r


def spearman(a, b):
    ra, rb = ranks(a), ranks(b)
    ra -= ra.mean()
    rb -= rb.mean()
    d = math.sqrt((ra * ra).sum() * (rb * rb).sum())
    return float((ra * rb).sum() / d) if d > 0 else float("nan")


# ---------------------------------------------------------------- kernels
def motion_kernel(length, angle_deg):
    """A line of `length` px at `angle_deg`, drawn with 16x supersampled bilinear splats, sum 1."""
    size = int(math.ceil(length)) + 2
    size += 1 - size % 2
    k = np.zeros((size, size))
    c = size // 2
    a = math.radians(angle_deg)
    samples = 16 * int(math.ceil(length))
    for s in range(samples):
        t = (s + 0.5) / samples * length - length / 2.0
        x, y = c + t * math.cos(a), c - t * math.sin(a)  # image y points down
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        k[y0, x0] += (1 - fx) * (1 - fy)
        k[y0, x0 + 1] += fx * (1 - fy)
        k[y0 + 1, x0] += (1 - fx) * fy
        k[y0 + 1, x0 + 1] += fx * fy
    return k / k.sum()


def kernels():
    out = []
    for s in GAUSS_SIGMAS:
        out.append({"name": f"gauss_s{s:g}", "kind": "gaussian", "sigma_px": s, "family": "gaussian", "strength": s})
    for angle in MOTION_ANGLES:
        for length in MOTION_LENGTHS:
            out.append({"name": f"motion_l{length}_a{angle}", "kind": "motion", "length_px": length, "angle_deg": angle,
                        "family": f"motion_a{angle}", "strength": length})
    return out


def blur(img, k):
    if k["kind"] == "gaussian":
        return cv2.GaussianBlur(img.astype(np.float32), (0, 0), k["sigma_px"], borderType=cv2.BORDER_REFLECT)
    return cv2.filter2D(img.astype(np.float32), -1, motion_kernel(k["length_px"], k["angle_deg"]).astype(np.float32),
                        borderType=cv2.BORDER_REFLECT)


def noise_sigma(grey):
    """Immerkaer (1996) fast noise estimate, grey levels."""
    m = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float64)
    r = cv2.filter2D(grey.astype(np.float64), -1, m)[1:-1, 1:-1]
    return math.sqrt(math.pi / 2) / (6.0 * r.size) * np.abs(r).sum()


# ---------------------------------------------------------------- running mavis
def timed(cmd, timings, label):
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if p.returncode != 0:
        sys.exit(f"triage_fox: {' '.join(cmd)} failed ({p.returncode}):\n{p.stderr}")
    timings.append({"step": label, "seconds": round(dt, 3)})
    return dt


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mavis", default=os.path.join(ROOT, "build", "mavis"))
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data", "fox"))
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "triage_fox.json"))
    ap.add_argument("--work", help="keep the variants, logs and triage outputs here (default: a temporary folder)")
    args = ap.parse_args()
    data = os.path.realpath(args.data)
    if not os.path.isfile(os.path.join(data, "transforms.json")):
        print(f"triage_fox: {args.data} not found; skipped")
        return
    mavis = os.path.realpath(args.mavis)
    if not os.access(mavis, os.X_OK):
        sys.exit(f"triage_fox: {args.mavis} is not an executable (build mavis_cli first, or pass --mavis)")
    work = args.work or tempfile.mkdtemp(prefix="mavis_triage_fox.")
    os.makedirs(work, exist_ok=True)
    try:
        result = benchmark(mavis, data, work, args)
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")
    os.replace(tmp, args.out)
    print_table(result)
    print(f"wrote {os.path.relpath(args.out)}")


def neighbour_relative(values, window):
    """Each value over the median of the `window` values on each side (in the given order)."""
    n = len(values)
    return [values[i] / float(np.median([values[j] for j in range(max(0, i - window), min(n, i + window + 1)) if j != i]))
            for i in range(n)]


def benchmark(mavis, data, work, args):
    transforms = json.load(open(os.path.join(data, "transforms.json")))
    frames = transforms["frames"]
    n = len(frames)
    images = [cv2.imread(os.path.join(data, f["file_path"]), cv2.IMREAD_COLOR) for f in frames]
    if any(im is None for im in images):
        sys.exit("triage_fox: an image of the dataset cannot be read")
    ds_sharp = [float(f["sharpness"]) for f in frames]
    noise = float(np.median([noise_sigma(cv2.cvtColor(im, cv2.COLOR_BGR2GRAY)) for im in images]))
    blurred_idx = list(range(BLUR_OFFSET, n, BLUR_EVERY))
    blurred = set(blurred_idx)
    rng = np.random.default_rng(SEED)
    shuffle = [int(i) for i in np.random.default_rng(SEED + 1).permutation(n)]
    timings = []

    def run(name, replace, order=None):
        """Builds the variant (original images copied byte for byte, blurred frames written as PNG)
        and imports and triages it; returns the quality.csv rows indexed by the original frame
        index, the metrics and the two times. With `order`, the files are renamed p000, p001, ...
        in that order, so their name order (the importer's frame order) is `order`."""
        folder = os.path.join(work, "data_" + name)
        os.makedirs(os.path.join(folder, "images"), exist_ok=True)
        t = json.loads(json.dumps(transforms))
        t["frames"], index_of = [], {}
        for pos, i in enumerate(order or range(n)):
            f = dict(frames[i])
            stem, ext = os.path.splitext(f["file_path"])
            if order:
                stem = os.path.join(os.path.dirname(stem), f"p{pos:03d}")
            if i in replace:
                f["file_path"] = stem + "_blurred.png"
                cv2.imwrite(os.path.join(folder, f["file_path"]), replace[i])
            else:
                f["file_path"] = stem + ext
                shutil.copyfile(os.path.join(data, frames[i]["file_path"]), os.path.join(folder, f["file_path"]))
            index_of[os.path.basename(stem)] = i
            t["frames"].append(f)
        json.dump(t, open(os.path.join(folder, "transforms.json"), "w"), indent=1)
        log, out = os.path.join(work, "log_" + name), os.path.join(work, "triage_" + name)
        ti = timed([mavis, "--quiet", "import", "--from", "nerfstudio", "--in", folder, "--out", log], timings,
                   f"{name}: import")
        tt = timed([mavis, "--quiet", "triage", "--log", log, "--out", out], timings, f"{name}: triage")
        # Frame id -> original index, through the image names the importer wrote to frames.csv.
        image_of = {r["id"]: r["image"] for r in csv.DictReader(open(os.path.join(log, "frames.csv")))}
        got = list(csv.DictReader(open(os.path.join(out, "quality.csv"))))
        assert len(got) == n, f"{name}: {len(got)} rows for {n} frames"
        rows = [None] * n
        for r in got:
            stem = os.path.splitext(os.path.basename(image_of[r["frame"]]))[0].replace("_blurred", "")
            rows[index_of[stem]] = r
        assert all(r is not None for r in rows), f"{name}: frames.csv does not name every image"
        return rows, json.load(open(os.path.join(out, "metrics.json"))), ti, tt

    def blurred_copy(k):
        out = {}
        for i in blurred_idx:
            b = blur(images[i], k) + rng.normal(0.0, noise, images[i].shape).astype(np.float32)
            out[i] = np.clip(np.rint(b), 0, 255).astype(np.uint8)
        return out

    col = lambda rs, key: [float(r[key]) for r in rs]

    # The originals.
    rows, metrics, ti, tt = run("original", {})
    orig_drop = {i for i, r in enumerate(rows) if r["keep"] == "0"}
    ds_rel = neighbour_relative(ds_sharp, 7)
    orig = {
        "frames": n,
        "kept": metrics["kept"],
        "dropped": metrics["dropped"],
        "dropped_by_reason": metrics["dropped_by_reason"],
        "dropped_frames": [{"index": i, "file": frames[i]["file_path"], "reason": rows[i]["reason"],
                            "dataset_sharpness": ds_sharp[i],
                            "dataset_sharpness_rank_from_lowest": int(ranks(ds_sharp)[i]),
                            "dataset_sharpness_over_neighbours": ds_rel[i],
                            "dataset_sharpness_over_neighbours_rank_from_lowest": int(ranks(ds_rel)[i]),
                            "relative_sharpness": float(rows[i]["relative_sharpness"]),
                            "niqe": float(rows[i]["niqe"])} for i in sorted(orig_drop)],
        "spearman_with_dataset_sharpness": {
            "sharpness": spearman(ds_sharp, col(rows, "sharpness")),
            "relative_sharpness": spearman(ds_sharp, col(rows, "relative_sharpness")),
            "niqe": spearman(ds_sharp, col(rows, "niqe")),
        },
        # The dataset's score over the median of its 7 neighbours on each side (the window
        # triage uses): content cancels partly, as in relative sharpness.
        "spearman_with_dataset_sharpness_over_neighbours": {
            "sharpness": spearman(ds_rel, col(rows, "sharpness")),
            "relative_sharpness": spearman(ds_rel, col(rows, "relative_sharpness")),
            "niqe": spearman(ds_rel, col(rows, "niqe")),
        },
        "relative_sharpness_min": min(col(rows, "relative_sharpness")),
        "relative_sharpness_p5": float(np.percentile(col(rows, "relative_sharpness"), 5)),
        "niqe_max_over_median": max(col(rows, "niqe")) / float(np.median(col(rows, "niqe"))),
        # What the paper's rule (normalised NIQE > s_dis 0.7) would drop: min-max normalisation
        # always puts the worst frame at 1.
        "niqe_rule_drops": sum(float(r["niqe_norm"]) > 0.7 for r in rows),
        "neighbours": metrics.get("neighbours"),
        "import_seconds": round(ti, 3),
        "triage_seconds": round(tt, 3),
    }
    orig_niqe, orig_rel = col(rows, "niqe"), col(rows, "relative_sharpness")

    def score(k, rows_k, m):
        dropped = {i for i, r in enumerate(rows_k) if r["keep"] == "0"}
        tp = len(dropped & blurred)
        # Precision again, leaving out the frames the policy already drops as originals (soft
        # photos of the dataset itself, see "originals"), since they are not sharp either.
        d2 = dropped - (orig_drop - blurred)
        med = float(np.median(col(rows_k, "niqe")))
        e = dict(k)
        e.update({
            "blurred": len(blurred), "dropped": len(dropped), "true_drops": tp, "false_drops": len(dropped - blurred),
            "recall": tp / len(blurred),
            "precision": tp / len(dropped) if dropped else 1.0,
            "precision_without_original_drops": len(d2 & blurred) / len(d2) if d2 else 1.0,
            "missed": [frames[i]["file_path"] for i in sorted(blurred - dropped)],
            "false_drop_files": [frames[i]["file_path"] for i in sorted(dropped - blurred)],
            "dropped_by_reason": m["dropped_by_reason"],
            "blurred_relative_sharpness_max": max(float(rows_k[i]["relative_sharpness"]) for i in blurred_idx),
            "sharp_relative_sharpness_min": min(float(r["relative_sharpness"]) for i, r in enumerate(rows_k)
                                                if i not in blurred),
            "sharp_relative_sharpness_min_without_original_drops": min(
                float(r["relative_sharpness"]) for i, r in enumerate(rows_k) if i not in blurred and i not in orig_drop),
            "blurred_niqe_median_ratio_to_original": float(np.median([float(rows_k[i]["niqe"]) / orig_niqe[i]
                                                                      for i in blurred_idx])),
            # The combined policy's NIQE rule needs niqe > 2 x the flight median (and niqe_norm > 0.7).
            "blurred_niqe_over_flight_median_min": min(float(rows_k[i]["niqe"]) for i in blurred_idx) / med,
            "sharp_niqe_over_flight_median_max": max(float(r["niqe"]) for i, r in enumerate(rows_k)
                                                     if i not in blurred) / med,
            # What the paper's rule (normalised NIQE > s_dis 0.7) would drop on the same scores.
            "niqe_rule_recall": sum(float(rows_k[i]["niqe_norm"]) > 0.7 for i in blurred_idx) / len(blurred),
            "niqe_rule_false_drops": sum(float(r["niqe_norm"]) > 0.7 for i, r in enumerate(rows_k) if i not in blurred),
        })
        return e

    per_kernel, by_family, copies, run_rows = [], {}, {}, {"original": rows}
    for k in kernels():
        copies[k["name"]] = blurred_copy(k)
        rows_k, m, ti, tt = run(k["name"], copies[k["name"]])
        run_rows[k["name"]] = rows_k
        e = score(k, rows_k, m)
        e.update({"import_seconds": round(ti, 3), "triage_seconds": round(tt, 3)})
        per_kernel.append(e)
        fam = by_family.setdefault(k["family"], {0.0: {i: (orig_niqe[i], orig_rel[i]) for i in blurred_idx}})
        fam[float(k["strength"])] = {i: (float(rows_k[i]["niqe"]), float(rows_k[i]["relative_sharpness"]))
                                     for i in blurred_idx}

    # Neighbour order: the same frames renamed so that their name order is a seeded random
    # permutation. The importer numbers and timestamps frames in name order, and triage compares
    # each frame with its neighbours in timestamp order, so the neighbours are then unrelated views.
    shuffled = {}
    for name in SHUFFLED:
        rows_s, m, ti, tt = run("shuffled_" + name, copies.get(name, {}), shuffle)
        k = next((k for k in kernels() if k["name"] == name), {"name": name})
        e = score(k, rows_s, m) if name != "original" else {
            "dropped": m["dropped"], "dropped_by_reason": m["dropped_by_reason"],
            "dropped_files": [frames[i]["file_path"] for i, r in enumerate(rows_s) if r["keep"] == "0"],
            "relative_sharpness_min": min(col(rows_s, "relative_sharpness"))}
        e["spearman_relative_sharpness_with_file_order_run"] = spearman(col(rows_s, "relative_sharpness"),
                                                                         col(run_rows[name], "relative_sharpness"))
        e.update({"import_seconds": round(ti, 3), "triage_seconds": round(tt, 3)})
        shuffled[name] = e

    # Rank correlation with blur strength, per family: pooled over the blurred frames, and the
    # mean over frames of each frame's own correlation across strengths (content held fixed).
    strength_corr = {}
    for fam, levels in by_family.items():
        s = sorted(levels)
        out = {"strengths": s}
        for j, measure in ((0, "niqe"), (1, "relative_sharpness")):
            xs = [lv for lv in s for i in blurred_idx]
            ys = [levels[lv][i][j] for lv in s for i in blurred_idx]
            within = [spearman(s, [levels[lv][i][j] for lv in s]) for i in blurred_idx]
            out[measure] = {"pooled": spearman(xs, ys), "within_frame_mean": float(np.nanmean(within))}
        strength_corr[fam] = out

    cpu = subprocess.run(["sh", "-c", "lscpu | sed -n 's/^Model name: *//p' | head -1"], capture_output=True,
                         text=True).stdout.strip()
    version = subprocess.run([mavis, "--version"], capture_output=True, text=True).stdout.strip()
    return {
        "benchmark": "triage_fox",
        "machine": {"cpu": cpu, "cores": os.cpu_count()},
        "load_average_at_start": LOAD_AT_START,
        "mavis": mavis, "mavis_version": version,
        "command": "benchmarks/real/triage_fox.py --mavis BUILD/mavis",
        "commands": ["mavis --quiet import --from nerfstudio --in VARIANT --out LOG   (default flags: undistorts)",
                     "mavis --quiet triage --log LOG --out OUT   (default combined policy)"],
        "dataset": {"path": data, "frames": n, "size": [int(images[0].shape[1]), int(images[0].shape[0])],
                    "note": "half-size photos (INTER_AREA); file-name order (also the transforms.json order); 17 of "
                            "instant-ngp's 67 frames are missing, so neighbours are up to 18 names apart"},
        "order": "triage compares each frame with the `window` (7) frames on each side in timestamp order; "
                 "the nerfstudio importer orders frames by image file name (digit runs as numbers) and sets "
                 "timestamp = position / --frame-rate",
        "blur": {"frames": [frames[i]["file_path"] for i in blurred_idx], "every": BLUR_EVERY, "offset": BLUR_OFFSET,
                 "noise_sigma_grey_levels": noise, "seed": SEED, "shuffle_seed": SEED + 1,
                 "note": "synthetic blur on 8-bit sRGB values, then seeded Gaussian noise of the originals' median "
                         "Immerkaer noise estimate, stored as PNG"},
        "originals": orig,
        "kernels": per_kernel,
        "shuffled_order": shuffled,
        "rank_correlation_with_blur_strength": strength_corr,
        "timings": timings,
        "total_seconds": round(sum(t["seconds"] for t in timings), 2),
    }


def print_table(r):
    o = r["originals"]
    sp, sn = o["spearman_with_dataset_sharpness"], o["spearman_with_dataset_sharpness_over_neighbours"]
    print(f"machine: {r['machine']['cpu']}, {r['machine']['cores']} cores, load {r['load_average_at_start']:.1f}")
    print(f"originals: kept {o['kept']} of {o['frames']}, dropped {o['dropped']} {o['dropped_by_reason']} "
          f"(NIQE-only rule, s_dis 0.7, would drop {o['niqe_rule_drops']}); lowest relative sharpness "
          f"{o['relative_sharpness_min']:.3f}")
    print(f"  Spearman with dataset sharpness:                 sharpness {sp['sharpness']:+.3f}  "
          f"relative {sp['relative_sharpness']:+.3f}  niqe {sp['niqe']:+.3f}")
    print(f"  Spearman with dataset sharpness / its neighbours: sharpness {sn['sharpness']:+.3f}  "
          f"relative {sn['relative_sharpness']:+.3f}  niqe {sn['niqe']:+.3f}")
    for d in o["dropped_frames"]:
        print(f"  dropped {d['file']} (dataset sharpness rank {d['dataset_sharpness_rank_from_lowest']}, "
              f"over neighbours rank {d['dataset_sharpness_over_neighbours_rank_from_lowest']} of {o['frames']}): {d['reason']}")
    print(f"{'kernel':16s} {'recall':>6s} {'prec':>5s} {'prec*':>5s} {'drops':>5s} {'blur rel':>8s} {'sharp rel':>9s} "
          f"{'blur niqe/med':>13s} {'niqe rule R':>11s} {'reasons'}")
    for e in r["kernels"]:
        print(f"{e['name']:16s} {e['recall']:6.3f} {e['precision']:5.3f} {e['precision_without_original_drops']:5.3f} "
              f"{e['dropped']:5d} {e['blurred_relative_sharpness_max']:8.3f} {e['sharp_relative_sharpness_min']:9.3f} "
              f"{e['blurred_niqe_over_flight_median_min']:13.3f} {e['niqe_rule_recall']:11.3f} {e['dropped_by_reason']}")
    print("  (prec*: leaving out the originals the policy drops anyway; blur rel: highest relative sharpness of a "
          "blurred copy; sharp rel: lowest of the other frames; blur niqe/med: lowest NIQE of a blurred copy over the "
          "flight median, the combined rule needs > 2)")
    print("shuffled name order (files renamed in a seeded random order):")
    for name, e in r["shuffled_order"].items():
        extra = (f"dropped {e['dropped']} {e['dropped_by_reason']}" if name == "original" else
                 f"recall {e['recall']:.3f} precision {e['precision']:.3f} dropped {e['dropped']} {e['dropped_by_reason']}")
        print(f"  {name:14s} {extra}; relative sharpness vs file order: Spearman "
              f"{e['spearman_relative_sharpness_with_file_order_run']:+.3f}")
    print("Spearman with blur strength (pooled / within frame):")
    for fam, c in r["rank_correlation_with_blur_strength"].items():
        print(f"  {fam:12s} niqe {c['niqe']['pooled']:+.3f} / {c['niqe']['within_frame_mean']:+.3f}   "
              f"relative sharpness {c['relative_sharpness']['pooled']:+.3f} / "
              f"{c['relative_sharpness']['within_frame_mean']:+.3f}")
    print(f"total CLI time {r['total_seconds']:.1f} s over {len(r['timings'])} calls")


if __name__ == "__main__":
    main()
