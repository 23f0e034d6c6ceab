"""Runs a superpose Maya script against the maya.cmds stand-in and evaluates the graph.

usage: python3 run_rig.py RIG.py CASES.json OUT.bin
CASES.json: a list of {muscle name: weight}. OUT.bin: float64, for each case the world positions of
every vertex (x, y, z). Prints a JSON summary on stdout: node types, Maya names -> original names,
the blendShape's targets, the linear unit and the commands used.
"""
import json
import os
import runpy
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import maya.cmds as cmds  # noqa: E402  the stand-in
import numpy as np  # noqa: E402


def main():
    script, cases_path, out_path = sys.argv[1:4]
    runpy.run_path(script, run_name="__main__")
    info = [n.name for n in cmds.scene.nodes.values() if n.type == "network" and "superposeRig" in n.attrs]
    if len(info) != 1:
        raise RuntimeError("expected one network node with superposeRig, found %d" % len(info))
    meta = json.loads(cmds.getAttr(info[0] + ".superposeRig"))
    bs = meta["blendshape"]
    cases = json.load(open(cases_path))
    with open(out_path, "wb") as out:
        for case in cases:
            for s in meta["shapes"]:
                cmds.setAttr(bs + "." + s["maya"], float(case.get(s["name"], 0.0)))
            if bs in cmds.scene.nodes and cmds.scene.nodes[bs].type == "blendShape":
                pts = cmds.deformed_points(bs)
            else:  # no targets: the mesh alone
                node = cmds.scene.nodes[meta["mesh"]]
                pts = np.asarray(node.points, dtype=float) + np.asarray(node.attrs["translate"], dtype=float)
            out.write(np.ascontiguousarray(pts, dtype="<f8").tobytes())
            for s in meta["shapes"]:
                cmds.setAttr(bs + "." + s["maya"], 0.0)
    types = {}
    for n in cmds.scene.nodes.values():
        types[n.type] = types.get(n.type, 0) + 1
    targets = [a for a, _ in cmds.scene.nodes[bs].targets] if bs in cmds.scene.nodes else []
    print(json.dumps({
        "node_types": types,
        "names": {t["maya"]: t["name"] for t in meta["shapes"] + meta["correctives"]},
        "targets": targets,
        "unit": cmds.scene.unit,
        "commands": sorted(set(c for c, _, _ in cmds.scene.log)),
        "connections": len(cmds.scene.connections),
    }))


if __name__ == "__main__":
    main()
