#include "superpose/io/export_blender.hpp"

#include "script_util.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/export_common.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/facs.hpp"

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sys/wait.h>
#include <unistd.h>

namespace fs = std::filesystem;
using nlohmann::json;

namespace superpose::io {
namespace {

const char* kBody = R"PY(

# The way back from a sculpt: a text block of the .blend (and this module's write_rig_folder)
# that writes the Basis and every muscle's shape key, as they stand, into a rig folder in the
# rig's own frame and units, for `superpose fit SESSION --shapes-from FOLDER`, which keeps them
# and fits the correctives again from the scans.
_SHAPES_OUT = r"""# superpose: writes this rig's neutral (the Basis key) and every muscle action's shape key, as
# sculpted, into a rig folder: FOLDER/neutral.obj and FOLDER/shapes/<AU>.obj, in the rig's frame
# and units. Then `superpose fit SESSION -o RIG --shapes-from FOLDER` keeps them and fits the
# correctives again. Run it from the Text Editor (FOLDER: rig_sculpted/ beside the .blend), or
#   blender -b RIG.blend --python-text superpose_shapes_out.py -- FOLDER
import json
import os
import sys

import bpy


def _rig_object():
    for o in bpy.data.objects:
        if o.type == 'MESH' and "superpose_rule" in o.keys() and o.data.shape_keys is not None:
            return o
    raise RuntimeError("superpose: this file has no superpose rig object (one with a superpose_rule property)")


def _write_obj(path, co, faces, centre):
    tmp = path + ".partial"
    with open(tmp, "w") as f:
        f.write("# superpose rig target, written from Blender by superpose_shapes_out.py\n")
        for x, y, z in co:
            f.write("v %r %r %r\n" % (x + centre[0], y + centre[1], z + centre[2]))
        for p in faces:
            f.write("f " + " ".join(str(i + 1) for i in p) + "\n")
    os.replace(tmp, path)


def write_rig_folder(folder, obj=None):
    '''Writes the neutral and the muscle shapes of the superpose rig `obj` (default: the one in
    this file) into `folder`; returns how many muscle shapes it wrote.'''
    obj = obj or _rig_object()
    key = obj.data.shape_keys
    info = json.loads(key["superpose"])
    centre = [float(c) for c in obj["superpose_centre"]]
    faces = [tuple(p.vertices) for p in obj.data.polygons]
    os.makedirs(os.path.join(folder, "shapes"), exist_ok=True)
    _write_obj(os.path.join(folder, "neutral.obj"), [tuple(d.co) for d in key.reference_key.data], faces, centre)
    for kname, s in info["shapes"].items():
        _write_obj(os.path.join(folder, "shapes", s["name"] + ".obj"), [tuple(d.co) for d in key.key_blocks[kname].data], faces, centre)
    return len(info["shapes"])


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    if len(argv) > 1:
        raise SystemExit("usage: blender -b RIG.blend --python-text superpose_shapes_out.py -- FOLDER")
    if argv:
        folder = argv[0]
    elif bpy.data.filepath:
        folder = bpy.path.abspath("//rig_sculpted")
    else:
        raise SystemExit("superpose: save the .blend first, or pass a folder: --python-text superpose_shapes_out.py -- FOLDER")
    n = write_rig_folder(folder)
    print("superpose: wrote the neutral and %d muscle shapes to %s" % (n, folder))
"""


def write_rig_folder(folder, obj=None):
    """The text block's write_rig_folder (inside Blender: it imports bpy)."""
    ns = {"__name__": "superpose_shapes_out"}
    exec(compile(_SHAPES_OUT, "superpose_shapes_out.py", "exec"), ns)
    return ns["write_rig_folder"](folder, obj)


def _key_names():
    return [t["key"] for t in META["shapes"]] + [t["key"] for t in META["correctives"]]


def build(name=None):
    """Builds the rig in the current scene and returns its object."""
    import bpy
    units = META["units"]
    us = bpy.context.scene.unit_settings
    us.system = 'METRIC'
    us.scale_length = {"mm": 0.001, "cm": 0.01, "m": 1.0}[units]
    us.length_unit = {"mm": 'MILLIMETERS', "cm": 'CENTIMETERS', "m": 'METERS'}[units]
    name = name or META["object"]
    nv, nf = len(VERTS) // 3, len(FACES) // 3
    me = bpy.data.meshes.new(name)
    me.vertices.add(nv)
    me.vertices.foreach_set("co", array("f", VERTS))
    me.loops.add(3 * nf)
    me.loops.foreach_set("vertex_index", FACES)
    me.polygons.add(nf)
    me.polygons.foreach_set("loop_start", range(0, 3 * nf, 3))
    me.polygons.foreach_set("loop_total", [3] * nf)
    me.polygons.foreach_set("use_smooth", [True] * nf)
    me.update(calc_edges=True)
    if UVS is not None:
        me.uv_layers.new(name="UVMap").data.foreach_set("uv", array("f", UVS))
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = META["centre"]
    obj.shape_key_add(name="Basis", from_mix=False)
    key = me.shape_keys
    key.use_relative = True
    names = _key_names()
    for t, kname in enumerate(names):
        kb = obj.shape_key_add(name=kname, from_mix=False)
        if kb.name != kname:
            raise RuntimeError("superpose: Blender renamed shape key %r to %r" % (kname, kb.name))
        idx, d = DELTAS[t]
        co = array("d", VERTS)
        for j, v in enumerate(idx):
            co[3 * v] += d[3 * j]
            co[3 * v + 1] += d[3 * j + 1]
            co[3 * v + 2] += d[3 * j + 2]
        kb.data.foreach_set("co", array("f", co))
        kb.slider_min, kb.slider_max = 0.0, 1.0
    info = {"rule": META["rule"], "units": units, "shapes": {}, "correctives": {}}
    for s in META["shapes"]:
        info["shapes"][s["key"]] = {"name": s["name"], "label": s["label"], "region": s["region"], "side": s["side"]}
    for c in META["correctives"]:
        kb = key.key_blocks[c["key"]]
        fc = kb.driver_add("value")
        drv = fc.driver
        inputs = c["driver"]["inputs"]
        for j, src in enumerate(inputs):
            var = drv.variables.new()
            var.name = "x%d" % j
            var.type = 'SINGLE_PROP'
            tgt = var.targets[0]
            tgt.id_type = 'KEY'
            tgt.id = key
            tgt.data_path = 'key_blocks[%s].value' % json.dumps(src["key"])
        if c["driver"]["kind"] == "min":
            drv.type = 'MIN'
        else:
            drv.type = 'SCRIPTED'
            drv.expression = "*".join("x%d" % j for j in range(len(inputs)))
        if hasattr(kb, "lock_shape"):
            kb.lock_shape = True
        info["correctives"][c["key"]] = {"name": c["name"], "members": c["members"], "driver": c["driver"]}
    key["superpose"] = json.dumps(info)
    obj["superpose_rule"] = META["rule"]
    obj["superpose_correctives"] = [c["key"] for c in META["correctives"]]
    obj["superpose_centre"] = [float(c) for c in META["centre"]]
    text = bpy.data.texts.get("superpose_shapes_out.py") or bpy.data.texts.new("superpose_shapes_out.py")
    text.from_string(_SHAPES_OUT)
    return obj


if __name__ == "__main__":
    import sys
    import bpy
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    save = argv[argv.index("--save") + 1] if "--save" in argv else None
    if save:
        bpy.ops.wm.read_homefile(use_empty=True)
    build()
    if save:
        bpy.ops.wm.save_as_mainfile(filepath=save, check_existing=False)
)PY";

std::string side_name(const std::string& n) {
  const auto p = parse_shape_name(n);
  if (!p) return "none";
  return p->side == Side::left ? "L" : p->side == Side::right ? "R" : "none";
}

std::string find_on_path(const std::string& exe) {
  if (exe.find('/') != std::string::npos) return ::access(exe.c_str(), X_OK) == 0 ? exe : "";
  const char* p = std::getenv("PATH");
  std::string path = p ? p : "/usr/bin:/bin";
  size_t s = 0;
  while (s <= path.size()) {
    const size_t e = path.find(':', s);
    const std::string dir = path.substr(s, e == std::string::npos ? std::string::npos : e - s);
    const std::string f = (dir.empty() ? "." : dir) + "/" + exe;
    if (::access(f.c_str(), X_OK) == 0) return f;
    if (e == std::string::npos) break;
    s = e + 1;
  }
  return "";
}

}  // namespace

