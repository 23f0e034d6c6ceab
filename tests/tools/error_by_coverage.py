#!/usr/bin/python3
"""Where a fitted rig's error lives, against what the scans can show (a diagnostic; reads gt/).

usage: error_by_coverage.py DATASET_DIR RIG_DIR [--captures NAME,NAME,...] [--regions N] [--correctives] [--floor]
                            [--placement] [--swap] [--combinations [MM]] [--oracle-rig OUT] [--tangential]
                            [--never-truth OUT] [--neutral-holes] [--rim]

For every capture it splits the face region's vertices by what the scans saw of them (through the
true pose in gt/rigid): seen by that capture's scan, in a hole of that scan but seen by another
scan, or seen by no scan at all ("never": occluded from the scanner in every capture). For each
class it prints the rig's point-to-surface error against gt/surfaces (score.py's distance, from the
rig's vertices, and for captures also from the truth's vertices to the rig). For the neutral it also prints the floor of a smoothness prior: the ground truth
kept where some scan sees it and filled by the bi-Laplacian of the displacement from the
similarity-aligned template elsewhere; no fitter that fills unseen skin from a smoothness prior
does better there. And the same fill from the rig's own rim: when it scores like the rig, the
never-seen error is the rim's, not the fill's.

With --regions N it also prints, per capture, the N facial regions (each face-region vertex goes to
its nearest template landmark; physical mk_* markers are left out) that hold the largest share of
score.py's squared error, both directions, with the vertex error of the rig there (how far its
vertices are from where the truth's are: motion along the skin shows here, not in the surface error).

With --floor it prints, for every single-action capture, the floor of a smoothness fill: the true
neutral plus the true delta where that capture's scan sees the skin, filled elsewhere by the
membrane or the bi-Laplacian, scored as score.py does, beside the rig's own score.

With --placement it splits the fitted neutral's vertex error along the true normals and along the
skin, and the part along the skin into what an 8 mm average keeps (a slide of the whole
parametrisation) and the rest, per landmark region beside the neutral scan's own marker error there
(score.py charges a slide only where the surface curves). It also scores the rig's parametrisation
laid on the true surface (every fitted neutral vertex moved to its closest point on the truth): what
the slide alone costs in score.py's neutral figure, the floor of any fit that places the template's
vertices where this one does.

With --swap it prints, for every single-action capture, the rig's score beside the score of the
rig's delta on the true neutral and of the true delta on the rig's neutral: which half of the error
is the neutral's and which the action's.

With --combinations [MM] it prints, for every single-action capture, how much of the skin in its
scan's holes (seen by another scan) some combination containing the action sees where the other
members' true motion is under MM (default 0.3): there that combination shows the action alone. It
prints the rig's error there and over the rest of the hole: the upper bound of filling a single
action's holes from its combinations.

With --oracle-rig OUT it writes a whole rig (neutral.obj, shapes/, correctives/) that knows the
truth wherever a scan sees the skin and fills the rest by the bi-Laplacian: the neutral is the
floor above; each action's delta is the truth where its own capture sees the skin; each declared
corrective is, where its own capture (the one activating exactly its members) sees the skin, what
that capture's truth leaves over after the oracle's muscles and lower-order correctives, divided by
the product of the weights. `score.py DATASET OUT` then grades it like any rig: what a fitter whose
only knowledge of unseen skin is smoothness could reach with perfect data everywhere else.

With --tangential it prints, for every single-action capture, how much of the true motion along
the skin (the part orthogonal to the rig neutral's normals) the rig's delta has over the skin its
own scan sees: the share (projection on the truth's over its energy) and the median cosine, where
the truth slides 2-5 mm and more than 5 mm. Beside it, the share an idealised estimator recovers:
the true delta's normal part observed exactly at every seen vertex (no noise, no closest points),
everything else left to the bi-Laplacian at 1 mm with membrane share 0.2 (the muscles' defaults) or
at 3 mm without a membrane. When the rig's share is near the estimator's, the shortfall is what
point-to-plane data and smoothness allow, not the optimiser's.

With --never-truth OUT it writes the rig with its neutral, every delta and every corrective
replaced by the truth's on the skin no scan sees and kept everywhere else: score.py then tells how
much of each figure is that skin (docs/fitting.md, "Where the error is", session 40).

With --neutral-holes it asks whether the moving captures could fill the neutral scan's holes: over
the holes some capture sees, each capture's fitted surface minus its delta continued into the holes
from the skin the neutral scan sees (bi-Laplacian) implies a neutral; it prints the hole's error for
their averages under a few weightings, each capture's own error there, and the rig's error by how
many captures barely move there.

With --rim it prints, for every single-action capture, how much of the action's true motion its
delta has next to the skin no scan sees: by distance along the skin from the never-seen vertices
the action moves more than 3 mm, for the skin its own scan sees, its holes and the never-seen
skin, the mean true and fitted motion, their ratio and the vertex error. The fill of the
never-seen skin continues that rim (docs/benchmarks.md, Fit, session 41: the mouth corners).

With --correctives it prints every declared corrective's true delta split into its part along the
true neutral's normals and along the skin, the rig's delta and its normal part, and the errors;
then, over all correctives, what their true normal parts allow: nothing along the skin, the rig's
part along the skin, or the attenuation model (-beta times the true base's part along the skin);
and where each corrective's vertex error lies: on skin its own captures see, in their holes that
another scan sees, or on skin no scan sees.
"""
import argparse, importlib.util, json, os, sys
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

