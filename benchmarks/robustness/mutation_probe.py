#!/usr/bin/env python3
"""Seeded byte-mutation probe: N mutated copies each of an ascii PLY, a binary PLY and a PNG,
fed to the command that reads them (`mavis segment --map`, `mavis niqe`), each under a time
limit. Counts hangs (time limit hit), crashes (killed by a signal), internal errors (exit 1),
bad-input refusals (exit 2) and successes, and writes them to a JSON file.

    benchmarks/robustness/mutation_probe.py [--mavis build/mavis] [--files 300] [--seed 1]
        [--timeout 20] [--out benchmarks/results/mutation_probe.json]

The inputs are made here: a 2 k-point room (floor, roof, four walls, a column) as a PLY in
both encodings, in the layout mavis writes (docs/formats.md), and a 96 x 96 grey PNG. Each
mutation flips, overwrites, inserts or deletes 1..8 bytes at seeded positions, or truncates
the file. A problem is a hang, a crash, an internal error, or a refusal of more than one line.
"""
import argparse
import json
import math
import os
import platform
import random
import re
import struct
import subprocess
import sys
import tempfile
import time
import zlib


LOG_LINE = re.compile(r"^\[\d\d:\d\d:\d\d (trace|debug|info|warning)\] ")


def base_points(rng):
    pts = []
    for _ in range(2000):
        k = rng.random()
        if k < 0.4:  # floor
            pts.append((rng.uniform(0, 10), rng.uniform(0, 8), 0.0, 1, 0))
        elif k < 0.6:  # roof
            pts.append((rng.uniform(0, 10), rng.uniform(0, 8), 4.0, 2, 1))
        elif k < 0.9:  # walls
            side = rng.randrange(4)
            t, z = rng.random(), rng.uniform(0, 4)
            xy = [(10 * t, 0.0), (10 * t, 8.0), (0.0, 8 * t), (10.0, 8 * t)][side]
            pts.append((xy[0], xy[1], z, 3, 2 + side))
        else:  # a column at (5, 4)
            a = rng.uniform(0, 2 * math.pi)
            pts.append((5 + 0.3 * math.cos(a), 4 + 0.3 * math.sin(a), rng.uniform(0, 4), 4, 6))
    return pts


def ply(points, binary):
    header = ("ply\nformat {} 1.0\nelement vertex {}\nproperty float x\nproperty float y\n"
              "property float z\nproperty uchar label\nproperty int instance\nend_header\n").format(
                  "binary_little_endian" if binary else "ascii", len(points))
    if binary:
        body = b"".join(struct.pack("<fffBi", *p) for p in points)
    else:
        body = "".join("{:.4f} {:.4f} {:.4f} {} {}\n".format(*p) for p in points).encode()
    return header.encode() + body


def png(rng, size=96):
    raw = b"".join(b"\x00" + bytes(rng.randrange(256) for _ in range(size)) for _ in range(size))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", size, size, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def mutate(data, rng):
    b = bytearray(data)
    kind = rng.randrange(5)
    if kind == 4 and len(b) > 1:
        return bytes(b[: rng.randrange(1, len(b))])  # truncated
    for _ in range(rng.randint(1, 8)):
        if not b:
            break
        i = rng.randrange(len(b))
        if kind == 0:
            b[i] ^= 1 << rng.randrange(8)
        elif kind == 1:
            b[i] = rng.randrange(256)
        elif kind == 2:
            b.insert(i, rng.randrange(256))
        else:
            del b[i]
    return bytes(b)


def run(cmd, timeout):
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "hang", time.monotonic() - t0, ""
    seconds = time.monotonic() - t0
    err = p.stderr.decode(errors="replace")
    if p.returncode < 0:
        return "crash", seconds, err
    return {0: "ok", 1: "internal_error", 2: "bad_input"}.get(p.returncode, "exit_%d" % p.returncode), seconds, err


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mavis", default="build/mavis")
    ap.add_argument("--files", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=20.0)
    ap.add_argument("--out", default="benchmarks/results/mutation_probe.json")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    points = base_points(rng)
    bases = {"ply_ascii": ply(points, False), "ply_binary": ply(points, True), "png": png(rng)}
    result = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
              "seed": args.seed, "files_per_kind": args.files, "timeout_s": args.timeout, "kinds": {}}
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        for kind, base in bases.items():
            counts, slowest, examples = {}, 0.0, []
            for i in range(args.files):
                path = os.path.join(tmp, "m%03d%s" % (i, ".png" if kind == "png" else ".ply"))
                with open(path, "wb") as f:
                    f.write(mutate(base, rng))
                if kind == "png":
                    cmd = [args.mavis, "--quiet", "niqe", "--strict", path]
                else:
                    cmd = [args.mavis, "--quiet", "segment", "--map", path, "--out", os.path.join(tmp, "seg%03d" % i)]
                outcome, seconds, err = run(cmd, args.timeout)
                counts[outcome] = counts.get(outcome, 0) + 1
                slowest = max(slowest, seconds)
                # Log lines ("[12:00:00 warning] ...") are mavis's own; anything else but the one
                # error line (a codec's message, a second error) is a problem.
                lines = [l for l in err.splitlines() if l.strip() and not LOG_LINE.match(l)]
                one_line = len(lines) == (1 if outcome in ("bad_input", "internal_error") else 0)
                if outcome in ("hang", "crash", "internal_error") or not one_line:
                    bad += 1
                    if len(examples) < 5:
                        examples.append({"file": i, "outcome": outcome, "stderr": lines[:3]})
            result["kinds"][kind] = {"counts": counts, "slowest_s": round(slowest, 3), "problems": examples}
            print(kind, counts, "slowest %.2f s" % slowest, file=sys.stderr)
    result["problems"] = bad
    with open(args.out + ".tmp", "w") as f:
        json.dump(result, f, indent=1)
    os.replace(args.out + ".tmp", args.out)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
