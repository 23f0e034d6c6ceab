#!/usr/bin/python3
"""How much of a change in the truth two rigs follow (a diagnostic; reads gt/).

usage: interference_recovery.py DATASET_A RIG_A DATASET_B RIG_B CAPTURE [CAPTURE ...]

DATASET_B is DATASET_A with another truth on the same scanning (resample_truth.py with and
without --interference, or two --scale values: same template, same captures), RIG_A and RIG_B
their fitted rigs. For each capture the truth's change T_B - T_A (gt/surfaces, vertex by vertex)
is compared with the rigs' change R_B - R_A, both rigs evaluated at the capture's activations by
the product rule as score.py does. Vertices are grouped by how far the truth moved and by whether
the capture's scan sees them in both copies (the true surface within 1 mm of a scan point, the
scan posed by gt/rigid). Per group it prints

  recovered  <R_B - R_A, T_B - T_A> / |T_B - T_A|^2: 1 when the rigs follow the change, 0 when
             they ignore it, negative when they move the other way;
  error      the vertex error RMS |R - T| of rig A and of rig B (motion along the skin shows
             here, not in score.py's surface error).
"""
import argparse, glob, json, os, sys
import numpy as np
from scipy.spatial import cKDTree

here = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, here)
sys.path.insert(0, os.path.join(here, "..", "..", "..", "shared", "tools"))
from perturb_dataset import read_ply  # noqa: E402
from resample_truth import read_obj  # noqa: E402

BANDS = [(0.5, 1.0), (1.0, 4.0), (4.0, np.inf)]


def evaluate(rig, w):
    """The rig at activations w: neutral + sum w_i shape deltas + sum prod(w) corrective deltas."""
    N = read_obj(os.path.join(rig, "neutral.obj"))[0]
    V = N.copy()
    for name, x in w.items():
        p = os.path.join(rig, "shapes", name + ".obj")
        if not os.path.exists(p):
            raise SystemExit("%s: no shape %s" % (rig, name))
        V += x * (read_obj(p)[0] - N)
    for p in sorted(glob.glob(os.path.join(rig, "correctives", "*.obj"))):
        members = os.path.basename(p)[:-4].split("+")
        if all(w.get(m, 0) > 0 for m in members):
            V += np.prod([w[m] for m in members]) * (read_obj(p)[0] - N)
    return V


def seen_by_scan(dataset, scan, truth):
    """#V flags: the true capture surface lies within 1 mm of a point of its scan (posed by gt/rigid)."""
    _, S, _ = read_ply(os.path.join(dataset, scan["mesh"]))
    M = np.array(json.load(open(os.path.join(dataset, "gt", "rigid", scan["name"] + ".json")))["scan_to_neutral_scan"])
    S = S[:, :3] @ M[:3, :3].T + M[:3, 3]
    return cKDTree(S).query(truth)[0] < 1.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset_a")
    ap.add_argument("rig_a")
    ap.add_argument("dataset_b")
    ap.add_argument("rig_b")
    ap.add_argument("captures", nargs="+")
    a = ap.parse_args()
    scans = {s["name"]: s for s in json.load(open(os.path.join(a.dataset_a, "session.json")))["scans"]}
    for cap in a.captures:
        if cap not in scans:
            raise SystemExit("%s: no capture %s in session.json" % (a.dataset_a, cap))
        w = scans[cap]["activations"]
        TA = read_obj(os.path.join(a.dataset_a, "gt", "surfaces", cap + ".obj"))[0]
        TB = read_obj(os.path.join(a.dataset_b, "gt", "surfaces", cap + ".obj"))[0]
        RA, RB = evaluate(a.rig_a, w), evaluate(a.rig_b, w)
        if not (len(TA) == len(TB) == len(RA) == len(RB)):
            raise SystemExit("%s: the truths and rigs have %d, %d, %d, %d vertices" % (cap, len(TA), len(TB), len(RA), len(RB)))
        dT, dR = TB - TA, RB - RA
        moved = np.linalg.norm(dT, axis=1)
        eA, eB = np.linalg.norm(RA - TA, axis=1), np.linalg.norm(RB - TB, axis=1)
        seen = seen_by_scan(a.dataset_a, scans[cap], TA) & seen_by_scan(a.dataset_b, scans[cap], TB)
        print("%s: the truth's change %.3f mm RMS, %.3f max; %d of %d vertices seen in both copies" % (
            cap, np.sqrt((moved ** 2).mean()), moved.max(), seen.sum(), len(seen)))
        for label, mask in [("seen", seen), ("unseen", ~seen)]:
            for lo, hi in BANDS:
                s = mask & (moved >= lo) & (moved < hi)
                if not s.any():
                    continue
                r = (dR[s] * dT[s]).sum() / (dT[s] ** 2).sum()
                print("  %-6s moved %4.1f-%-4s mm: %5d vertices, recovered %5.2f, error A %.3f B %.3f" % (
                    label, lo, "" if np.isinf(hi) else "%.1f" % hi, s.sum(), r,
                    np.sqrt((eA[s] ** 2).mean()), np.sqrt((eB[s] ** 2).mean())))


if __name__ == "__main__":
    main()
