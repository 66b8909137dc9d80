# Samples points on a site mesh near one instance, a stand-in for the prior map when initialising
# a splat model of an orbit capture (docs/splatting.md, "Quality"). Pure Python, no numpy.
# Usage: site_points.py SITE INSTANCE RADIUS_M N_INSTANCE N_BACKGROUND OUT.ply [FALLOFF_M]
# With FALLOFF_M, background density is uniform within FALLOFF_M of the instance and falls as
# 1/distance^2 beyond (about constant density in the images of an orbit around it).
import itertools, struct, sys, random, math
site, inst, radius, n_inst, n_bg, out = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), sys.argv[6]
falloff = float(sys.argv[7]) if len(sys.argv) > 7 else 0.0
import json
meta = json.load(open(site + '/site.json'))
c = [i for i in meta['instances'] if i['id'] == inst][0]['centre']
data = open(site + '/mesh.ply', 'rb').read()
h = data.index(b'end_header\n') + len(b'end_header\n')
head = data[:h].decode()
nv = int(head.split('element vertex ')[1].split()[0]); nf = int(head.split('element face ')[1].split()[0])
V = [struct.unpack_from('<5f', data, h + 20 * i)[:3] for i in range(nv)]
o = h + 20 * nv
faces = []
for i in range(nf):
    k = data[o]; idx = struct.unpack_from('<%di' % k, data, o + 1); o += 1 + 4 * k
    label, fi, mat = struct.unpack_from('<BiH', data, o); o += 7
    faces.append((idx, fi))
random.seed(1)
def tri_area(a, b, cc):
    u = [b[j] - a[j] for j in range(3)]; v = [cc[j] - a[j] for j in range(3)]
    x = [u[1]*v[2]-u[2]*v[1], u[2]*v[0]-u[0]*v[2], u[0]*v[1]-u[1]*v[0]]
    return 0.5 * math.sqrt(sum(t*t for t in x))
tris_i, tris_b = [], []
for idx, fi in faces:
    for t in range(1, len(idx) - 1):
        tri = (V[idx[0]], V[idx[t]], V[idx[t + 1]])
        (tris_i if fi == inst else tris_b).append(tri)
def sample(tris, n, keep):
    cum = list(itertools.accumulate(tri_area(*t) for t in tris))
    pts = []
    tries = 0
    while len(pts) < n and tries < 200 * n:
        for a, b, cc in random.choices(tris, cum_weights=cum, k=min(4096, 200 * n - tries)):
            tries += 1
            r1, r2 = random.random(), random.random()
            if r1 + r2 > 1: r1, r2 = 1 - r1, 1 - r2
            p = [a[j] + r1 * (b[j] - a[j]) + r2 * (cc[j] - a[j]) for j in range(3)]
            if keep(p) and len(pts) < n: pts.append(p)
    return pts
# Background triangles clipped to the radius first so sampling is not wasted far away.
def near(p):
    d2 = (p[0]-c[0])**2 + (p[1]-c[1])**2
    return d2 < radius**2 and (falloff <= 0 or d2 <= falloff**2 or random.random() < falloff**2 / d2)
tris_b = [t for t in tris_b if any(near(v) for v in t) or tri_area(*t) > 4]
P = [(p, inst) for p in sample(tris_i, n_inst, lambda p: True)] + [(p, -1) for p in sample(tris_b, n_bg, near)]
with open(out, 'wb') as f:
    f.write(('ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\n'
             'property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n' % len(P)).encode())
    for p, i in P: f.write(struct.pack('<3f3B', *p, 128, 128, 128))
print(len(P), 'points')
