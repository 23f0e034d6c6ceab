#!/usr/bin/python3
"""Make a copy of a capture session whose scans are dense, independent samples of the truth: a
stand-in for a denser scanner, where every sample carries noise of its own.

usage: resample_truth.py DATASET OUT [--split N] [--noise MM] [--seed N] [--scale ACTION=S ...]
                         [--interference bulge|twist]

  --split N    the true surface of every capture (gt/neutral.obj, gt/surfaces/<capture>.obj) split
               1:4 at its edge midpoints N times (default 2: ict-dev's 2.8 mm truth becomes 0.7 mm
               between samples); the new vertices lie on the truth's flat triangles, so the truth
               score.py measures against is exactly the surface sampled
  --noise MM   Gaussian noise of MM per axis on every sample, independent from sample to sample
               (default 0.15, ict-dev's scans' noise)
  --seed N     the noise's seed (default 1)
  --scale ACTION=S
               an actor whose ACTION is S times the one in DATASET (repeatable; e.g. AU12_R=0.6 for
               a smile weaker on one side): the truth of every capture of ACTION alone
               (gt/surfaces/<capture>.obj) and the action's true shape (gt/shapes/<ACTION>.obj)
               become neutral + S x their motion before sampling, and are written so into OUT/gt.
               Combinations, novel meshes and correctives keep DATASET's truth, so score.py's
               captures compare and its novel and corrective figures do not.
  --interference MODEL
               another interference model, with the same size as DATASET's at every vertex: each
               true corrective delta C (gt/correctives) becomes
                 bulge  |C| along the true neutral's outward normal (skin bunching out of the
                        surface instead of DATASET's interference, whatever that is),
                 twist  C's normal part kept, its tangential part turned 90 degrees about the
                        normal (the skin bunching sideways);
               and every capture a corrective is active in (gt/surfaces) and every novel mesh
               (gt/eval.json) changes by sum_C prod_members(w) (C_new - C), the product rule. The
               new truth is written into OUT/gt and sampled. Applied after --scale, which leaves
               combinations alone.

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


def write_obj_vertices(path, V):
    """Rewrites an OBJ's vertices as V, every other line as it was."""
    lines, k = [], 0
    for line in open(path):
        w = line.split()
        if w and w[0] == "v":
            if k >= len(V):
                raise SystemExit("%s: more than the %d vertices expected" % (path, len(V)))
            lines.append("v %.6f %.6f %.6f\n" % tuple(V[k]))
            k += 1
        else:
            lines.append(line)
    if k != len(V):
        raise SystemExit("%s: %d vertices, expected %d" % (path, k, len(V)))
    open(path, "w").writelines(lines)


def scale_obj(path, N, s):
    """Rewrites an OBJ's vertices V as N + s (V - N)."""
    V = read_obj(path)[0]
    if len(V) != len(N):
        raise SystemExit("%s: %d vertices, gt/neutral.obj has %d" % (path, len(V), len(N)))
    write_obj_vertices(path, N + s * (V - N))


def scale_truth(src, out, session, scales):
    """--scale: the captures of one action alone, and its true shape, scaled about the true neutral."""
    N, _ = read_obj(os.path.join(src, "gt", "neutral.obj"))
    for name, s in sorted(scales.items()):
        scale_obj(os.path.join(out, "gt", "shapes", name + ".obj"), N, s)
        caps = [c["name"] for c in session["scans"] if set(k for k, w in c["activations"].items() if w > 0) == {name}]
        for cap in caps:
            scale_obj(os.path.join(out, "gt", "surfaces", cap + ".obj"), N, s)
        print("%s: truth scaled by %g (shape and captures %s)" % (name, s, ", ".join(caps) or "none"))


