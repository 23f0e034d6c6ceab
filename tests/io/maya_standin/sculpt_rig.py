"""The way back from a sculpt, against the maya.cmds stand-in: a superpose Maya script's write_rig_folder.

usage: python3 sculpt_rig.py sculpt RIG.py FOLDER SHAPE SCALE WEIGHTS.json
           builds the rig, sets the user's weights (WEIGHTS.json: {name: weight}, "envelope" too) and
           the linear unit to cm, sculpts SHAPE's target to SCALE times its deltas, runs the script
           again (which must not build a second rig) and calls its write_rig_folder(FOLDER).
       python3 sculpt_rig.py two FIRST.py SECOND.py FOLDER
           two rigs of the same mesh name in one scene; each script run again builds nothing;
           the second's shapes written to FOLDER/second with write_rig_folder(mesh=)
       python3 sculpt_rig.py faults RIG.py FOLDER
           write_rig_folder where it must refuse (no rig; a corrective whose driver moves it at a
           single muscle's setting; a driven muscle weight), and once where it must not
           (FOLDER/clean). RIG.py must have the muscles A, B, C and the corrective A+B.
Prints a JSON summary on stdout.
"""
import contextlib
import io
import json
import os
import runpy
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import maya.cmds as cmds  # noqa: E402  the stand-in


def rig_meta():
    info = [n.name for n in cmds.scene.nodes.values() if n.type == "network" and "superposeRig" in n.attrs]
    if len(info) != 1:
        raise RuntimeError("expected one network node with superposeRig, found %d" % len(info))
    return json.loads(cmds.scene.nodes[info[0]].attrs["superposeRig"])


def weights(meta):
    """Every weight of the blendShape (original names) and its envelope, as the user sees them."""
    bs = meta["blendshape"]
    w = {t["name"]: cmds.value(bs + "." + t["maya"]) for t in meta["shapes"] + meta["correctives"]}
    w["envelope"] = cmds.value(bs + ".envelope")
    return w


def refusal(call):
    try:
        call()
    except RuntimeError as e:
        return str(e)
    return None


def sculpt(script, folder, shape, scale, weights_path):
    runpy.run_path(script, run_name="__main__")
    meta = rig_meta()
    bs = meta["blendshape"]
    maya = {t["name"]: t["maya"] for t in meta["shapes"] + meta["correctives"]}
    for name, w in json.load(open(weights_path)).items():
        cmds.setAttr(bs + "." + ("envelope" if name == "envelope" else maya[name]), float(w))
    cmds.currentUnit(linear="cm")  # the user works in another unit than the rig's
    before = weights(meta)
    cmds.sculpt_target(bs, maya[shape], lambda d: scale * d)
    nodes = len(cmds.scene.nodes)
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        ns = runpy.run_path(script, run_name="__main__")  # run again in the scene that holds the rig
    rerun_nodes = len(cmds.scene.nodes)
    first = len(cmds.scene.log)
    written = ns["write_rig_folder"](folder)
    return {
        "written": written,
        "before": before,
        "after": weights(meta),
        "unit": cmds.scene.unit,
        "nodes": nodes,
        "rerun_nodes": rerun_nodes,
        "rerun_said": said.getvalue(),
        "commands": sorted(set(c for c, _, _ in cmds.scene.log[first:])),
    }


def two(first, second, folder):
    """Two rigs of the same mesh name in one scene (two actors): the second is built beside the first
    (Maya makes its names unique), run again builds neither, and write_rig_folder(mesh=) reads the
    second one's shapes."""
    runpy.run_path(first, run_name="__main__")
    nodes_one = len(cmds.scene.nodes)
    runpy.run_path(second, run_name="__main__")
    nodes_two = len(cmds.scene.nodes)
    infos = [json.loads(n.attrs["superposeRig"]) for n in cmds.scene.nodes.values()
             if n.type == "network" and "superposeRig" in n.attrs]
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        runpy.run_path(first, run_name="__main__")
        ns = runpy.run_path(second, run_name="__main__")
    second_mesh = infos[-1]["mesh"]
    return {
        "nodes_one": nodes_one,
        "nodes_two": nodes_two,
        "rerun_nodes": len(cmds.scene.nodes),
        "meshes": [i["mesh"] for i in infos],
        "rerun_said": said.getvalue(),
        "ambiguous": refusal(lambda: ns["write_rig_folder"](folder + "/ambiguous")),
        "written": ns["write_rig_folder"](folder + "/second", mesh=second_mesh),
    }


def faults(script, folder):
    ns = runpy.run_path(script, run_name="superpose_rig")  # the module alone: no build
    out = {
        "no_rig": refusal(lambda: ns["write_rig_folder"](folder + "/none")),
        "no_rig_named": refusal(lambda: ns["write_rig_folder"](folder + "/none", mesh="superpose_rig")),
        "none_created": os.path.exists(folder + "/none"),
    }
    ns["build"]()
    meta = rig_meta()
    bs = meta["blendshape"]
    maya = {t["name"]: t["maya"] for t in meta["shapes"] + meta["correctives"]}
    out["clean"] = ns["write_rig_folder"](folder + "/clean")
    cmds.setAttr(bs + "." + maya["B"], 0.4)
    # A+B follows A alone: at A's setting (A 1, B 0) it is 1, so what the mesh shows is not A's shape.
    cmds.connectAttr(bs + "." + maya["A"], bs + "." + maya["A+B"], force=True)
    before = weights(meta)
    out["rewired"] = refusal(lambda: ns["write_rig_folder"](folder + "/rewired"))
    out["rewired_kept"] = weights(meta) == before
    out["rewired_created"] = os.path.exists(folder + "/rewired")
    # A muscle weight driven by the user's own node cannot be set.
    mult = cmds.createNode("multiplyDivide", name="user_mult")
    cmds.connectAttr(mult + ".outputX", bs + "." + maya["C"])
    out["driven_muscle"] = refusal(lambda: ns["write_rig_folder"](folder + "/driven"))
    return out


def main():
    mode = sys.argv[1] if len(sys.argv) > 1 else ""
    if mode == "sculpt" and len(sys.argv) == 7:
        summary = sculpt(sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5]), sys.argv[6])
    elif mode == "two" and len(sys.argv) == 5:
        summary = two(sys.argv[2], sys.argv[3], sys.argv[4])
    elif mode == "faults" and len(sys.argv) == 4:
        summary = faults(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(__doc__)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
