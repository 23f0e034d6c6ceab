#!/usr/bin/env python3
"""Compare two rig folders written by `superpose fit`, mesh by mesh.

    scripts/compare_rigs.py RIG_A RIG_B

Every OBJ of the rig (neutral.obj, shapes/*.obj, correctives/*.obj) is matched by its path in the
folder. For each pair: byte-identical, or the largest distance between corresponding vertices (in
the rig's units). rig.json is compared on its shapes (names, labels) and correctives (member sets),
ignoring the order they are listed in and the provenance. Used to check that the fit from a folder
of scans equals the fit from the session file (docs/batch.md).

Exit code 0 when both rigs have the same meshes and every vertex agrees within 1e-6 units.
"""
import json
import math
import os
import sys


def meshes(root):
    out = {}
    for sub in ("", "shapes", "correctives"):
        d = os.path.join(root, sub)
        if not os.path.isdir(d):
            continue
        for f in os.listdir(d):
            if f.endswith(".obj"):
                out[os.path.join(sub, f)] = os.path.join(d, f)
    return out


def vertices(path):
    v = []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                p = line.split()
                v.append((float(p[1]), float(p[2]), float(p[3])))
    return v


def rig_summary(root):
    with open(os.path.join(root, "rig.json")) as f:
        r = json.load(f)
    shapes = {s["name"]: s.get("label", "") for s in r.get("shapes", [])}
    corr = {frozenset(c["members"]) for c in r.get("correctives", [])}
    return r.get("rule"), r.get("units"), shapes, corr


def main(argv):
    if len(argv) != 3:
        print("usage: scripts/compare_rigs.py RIG_A RIG_B", file=sys.stderr)
        return 2
    a, b = meshes(argv[1]), meshes(argv[2])
    problems = []
    for k in sorted(set(a) ^ set(b)):
        problems.append("%s: only in %s" % (k, argv[1] if k in a else argv[2]))
    identical, worst, worst_file = 0, 0.0, ""
    common = sorted(set(a) & set(b))
    for k in common:
        with open(a[k], "rb") as fa, open(b[k], "rb") as fb:
            if fa.read() == fb.read():
                identical += 1
                continue
        va, vb = vertices(a[k]), vertices(b[k])
        if len(va) != len(vb):
            problems.append("%s: %d vs %d vertices" % (k, len(va), len(vb)))
            continue
        d = max((math.dist(p, q) for p, q in zip(va, vb)), default=0.0)
        if d > worst:
            worst, worst_file = d, k
    ra, rb = rig_summary(argv[1]), rig_summary(argv[2])
    for what, x, y in (("rule", ra[0], rb[0]), ("units", ra[1], rb[1]), ("shapes", ra[2], rb[2]), ("correctives", ra[3], rb[3])):
        if x != y:
            problems.append("rig.json %s differ" % what)
    print("%d meshes in common, %d byte-identical; largest vertex difference %.3g%s"
          % (len(common), identical, worst, (" (" + worst_file + ")") if worst_file else ""))
    for p in problems:
        print("DIFFERS: " + p)
    ok = not problems and worst <= 1e-6
    print("equal" if ok else "different")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
