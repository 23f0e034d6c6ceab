#!/usr/bin/python3
"""Make a copy of a capture session that is harder in a known way: a stand-in for held-out sessions.

usage: perturb_dataset.py DATASET OUT [--densify N] [--noise MM] [--motion DEG,MM] [--identity MM] [--border MM]
                          [--seed N]

  --densify N       denser scans, as other scanners give them: every scan triangle split in four at its
                    edge midpoints, N times (4^N times the vertices; ict-dev's 35k become 140k at 1, 560k
                    at 2). A new vertex lies on the arc its edge's vertex normals give, not on the old flat
                    triangle (so the copy samples the skin and gt/ stays its truth); its noise is the
                    average of its ends' plus what --noise adds. For the scan-density benchmark.

  --noise MM        Gaussian noise of MM per axis added to every scan vertex (on top of the scan's own)
  --motion DEG,MM   every expression scan (and its markers) moved by a further rigid motion: a turn of
                    DEG/2..DEG degrees about a random axis through the face and a shift of MM/2..MM mm
  --identity MM     another actor: a smooth non-rigid warp of the actor's face (anisotropic scaling of
                    a few per cent and Gaussian bumps of up to MM mm, 20-30 mm wide) applied to every
                    scan, marker and ground-truth mesh in the neutral scan's frame; the template is
                    not warped, so the actor is that much farther from it
  --border MM       ragged scan borders, as scanners give them at silhouettes and trims: every vertex on a
                    scan's border (hole rims and the outer trim) gets a further Gaussian offset of MM per
                    axis, the next ring MM/2 (on top of --noise); the ground truth is not changed

The template, session.json and the licence travel unchanged; gt/ is rewritten to stay the truth of
the new scans (gt/rigid composes the extra motion; the warped gt meshes are warped point by point,
so the per-shape and per-corrective deltas of score.py are exact to first order in the warp's
gradient, the capture surfaces and novel meshes exactly). Deterministic for a seed. Scans must be
binary little-endian PLY with float x, y, z vertices (the layout of the bundled datasets).

A diagnostic for development: the product never reads gt/, and nothing here is an input of a fit.
"""
import argparse, glob, json, os, re, shutil, sys
import numpy as np


def read_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise SystemExit("%s: expected a binary little-endian PLY" % path)
    props, nv, in_vertex = [], None, False
    for line in header:
        w = line.split()
        if w[:2] == ["element", "vertex"]:
            nv, in_vertex = int(w[2]), True
        elif w[:1] == ["element"]:
            in_vertex = False
        elif w[:1] == ["property"] and in_vertex:
            props.append((w[1], w[2]))
    if props != [("float", "x"), ("float", "y"), ("float", "z")]:
        raise SystemExit("%s: vertex element must be float x, y, z only, found %s" % (path, props))
    V = np.frombuffer(data[end:end + 12 * nv], "<f4").reshape(nv, 3).astype(np.float64)
    return data[:end], V, data[end + 12 * nv:]


def ply_triangles(path, head, tail):
    """The faces of a PLY whose face element is a uchar-counted int list of triangles only."""
    h = head.decode("ascii")
    nf = int(h.split("element face ")[1].split()[0]) if "element face " in h else 0
    if "property list uchar int vertex_indices" not in h or len(tail) < 13 * nf:
        raise SystemExit("%s: expected triangles as 'property list uchar int vertex_indices'" % path)
    rec = np.frombuffer(tail[:13 * nf], dtype=np.dtype([("n", "u1"), ("v", "<i4", 3)]))
    if nf and (rec["n"] != 3).any():
        raise SystemExit("%s: --border needs a triangle mesh" % path)
    return rec["v"].astype(np.int64)


def vertex_normals(V, F):
    N = np.zeros_like(V)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    for k in range(3):
        np.add.at(N, F[:, k], fn)
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)


