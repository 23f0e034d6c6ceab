#!/usr/bin/python3
"""Make a copy of a capture session whose scans are dense, independent samples of the truth: a
stand-in for a denser scanner, where every sample carries noise of its own.

usage: resample_truth.py DATASET OUT [--split N] [--noise MM] [--seed N]

  --split N    the true surface of every capture (gt/neutral.obj, gt/surfaces/<capture>.obj) split
               1:4 at its edge midpoints N times (default 2: ict-dev's 2.8 mm truth becomes 0.7 mm
               between samples); the new vertices lie on the truth's flat triangles, so the truth
               score.py measures against is exactly the surface sampled
  --noise MM   Gaussian noise of MM per axis on every sample, independent from sample to sample
               (default 0.15, ict-dev's scans' noise)
  --seed N     the noise's seed (default 1)

Each dense surface is posed into its scan's frame (the inverse of gt/rigid), and only the part the
original scan covers is kept: the dense triangles whose corners all lie within 0.7 times the
original scan's median edge of one of its vertices, so the copy keeps the original's holes, trimmed
borders and openings. The markers, the template, session.json, the licence and gt/ travel unchanged.
Deterministic for a seed. Scans must be binary little-endian PLY with float x, y, z vertices.

What it shows, against perturb_dataset.py --densify (whose new samples interpolate the original's
noisy ones, so they carry no new information): whether a fit, or the reduction of dense scans to a
working spacing, uses the information that independent samples add.

A diagnostic for development: it reads gt/, which the product never does.
"""
import argparse, json, os, shutil, sys
import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from perturb_dataset import read_ply, ply_triangles, ply_with, split_triangles, write_ply  # noqa: E402


def read_obj(path):
    V, F = [], []
    for line in open(path):
        w = line.split()
        if not w:
            continue
        if w[0] == "v":
            V.append([float(x) for x in w[1:4]])
        elif w[0] == "f":
            idx = [int(x.split("/")[0]) - 1 for x in w[1:]]
            for k in range(1, len(idx) - 1):
                F.append([idx[0], idx[k], idx[k + 1]])
    return np.array(V, dtype=np.float64), np.array(F, dtype=np.int64)


def median_edge(V, F):
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return float(np.median(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("out")
    ap.add_argument("--split", type=int, default=2)
    ap.add_argument("--noise", type=float, default=0.15)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    if a.split < 0 or a.noise < 0:
        raise SystemExit("--split and --noise must not be negative")
    src, out = a.dataset, a.out
    if os.path.exists(out):
        raise SystemExit("%s exists; give a new folder" % out)
    shutil.copytree(src, out, ignore=shutil.ignore_patterns("scans"))
    os.makedirs(os.path.join(out, "scans"))
    for name in sorted(os.listdir(os.path.join(src, "scans"))):
        if not name.endswith(".ply"):
            shutil.copy(os.path.join(src, "scans", name), os.path.join(out, "scans", name))
    rng = np.random.default_rng(a.seed)
    for name in sorted(os.listdir(os.path.join(src, "scans"))):
        if not name.endswith(".ply"):
            continue
        cap = name[:-4]
        path = os.path.join(src, "scans", name)
        head, S, tail = read_ply(path)
        SF = ply_triangles(path, head, tail)
        truth = os.path.join(src, "gt", "neutral.obj") if cap == "neutral" else os.path.join(src, "gt", "surfaces", cap + ".obj")
        rigid = os.path.join(src, "gt", "rigid", cap + ".json")
        if not os.path.exists(truth) or not os.path.exists(rigid):
            raise SystemExit("%s: no %s or %s" % (path, truth, rigid))
        V, F = read_obj(truth)
        M = np.array(json.load(open(rigid))["scan_to_neutral_scan"], dtype=np.float64)
        R, t = M[:3, :3], M[:3, 3]
        V = (V - t) @ R  # neutral-scan frame -> this scan's frame (R^T (p - t))
        for _ in range(a.split):
            V, F = split_triangles(V, F, arc=False)
        reach = 0.7 * median_edge(S, SF)
        d, _ = cKDTree(S).query(V, distance_upper_bound=reach)
        near = np.isfinite(d)
        F = F[near[F].all(1)]
        used = np.unique(F)
        remap = np.full(len(V), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        V, F = V[used], remap[F]
        V = V + rng.normal(0.0, a.noise, V.shape)
        h, ftail = ply_with(head, V, F)
        write_ply(os.path.join(out, "scans", name), h, V, ftail)
        print("%s: %d vertices, %d triangles (original %d vertices)" % (cap, len(V), len(F), len(S)))


if __name__ == "__main__":
    main()
