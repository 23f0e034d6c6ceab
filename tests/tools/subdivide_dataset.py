#!/usr/bin/python3
"""A copy of a dataset whose template is denser: every triangle split in four at its edge midpoints.

usage: subdivide_dataset.py DATASET_DIR OUT_DIR [--levels N]

For the scaling benchmark (docs/benchmarks.md, "Template density"): production heads have 30k
vertices and more, the bundled template 8k. The template's own vertices keep their indices (so
its markers stay valid) and each edge adds one vertex at its midpoint. The ground truth in gt/
(neutral, shapes, correctives, capture surfaces, novel combinations) is subdivided the same way,
which is exact for the rig's linear evaluation, so score.py scores a rig fitted with the dense
template. The face region grows by the midpoints of its edges. Scans, markers and gt/rigid are
linked, not copied, and the session is copied: the captures are the same, only the template changes.
N levels multiply the triangle count by 4^N (1: the 8k template becomes 32k vertices).
"""
import argparse, json, os, sys

import numpy as np

SHARED_TOOLS = os.environ.get("SUPERPOSE_SCORE_TOOLS", "/work/shared/tools")
sys.path.insert(0, SHARED_TOOLS)
from meshio import load_obj, load_obj_verts  # noqa: E402


def subdivide(F, n):
    """Faces and the edge table of one midpoint split: (new faces, (#E, 2) edge endpoints)."""
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), 1)
    edges, inverse = np.unique(E, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    m = len(F)
    mid = n + inverse  # the midpoint vertex of each face's edges (01, 12, 20)
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = mid[:m], mid[m:2 * m], mid[2 * m:]
    G = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1), np.stack([ca, bc, c], 1),
                        np.stack([ab, bc, ca], 1)])
    return G, edges


def apply(V, edges):
    return np.concatenate([V, 0.5 * (V[edges[:, 0]] + V[edges[:, 1]])])


def write_obj(path, V, F, header=""):
    with open(path, "w") as f:
        if header:
            f.write(header)
        f.write("".join("v %.6f %.6f %.6f\n" % tuple(v) for v in V))
        f.write("".join("f %d %d %d\n" % tuple(t + 1) for t in F))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset"); ap.add_argument("out"); ap.add_argument("--levels", type=int, default=1)
    a = ap.parse_args()
    D, O = os.path.abspath(a.dataset), os.path.abspath(a.out)
    ses = json.load(open(os.path.join(D, "session.json")))
    T, F = load_obj(os.path.join(D, ses["template"]["mesh"]), tri=True)
    n0 = len(T)
    steps = []
    n = n0
    for _ in range(a.levels):
        F, edges = subdivide(F, n)
        steps.append(edges)
        n += len(edges)

    def dense(V):
        for edges in steps:
            V = apply(V, edges)
        return V

    os.makedirs(os.path.join(O, "gt"), exist_ok=True)
    header = "".join(l for l in open(os.path.join(D, ses["template"]["mesh"])) if l.startswith("#"))
    header += "# Midpoint-subdivided %d time(s) by superpose tests/tools/subdivide_dataset.py.\n" % a.levels
    write_obj(os.path.join(O, ses["template"]["mesh"]), dense(T), F, header)
    # The session is copied (its paths are relative to its own folder); everything else it names
    # is the same file.
    with open(os.path.join(O, "session.json"), "w") as f:
        json.dump(ses, f, indent=1)
    for name in os.listdir(D):
        if name not in ("gt", ses["template"]["mesh"]) and not os.path.exists(os.path.join(O, name)):
            os.symlink(os.path.join(D, name), os.path.join(O, name))
    gt = os.path.join(D, "gt")
    if os.path.isdir(gt):
        for name in os.listdir(gt):
            src, dst = os.path.join(gt, name), os.path.join(O, "gt", name)
            if name in ("neutral.obj",):
                write_obj(dst, dense(load_obj_verts(src)), F)
            elif name in ("shapes", "correctives", "surfaces", "novel"):
                os.makedirs(dst, exist_ok=True)
                for f in os.listdir(src):
                    if f.endswith(".obj"):
                        write_obj(os.path.join(dst, f), dense(load_obj_verts(os.path.join(src, f))), F)
            elif name == "face_region.json":
                region = np.zeros(n0, bool)
                region[json.load(open(src))["face_region_vertices"]] = True
                for edges in steps:
                    region = np.concatenate([region, region[edges[:, 0]] & region[edges[:, 1]]])
                json.dump({"face_region_vertices": np.nonzero(region)[0].tolist()}, open(dst, "w"))
            elif not os.path.exists(dst):
                os.symlink(src, dst)
    print("%s: template %d -> %d vertices, %d triangles" % (O, n0, n, len(F)))


if __name__ == "__main__":
    main()
