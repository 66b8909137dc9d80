#!/usr/bin/python3
"""Camera path (TUM, world_from_cam) of a gusty orbit around one column, for the triage
accuracy benchmark (benchmarks/quality/triage_blur.sh, docs/quality.md).

The camera circles the column at a slow base speed, level and facing its axis. A seeded share
of the frames gets a disturbance during its exposure: a speed burst along the orbit, or an
attitude wobble (a constant pitch/yaw rate about a random axis across the optical axis). The
speed and the wobble change only between exposures, so every frame sees one constant motion
and the true blur (frames.csv) spreads bimodally rather than piling up near the boundary.

usage: blur_flight.py SITE_JSON INSTANCE OUT.tum --frames N --fps F --exposure T
                      [--radius R] [--height Z] [--base-speed V] [--max-speed V]
                      [--blurred-share P] [--blur-min PX] [--seed S]
"""
import argparse
import json
import math

import numpy as np

FOCAL_PX = 457.0  # fx of the default 640x480, 70 degree capture camera


def quaternion_xyzw(r):
    """Unit quaternion (x, y, z, w) of a rotation matrix."""
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return x, y, z, w


def rodrigues(v):
    angle = np.linalg.norm(v)
    if angle < 1e-15:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('site_json')
    ap.add_argument('instance', type=int)
    ap.add_argument('out')
    ap.add_argument('--frames', type=int, required=True)
    ap.add_argument('--fps', type=float, required=True)
    ap.add_argument('--exposure', type=float, required=True)
    ap.add_argument('--radius', type=float, default=1.8, help='m from the column axis')
    ap.add_argument('--height', type=float, default=1.5, help='m above the floor')
    ap.add_argument('--base-speed', type=float, default=0.2, help='m/s of the undisturbed orbit')
    ap.add_argument('--max-speed', type=float, default=3.0, help='m/s cap of a speed burst')
    ap.add_argument('--blurred-share', type=float, default=0.35)
    ap.add_argument('--blur-min', type=float, default=4.5, help='px at the image centre, least target blur of a disturbed frame')
    ap.add_argument('--seed', type=int, default=1)
    a = ap.parse_args()

    site = json.load(open(a.site_json))
    inst = next(i for i in site['instances'] if i['id'] == a.instance)
    centre = np.array([(inst['bbox_min'][0] + inst['bbox_max'][0]) / 2, (inst['bbox_min'][1] + inst['bbox_max'][1]) / 2,
                       inst['bbox_min'][2] + a.height])
    rng = np.random.default_rng(a.seed)
    period, t_exp = 1.0 / a.fps, a.exposure
    gap = period - t_exp
    # Per frame: speed along the orbit and wobble rate vector (rad/s, camera x = pitch, y = yaw).
    speed = np.full(a.frames, a.base_speed)
    wobble = np.zeros((a.frames, 2))
    # Background blur per m/s of orbit speed: measured ~1.2 f T / R (the nearest floor and column points).
    px_per_mps = 1.2 * FOCAL_PX * t_exp / a.radius
    for k in range(a.frames):
        if rng.random() >= a.blurred_share:
            continue
        target = math.exp(rng.uniform(math.log(a.blur_min), math.log(12.0)))  # px, log-uniform
        if rng.random() < 0.4 and target / px_per_mps <= a.max_speed:
            speed[k] = target / px_per_mps
        else:
            phi = rng.uniform(0, math.pi)
            wobble[k] = target / (FOCAL_PX * t_exp) * np.array([math.cos(phi), math.sin(phi)])
    # Knots: frame k holds its speed on [open - gap/2, close + gap/2]; its wobble angle is linear
    # through the exposure (zero at mid-exposure) and returns towards the next frame's in the gap.
    dt = 0.0025
    end = (a.frames - 1) * period + t_exp + 0.001
    times = np.arange(0.0, end + dt / 2, dt)
    frame_of = np.clip(np.floor((times + gap / 2) / period).astype(int), 0, a.frames - 1)
    arc = np.concatenate([[0.0], np.cumsum(speed[frame_of][:-1] * dt)])
    knot_t, knot_a = [], []
    margin = gap / 4
    for k in range(a.frames):
        mid = k * period + t_exp / 2
        for t in (mid - t_exp / 2 - margin, mid + t_exp / 2 + margin):
            knot_t.append(t)
            knot_a.append(wobble[k] * (t - mid))
    knot_t, knot_a = np.array(knot_t), np.array(knot_a)
    ax = np.interp(times, knot_t, knot_a[:, 0])
    ay = np.interp(times, knot_t, knot_a[:, 1])
    theta0 = rng.uniform(0, 2 * math.pi)
    with open(a.out, 'w') as f:
        f.write('# timestamp tx ty tz qx qy qz qw (world_from_cam), benchmarks/quality/blur_flight.py\n')
        for t, s, wx, wy in zip(times, arc, ax, ay):
            th = theta0 + s / a.radius
            p = centre + a.radius * np.array([math.cos(th), math.sin(th), 0.0])
            fwd = (centre - p) / np.linalg.norm(centre - p)
            down = np.array([0.0, 0.0, -1.0])
            right = np.cross(down, fwd)
            r = np.column_stack([right, down, fwd]) @ rodrigues(np.array([wx, wy, 0.0]))
            q = quaternion_xyzw(r)
            f.write(f'{t:.6f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}\n')


if __name__ == '__main__':
    main()