std::string blender_key_name(const std::string& name, int index) {
  if (name.size() <= 63) return name;
  return name.substr(0, 50) + "~" + std::to_string(index);
}

std::string blender_script(const Rig& rig, const BlenderExportOptions& opt) {
  check_exportable(rig);
  metres_per_unit(rig.units);  // validates the unit
  const ActivationPlan plan = rig.plan();
  const Eigen::Vector3d centre = export_centre(rig);
  std::vector<std::string> keys;
  json shapes = json::array(), correctives = json::array();
  for (size_t k = 0; k < rig.shapes.size(); ++k) {
    keys.push_back(blender_key_name(rig.shapes[k].name, static_cast<int>(k)));
    const auto region = facs_region(rig.shapes[k].name);
    shapes.push_back({{"name", rig.shapes[k].name}, {"key", keys.back()}, {"label", rig.shapes[k].label},
                      {"region", region ? to_string(*region) : "other"}, {"side", side_name(rig.shapes[k].name)}});
  }
  for (size_t c = 0; c < rig.correctives.size(); ++c)
    keys.push_back(blender_key_name(rig.correctives[c].name(), static_cast<int>(rig.shapes.size() + c)));
  for (size_t i = 0; i < keys.size(); ++i)
    for (size_t j = 0; j < i; ++j)
      if (keys[i] == keys[j]) throw InvalidInputError("rig: two targets share the name '" + keys[i] + "'");
  for (size_t c = 0; c < rig.correctives.size(); ++c) {
    json d = driver_json(rig, plan, static_cast<int>(c));
    const Driver& dr = plan.drivers[c];
    for (size_t j = 0; j < dr.inputs.size(); ++j)
      d["inputs"][j]["key"] = keys[static_cast<size_t>(dr.inputs[j].is_corrective ? static_cast<int>(rig.shapes.size()) + dr.inputs[j].index
                                                                                : dr.inputs[j].index)];
    correctives.push_back({{"name", rig.correctives[c].name()}, {"key", keys[rig.shapes.size() + c]},
                           {"members", rig.correctives[c].members}, {"driver", d}});
  }
  json order = json::array();
  for (int c : plan.evaluation_order) order.push_back(keys[rig.shapes.size() + static_cast<size_t>(c)]);
  const json meta{{"schema", "superpose.blender/1"}, {"object", opt.object_name}, {"units", rig.units},
                  {"centre", {centre.x(), centre.y(), centre.z()}}, {"rule", to_string(rig.rule)},
                  {"shapes", shapes}, {"correctives", correctives}, {"corrective_order", order}};
  std::string s;
  s.reserve(static_cast<size_t>(rig.neutral.num_vertices()) * 60 * (1 + rig.shapes.size() + rig.correctives.size()) / 4);
  s += "# superpose rig for Blender (bpy), generated by superpose. Build: blender -b --python THIS.py\n";
  s += "# [-- --save OUT.blend]; or run it from Blender's Text Editor; or import it and call build().\n";
  s += "# " + std::to_string(rig.shapes.size()) + " muscle actions, " + std::to_string(rig.correctives.size()) +
       " correctives, rule " + to_string(rig.rule) + ", units " + rig.units + ".\n";
  s += "import json\n";
  std::vector<int> in_rig_order(rig.correctives.size());
  for (size_t c = 0; c < in_rig_order.size(); ++c) in_rig_order[c] = static_cast<int>(c);
  detail::py_rig_data(s, rig, meta, centre, in_rig_order, "on the object's location");
  s += kBody;
  return s;
}

