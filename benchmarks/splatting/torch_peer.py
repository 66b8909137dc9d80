#!/usr/bin/python3
"""Peer row of issue #7's speed claim: a PyTorch-on-CPU 3DGS trainer, trained on the same views
as `mavis splat train`, so "at least 10x the throughput of a libtorch-on-CPU trainer at equal
PSNR" is a measurement and not a guess.

What the peer is. A 3DGS trainer written here from the paper (Kerbl et al. 2023), the way one
writes it in PyTorch when there is no CUDA rasteriser: every step is torch ops on CPU tensors and
the gradients come from autograd (torch.set_num_threads sets the threads).
- Parameters as ours: means, log-scales, quaternion w x y z (normalised in the forward), logit
  opacity, SH DC + rest up to degree 3 (degree raised every 1000 iterations, as ours).
- Projection: t = R x + T, culled at z <= 0.1 m; EWA with x/z, y/z clamped to 1.3x the half field
  of view, Sigma' = J W Sigma W^T J^T + 0.3 I; radius ceil(3 sqrt(lambda_max)); pixel centres at
  integer coordinates (as ours and the reference).
- Binning: visible Gaussians sorted by depth (stable), 16x16 tiles; a Gaussian is listed in every
  tile its 3-sigma square [u - r, u + r] x [v - r, v + r] touches (the reference's rule; ours uses
  the tighter box of the ellipse). The (tile, Gaussian) list is one `nonzero` of the overlap
  matrix, tile-major and depth-ordered inside a tile, i.e. the reference's sorted key list.
- Blending: per tile, the listed Gaussians x the tile's pixels as a [K, P] tensor:
  alpha = min(0.99, o exp(power)), skipped when power > 0 or alpha < 1/255, stopped before T
  falls below 1e-4 (masks computed without gradient, as the reference's branches), T by cumprod
  over the sorted list, colour = sum alpha T c + T_final bg. torch.clamp gives the 0.99 clamp a
  zero slope (as ours; the reference passes the gradient through).
- Loss 0.8 L1 + 0.2 (1 - SSIM), SSIM on 11x11 Gaussian windows (sigma 1.5) with zero padding.
- Adam (eps 1e-15) with ours' = the reference's learning rates: position 1.6e-4 -> 1.6e-6
  exponential over the run times the scene extent (1.1 x the radius of the camera centres), SH DC
  2.5e-3, rest /20, opacity 0.05, scale 5e-3, rotation 1e-3.
- Initialisation as ours: one Gaussian per point, log-scale from the mean squared distance to the
  3 nearest neighbours (exact here, ours uses a grid), opacity 0.1, identity rotation, SH DC from
  the point colour.
- No densification (clone/split/prune, opacity reset): the comparison is throughput at a fixed
  model size, so ours runs with densification off too (densify_until 0, opacity_reset_every 0).

The images are exactly ours: the driver first runs `mavis splat train` (which undistorts and
downscales into its cache), then the peer decodes each view itself (undistortion through the
OPENCV model, bilinear, then box downscale) only to find which cache file holds that view, and
trains on the cache's floats. The JSON records the largest mean difference between a decode and
its matched cache file, and the smallest between a decode and any other view's file. Views,
split (every 8th held out, in log order), initial points, resolution, Gaussians, iterations, SH
degree, background (black) and threads are the same for both; only the view order (a shuffled
queue per epoch) comes from each trainer's own RNG. PSNR is ours' formula (mean over held-out
views of -10 log10 MSE, render not clamped).

Timing: for ours, `seconds` of metrics.json (the whole TrainSplat before evaluation: set-up, the
image checks and the loop), and user + sys CPU time of the whole process from /usr/bin/time
(including evaluation); both count against ours. For the peer, only the training loop (wall,
time.perf_counter; CPU, time.process_time over all its threads); set-up and evaluation are
excluded. Peak memory is ru_maxrss for both (the peer's includes the Python interpreter and
torch, about 0.3 GB). Ours also runs at several other iteration counts, so the JSON has the time
ours needs to reach the peer's PSNR ("equal PSNR").

Reproduce (Debian 12: apt-get install python3-torch python3-numpy python3-pil; run with
/usr/bin/python3, the system interpreter that has torch):
    mavis site generate --preset paper --seed 1 --out /tmp/tp/site
    mavis capture --site /tmp/tp/site --orbit 101 --out /tmp/tp/orbit --fps 0.5 --subframes 1 \
        --no-lidar --no-imu --height-max 5.5                                    # 71 frames 640x480
    python3 benchmarks/splatting/site_points.py /tmp/tp/site 101 12 4000 16000 /tmp/tp/init20k.ply
    python3 benchmarks/splatting/site_points.py /tmp/tp/site 101 12 8000 40000 /tmp/tp/init48k.ply
    /usr/bin/python3 benchmarks/splatting/torch_peer.py --mavis build/mavis --data /tmp/tp/orbit \
        --points /tmp/tp/init20k.ply --downscale 4 --iterations 300 --threads 2,1 \
        --ours-extra 150,600,1200 --work /tmp/tp/work --out benchmarks/results/splatting_torch_peer.json
    /usr/bin/python3 benchmarks/splatting/torch_peer.py --mavis build/mavis --data /tmp/tp/orbit \
        --points /tmp/tp/init48k.ply --downscale 2 --iterations 100 --threads 2 \
        --ours-extra 50,200,400 --work /tmp/tp/work320 --out benchmarks/results/splatting_torch_peer.json
(about 25 and 25 minutes on the shared machine; each run adds or replaces its case in the JSON;
`--rescore` recomputes the ratios of an existing JSON.)

Measured (2026-12-12, AMD EPYC, 2 cores, load average 9-17 throughout, so wall times are 2-3.5x
the CPU times; 62 training / 9 held-out views; SH degree 3 allowed, degree 0 active at these
lengths):
    case                         thr  ours it/s  peer it/s  wall x  CPU-s/step ours/peer  CPU x  PSNR ours/peer
    160x120, 20k G, 300 it        2     24.3       0.65      37     0.021 / 0.476         23    18.76 / 18.77
    160x120, 20k G, 300 it        1     15.1       0.78      20     0.020 / 0.367         18    18.76 / 18.77
    320x240, 48k G, 100 it        2     3.61       0.108     33     0.076 / 2.67          35    14.30 / 14.29
The PSNR trajectories agree (equal iterations give equal PSNR within 0.015 dB), so the ratio at
equal PSNR is the per-step ratio. Ours' marginal loop cost (difference of its two longest runs)
makes the CPU ratio 30x, 20x and 41x. The peer's model scored by `mavis splat eval` gives its own
PSNR within 0.004 dB (the forward passes agree). Peer memory 0.75-1.7 GB against ours' 0.13-0.2 GB.
Caveats: short runs at low PSNR (no densification, 100-300 iterations), not the 30 dB regime;
the peer is pure torch autograd, not a libtorch trainer with a hand-written C++ CPU rasteriser
(e.g. OpenSplat's CPU mode), which would sit between the two and is not measured here; the
peer's 2-thread run is slower than its 1-thread run on this oversubscribed machine.
"""
import argparse
import json
import math
import os
import re
import resource
import struct
import subprocess
import sys
import time

