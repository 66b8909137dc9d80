#!/usr/bin/env python3
"""The best pose accuracy the priors of a capture log allow: with perfect relative geometry the
only error left is the gauge (rotation, translation, scale of the whole model), which the pose
priors alone fix. This fits that 7-DoF similarity to the true poses by the same maximum-likelihood
weights the bundle adjustment's prior residual uses (independent normal errors of per-axis
sigma = RMS/sqrt(3) on the camera centre and on a world-frame rotation vector), linearised, and
prints the per-frame errors it leaves; with --refined POSES.tum it also prints that result's.

  benchmarks/recon/gauge_bound.py --log LOG [--refined OUT/poses.tum] [--noise 0.05,1]
"""
import argparse
import math
import os


def read_tum(path):
    poses = {}
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        v = [float(x) for x in line.split()]
        poses[round(v[0], 6)] = (v[1:4], v[4:8])  # centre, q (x y z w) world_from_cam
    return poses


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def qinv(q):
    return (-q[0], -q[1], -q[2], q[3])


def rotation_vector(q):
    x, y, z, w = q
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-15:
        return [0.0, 0.0, 0.0]
    a = 2 * math.atan2(n, w)
    return [a * x / n, a * y / n, a * z / n]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def solve(a, b):
    n = len(b)
    m = [a[i][:] + [b[i]] for i in range(n)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(m[r][c]))
        m[c], m[p] = m[p], m[c]
        for r in range(n):
            if r != c:
                f = m[r][c] / m[c][c]
                for k in range(c, n + 1):
                    m[r][k] -= f * m[c][k]
    return [m[i][n] / m[i][i] for i in range(n)]


def percentile(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * len(v)))]


def report(label, metres, degrees):
    print(f"{label}: median {1000 * percentile(metres, 0.5):.2f} mm / {percentile(degrees, 0.5):.4f} deg, "
          f"p95 {1000 * percentile(metres, 0.95):.2f} mm / {percentile(degrees, 0.95):.4f} deg")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", required=True, help="capture log with poses.tum and poses_gt.tum")
    ap.add_argument("--refined", help="refined poses.tum to compare")
    ap.add_argument("--noise", default="0.05,1", help="RMS METRES,DEGREES of the priors")
    a = ap.parse_args()
    noise_m, noise_deg = (float(x) for x in a.noise.split(","))
    sp = noise_m / math.sqrt(3)
    sr = math.radians(noise_deg) / math.sqrt(3)
    truth = read_tum(os.path.join(a.log, "poses_gt.tum"))
    prior = read_tum(os.path.join(a.log, "poses.tum"))
    keys = sorted(truth)
    n = len(keys)
    mean = [sum(truth[k][0][j] for k in keys) / n for j in range(3)]
    # Unknowns x = [w (3), t (3), s]: rotation vector, translation and scale about the centroid.
    normal = [[0.0] * 7 for _ in range(7)]
    rhs = [0.0] * 7
    for k in keys:
        c = [truth[k][0][j] - mean[j] for j in range(3)]
        delta = rotation_vector(qmul(prior[k][1], qinv(truth[k][1])))
        eps = [prior[k][0][j] - truth[k][0][j] for j in range(3)]
        rows = []
        for j in range(3):
            r = [0.0] * 7
            r[j] = 1 / sr
            rows.append((r, delta[j] / sr))
            r = [0.0] * 7
            for i in range(3):
                e = [0.0] * 3
                e[i] = 1.0
                r[i] = cross(e, c)[j] / sp
            r[3 + j] = 1 / sp
            r[6] = c[j] / sp
            rows.append((r, eps[j] / sp))
        for r, y in rows:
            for i in range(7):
                rhs[i] += r[i] * y
                for j in range(7):
                    normal[i][j] += r[i] * r[j]
    x = solve(normal, rhs)
    w, t, s = x[:3], x[3:6], x[6]
    angle = math.degrees(math.sqrt(sum(v * v for v in w)))
    print(f"{n} frames: gauge offset the priors leave: rotation {angle:.4f} deg, translation "
          f"{1000 * math.sqrt(sum(v * v for v in t)):.2f} mm, scale {1e6 * s:.0f} ppm")
    metres = []
    for k in keys:
        c = [truth[k][0][j] - mean[j] for j in range(3)]
        d = [cross(w, c)[j] + t[j] + s * c[j] for j in range(3)]
        metres.append(math.sqrt(sum(v * v for v in d)))
    report("best possible", metres, [angle] * n)
    if a.refined:
        refined = read_tum(a.refined)
        metres, degrees = [], []
        for k in keys:
            if k not in refined:
                continue
            metres.append(math.dist(refined[k][0], truth[k][0]))
            degrees.append(math.degrees(math.sqrt(sum(v * v for v in rotation_vector(qmul(refined[k][1], qinv(truth[k][1])))))))
        report("refined", metres, degrees)


if __name__ == "__main__":
    main()
