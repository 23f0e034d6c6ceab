"""Builds a superpose rig inside Blender and reads evaluated meshes back (tests only).

usage: blender -b --factory-startup --python-exit-code 1 --python blender_check.py -- \
           RIG.py CASES.json OUT_RIG.bin [GLB OUT_GLB.bin] SUMMARY.json
For every case ({muscle name: weight}) the muscle shape keys are set, the depsgraph evaluated and
the world positions (float64 x, y, z per vertex) appended to OUT_RIG.bin: the correctives move
only through their drivers. With a GLB, it is imported with Blender's glTF importer, its shape
keys named by the case are set (no drivers: the pure sum) and the world positions, converted back
to glTF axes (Blender's Z-up to glTF's Y-up) and metres, appended to OUT_GLB.bin. SUMMARY.json gets key names,
driver counts, timings.
"""
import json
import runpy
import struct
import sys
import time

import bpy


def evaluated_world(obj):
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    mw = ev.matrix_world
    pts = [mw @ v.co for v in me.vertices]
    ev.to_mesh_clear()
    return pts


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    rig_py, cases_path, out_rig = argv[0], argv[1], argv[2]
    glb, out_glb = (argv[3], argv[4]) if len(argv) == 6 else (None, None)
    summary_path = argv[-1]
    cases = json.load(open(cases_path))
    bpy.ops.wm.read_homefile(use_empty=True)
    summary = {}
    t0 = time.time()
    mod = runpy.run_path(rig_py, run_name="superpose_rig")
    obj = mod["build"]()
    summary["build_seconds"] = time.time() - t0
    meta = mod["META"]
    key = obj.data.shape_keys
    summary["rig_keys"] = [kb.name for kb in key.key_blocks]
    summary["rig_drivers"] = len(key.animation_data.drivers) if key.animation_data else 0
    summary["rig_vertices"] = len(obj.data.vertices)
    summary["uv_layers"] = len(obj.data.uv_layers)
    summary["key_info"] = json.loads(key["superpose"])
    summary["location"] = list(obj.location)
    summary["unit_scale"] = bpy.context.scene.unit_settings.scale_length
    t0 = time.time()
    with open(out_rig, "wb") as out:
        for case in cases:
            for s in meta["shapes"]:
                key.key_blocks[s["key"]].value = float(case.get(s["name"], 0.0))
            pts = evaluated_world(obj)
            out.write(struct.pack("<%dd" % (3 * len(pts)), *[c for p in pts for c in p]))
        summary["driver_values_last_case"] = {c["name"]: key.key_blocks[c["key"]].value for c in meta["correctives"]}
    summary["evaluate_seconds"] = time.time() - t0
    if glb:
        # Debian's Blender 3.4 glTF importer uses np.bool, which numpy 1.24 (Debian 12) removed; give the
        # alias back (it is the builtin bool) so the importer runs. Nothing else is patched.
        import numpy
        if "bool" not in numpy.__dict__:
            numpy.bool = bool
        before = set(bpy.data.objects)
        bpy.ops.import_scene.gltf(filepath=glb)
        new = [o for o in bpy.data.objects if o not in before and o.type == 'MESH']
        if len(new) != 1:
            raise RuntimeError("glTF import made %d mesh objects" % len(new))
        g = new[0]
        gkey = g.data.shape_keys
        summary["glb_keys"] = [kb.name for kb in gkey.key_blocks] if gkey else []
        summary["glb_vertices"] = len(g.data.vertices)
        summary["glb_drivers"] = len(gkey.animation_data.drivers) if gkey and gkey.animation_data else 0
        # The importer converts glTF metres to scene units (the rig script set them): back to metres.
        m = bpy.context.scene.unit_settings.scale_length
        with open(out_glb, "wb") as out:
            for case in cases:
                for kb in gkey.key_blocks[1:]:
                    kb.value = float(case.get(kb.name, 0.0))
                pts = evaluated_world(g)
                # Blender (x, y, z) = glTF (x, -z, y)
                out.write(struct.pack("<%dd" % (3 * len(pts)), *[m * c for p in pts for c in (p[0], p[2], -p[1])]))
    json.dump(summary, open(summary_path, "w"))


main()