SHARED_TOOLS = os.environ.get("SUPERPOSE_SCORE_TOOLS", "/work/shared/tools")
sys.path.insert(0, SHARED_TOOLS)
from meshio import load_obj, load_obj_verts, save_obj  # noqa: E402

spec = importlib.util.spec_from_file_location("score", os.path.join(SHARED_TOOLS, "score.py"))
score = importlib.util.module_from_spec(spec)
spec.loader.exec_module(score)


def load_ply(path):
    """Binary little-endian PLY with float xyz and uchar/int triangles (the dataset's format)."""
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    nv = int(next(l for l in header if l.startswith("element vertex")).split()[2])
    return np.frombuffer(data[end:end + 12 * nv], "<f4").reshape(nv, 3).astype(float)


def similarity(A, B):
    ma, mb = A.mean(0), B.mean(0)
    a, b = A - ma, B - mb
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    R = U @ d @ Vt
    s = (S * np.diag(d)).sum() / (a ** 2).sum()
    return s * (A - ma) @ R.T + mb


def closest_points_on_mesh(P, V, F, k=16):
    """The closest point on the triangle mesh (V, F) to each row of P, among the k triangles with the
    nearest centroids (Ericson, RTCD 5.1.5, as score.py measures distances)."""
    _, idx = cKDTree(V[F].mean(1)).query(P, k=k)
    best = np.full(len(P), np.inf)
    Q = np.array(P, dtype=float)
    for j in range(k):
        f = F[idx[:, j]]
        A, B, C = V[f[:, 0]], V[f[:, 1]], V[f[:, 2]]
        ab, ac, ap = B - A, C - A, P - A
        d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
        bp, cp = P - B, P - C
        d3, d4, d5, d6 = (ab * bp).sum(1), (ac * bp).sum(1), (ab * cp).sum(1), (ac * cp).sum(1)
        vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
        safe = lambda x: np.where(np.abs(x) < 1e-30, 1e-30, x)  # noqa: E731
        den = safe(va + vb + vc)
        X = A + ab * (vb / den)[:, None] + ac * (vc / den)[:, None]
        t = d1 / safe(d1 - d3)
        X = np.where(((vc <= 0) & (d1 >= 0) & (d3 <= 0))[:, None], A + ab * t[:, None], X)
        t = d2 / safe(d2 - d6)
        X = np.where(((vb <= 0) & (d2 >= 0) & (d6 <= 0))[:, None], A + ac * t[:, None], X)
        t = (d4 - d3) / safe((d4 - d3) + (d5 - d6))
        X = np.where(((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0))[:, None], B + (C - B) * t[:, None], X)
        X = np.where(((d1 <= 0) & (d2 <= 0))[:, None], A, X)
        X = np.where(((d3 >= 0) & (d4 <= d3))[:, None], B, X)
        X = np.where(((d6 >= 0) & (d5 <= d6))[:, None], C, X)
        d = np.linalg.norm(P - X, axis=1)
        closer = d < best
        best[closer] = d[closer]
        Q[closer] = X[closer]
    return Q