def split_triangles(V, F, arc=True):
    """One midpoint split of a triangle mesh: (V', F') with each triangle in four. A new vertex
    sits on the arc through its edge's ends that meets their vertex normals, not on the chord: the
    midpoint lifted by (n_a - n_b).(a - b) / 8 along the mean normal (the sagitta of a circle of
    the curvature the two normals give), so a denser copy samples the skin, not the old flat
    triangles. arc=False: on the chord (the flat triangles themselves)."""
    nv = len(V)
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    edges, inverse = np.unique(E, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    m = len(F)
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = nv + inverse[:m], nv + inverse[m:2 * m], nv + inverse[2 * m:]
    N = vertex_normals(V, F)
    pa, pb, na, nb = V[edges[:, 0]], V[edges[:, 1]], N[edges[:, 0]], N[edges[:, 1]]
    mean = na + nb
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-300)
    lift = ((na - nb) * (pa - pb)).sum(1) / 8.0 if arc else np.zeros(len(edges))
    W = np.concatenate([V, 0.5 * (pa + pb) + lift[:, None] * mean])
    G = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1), np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)])
    return W, G


def ply_with(head, V, F):
    """A PLY header and face block for new vertices and triangles (the header's other lines kept)."""
    h = head.decode("ascii")
    h = re.sub(r"element vertex \d+", "element vertex %d" % len(V), h)
    h = re.sub(r"element face \d+", "element face %d" % len(F), h)
    rec = np.empty(len(F), dtype=np.dtype([("n", "u1"), ("v", "<i4", 3)]))
    rec["n"] = 3
    rec["v"] = F
    return h.encode("ascii"), rec.tobytes()


