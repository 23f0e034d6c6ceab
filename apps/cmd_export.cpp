// superpose export RIG_DIR --format obj|glb|maya|blender|blend|json -o FILE [--animate SESSION] [--blender EXE]
#include "commands.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/export_blender.hpp"
#include "superpose/io/export_common.hpp"
#include "superpose/io/export_gltf.hpp"
#include "superpose/io/export_maya.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"

#include <chrono>
#include <cstdio>

using nlohmann::json;

namespace superpose::app {
namespace {

// OBJ targets as `fit` writes them, plus vertex normals and the template's UVs.
void write_obj_folder(const std::string& out, const Rig& rig, const json& rig_json) {
  io::check_exportable(rig);
  io::StagedDirectory staged(out);
  const std::string d = staged.path();
  io::make_directories(d + "/shapes");
  if (!rig.correctives.empty()) io::make_directories(d + "/correctives");
  io::WriteMeshOptions o;
  o.comment = "superpose rig, units " + rig.units + ", neutral-scan frame";
  auto target = [&](const RowMatrix3d& delta) {
    Mesh m = rig.neutral;
    m.V = rig.neutral.V + delta;
    compute_normals(m);
    return m;
  };
  Mesh n = rig.neutral;
  compute_normals(n);
  io::write_obj(d + "/neutral.obj", n, o);
  for (const auto& s : rig.shapes) io::write_obj(d + "/shapes/" + s.name + ".obj", target(s.delta), o);
  for (const auto& c : rig.correctives) io::write_obj(d + "/correctives/" + c.name() + ".obj", target(c.delta), o);
  json extra = json::object();
  for (const auto& [k, v] : rig_json.items())
    if (!io::rig_to_json(rig).contains(k)) extra[k] = v;  // keep provenance, fit options, residuals
  io::write_json(d + "/rig.json", io::rig_to_json(rig, extra));
  staged.commit();
}

}  // namespace

int cmd_export(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv, {"format", "out", "blender", "animate"}, {});
  if (a.positional.size() != 1) throw UsageError("export takes one RIG_DIR (a folder written by fit)");
  if (!a.has("format")) throw UsageError("export needs --format obj|glb|maya|blender|blend|json");
  if (!a.has("out")) throw UsageError("export needs -o FILE (a folder for --format obj)");
  const std::string fmt = a.get("format"), out = a.get("out");
  static const std::set<std::string> formats{"obj", "glb", "gltf", "maya", "blender", "blend", "json"};
  if (a.has("animate") && fmt != "glb" && fmt != "gltf") throw UsageError("--animate SESSION is for --format glb");
  if (!formats.count(fmt)) throw UsageError("unknown export format '" + fmt + "' (expected obj, glb, maya, blender, blend or json)");
  const auto t0 = std::chrono::steady_clock::now();
  json rig_json;
  const Rig rig = io::read_rig(a.positional[0], &rig_json);
  const auto t1 = std::chrono::steady_clock::now();
  con.progress("[export] " + a.positional[0] + ": " + std::to_string(rig.shapes.size()) + " muscle actions, " +
               std::to_string(rig.correctives.size()) + " correctives, rule " + to_string(rig.rule));
  if (fmt == "obj") {
    write_obj_folder(out, rig, rig_json);
  } else if (fmt == "glb" || fmt == "gltf") {
    io::GltfExportOptions go;
    if (a.has("animate")) {  // one keyframe per capture of the session, in session order
      const Session s = io::read_session(a.get("animate"));
      for (const auto& sc : s.scans) go.animation.push_back({sc.name, sc.activations});
    }
    io::write_gltf(out, rig, go);
  } else if (fmt == "maya") {
    io::write_maya_script(out, rig);
  } else if (fmt == "blender") {
    io::write_blender_script(out, rig);
  } else if (fmt == "blend") {
    io::BlendFileOptions bo;
    if (a.has("blender")) bo.blender = a.get("blender");
    if (!io::blender_available(bo.blender))
      throw superpose::IoError("--format blend needs Blender, but '" + bo.blender +
                               "' was not found on PATH: install it (apt-get install blender) or use --format blender "
                               "and run the script in Blender (blender -b --python rig.py -- --save rig.blend)");
    con.progress("[export] running Blender to build and save " + out);
    io::write_blend_file(out, rig, {}, bo);
  } else {  // json
    json extra = json::object();
    const json base = io::rig_to_json(rig);
    for (const auto& [k, v] : rig_json.items())
      if (!base.contains(k)) extra[k] = v;
    io::write_json(out, io::rig_to_json(rig, extra));
  }
  const auto t2 = std::chrono::steady_clock::now();
  char line[96];
  std::snprintf(line, sizeof line, "%.2f s (reading the rig %.2f s, writing %.2f s)",
                std::chrono::duration<double>(t2 - t0).count(), std::chrono::duration<double>(t1 - t0).count(),
                std::chrono::duration<double>(t2 - t1).count());
  con.progress("[export] wrote " + out + " (" + fmt + ") in " + line);
  return kOk;
}

}  // namespace superpose::app