def vertex_normals(V, F):
    """Area-weighted unit vertex normals, and the face normals (twice each face's area) they sum."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.zeros_like(V)
    for k in range(3):
        np.add.at(vn, F[:, k], fn)
    return vn / (np.linalg.norm(vn, axis=1)[:, None] + 1e-30), fn


def cotangent_laplacian(V, F):
    n = len(V)
    I, J, W = [], [], []
    for k in range(3):
        i, j, l = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        u, v = V[i] - V[l], V[j] - V[l]
        c = (u * v).sum(1) / np.maximum(np.linalg.norm(np.cross(u, v), axis=1), 1e-12)
        I += [i, j]; J += [j, i]; W += [0.5 * c, 0.5 * c]
    Wm = sp.coo_matrix((np.concatenate(W), (np.concatenate(I), np.concatenate(J))), shape=(n, n)).tocsr()
    return sp.diags(np.asarray(Wm.sum(1)).ravel()) - Wm


def write_oracle_rig(out, ses, D, F, neutral, gN, seen):
    """The --oracle-rig: truth where a scan sees the skin, the bi-Laplacian fill elsewhere."""
    Lg = cotangent_laplacian(gN, F)
    K = (Lg.T @ Lg).tocsr()

    def fill(X, known):
        X = X.copy()
        u = ~known
        X[u] = sla.spsolve(K[u][:, u].tocsc(), -(K[u][:, known] @ X[known]))
        return X

    truth = {s["name"]: load_obj_verts(os.path.join(D, "gt", "surfaces", s["name"] + ".obj")) for s in ses["scans"]}
    save_obj(os.path.join(out, "neutral.obj"), neutral, F)
    deltas = {}
    for s in ses["scans"]:
        if len(s["activations"]) != 1:
            continue
        (nm, w), = s["activations"].items()
        if nm in deltas or w <= 0:
            continue
        deltas[nm] = fill((truth[s["name"]] - gN) / w, seen[s["name"]])
        save_obj(os.path.join(out, "shapes", nm + ".obj"), neutral + deltas[nm], F)
    corr = {}
    for members in sorted(ses.get("correctives", []), key=len):
        key = frozenset(members)
        cap = next((s for s in ses["scans"] if frozenset(s["activations"]) == key), None)
        if cap is None or any(m not in deltas for m in members):
            continue
        w = cap["activations"]
        model = neutral + sum(w[m] * deltas[m] for m in members)
        for k, C in corr.items():
            if k < key:
                model = model + np.prod([w[m] for m in k]) * C
        corr[key] = fill((truth[cap["name"]] - model) / np.prod([w[m] for m in members]), seen[cap["name"]])
        save_obj(os.path.join(out, "correctives", "+".join(members) + ".obj"), neutral + corr[key], F)
    print("oracle rig written to %s: %d shapes, %d correctives" % (out, len(deltas), len(corr)))


def tangential_shares(ses, D, F, rN, rS, gN, seen, region, want):
    """--tangential: the rig's share of the true motion along the seen skin, and an idealised
    normal-only estimator's."""
    n = len(rN)
    vn, fn = vertex_normals(rN, F)
    mass = np.zeros(n)
    for k in range(3):
        np.add.at(mass, F[:, k], np.linalg.norm(fn, axis=1) / 6)
    L = cotangent_laplacian(rN, F)
    K = (L.T @ sp.diags(1 / np.maximum(mass, 1e-12)) @ L).tocsr()
    along = lambda X: X - (X * vn).sum(1)[:, None] * vn  # noqa: E731
    r, c = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    rows_i = (3 * np.arange(n)[:, None, None] + r[None]).ravel()
    cols_i = (3 * np.arange(n)[:, None, None] + c[None]).ravel()

    def estimate(g, known, length, membrane):
        # min sum_i m_i known_i (n_i . (x_i - g_i))^2 + length^4 x'Kx + membrane length^2 x'Lx + 1e-4 |x|^2_M
        blocks = (mass * known)[:, None, None] * vn[:, :, None] * vn[:, None, :]
        A = sp.coo_matrix((blocks.ravel(), (rows_i, cols_i)), shape=(3 * n, 3 * n)).tocsr()
        A = A + sp.kron(length ** 4 * K + membrane * length ** 2 * L + 1e-4 * sp.diags(mass), sp.eye(3)).tocsr()
        return sla.spsolve(A.tocsc(), (blocks @ g[:, :, None])[:, :, 0].ravel()).reshape(n, 3)

    def share(X, gt, k):
        xt = along(X)
        cos = (xt[k] * gt[k]).sum(1) / (np.linalg.norm(xt[k], axis=1) * np.linalg.norm(gt[k], axis=1) + 1e-12)
        return (xt[k] * gt[k]).sum() / max((gt[k] ** 2).sum(), 1e-30), float(np.median(cos))

    print("%-10s %-9s %6s %14s %14s %14s" % ("single", "true mm", "verts", "rig share/cos", "est 1mm,0.2", "est 3mm,0"))
    for s in ses["scans"]:
        if len(s["activations"]) != 1 or (want and s["name"] not in want):
            continue
        (nm, w), = s["activations"].items()
        if nm not in rS or w <= 0:
            continue
        g = (load_obj_verts(os.path.join(D, "gt", "surfaces", s["name"] + ".obj")) - gN) / w
        gt = along(g)
        mag = np.linalg.norm(gt, axis=1)
        known = seen[s["name"]].astype(float)
        est = [estimate(g, known, 1.0, 0.2), estimate(g, known, 3.0, 0.0)]
        for lo, hi in [(2.0, 5.0), (5.0, np.inf)]:
            k = seen[s["name"]] & region & (mag >= lo) & (mag < hi)
            if k.sum() < 5:
                continue
            rs, rc = share(rS[nm], gt, k)
            e = [share(X, gt, k)[0] for X in est]
            print("%-10s %-9s %6d %8.2f /%5.2f %14.2f %14.2f" % (nm, "%g-%g" % (lo, hi), k.sum(), rs, rc, e[0], e[1]), flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset"); ap.add_argument("rig"); ap.add_argument("--captures", default="")
    ap.add_argument("--regions", type=int, default=0)
    ap.add_argument("--tangential", action="store_true")
    ap.add_argument("--correctives", action="store_true")
    ap.add_argument("--floor", action="store_true")
    ap.add_argument("--placement", action="store_true")
    ap.add_argument("--swap", action="store_true")
    ap.add_argument("--combinations", type=float, nargs="?", const=0.3, default=None, metavar="MM")
    ap.add_argument("--oracle-rig", default="", metavar="OUT")
    ap.add_argument("--never-truth", default="", metavar="OUT")
    ap.add_argument("--neutral-holes", action="store_true")
    ap.add_argument("--rim", action="store_true")
    a = ap.parse_args()
    D, R = a.dataset, a.rig
    ses = json.load(open(os.path.join(D, "session.json")))
    T, F = load_obj(os.path.join(D, "template.obj"), tri=True)
    n = len(T)
    region = np.zeros(n, bool)
    region[json.load(open(os.path.join(D, "gt", "face_region.json")))["face_region_vertices"]] = True
    incident = np.zeros(n, np.int64)
    for k in range(3):
        incident[F[:, k]] = np.arange(len(F))
    gN = load_obj_verts(os.path.join(D, "gt", "neutral.obj"))
    # score.py's samples over the face region: its triangles and vertices.
    score_region = ((np.nonzero(region[F].all(1))[0], incident[region]), np.nonzero(region)[0])

    def surface_rms(A, B):
        return score.surface_error(A, B, F, *score_region)["rms"]

    # What each scan sees: gt vertices within 1.5 mm of the scan (the scans' spacing is about 1.4 mm).
    captures = [s["name"] for s in ses["scans"]]
    seen = {}
    for name, mesh, truth in [("neutral", ses["neutral"]["mesh"], gN)] + [
            (s["name"], s["mesh"], None) for s in ses["scans"]]:
        P = load_ply(os.path.join(D, mesh))
        if name != "neutral":
            M = np.array(json.load(open(os.path.join(D, "gt", "rigid", name + ".json")))["scan_to_neutral_scan"])
            P = P @ M[:3, :3].T + M[:3, 3]
            truth = load_obj_verts(os.path.join(D, "gt", "surfaces", name + ".obj"))
        seen[name] = cKDTree(P).query(truth)[0] < 1.5
    never = ~np.any(np.array(list(seen.values())), axis=0)
    print("face region: %d vertices; never seen by any scan: %.1f %%; holes of the neutral scan: %.1f %%" % (
        region.sum(), 100 * (never & region).mean() / region.mean(), 100 * (~seen["neutral"] & region).mean() / region.mean()))

    def never_seen_refilled(V):
        """V where some scan sees the skin; elsewhere the bi-Laplacian fill of V's displacement from
        the template similarity-aligned to V."""
        TS = similarity(T, V)
        L = cotangent_laplacian(TS, F)
        K = (L.T @ L).tocsr()
        X = V - TS
        X[never] = sla.spsolve(K[never][:, never].tocsc(), -(K[never][:, ~never] @ X[~never]))
        return TS + X

    # The floor of a smoothness prior for the neutral.
    filled = never_seen_refilled(gN)
    floor = score.surface_error(filled, gN, F, *score_region)
    d = score.point_to_surface(filled, incident, gN, F)
    print("neutral floor (gt where seen, bi-Laplacian fill where never seen): score surface RMS %.3f mm, %.3f mm over never-seen"
          % (floor["rms"], np.sqrt((d[region & never] ** 2).mean())))

    if a.oracle_rig:
        write_oracle_rig(a.oracle_rig, ses, D, F, filled, gN, seen)

    rN = load_obj_verts(os.path.join(R, "neutral.obj"))
    rS = {s["name"]: load_obj_verts(os.path.join(R, "shapes", s["name"] + ".obj")) - rN for s in ses["shapes"]
          if os.path.exists(os.path.join(R, "shapes", s["name"] + ".obj"))}
    rC = {}
    cdir = os.path.join(R, "correctives")
    if os.path.isdir(cdir):
        for f in sorted(os.listdir(cdir)):
            if f.endswith(".obj"):
                rC[frozenset(f[:-4].split("+"))] = load_obj_verts(os.path.join(cdir, f)) - rN

    def evaluate(w):
        V = rN.copy()
        for k, x in w.items():
            if k in rS:
                V += x * rS[k]
        for k, C in rC.items():
            if all(m in w and w[m] > 0 for m in k):
                V += np.prod([w[m] for m in k]) * C
        return V

    def rms(x):
        return float(np.sqrt((x ** 2).mean())) if len(x) else 0.0

    d = score.point_to_surface(rN, incident, gN, F)
    print("%-40s %7s %7s %7s %7s   (share of the face: hole / never)" % ("", "all", "seen", "hole", "never"))
    sN = seen["neutral"]
    print("%-40s %7.3f %7.3f %7.3f %7.3f" % ("neutral", rms(d[region]), rms(d[region & sN]), rms(d[region & ~sN & ~never]),
                                            rms(d[region & never])))
    # The floor's fill from the rig's own rim instead of the truth: is the never-seen error the fill's or the rim's?
    dr = score.point_to_surface(never_seen_refilled(rN), incident, gN, F)
    print("%-40s %7.3f %31.3f   (the rig's never-seen skin refilled by the bi-Laplacian from its own rim)" % (
        "neutral, refilled", rms(dr[region]), rms(dr[region & never])))
    landmarks = {k: v for k, v in json.load(open(os.path.join(D, ses["template"]["markers"]))).items()
                 if not k.startswith("mk_")}
    lnames = sorted(landmarks)
    LP = T[[landmarks[k] for k in lnames]]
    ridx = np.nonzero(region)[0]
    nearest = np.argmin(((T[ridx][:, None, :] - LP[None]) ** 2).sum(2), 1) if lnames else np.zeros(len(ridx), int)

    def by_region(V, g, d_rig, d_truth):
        """The regions with the largest share of the symmetric squared error."""
        e2 = d_rig[ridx] ** 2 + d_truth[ridx] ** 2
        ve = np.linalg.norm(V[ridx] - g[ridx], axis=1)
        rows = []
        for i, n in enumerate(lnames):
            m = nearest == i
            if m.any():
                rows.append((e2[m].sum() / max(e2.sum(), 1e-30), n, m.sum(), np.sqrt(e2[m].mean() / 2), ve[m].mean()))
        rows.sort(reverse=True)
        for share, n, k, r, v in rows[:a.regions]:
            print("    %-18s %4d vertices  %4.0f %% of the squared error  surface %.3f mm  vertex %.2f mm" % (n, k, 100 * share, r, v))

    vn, _ = vertex_normals(gN, F)  # the true neutral's vertex normals

    if a.placement:
        E = rN - gN
        en = (E * vn).sum(1)
        Et = E - en[:, None] * vn
        tree = cKDTree(gN)
        low = np.array([Et[tree.query_ball_point(gN[i], 8.0)].mean(0) for i in ridx])
        print("neutral vertex error (RMS over the face, mm): along the normals %.3f, along the skin %.3f "
              "(its 8 mm average %.3f, the rest %.3f)" % (rms(en[ridx]), rms(np.linalg.norm(Et[ridx], axis=1)),
                                                         rms(np.linalg.norm(low, axis=1)),
                                                         rms(np.linalg.norm(Et[ridx] - low, axis=1))))
        print("the rig's parametrisation on the true surface (the slide alone): score surface RMS %.3f mm, the rig %.3f"
              % (surface_rms(closest_points_on_mesh(rN, gN, F), gN), surface_rms(rN, gN)))
        marks = json.load(open(os.path.join(D, ses["neutral"]["markers"]))).get("markers", {})
        print("    %-18s %8s %15s %15s   (the neutral scan's marker against the truth)" % ("region", "vertices", "along the skin",
                                                                                        "along normals"))
        for i, nme in enumerate(lnames):
            m = nearest == i
            if not m.any():
                continue
            line = "    %-18s %8d %15.2f %15.3f" % (nme, m.sum(), rms(np.linalg.norm(Et[ridx][m], axis=1)), rms(en[ridx][m]))
            v = landmarks[nme]
            if nme in marks:
                e = np.array(marks[nme]) - gN[v]
                line += "   marker: along the skin %.2f, normal %+.2f" % (np.linalg.norm(e - (e @ vn[v]) * vn[v]), e @ vn[v])
            print(line)

    if a.never_truth:
        out = a.never_truth
        for sub in ("shapes", "correctives"):
            os.makedirs(os.path.join(out, sub), exist_ok=True)
        N = rN.copy()
        N[never] = gN[never]
        save_obj(os.path.join(out, "neutral.obj"), N, F)
        for sh in ses["shapes"]:
            if sh["name"] in rS:
                d = rS[sh["name"]].copy()
                d[never] = (load_obj_verts(os.path.join(D, "gt", "shapes", sh["name"] + ".obj")) - gN)[never]
                save_obj(os.path.join(out, "shapes", sh["name"] + ".obj"), N + d, F)
        for key, C in rC.items():
            name = next("+".join(c) for c in ses["correctives"] if frozenset(c) == key)
            d = C.copy()
            d[never] = (load_obj_verts(os.path.join(D, "gt", "correctives", name + ".obj")) - gN)[never]
            save_obj(os.path.join(out, "correctives", name + ".obj"), N + d, F)
        print("rig with the truth on the never-seen skin written to %s" % out)

    if a.neutral_holes:
        H = region & ~seen["neutral"] & ~never
        U = ~seen["neutral"]
        Lr = cotangent_laplacian(rN, F)
        K = (Lr.T @ Lr).tocsr()
        solve_u = sla.splu(K[U][:, U].tocsc())
        Kuk = K[U][:, ~U]
        implied, moved, own = [], [], []
        for sc in ses["scans"]:
            m = H & seen[sc["name"]]
            if not m.any():
                continue
            X = evaluate(sc["activations"])
            d = X - rN
            cont = d.copy()
            cont[U] = solve_u.solve(-(Kuk @ d[~U]))
            implied.append(np.where(m[:, None], X - cont, 0.0))
            moved.append(np.where(m, np.linalg.norm(cont, axis=1), np.inf))
            g = load_obj_verts(os.path.join(D, "gt", "surfaces", sc["name"] + ".obj"))
            e = score.point_to_surface(X, incident, g, F)
            own.append((sc["name"], m.sum(), rms(e[m]), rms(e[region & seen[sc["name"]] & seen["neutral"]])))
        implied, moved = np.array(implied), np.array(moved)
        base = score.point_to_surface(rN, incident, gN, F)
        print("neutral holes some capture sees: %d face vertices (%.1f %% of the face), the rig %.3f mm there" % (
            H.sum(), 100 * H.sum() / region.sum(), rms(base[H])))
        seen_by = np.isfinite(moved)
        for label, W in [("equal weights", seen_by * 1.0), ("continued delta < 0.1 mm", (moved < 0.1) * 1.0),
                         ("continued delta < 0.3 mm", (moved < 0.3) * 1.0),
                         ("exp(-|d| / 0.3 mm)", np.where(seen_by, np.exp(-np.where(seen_by, moved, 0) / 0.3), 0)),
                         ("1 / (0.05 + |d|^2)", np.where(seen_by, 1 / (0.05 + np.where(seen_by, moved, 0) ** 2), 0))]:
            ws = W.sum(0)
            ok = H & (ws > 0)
            V = rN.copy()
            V[ok] = (implied * W[:, :, None]).sum(0)[ok] / ws[ok, None]
            e = score.point_to_surface(V, incident, gN, F)
            print("  implied by the captures, %-26s %4d vertices: %.3f -> %.3f; whole hole %.3f" % (label, ok.sum(), rms(base[ok]), rms(e[ok]),
                                                                                               rms(e[H])))
        for name, k, e_hole, e_both in own:
            print("  %-40s sees %4d: its fit against its truth %.3f there, %.3f where the neutral scan sees too" % (name, k, e_hole, e_both))
        still = np.sum(moved < 0.1, 0)
        for lo, hi in [(0, 0), (1, 2), (3, 5), (6, 10), (11, 10 ** 6)]:
            m = H & (still >= lo) & (still <= hi)
            if m.any():
                print("  seen by %d-%d captures that barely move there: %4d vertices, the rig %.3f" % (lo, min(hi, 999), m.sum(), rms(base[m])))

    if a.correctives:
        def vr(X):
            return float(np.sqrt((np.linalg.norm(X[region], axis=1) ** 2).mean()))

        def normal_part(X):
            return (X * vn).sum(1)[:, None] * vn
        gC = {frozenset(c): load_obj_verts(os.path.join(D, "gt", "correctives", "+".join(c) + ".obj")) - gN for c in ses["correctives"]}
        print("%-40s %24s %18s %7s %7s" % ("corrective (RMS over the face, mm)", "truth: all normal along", "rig: all normal",
                                           "error", "normal"))
        for c in ses["correctives"]:
            name = "+".join(c)
            g = gC[frozenset(c)]
            r = rC.get(frozenset(c), np.zeros_like(gN))
            gn, rn = normal_part(g), normal_part(r)
            print("%-40s %8.3f %7.3f %7.3f %10.3f %7.3f %7.3f %7.3f" % (name, vr(g), vr(gn), vr(g - gn), vr(r), vr(rn), vr(r - g),
                                                                       vr(rn - gn)))
        # What the normal parts alone allow: each corrective's error with its true normal part and
        # nothing along the skin, with the rig's part along the skin, and with the attenuation
        # model fed the truth (along the skin -beta times the true base's part, the base being the
        # members' true deltas and the true smaller correctives it contains, beta one number per
        # corrective fitted to the normal parts where the base's normal part exceeds a fifth of its
        # largest, as RigFitOptions::corrective_attenuation_weight's prior does with the rig's).
        gS = {sh["name"]: load_obj_verts(os.path.join(D, "gt", "shapes", sh["name"] + ".obj")) - gN for sh in ses["shapes"]}
        rows = []
        for c in ses["correctives"]:
            key = frozenset(c)
            g, r = gC[key], rC.get(key, np.zeros_like(gN))
            base = sum(gS[m] for m in c) + sum((C for k, C in gC.items() if k < key), np.zeros_like(gN))
            gn, bn = (g * vn).sum(1), (base * vn).sum(1)
            m = region & (np.abs(bn) > 0.2 * np.abs(bn[region]).max())
            beta = -(gn[m] * bn[m]).sum() / max((bn[m] ** 2).sum(), 1e-12)
            rows.append((vr(normal_part(g) - g), vr(normal_part(g) + r - normal_part(r) - g),
                         vr(normal_part(g) - beta * (base - normal_part(base)) - g)))
        if rows:
            print("mean over the correctives, with the true normal parts: nothing along the skin %.3f, the rig's part along the "
                  "skin %.3f, the attenuation model fed the truth %.3f" % tuple(np.array(rows).mean(0)))
        # Where each corrective's vertex error lies: skin its own captures (those activating all its
        # members) see, their holes that another scan sees, and skin no scan sees; per class its
        # share of the face, its RMS and its share of the corrective's squared error.
        print("%-40s %7s | %-24s| %-24s| %-24s" % ("corrective vertex error (mm)", "all", "own captures see: share rms (sq)",
                                                  "holes others see", "no scan sees"))
        for c in ses["correctives"]:
            key = frozenset(c)
            e2 = ((rC.get(key, np.zeros_like(gN)) - gC[key]) ** 2).sum(1)
            own = np.any(np.array([seen[s["name"]] for s in ses["scans"] if key <= frozenset(s["activations"])] +
                                  [np.zeros(n, bool)]), axis=0)
            total = max(e2[region].sum(), 1e-30)
            cells = []
            for m in (own & region, ~own & ~never & region, never & region):
                cells.append("%.2f %.3f (%.3f)" % (m.sum() / region.sum(), np.sqrt(e2[m].mean()) if m.any() else 0.0, e2[m].sum() / total))
            print("%-40s %7.3f | %s" % ("+".join(c), np.sqrt(e2[region].mean()), " | ".join(cells)))

    want = set(filter(None, a.captures.split(",")))
    if a.floor:
        # The floor of a smoothness fill for each single action: the true neutral, the true delta
        # where that capture's scan sees the skin, and the delta filled elsewhere by the membrane
        # (Laplacian) or the bi-Laplacian of the true neutral. No fitter that fills what its capture
        # does not see from smoothness alone does better.
        Lg = cotangent_laplacian(gN, F)
        Kb = (Lg.T @ Lg).tocsr()
        Km = Lg.tocsr()
        ins = [c for c in ses["scans"] if len(c["activations"]) == 1 and (not want or c["name"] in want)]
        print("%-40s %9s %9s %9s   (score surface RMS, mm; fill from the capture's own scan)" % ("single-action floor", "membrane", "bi-lapl", "rig"))
        floors = []
        for s in ins:
            g = load_obj_verts(os.path.join(D, "gt", "surfaces", s["name"] + ".obj"))
            (nm, w), = s["activations"].items()
            kn = seen[s["name"]]
            u = ~kn
            row = []
            for K in (Km, Kb):
                X = (g - gN)
                X = X.copy()
                X[u] = sla.spsolve(K[u][:, u].tocsc(), -(K[u][:, kn] @ X[kn]))
                row.append(surface_rms(gN + X, g))
            rig = surface_rms(evaluate(s["activations"]), g)
            floors.append(row + [rig])
            print("%-40s %9.3f %9.3f %9.3f" % (s["name"], row[0], row[1], rig))
        if floors:
            f = np.array(floors)
            print("%-40s %9.3f %9.3f %9.3f" % ("median", *np.median(f, 0)))
            print("%-40s %9.3f %9.3f %9.3f" % ("worst", *f.max(0)))
    def single_captures():
        """The single-action captures asked for (--captures) whose action the rig has: (scan, action, weight)."""
        for s in ses["scans"]:
            if len(s["activations"]) != 1 or (want and s["name"] not in want):
                continue
            (nm, w), = s["activations"].items()
            if nm in rS:
                yield s, nm, w

    if a.swap:
        # Which half of a single action's error is the neutral's: the rig's delta on the true
        # neutral, and the true delta on the rig's neutral, each scored as score.py does.
        print("%-40s %9s %9s %9s   (score surface RMS, mm)" % ("single actions", "rig", "gtN+rigD", "rigN+gtD"))
        rows = []
        for s, nm, w in single_captures():
            g = load_obj_verts(os.path.join(D, "gt", "surfaces", s["name"] + ".obj"))
            row = [surface_rms(V, g) for V in (evaluate(s["activations"]), gN + w * rS[nm], rN + (g - gN))]
            rows.append(row)
            print("%-40s %9.3f %9.3f %9.3f" % (s["name"], *row))
        if rows:
            print("%-40s %9.3f %9.3f %9.3f" % ("median", *np.median(np.array(rows), 0)))
    if a.tangential:
        tangential_shares(ses, D, F, rN, rS, gN, seen, region, want)
    if a.rim:
        # How much of each single action's true motion its delta has, by distance along the skin
        # from the never-seen skin that the action moves more than 3 mm, per class of skin: the
        # fill of the skin no scan sees continues this rim.
        I = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
        J = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
        G = sp.coo_matrix((np.linalg.norm(gN[I] - gN[J], axis=1), (I, J)), shape=(n, n)).tocsr()
        G = G.maximum(G.T)
        for s, nm, _ in single_captures():
            gs = load_obj_verts(os.path.join(D, "gt", "shapes", nm + ".obj")) - gN
            src = np.nonzero(never & (np.linalg.norm(gs, axis=1) > 3.0))[0]
            if len(src) == 0:
                continue
            dist = dijkstra(G, indices=src, min_only=True)
            own = seen[s["name"]]
            print("%s: %d never-seen vertices move more than 3 mm (truth |d| / rig |d| / ratio / vertex error, mm)" % (nm, len(src)))
            for lo, hi in [(0, 1e-9), (1e-9, 2), (2, 4), (4, 6), (6, 10), (10, 15)]:
                for lab, m in (("own scan sees", own), ("hole", ~own & ~never), ("never seen", never)):
                    sel = (dist >= lo) & (dist < hi) & m
                    if sel.sum() < 3:
                        continue
                    t = np.linalg.norm(gs[sel], axis=1).mean()
                    r = np.linalg.norm(rS[nm][sel], axis=1).mean()
                    print("  %4.1f-%4.1f mm  %-14s %4d vertices  %6.2f %6.2f %5.2f %5.2f" % (
                        lo, hi, lab, sel.sum(), t, r, r / t, np.linalg.norm(gs[sel] - rS[nm][sel], axis=1).mean()))
    if a.combinations is not None:
        # A single action's holes that a combination sees where only this action moves the skin.
        gS = {sh["name"]: load_obj_verts(os.path.join(D, "gt", "shapes", sh["name"] + ".obj")) - gN for sh in ses["shapes"]}
        print("%-40s %6s %9s %9s %9s   (rig surface RMS from its vertices, mm)" % (
            "single actions, holes seen by a combination", "hole", "combined", "there", "rest"))
        for s in ses["scans"]:
            if len(s["activations"]) != 1 or (want and s["name"] not in want):
                continue
            (nm, _), = s["activations"].items()
            hole = region & ~seen[s["name"]] & ~never
            shown = np.zeros(n, bool)
            for c in ses["scans"]:
                wc = c["activations"]
                if len(wc) < 2 or nm not in wc:
                    continue
                others = sum(x * gS[m] for m, x in wc.items() if m != nm)
                shown |= seen[c["name"]] & (np.linalg.norm(others, axis=1) < a.combinations)
            g = load_obj_verts(os.path.join(D, "gt", "surfaces", s["name"] + ".obj"))
            d = score.point_to_surface(evaluate(s["activations"]), incident, g, F)
            print("%-40s %6d %9d %9.3f %9.3f" % (s["name"], hole.sum(), (hole & shown).sum(), rms(d[hole & shown]), rms(d[hole & ~shown])))
    for s in ses["scans"]:
        if want and s["name"] not in want:
            continue
        g = load_obj_verts(os.path.join(D, "gt", "surfaces", s["name"] + ".obj"))
        V = evaluate(s["activations"])
        c = seen[s["name"]]
        hole = region & ~c & ~never
        # score.py's distance is symmetric: from the rig's samples to the truth and back. The second
        # direction finds truth that the rig does not cover (a feature that slid away from it).
        both = (score.point_to_surface(V, incident, g, F), score.point_to_surface(g, incident, V, F))
        for label, d in zip(("", "  truth->rig"), both):
            print("%-40s %7.3f %7.3f %7.3f %7.3f   %.2f / %.2f" % (s["name"] + label if not label else label, rms(d[region]),
                                                             rms(d[region & c]), rms(d[hole]), rms(d[region & never]),
                                                             hole.sum() / region.sum(), (region & never).sum() / region.sum()))
        if a.regions > 0:
            by_region(V, g, *both)


if __name__ == "__main__":
    main()