def border_rings(F, nv):
    """Per vertex: 0 on a border edge, 1 on the next ring, 2 elsewhere."""
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = E[:, 0] * nv + E[:, 1]
    u, cnt = np.unique(key, return_counts=True)
    b = u[cnt == 1]
    ring = np.full(nv, 2)
    ring[np.concatenate([b // nv, b % nv])] = 0
    on = ring == 0
    nxt = on[F].any(1)
    ring[np.unique(F[nxt])] = np.minimum(ring[np.unique(F[nxt])], 1)
    return ring


def write_ply(path, head, V, tail):
    with open(path, "wb") as f:
        f.write(head)
        f.write(np.ascontiguousarray(V, dtype="<f4").tobytes())
        f.write(tail)


def obj_vertices_map(path, fn):
    """Rewrites the v lines of an OBJ through fn(V) and keeps every other line as it is."""
    lines = open(path).read().splitlines()
    idx = [i for i, l in enumerate(lines) if l.startswith("v ")]
    V = np.array([[float(x) for x in lines[i].split()[1:4]] for i in idx])
    W = fn(V)
    for i, p in zip(idx, W):
        lines[i] = "v %.6f %.6f %.6f" % tuple(p)
    open(path, "w").write("\n".join(lines) + "\n")


def rotation(axis, deg):
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def apply(T, P):
    return P @ T[:3, :3].T + T[:3, 3]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("out")
    ap.add_argument("--densify", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.0)
    ap.add_argument("--motion", default="")
    ap.add_argument("--identity", type=float, default=0.0)
    ap.add_argument("--border", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    if os.path.abspath(a.out) == os.path.abspath(a.dataset):
        raise SystemExit("OUT must differ from DATASET")
    rng = np.random.default_rng(a.seed)
    if os.path.exists(a.out):
        shutil.rmtree(a.out)
    shutil.copytree(a.dataset, a.out)
    ses = json.load(open(os.path.join(a.dataset, "session.json")))

    # The face's centre and size, from the neutral scan's markers (the warp and turns act about it).
    nm = json.load(open(os.path.join(a.dataset, ses["neutral"]["markers"])))["markers"]
    M = np.array(list(nm.values()), float)
    centre = M.mean(0)
    size = np.linalg.norm(M - centre, axis=1).max()

    # Identity warp in the neutral frame.
    S = np.diag(1 + rng.uniform(-0.04, 0.04, 3))
    bumps = []
    if a.identity > 0:
        for _ in range(6):
            c = centre + rng.normal(size=3) * 0.5 * size
            bumps.append((c, rng.uniform(20, 30), rng.normal(size=3) / np.sqrt(3) * a.identity))

    def warp(P):
        if a.identity <= 0:
            return P
        Q = centre + (P - centre) @ S.T
        for c, r, h in bumps:
            Q = Q + np.exp(-((P - c) ** 2).sum(1) / (2 * r * r))[:, None] * h
        return Q

    mot = [float(x) for x in a.motion.split(",")] if a.motion else [0.0, 0.0]
    log = {"seed": a.seed, "densify": a.densify, "noise_mm": a.noise, "border_mm": a.border, "motion": mot, "identity_mm": a.identity, "scans": {}}
    scans = [("neutral", ses["neutral"])] + [(s["name"], s) for s in ses["scans"]]
    for name, s in scans:
        rig_path = os.path.join(a.out, "gt", "rigid", name + ".json")
        T = np.eye(4)
        if os.path.exists(rig_path):
            T = np.array(json.load(open(rig_path))["scan_to_neutral_scan"], float)
        elif name != "neutral":
            raise SystemExit("%s: no gt/rigid/%s.json" % (a.dataset, name))
        Tinv = np.linalg.inv(T)
        # extra motion X (new scan frame = X * old scan frame)
        X = np.eye(4)
        if name != "neutral" and mot[0] > 0:
            ax = rng.normal(size=3)
            R = rotation(ax, rng.uniform(0.5, 1.0) * mot[0])
            shift = rng.normal(size=3)
            shift *= rng.uniform(0.5, 1.0) * mot[1] / np.linalg.norm(shift)
            cs = apply(Tinv, centre[None])[0]  # turn about the face centre in the scan's frame
            X[:3, :3] = R
            X[:3, 3] = cs - R @ cs + shift
        def move(P):
            return apply(X, apply(Tinv, warp(apply(T, P))))
        head, V, tail = read_ply(os.path.join(a.dataset, s["mesh"]))
        if a.densify > 0:
            F = ply_triangles(s["mesh"], head, tail)
            for _ in range(a.densify):
                V, F = split_triangles(V, F)
            head, tail = ply_with(head, V, F)
        V = move(V)
        if a.noise > 0:
            V = V + rng.normal(scale=a.noise, size=V.shape)
        if a.border > 0:
            ring = border_rings(ply_triangles(s["mesh"], head, tail), len(V))
            scale = np.where(ring == 0, a.border, np.where(ring == 1, 0.5 * a.border, 0.0))
            V = V + rng.normal(size=V.shape) * scale[:, None]
        write_ply(os.path.join(a.out, s["mesh"]), head, V, tail)
        mk_path = os.path.join(a.out, s["markers"])
        mk = json.load(open(mk_path))
        for k, p in mk["markers"].items():
            mk["markers"][k] = [round(float(x), 4) for x in move(np.array([p], float))[0]]
        json.dump(mk, open(mk_path, "w"), indent=1)
        if os.path.exists(rig_path):
            j = json.load(open(rig_path))
            j["scan_to_neutral_scan"] = (T @ np.linalg.inv(X)).tolist()
            json.dump(j, open(rig_path, "w"), indent=1)
        log["scans"][name] = {"extra_motion": X.tolist()}
        print("%-40s %6d vertices" % (name, len(V)), flush=True)
    if a.identity > 0:
        for p in sorted(glob.glob(os.path.join(a.out, "gt", "**", "*.obj"), recursive=True)):
            obj_vertices_map(p, warp)
    json.dump(log, open(os.path.join(a.out, "perturbation.json"), "w"), indent=1)
    readme = os.path.join(a.out, "README.md")
    with open(readme, "a") as f:
        f.write("\n\nPerturbed copy (tests/tools/perturb_dataset.py): noise %g mm, motion %s, identity warp %g mm, "
                "border noise %g mm, scan triangles split %d times, seed %d. Not a capture: a development check of the fit's "
                "generality.\n" % (a.noise, a.motion or "none", a.identity, a.border, a.densify, a.seed))


if __name__ == "__main__":
    main()