# OpenMP's default busy-waiting makes torch 5-20x slower with 2 threads on a shared, oversubscribed
# machine (measured here at load 7: 10-30 s instead of 1.4 s a step); passive waiting is the
# peer's best setting, so it gets it.
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')
import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

TILE = 16
SH_C0 = 0.28209479177387814
SH_C1 = 0.4886025119029199
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
SH_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154, -0.4570457994644658,
         1.445305721320277, -0.5900435899266435)


# ---------------------------------------------------------------------------------------------
# Data: the capture log, decoded like ours, matched to ours' cache.

def read_capture_log(log_dir):
    meta = json.load(open(os.path.join(log_dir, 'capture.json')))
    cam = meta['camera']
    rows = [l.strip().split(',') for l in open(os.path.join(log_dir, 'frames.csv')) if l.strip()]
    head, rows = rows[0], rows[1:]
    images = [r[head.index('image')] for r in rows]
    poses = [list(map(float, l.split()[1:])) for l in open(os.path.join(log_dir, 'poses.tum'))
             if l.strip() and not l.startswith('#')]
    if len(poses) != len(images):
        sys.exit(f'{log_dir}: {len(images)} frames but {len(poses)} poses')
    return cam, images, poses


def quat_to_matrix(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def decode(path, cam, ds):
    """Undistorts through the OPENCV model (bilinear, border replicate) and box-downscales."""
    img = np.asarray(Image.open(path).convert('RGB'), dtype=np.float32) / 255.0
    h, w = img.shape[:2]
    fx, fy, cx, cy = cam['params'][:4]
    k1, k2, p1, p2 = (cam['params'][4:8] + [0, 0, 0, 0])[:4] if cam['model'] == 'OPENCV' else (0, 0, 0, 0)
    if any((k1, k2, p1, p2)):
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        x, y = (u - cx) / fx, (v - cy) / fy
        r2 = x * x + y * y
        rad = 1 + k1 * r2 + k2 * r2 * r2
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        su, sv = np.clip(fx * xd + cx, 0, w - 1), np.clip(fy * yd + cy, 0, h - 1)
        u0, v0 = np.minimum(np.floor(su).astype(int), w - 2), np.minimum(np.floor(sv).astype(int), h - 2)
        au, av = (su - u0)[..., None], (sv - v0)[..., None]
        img = ((1 - av) * ((1 - au) * img[v0, u0] + au * img[v0, u0 + 1]) +
               av * ((1 - au) * img[v0 + 1, u0] + au * img[v0 + 1, u0 + 1])).astype(np.float32)
    tw, th = w // ds, h // ds
    img = img[:th * ds, :tw * ds].reshape(th, ds, tw, ds, 3).mean(axis=(1, 3))
    return np.ascontiguousarray(np.clip(img, 0, 1).transpose(2, 0, 1))  # planar 3 x h x w


def read_cache(cache_dir, tw, th):
    out = {}
    for name in sorted(os.listdir(cache_dir)):
        if not name.endswith('.f32'):
            continue
        data = open(os.path.join(cache_dir, name), 'rb').read()
        if data[:8] != b'MVSPIMG1' or struct.unpack_from('<2i', data, 8) != (tw, th):
            continue
        out[name] = np.frombuffer(data, dtype=np.float32, offset=16).reshape(3, th, tw)
    return out


def load_views(log_dir, ds, cache_dir):
    cam, images, poses = read_capture_log(log_dir)
    W, H = cam['width'], cam['height']
    tw, th = W // ds, H // ds
    sx, sy = tw / W, th / H
    fx, fy, cx, cy = cam['params'][:4]
    intr = (fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5)
    cache = read_cache(cache_dir, tw, th) if cache_dir else {}
    keys = list(cache)
    stack = np.stack([cache[k] for k in keys]) if keys else None
    views, match, other = [], 0.0, float('inf')
    for img_rel, p in zip(images, poses):
        img = decode(os.path.join(log_dir, img_rel), cam, ds)
        if stack is not None:
            d = np.abs(stack - img[None]).mean(axis=(1, 2, 3))
            order = np.argsort(d)
            match = max(match, float(d[order[0]]))
            if len(order) > 1:
                other = min(other, float(d[order[1]]))
            img = stack[order[0]]
        world_from_cam_r = quat_to_matrix(p[6], p[3], p[4], p[5])
        r = world_from_cam_r.T
        t = -r @ np.array(p[:3])
        views.append({'name': os.path.splitext(os.path.basename(img_rel))[0], 'image': torch.from_numpy(img.copy()),
                      'R': torch.tensor(r, dtype=torch.float32), 'T': torch.tensor(t, dtype=torch.float32),
                      'center': torch.tensor(p[:3], dtype=torch.float32)})
    info = {'views': len(views), 'width': tw, 'height': th, 'fx': intr[0], 'fy': intr[1], 'cx': intr[2], 'cy': intr[3],
            'pixels_from_mavis_cache': stack is not None,
            'max_mean_abs_diff_decode_vs_matched_cache': match if stack is not None else None,
            'min_mean_abs_diff_decode_vs_other_cache': other if stack is not None and other < float('inf') else None}
    return views, info


def read_points(path):
    data = open(path, 'rb').read()
    end = data.index(b'end_header\n') + len(b'end_header\n')
    head = data[:end].decode().split('\n')
    n = int([l for l in head if l.startswith('element vertex')][0].split()[2])
    props = [l.split()[1:] for l in head if l.startswith('property')]
    kinds = {'float': ('f', 4), 'uchar': ('B', 1), 'int': ('i', 4), 'double': ('d', 8)}
    fmt = '<' + ''.join(kinds[t][0] for t, _ in props)
    names = [nm for _, nm in props]
    rows = np.array(list(struct.iter_unpack(fmt, data[end:end + n * struct.calcsize(fmt)])), dtype=np.float64)
    xyz = rows[:, [names.index('x'), names.index('y'), names.index('z')]]
    if 'red' in names:
        rgb = rows[:, [names.index('red'), names.index('green'), names.index('blue')]]
        if dict((nm, t) for t, nm in props)['red'] == 'uchar':
            rgb = rgb / 255.0
    else:
        rgb = np.full_like(xyz, 0.5)
    return torch.tensor(xyz, dtype=torch.float32), torch.tensor(np.clip(rgb, 0, 1), dtype=torch.float32)


# ---------------------------------------------------------------------------------------------
# Model, rasteriser, loss.

def init_model(xyz, rgb):
    d2 = torch.empty(len(xyz))
    for s in range(0, len(xyz), 2048):  # exact 3 nearest neighbours in chunks (memory)
        dist = torch.cdist(xyz[s:s + 2048], xyz).square()
        d2[s:s + 2048] = dist.topk(4, dim=1, largest=False).values[:, 1:].mean(dim=1)
    n = len(xyz)
    params = {
        'means': xyz.clone(),
        'log_scales': torch.log(torch.sqrt(d2.clamp_min(1e-10)))[:, None].repeat(1, 3),
        'quats': torch.tensor([1.0, 0.0, 0.0, 0.0]).repeat(n, 1),
        'opacity': torch.full((n, 1), math.log(0.1 / 0.9)),
        'sh_dc': ((rgb - 0.5) / SH_C0)[:, None, :],
        'sh_rest': torch.zeros(n, 15, 3),
    }
    return {k: torch.nn.Parameter(v.contiguous()) for k, v in params.items()}


def sh_colour(degree, dc, rest, d):
    x, y, z = d[:, 0:1], d[:, 1:2], d[:, 2:3]
    c = SH_C0 * dc[:, 0]
    if degree > 0:
        c = c - SH_C1 * y * rest[:, 0] + SH_C1 * z * rest[:, 1] - SH_C1 * x * rest[:, 2]
    if degree > 1:
        xx, yy, zz = x * x, y * y, z * z
        c = (c + SH_C2[0] * x * y * rest[:, 3] + SH_C2[1] * y * z * rest[:, 4] +
             SH_C2[2] * (2 * zz - xx - yy) * rest[:, 5] + SH_C2[3] * x * z * rest[:, 6] + SH_C2[4] * (xx - yy) * rest[:, 7])
    if degree > 2:
        c = (c + SH_C3[0] * y * (3 * xx - yy) * rest[:, 8] + SH_C3[1] * x * y * z * rest[:, 9] +
             SH_C3[2] * y * (4 * zz - xx - yy) * rest[:, 10] + SH_C3[3] * z * (2 * zz - 3 * xx - 3 * yy) * rest[:, 11] +
             SH_C3[4] * x * (4 * zz - xx - yy) * rest[:, 12] + SH_C3[5] * z * (xx - yy) * rest[:, 13] +
             SH_C3[6] * x * (xx - 3 * yy) * rest[:, 14])
    return torch.clamp_min(c + 0.5, 0.0)


class Rasteriser:
    def __init__(self, info, near=0.1, bg=(0.0, 0.0, 0.0)):
        self.w, self.h = info['width'], info['height']
        self.fx, self.fy, self.cx, self.cy = info['fx'], info['fy'], info['cx'], info['cy']
        self.near = near
        self.bg = torch.tensor(bg, dtype=torch.float32)
        self.lim_x = 1.3 * max(self.cx + 0.5, self.w - 0.5 - self.cx) / self.fx
        self.lim_y = 1.3 * max(self.cy + 0.5, self.h - 0.5 - self.cy) / self.fy
        self.tx, self.ty = (self.w + TILE - 1) // TILE, (self.h + TILE - 1) // TILE
        tiles = torch.arange(self.tx * self.ty)
        self.tile_x, self.tile_y = tiles % self.tx, tiles // self.tx
        self.tile_px, self.tile_py, flat = [], [], []
        for t in range(self.tx * self.ty):
            x0, y0 = int(self.tile_x[t]) * TILE, int(self.tile_y[t]) * TILE
            yy, xx = torch.meshgrid(torch.arange(y0, min(y0 + TILE, self.h)), torch.arange(x0, min(x0 + TILE, self.w)),
                                    indexing='ij')
            self.tile_px.append(xx.reshape(-1).float()[None])
            self.tile_py.append(yy.reshape(-1).float()[None])
            flat.append((yy * self.w + xx).reshape(-1))
        self.from_tiles = torch.argsort(torch.cat(flat))  # tile-major pixel order -> row-major
        self.stats = {}

    def project(self, p, R, T, center, degree):
        t = p['means'] @ R.T + T
        z = t[:, 2]
        valid = z > self.near
        zs = torch.where(valid, z, torch.ones_like(z))
        q = F.normalize(p['quats'], dim=1)
        w, x, y, zq = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        rot = torch.stack([1 - 2 * (y * y + zq * zq), 2 * (x * y - w * zq), 2 * (x * zq + w * y),
                           2 * (x * y + w * zq), 1 - 2 * (x * x + zq * zq), 2 * (y * zq - w * x),
                           2 * (x * zq - w * y), 2 * (y * zq + w * x), 1 - 2 * (x * x + y * y)], dim=1).view(-1, 3, 3)
        m = rot * torch.exp(p['log_scales'])[:, None, :]
        sigma = m @ m.transpose(1, 2)
        ux = torch.clamp(t[:, 0] / zs, -self.lim_x, self.lim_x)
        uy = torch.clamp(t[:, 1] / zs, -self.lim_y, self.lim_y)
        zero = torch.zeros_like(zs)
        j = torch.stack([self.fx / zs, zero, -self.fx * ux / zs, zero, self.fy / zs, -self.fy * uy / zs], dim=1).view(-1, 2, 3)
        tm = j @ R
        cov = tm @ sigma @ tm.transpose(1, 2)
        a, b, c = cov[:, 0, 0] + 0.3, cov[:, 0, 1], cov[:, 1, 1] + 0.3
        det = a * c - b * b
        valid = valid & (det > 0)
        dets = torch.where(valid, det, torch.ones_like(det))
        conic = torch.stack([c / dets, -b / dets, a / dets], dim=1)
        u = self.fx * t[:, 0] / zs + self.cx
        v = self.fy * t[:, 1] / zs + self.cy
        with torch.no_grad():
            mid = 0.5 * (a + c)
            lam = mid + torch.sqrt(torch.clamp_min(mid * mid - det, 0.1))
            radius = torch.ceil(3.0 * torch.sqrt(lam))
            valid = valid & torch.isfinite(u) & torch.isfinite(v) & (radius > 0)
        d = F.normalize(p['means'] - center, dim=1)
        rgb = sh_colour(degree, p['sh_dc'], p['sh_rest'], d)
        return torch.stack([u, v], dim=1), conic, torch.sigmoid(p['opacity']), rgb, z, radius, valid

    def render(self, p, view, degree):
        mean2d, conic, opac, rgb, z, radius, valid = self.project(p, view['R'], view['T'], view['center'], degree)
        with torch.no_grad():
            vis = torch.nonzero(valid).squeeze(1)
            vis = vis[torch.sort(z[vis], stable=True).indices]
            u, v, r = mean2d[vis, 0], mean2d[vis, 1], radius[vis]
            x0 = torch.clamp(torch.floor((u - r) / TILE), 0, self.tx)
            x1 = torch.clamp(torch.floor((u + r + TILE - 1) / TILE), 0, self.tx)
            y0 = torch.clamp(torch.floor((v - r) / TILE), 0, self.ty)
            y1 = torch.clamp(torch.floor((v + r + TILE - 1) / TILE), 0, self.ty)
            tx, ty = self.tile_x[:, None].float(), self.tile_y[:, None].float()
            overlap = (tx >= x0[None]) & (tx < x1[None]) & (ty >= y0[None]) & (ty < y1[None])
            pairs = torch.nonzero(overlap)  # (tile, rank in depth order), tile-major
            gauss = vis[pairs[:, 1]]
            counts = torch.bincount(pairs[:, 0], minlength=self.tx * self.ty).tolist()
        self.stats = {'visible': int(len(vis)), 'pairs': int(len(pairs))}
        # Gathered once per pair (one differentiable index_select per quantity), sliced per tile.
        m2, cn, op, cl = mean2d[gauss], conic[gauss], opac[gauss], rgb[gauss]
        outs, start = [], 0
        for t, k in enumerate(counts):
            px, py = self.tile_px[t], self.tile_py[t]
            if k == 0:
                outs.append(self.bg.expand(px.shape[1], 3))
                continue
            s = slice(start, start + k)
            start += k
            dx = px - m2[s, 0:1]
            dy = py - m2[s, 1:2]
            power = -0.5 * (cn[s, 0:1] * dx * dx + cn[s, 2:3] * dy * dy) - cn[s, 1:2] * dx * dy
            alpha = torch.clamp(op[s] * torch.exp(power), max=0.99)
            with torch.no_grad():
                keep = (power <= 0) & (alpha >= 1.0 / 255.0)
                t_incl = torch.cumprod(1 - alpha * keep, dim=0)
                keep &= t_incl >= 1e-4  # the reference stops before T would fall below 1e-4
            alpha = torch.where(keep, alpha, torch.zeros_like(alpha))
            trans = torch.cumprod(1 - alpha, dim=0)
            trans_before = torch.cat([torch.ones_like(trans[:1]), trans[:-1]], dim=0)
            colour = (alpha * trans_before).T @ cl[s] + trans[-1][:, None] * self.bg
            outs.append(colour)
        image = torch.cat(outs, dim=0)[self.from_tiles]
        return image.T.reshape(3, self.h, self.w)


def gaussian_window(size=11, sigma=1.5):
    g = torch.exp(-(torch.arange(size) - size // 2).float() ** 2 / (2 * sigma * sigma))
    g = g / g.sum()
    return (g[:, None] * g[None, :]).expand(3, 1, size, size).contiguous()


def ssim(a, b, win):
    a, b = a[None], b[None]
    mu_a, mu_b = F.conv2d(a, win, padding=5, groups=3), F.conv2d(b, win, padding=5, groups=3)
    saa = F.conv2d(a * a, win, padding=5, groups=3) - mu_a * mu_a
    sbb = F.conv2d(b * b, win, padding=5, groups=3) - mu_b * mu_b
    sab = F.conv2d(a * b, win, padding=5, groups=3) - mu_a * mu_b
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    return (((2 * mu_a * mu_b + c1) * (2 * sab + c2)) / ((mu_a * mu_a + mu_b * mu_b + c1) * (saa + sbb + c2))).mean()


def psnr(a, b):
    mse = float(((a.double() - b.double()) ** 2).mean())
    return -10.0 * math.log10(mse) if mse > 0 else float('inf')


# ---------------------------------------------------------------------------------------------
# Training and evaluation of the peer.

def train_peer(args, views, info):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    test = list(range(0, len(views), args.test_every))
    train = [i for i in range(len(views)) if i not in test]
    centers = torch.stack([v['center'] for v in views]).double()
    extent = max(float((centers - centers.mean(0)).norm(dim=1).max()) * 1.1, 1e-3)
    xyz, rgb = read_points(args.points)
    p = init_model(xyz, rgb)
    lr0, lr1 = 1.6e-4 * extent, 1.6e-6 * extent
    opt = torch.optim.Adam([
        {'params': [p['means']], 'lr': lr0}, {'params': [p['log_scales']], 'lr': 5e-3},
        {'params': [p['quats']], 'lr': 1e-3}, {'params': [p['opacity']], 'lr': 0.05},
        {'params': [p['sh_dc']], 'lr': 2.5e-3}, {'params': [p['sh_rest']], 'lr': 2.5e-3 / 20}], eps=1e-15)
    rast = Rasteriser(info)
    win = gaussian_window()
    queue, t_fwd, t_bwd, t_opt, pairs = [], 0.0, 0.0, 0.0, 0
    n = args.iterations
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for it in range(1, n + 1):
        if not queue:
            queue = list(rng.permutation(train))
        view = views[queue.pop()]
        degree = min(args.sh_degree, (it - 1) // 1000)
        tt = (it - 1) / max(1, n - 1)
        opt.param_groups[0]['lr'] = math.exp((1 - tt) * math.log(lr0) + tt * math.log(lr1))
        a = time.perf_counter()
        image = rast.render(p, view, degree)
        loss = 0.8 * (image - view['image']).abs().mean() + 0.2 * (1 - ssim(image, view['image'], win))
        b = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        c = time.perf_counter()
        opt.step()
        d = time.perf_counter()
        t_fwd, t_bwd, t_opt, pairs = t_fwd + b - a, t_bwd + c - b, t_opt + d - c, pairs + rast.stats['pairs']
        if not math.isfinite(float(loss)):
            sys.exit(f'peer: loss became {float(loss)} at iteration {it}')
        if it % max(1, n // 10) == 0 or it == n:
            el = time.perf_counter() - wall0
            print(f'peer {it}/{n} loss {float(loss):.4f} psnr {psnr(image.detach(), view["image"]):.2f} '
                  f'{it / el:.3f} it/s pairs {rast.stats["pairs"]}', file=sys.stderr, flush=True)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    with torch.no_grad():
        per_view = [psnr(rast.render(p, views[i], args.sh_degree), views[i]['image']) for i in test]
    ply = os.path.join(args.work, 'peer_model.ply')
    write_inria_ply(p, ply)
    return {
        'trainer': f'PyTorch {torch.__version__} on CPU, autograd (benchmarks/splatting/torch_peer.py)',
        'threads': torch.get_num_threads(), 'iterations': n, 'gaussians': len(xyz),
        'train_views': len(train), 'test_views': len(test), 'scene_extent': extent,
        'psnr': sum(per_view) / len(per_view), 'psnr_per_view': per_view,
        'psnr_of_this_model_rendered_by_mavis': eval_with_ours(args, ply),
        'loop_wall_s': wall, 'loop_cpu_s': cpu,
        'iterations_per_s': n / wall, 's_per_step': wall / n, 'cpu_s_per_step': cpu / n,
        'forward_loss_s_per_step': t_fwd / n, 'backward_s_per_step': t_bwd / n, 'adam_s_per_step': t_opt / n,
        'tile_gaussian_pairs_per_step': pairs / n,
        'peak_memory_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


# ---------------------------------------------------------------------------------------------
# Ours, through the command line.

def run_ours(args, iterations, out_dir):
    config = os.path.join(args.work, 'ours_config.json')
    with open(config, 'w') as f:
        json.dump({'densify_until': 0, 'opacity_reset_every': 0, 'checkpoint_every': 0}, f)
    cmd = ['/usr/bin/time', '-v', args.mavis, '--threads', str(args.threads), '--quiet', 'splat', 'train',
           '--data', args.data, '--points', args.points, '--downscale', str(args.downscale),
           '--iterations', str(iterations), '--sh-degree', str(args.sh_degree), '--seed', str(args.seed),
           '--test-every', str(args.test_every), '--out', out_dir, '--cache', os.path.join(args.work, 'cache'),
           '--no-renders', '--config', config]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f'ours failed ({res.returncode}): {" ".join(cmd)}\n{res.stderr[-3000:]}')
    tv = dict(re.findall(r'^\s*(.+?): (.*)$', res.stderr, re.M))
    m = json.load(open(os.path.join(out_dir, 'metrics.json')))
    cpu = float(tv['User time (seconds)']) + float(tv['System time (seconds)'])
    return {
        'trainer': 'mavis splat train (hand-written C++ forward/backward)', 'command': ' '.join(cmd[2:]),
        'threads': args.threads, 'iterations': m['iterations'], 'gaussians': m['gaussians'],
        'train_views': m['train_views'], 'test_views': m['test_views'], 'scene_extent': m['scene_extent'],
        'psnr': m['psnr'], 'psnr_per_view': [v['psnr'] for v in m['views']],
        'train_wall_s': m['seconds'], 'process_cpu_s': cpu,
        'iterations_per_s': m['iterations'] / m['seconds'], 's_per_step': m['seconds'] / m['iterations'],
        'cpu_s_per_step': cpu / m['iterations'], 'peak_memory_mb': m['peak_memory_mb'],
    }


def write_inria_ply(p, path):
    """The peer's model in the Inria layout, so ours can render and score it (a cross-check)."""
    with torch.no_grad():
        n = len(p['means'])
        cols = [p['means'], torch.zeros(n, 3), p['sh_dc'][:, 0], p['sh_rest'].transpose(1, 2).reshape(n, 45),
                p['opacity'], p['log_scales'], p['quats']]
        data = torch.cat(cols, dim=1).float().contiguous().numpy()
    names = ['x', 'y', 'z', 'nx', 'ny', 'nz'] + [f'f_dc_{i}' for i in range(3)] + [f'f_rest_{i}' for i in range(45)] + \
        ['opacity'] + [f'scale_{i}' for i in range(3)] + [f'rot_{i}' for i in range(4)]
    head = 'ply\nformat binary_little_endian 1.0\nelement vertex %d\n' % n + \
        ''.join(f'property float {nm}\n' for nm in names) + 'end_header\n'
    with open(path, 'wb') as f:
        f.write(head.encode())
        f.write(data.astype('<f4').tobytes())


def eval_with_ours(args, ply):
    out = os.path.join(args.work, 'peer_eval_by_ours.json')
    cmd = [args.mavis, '--threads', str(args.threads), '--quiet', 'splat', 'eval', '--model', ply, '--data', args.data,
           '--downscale', str(args.downscale), '--cache', os.path.join(args.work, 'cache'),
           '--sh-degree', str(args.sh_degree), '--test-every', str(args.test_every), '--out', out]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f'ours eval failed ({res.returncode}): {" ".join(cmd)}\n{res.stderr[-3000:]}')
    return json.load(open(out))['psnr']


def time_to_psnr(curve, target, key):
    """Ours' `key` time to reach `target` PSNR, linear between the bracketing runs of the curve."""
    for i, c in enumerate(curve):
        if c['psnr'] >= target:
            if i == 0:
                return c[key]
            a = curve[i - 1]
            return a[key] + (target - a['psnr']) / (c['psnr'] - a['psnr']) * (c[key] - a[key])
    return None


def ratios(run):
    ours, peer, curve = run['rows']['mavis'], run['rows']['torch_peer'], run['ours_psnr_vs_time']
    wall, cpu = time_to_psnr(curve, peer['psnr'], 'train_wall_s'), time_to_psnr(curve, peer['psnr'], 'process_cpu_s')
    out = {
        'iterations_per_s_wall': ours['iterations_per_s'] / peer['iterations_per_s'],
        'cpu_s_per_step': peer['cpu_s_per_step'] / ours['cpu_s_per_step'],
        'psnr_ours_minus_peer_db': ours['psnr'] - peer['psnr'],
        'wall_to_reach_peer_psnr': peer['loop_wall_s'] / wall if wall else None,
        'cpu_to_reach_peer_psnr': peer['loop_cpu_s'] / cpu if cpu else None,
    }
    if len(curve) >= 2:  # ours' loop alone: the two longest runs differ only in iterations
        a, b = curve[-2], curve[-1]
        out['ours_marginal_iterations_per_s_wall'] = (b['iterations'] - a['iterations']) / (b['train_wall_s'] - a['train_wall_s'])
        out['ours_marginal_cpu_s_per_step'] = (b['process_cpu_s'] - a['process_cpu_s']) / (b['iterations'] - a['iterations'])
        out['iterations_per_s_wall_marginal'] = out['ours_marginal_iterations_per_s_wall'] / peer['iterations_per_s']
        out['cpu_s_per_step_marginal'] = peer['cpu_s_per_step'] / out['ours_marginal_cpu_s_per_step']
    return out


def write_cases(path, doc):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + '.tmp', 'w') as f:
        json.dump(doc, f, indent=2)
    os.replace(path + '.tmp', path)


def machine():
    lscpu = subprocess.run(['lscpu'], capture_output=True, text=True).stdout
    field = lambda k: (re.search(rf'^{k}:\s*(.*)$', lscpu, re.M) or [None, None])[1]
    return {'cpu': field('Model name'), 'cpus': field(r'CPU\(s\)'), 'mhz': field('CPU MHz') or field('CPU max MHz')}


def loadavg():
    return subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--mavis', help='the mavis executable')
    ap.add_argument('--data', help='capture log folder')
    ap.add_argument('--points', help='initial points PLY (site_points.py)')
    ap.add_argument('--downscale', type=int, default=4)
    ap.add_argument('--iterations', type=int, default=300)
    ap.add_argument('--ours-extra', default='', help='other iteration counts for ours, comma separated (PSNR vs time)')
    ap.add_argument('--sh-degree', type=int, default=3)
    ap.add_argument('--threads', default='2', help='thread counts, comma separated; each runs both trainers')
    ap.add_argument('--test-every', type=int, default=8)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--work', help='scratch folder (cache and runs of ours)')
    ap.add_argument('--out', required=True, help='result JSON')
    ap.add_argument('--case', default='', help='name of this case in --out (default from resolution, Gaussians, iterations)')
    ap.add_argument('--rescore', action='store_true', help='only recompute the ratios of an existing --out JSON')
    args = ap.parse_args()
    if args.rescore:
        doc = json.load(open(args.out))
        for case in doc['cases'].values():
            for run in case['runs']:
                run['ratio'] = ratios(run)
        write_cases(args.out, doc)
        print(json.dumps({k: [{'threads': r['threads'], 'ratio': r['ratio']} for r in c['runs']] for k, c in doc['cases'].items()},
                         indent=2))
        return
    for need in ('mavis', 'data', 'points', 'work'):
        if not getattr(args, need):
            ap.error(f'--{need} is required')
    os.makedirs(args.work, exist_ok=True)
    result = {'benchmark': 'issue #7 peer row: PyTorch-on-CPU 3DGS trainer vs mavis splat train, same views',
              'machine': machine(), 'load_start': loadavg(),
              'case': {'data': os.path.abspath(args.data), 'points': os.path.abspath(args.points), 'downscale': args.downscale,
                       'iterations': args.iterations, 'sh_degree': args.sh_degree, 'test_every': args.test_every,
                       'densification': 'off in both', 'background': [0, 0, 0],
                       'peer_env': {'OMP_WAIT_POLICY': os.environ.get('OMP_WAIT_POLICY')}},
              'runs': []}
    thread_counts = [int(x) for x in args.threads.split(',')]
    args.threads = thread_counts[0]
    run_ours(args, 1, os.path.join(args.work, 'ours_warmup'))  # fills the cache of decoded images the peer trains on
    views, info = load_views(args.data, args.downscale, os.path.join(args.work, 'cache'))
    result['case']['views'] = info
    for threads in thread_counts:
        args.threads = threads
        torch.set_num_threads(threads)
        run = {'threads': threads, 'load_before': loadavg()}
        ours = run_ours(args, args.iterations, os.path.join(args.work, f'ours_{args.iterations}_t{threads}'))
        run['load_after_ours'] = loadavg()
        peer = train_peer(args, views, info)
        run['load_after_peer'] = loadavg()
        curve = [{'iterations': ours['iterations'], 'psnr': ours['psnr'], 'train_wall_s': ours['train_wall_s'],
                  'process_cpu_s': ours['process_cpu_s']}]
        for n in [int(x) for x in args.ours_extra.split(',') if x]:
            r = run_ours(args, n, os.path.join(args.work, f'ours_{n}_t{threads}'))
            curve.append({'iterations': n, 'psnr': r['psnr'], 'train_wall_s': r['train_wall_s'],
                          'process_cpu_s': r['process_cpu_s']})
        curve.sort(key=lambda c: c['iterations'])
        run['load_after'] = loadavg()
        run['rows'] = {'mavis': ours, 'torch_peer': peer}
        run['ours_psnr_vs_time'] = curve
        run['ratio'] = ratios(run)
        result['runs'].append(run)
        print(json.dumps({'threads': threads, 'rows': {k: {kk: v[kk] for kk in ('iterations_per_s', 'cpu_s_per_step', 'psnr',
                                                                                  'peak_memory_mb')}
                                                         for k, v in run['rows'].items()}, 'ratio': run['ratio']}, indent=2))
    result['load_end'] = loadavg()
    # One file, one entry per case (resolution, Gaussians, iterations); a run replaces its own.
    doc = json.load(open(args.out)) if os.path.exists(args.out) else {}
    doc = {'benchmark': result.pop('benchmark'), 'machine': result.pop('machine'), 'cases': doc.get('cases', {})}
    name = args.case or f"{info['width']}x{info['height']}_{len(views)}views_{result['runs'][0]['rows']['torch_peer']['gaussians']}g_{args.iterations}it"
    doc['cases'][name] = result
    write_cases(args.out, doc)


if __name__ == '__main__':
    main()