void write_blender_script(const std::string& path, const Rig& rig, const BlenderExportOptions& options) {
  write_text_atomic(path, blender_script(rig, options));
}

bool blender_available(const std::string& blender) { return !find_on_path(blender).empty(); }

void write_blend_file(const std::string& blend_path, const Rig& rig, const BlenderExportOptions& options,
                      const BlendFileOptions& run) {
  const std::string exe = find_on_path(run.blender);
  if (exe.empty())
    throw IoError(blend_path + ": cannot write a .blend: '" + run.blender +
                  "' was not found on PATH (install Blender, e.g. `apt-get install blender`, or export --format blender "
                  "for the script and run it in Blender yourself)");
  const std::string script = blender_script(rig, options);
  const std::string tag = std::to_string(::getpid());
  const std::string py = blend_path + ".tmp-" + tag + ".py";
  // Blender picks the format by the .blend suffix; keep it on the temporary name.
  const std::string tmp = blend_path + ".tmp-" + tag + ".blend";
  write_text_atomic(py, script);
  const std::string log = run.log.empty() ? blend_path + ".tmp-" + tag + ".log" : run.log;
  std::fflush(nullptr);  // the child must not inherit (and write out again) unflushed output
  pid_t pid = ::fork();
  if (pid < 0) {
    std::remove(py.c_str());
    throw IoError(blend_path + ": cannot start Blender (fork failed)");
  }
  if (pid == 0) {
    FILE* f = std::freopen(log.c_str(), "w", stdout);
    if (f) ::dup2(::fileno(stdout), 2);
    ::execl(exe.c_str(), exe.c_str(), "-b", "--factory-startup", "--python-exit-code", "1", "--python", py.c_str(), "--",
            "--save", tmp.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
  }
  std::remove(py.c_str());
  std::error_code ec;
  const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0 && fs::exists(tmp, ec);
  std::string tail;
  if (!ok) {
    try {
      const std::string all = read_file(log);
      tail = all.size() > 2000 ? all.substr(all.size() - 2000) : all;
    } catch (const Error&) {
    }
  }
  if (run.log.empty()) std::remove(log.c_str());
  fs::remove(tmp + "1", ec);  // Blender's backup of an existing file, if any
  if (!ok) {
    fs::remove(tmp, ec);
    throw IoError(blend_path + ": Blender failed (exit status " + std::to_string(WIFEXITED(status) ? WEXITSTATUS(status) : -1) +
                  ") while building the rig:\n" + tail);
  }
  fs::rename(tmp, blend_path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    throw IoError(blend_path + ": cannot rename the saved .blend into place (" + ec.message() + ")");
  }
}

}  // namespace superpose::io