def vertex_normals(V, F):
    """Area-weighted vertex normals, turned outward (away from the centroid) if the faces wind inward."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n = np.zeros_like(V)
    for k in range(3):
        np.add.at(n, F[:, k], fn)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    if ((V - V.mean(0)) * n).sum() < 0:
        n = -n
    return n


def change_interference(out, session, model):
    """--interference: every true corrective replaced by MODEL's, the surfaces that use it moved by the difference."""
    N, NF = read_obj(os.path.join(out, "gt", "neutral.obj"))
    n = vertex_normals(N, NF)
    change = {}
    for members in session["correctives"]:
        path = os.path.join(out, "gt", "correctives", "+".join(members) + ".obj")
        C = read_obj(path)[0] - N
        if len(C) != len(N):
            raise SystemExit("%s: %d vertices, gt/neutral.obj has %d" % (path, len(C), len(N)))
        normal = (C * n).sum(1, keepdims=True)
        if model == "bulge":
            new = np.linalg.norm(C, axis=1, keepdims=True) * n
        else:
            new = normal * n + np.cross(n, C - normal * n)
        write_obj_vertices(path, N + new)
        change[frozenset(members)] = new - C

    def moved(path, w):
        V = read_obj(path)[0]
        for key, d in change.items():
            if all(w.get(m, 0) > 0 for m in key):
                V = V + np.prod([w[m] for m in key]) * d
        write_obj_vertices(path, V)

    for cap in session["scans"]:
        moved(os.path.join(out, "gt", "surfaces", cap["name"] + ".obj"), cap["activations"])
    evp = os.path.join(out, "gt", "eval.json")
    if os.path.exists(evp):
        for e in json.load(open(evp))["novel"]:
            moved(os.path.join(out, e["mesh"]), e["activations"])
    print("interference: %s (%d correctives)" % (model, len(change)))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("out")
    ap.add_argument("--split", type=int, default=2)
    ap.add_argument("--noise", type=float, default=0.15)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scale", action="append", default=[], metavar="ACTION=S")
    ap.add_argument("--interference", choices=["bulge", "twist"])
    a = ap.parse_args()
    if a.split < 0 or a.noise < 0:
        raise SystemExit("--split and --noise must not be negative")
    scales = {}
    for item in a.scale:
        name, eq, value = item.partition("=")
        try:
            scales[name] = float(value)
        except ValueError:
            eq = ""
        if not eq or not name:
            raise SystemExit("--scale %s: expected ACTION=FACTOR, e.g. AU12_R=0.6" % item)
    src, out = a.dataset, a.out
    if os.path.exists(out):
        raise SystemExit("%s exists; give a new folder" % out)
    session = json.load(open(os.path.join(src, "session.json")))
    unknown = sorted(set(scales) - {sh["name"] for sh in session["shapes"]})
    if unknown:
        raise SystemExit("--scale %s: no shape of that name in %s/session.json" % (unknown[0], src))
    shutil.copytree(src, out, ignore=shutil.ignore_patterns("scans"))
    os.makedirs(os.path.join(out, "scans"))
    for name in sorted(os.listdir(os.path.join(src, "scans"))):
        if not name.endswith(".ply"):
            shutil.copy(os.path.join(src, "scans", name), os.path.join(out, "scans", name))
    if scales:
        scale_truth(src, out, session, scales)
    if a.interference:
        change_interference(out, session, a.interference)
    rng = np.random.default_rng(a.seed)
    for name in sorted(os.listdir(os.path.join(src, "scans"))):
        if not name.endswith(".ply"):
            continue
        cap = name[:-4]
        path = os.path.join(src, "scans", name)
        head, S, tail = read_ply(path)
        SF = ply_triangles(path, head, tail)
        rel = os.path.join("gt", "neutral.obj") if cap == "neutral" else os.path.join("gt", "surfaces", cap + ".obj")
        truth = os.path.join(out, rel)
        rigid = os.path.join(src, "gt", "rigid", cap + ".json")
        if not os.path.exists(truth) or not os.path.exists(rigid):
            raise SystemExit("%s: no %s or %s" % (path, truth, rigid))
        V, F = read_obj(truth)
        # The part the scan covers is found on DATASET's truth, which the scan sampled: a
        # surface moved by --scale or --interference keeps the same triangles.
        V0 = read_obj(os.path.join(src, rel))[0] if a.interference or scales else V
        M = np.array(json.load(open(rigid))["scan_to_neutral_scan"], dtype=np.float64)
        R, t = M[:3, :3], M[:3, 3]
        V, V0 = (V - t) @ R, (V0 - t) @ R  # neutral-scan frame -> this scan's frame (R^T (p - t))
        F0 = F
        for _ in range(a.split):
            V, F = split_triangles(V, F, arc=False)
            V0, F0 = split_triangles(V0, F0, arc=False)
        reach = 0.7 * median_edge(S, SF)
        d, _ = cKDTree(S).query(V0, distance_upper_bound=reach)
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
