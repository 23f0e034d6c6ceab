#!/usr/bin/env python3
"""Compare two session.json files by what they mean, not by how they are written.

    scripts/compare_sessions.py REFERENCE.json CANDIDATE.json

Used to check that `superpose init` on a folder of scans reproduces a hand-written session
(docs/batch.md). Compared: units, rule, the template and neutral files, the captures (matched by
their set of members; activations and the bytes of their mesh and markers files), the correctives
(as member sets) and the shapes (names and labels). Paths are resolved against each session's
folder and files are compared by content, so the two sessions may live in different folders.
Order is reported separately: a different order of captures, shapes, correctives or of the members
inside a name is listed as a note, not a difference.

Exit code 0 when the sessions are equivalent, 1 when they differ, 2 on a bad command line.
"""
import hashlib
import json
import os
import sys


def load(path):
    with open(path) as f:
        s = json.load(f)
    folder = os.path.dirname(os.path.abspath(path))
    return s, folder


def digest(folder, rel):
    p = rel if os.path.isabs(rel) else os.path.join(folder, rel)
    try:
        with open(p, "rb") as f:
            return hashlib.sha256(f.read()).hexdigest()
    except OSError as e:
        return "unreadable: %s" % e


def members_of(scan):
    return frozenset(scan["activations"].keys())


def main(argv):
    if len(argv) != 3:
        print("usage: " + __doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    ref, rf = load(argv[1])
    cand, cf = load(argv[2])
    diffs, notes = [], []

    for key, default in (("units", "mm"), ("rule", "product")):
        a, b = ref.get(key, default), cand.get(key, default)
        if a != b:
            diffs.append("%s: %s vs %s" % (key, a, b))
    for part in ("template", "neutral"):
        for f in ("mesh", "markers"):
            if digest(rf, ref[part][f]) != digest(cf, cand[part][f]):
                diffs.append("%s.%s: different file contents (%s vs %s)" % (part, f, ref[part][f], cand[part][f]))

    rs = {members_of(s): s for s in ref["scans"]}
    cs = {members_of(s): s for s in cand["scans"]}
    for k in sorted(set(rs) - set(cs), key=sorted):
        diffs.append("capture %s: only in the reference" % rs[k]["name"])
    for k in sorted(set(cs) - set(rs), key=sorted):
        diffs.append("capture %s: only in the candidate" % cs[k]["name"])
    for k in sorted(set(rs) & set(cs), key=sorted):
        a, b = rs[k], cs[k]
        if a["activations"] != b["activations"]:
            diffs.append("capture %s: activations %s vs %s" % (a["name"], a["activations"], b["activations"]))
        for f in ("mesh", "markers"):
            if digest(rf, a[f]) != digest(cf, b[f]):
                diffs.append("capture %s: %s differs (%s vs %s)" % (a["name"], f, a[f], b[f]))
        if a["name"] != b["name"]:
            notes.append("capture named %s in the reference, %s in the candidate (same members)" % (a["name"], b["name"]))
    ro = [members_of(s) for s in ref["scans"]]
    co = [members_of(s) for s in cand["scans"]]
    if ro != co and set(ro) == set(co):
        notes.append("captures in a different order")

    rc = [frozenset(c) for c in ref.get("correctives", [])]
    cc = [frozenset(c) for c in cand.get("correctives", [])]
    for c in sorted(set(rc) - set(cc), key=sorted):
        diffs.append("corrective %s: only in the reference" % "+".join(sorted(c)))
    for c in sorted(set(cc) - set(rc), key=sorted):
        diffs.append("corrective %s: only in the candidate" % "+".join(sorted(c)))
    if len(rc) != len(set(rc)) or len(cc) != len(set(cc)):
        diffs.append("a corrective is declared twice")
    if rc != cc and set(rc) == set(cc):
        notes.append("correctives in a different order")
    rcl = [list(c) for c in ref.get("correctives", [])]
    ccl = {frozenset(c): list(c) for c in cand.get("correctives", [])}
    reordered = [c for c in rcl if frozenset(c) in ccl and ccl[frozenset(c)] != c]
    if reordered:
        notes.append("%d correctives list their members in another order" % len(reordered))

    rsh = [(d["name"], d.get("label", "")) for d in ref["shapes"]]
    csh = [(d["name"], d.get("label", "")) for d in cand["shapes"]]
    rd, cd = dict(rsh), dict(csh)
    for n in sorted(set(rd) - set(cd)):
        diffs.append("shape %s: only in the reference" % n)
    for n in sorted(set(cd) - set(rd)):
        diffs.append("shape %s: only in the candidate" % n)
    for n in sorted(set(rd) & set(cd)):
        if rd[n] != cd[n]:
            diffs.append("shape %s: label '%s' vs '%s'" % (n, rd[n], cd[n]))
    if [n for n, _ in rsh] != [n for n, _ in csh] and set(rd) == set(cd):
        notes.append("shapes in a different order")
    if ref.get("name") != cand.get("name"):
        notes.append("session name %s vs %s" % (ref.get("name"), cand.get("name")))

    print("reference: %s (%d captures, %d shapes, %d correctives, units %s)"
          % (argv[1], len(ref["scans"]), len(ref["shapes"]), len(rc), ref.get("units", "mm")))
    print("candidate: %s (%d captures, %d shapes, %d correctives, units %s)"
          % (argv[2], len(cand["scans"]), len(cand["shapes"]), len(cc), cand.get("units", "mm")))
    for d in diffs:
        print("DIFFERS: " + d)
    for n in notes:
        print("note: " + n)
    print("equivalent" if not diffs else "%d differences" % len(diffs))
    return 0 if not diffs else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
