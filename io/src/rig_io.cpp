#include "superpose/io/rig_io.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/facs.hpp"

#include <algorithm>
#include <filesystem>

namespace fs = std::filesystem;
using nlohmann::json;

namespace superpose::io {
namespace {
std::string side_name(const std::string& n) {
  const auto p = parse_shape_name(n);
  if (!p) return "none";
  return p->side == Side::left ? "L" : p->side == Side::right ? "R" : "none";
}
Mesh with_positions(const Mesh& base, const RowMatrix3d& V) {
  Mesh m = base;
  m.V = V;
  m.N.resize(0, 3);
  return m;
}
}  // namespace

json rig_to_json(const Rig& rig, const json& extra) {
  json j;
  j["schema"] = kRigSchema;
  j["units"] = rig.units;
  j["frame"] = "neutral scan";
  j["rule"] = to_string(rig.rule);
  j["vertex_count"] = rig.neutral.num_vertices();
  j["face_count"] = rig.neutral.num_faces();
  j["neutral"] = "neutral.obj";
  j["evaluation"] = "x(w) = neutral + sum_k w_k (shape_k - neutral) + sum_c a_c(w) (corrective_c - neutral)";
  j["shapes"] = json::array();
  for (const auto& s : rig.shapes) {
    json e{{"name", s.name}, {"label", s.label}, {"file", "shapes/" + s.name + ".obj"}, {"side", side_name(s.name)}};
    const auto region = facs_region(s.name);
    e["region"] = region ? to_string(*region) : "other";
    j["shapes"].push_back(e);
  }
  const ActivationPlan plan = rig.plan();
  j["correctives"] = json::array();
  for (size_t c = 0; c < rig.correctives.size(); ++c) {
    const auto& cr = rig.correctives[c];
    json inputs = json::array();
    const Driver& d = plan.drivers[c];
    for (const auto& in : d.inputs)
      inputs.push_back(in.is_corrective ? json{{"corrective", rig.correctives[static_cast<size_t>(in.index)].name()}}
                                        : json{{"shape", rig.shapes[static_cast<size_t>(in.index)].name}});
    j["correctives"].push_back({{"name", cr.name()},
                                {"members", cr.members},
                                {"file", "correctives/" + cr.name() + ".obj"},
                                {"driver", {{"kind", d.kind == Driver::Kind::product ? "product" : "min"}, {"inputs", inputs}}}});
  }
  for (const auto& [k, v] : extra.items()) j[k] = v;
  return j;
}

void write_rig_files(const std::string& folder, const Rig& rig, const json& extra) {
  make_directories(folder + "/shapes");
  if (!rig.correctives.empty()) make_directories(folder + "/correctives");
  WriteMeshOptions o;
  o.normals = false;
  o.comment = "superpose rig, units " + rig.units + ", neutral-scan frame";
  write_obj(folder + "/neutral.obj", rig.neutral, o);
  for (const auto& s : rig.shapes) write_obj(folder + "/shapes/" + s.name + ".obj", with_positions(rig.neutral, rig.neutral.V + s.delta), o);
  for (const auto& c : rig.correctives)
    write_obj(folder + "/correctives/" + c.name() + ".obj", with_positions(rig.neutral, rig.neutral.V + c.delta), o);
  write_json(folder + "/rig.json", rig_to_json(rig, extra));
}

Rig read_rig(const std::string& folder, json* rig_json) {
  Rig rig;
  const std::string rj = folder + "/rig.json";
  ReadMeshOptions ro;
  ro.compute_normals = false;
  rig.neutral = read_obj(folder + "/neutral.obj", ro);
  auto load_target = [&](const std::string& path) {
    Mesh m = read_obj(path, ro);
    if (m.num_vertices() != rig.neutral.num_vertices())
      throw InvalidInputError(path + ": " + std::to_string(m.num_vertices()) + " vertices, but the neutral has " +
                              std::to_string(rig.neutral.num_vertices()) + " (targets must share the template's topology)");
    if (m.F != rig.neutral.F)
      throw InvalidInputError(path + ": faces differ from the neutral's (targets must share the template's topology)");
    return RowMatrix3d(m.V - rig.neutral.V);
  };
  std::error_code ec;
  if (fs::exists(rj, ec)) {
    const json j = read_json(rj);
    if (rig_json) *rig_json = j;
    if (!j.contains("schema") || !j["schema"].is_string() || j["schema"].get<std::string>().rfind("superpose.rig/", 0) != 0)
      throw InvalidInputError(rj + ": schema: expected \"" + std::string(kRigSchema) + "\"");
    try {
      rig.rule = parse_rule(j.value("rule", "product"));
      rig.units = j.value("units", "mm");
      for (const auto& s : j.at("shapes")) {
        Shape sh;
        sh.name = s.at("name").get<std::string>();
        sh.label = s.value("label", sh.name);
        sh.delta = load_target(folder + "/" + s.value("file", "shapes/" + sh.name + ".obj"));
        rig.shapes.push_back(std::move(sh));
      }
      for (const auto& c : j.value("correctives", json::array())) {
        Corrective cr;
        cr.members = c.at("members").get<std::vector<std::string>>();
        for (const auto& m : cr.members) {
          const int i = rig.shape_index(m);
          if (i < 0) throw InvalidInputError(rj + ": corrective " + corrective_name(cr.members) + ": unknown member '" + m + "'");
          cr.member_indices.push_back(i);
        }
        cr.delta = load_target(folder + "/" + c.value("file", "correctives/" + cr.name() + ".obj"));
        rig.correctives.push_back(std::move(cr));
      }
    } catch (const json::exception& e) {
      throw InvalidInputError(rj + ": malformed rig description (" + std::string(e.what()) + ")");
    }
  } else {
    // A bare folder of targets.
    std::vector<std::string> files;
    for (const auto& e : fs::directory_iterator(folder + "/shapes", ec))
      if (e.path().extension() == ".obj") files.push_back(e.path().string());
    if (ec) throw IoError(folder + ": no rig.json and no shapes/ folder");
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      Shape sh;
      sh.name = fs::path(f).stem().string();
      const std::string l = facs_label(sh.name);
      sh.label = l.empty() ? sh.name : l;
      sh.delta = load_target(f);
      rig.shapes.push_back(std::move(sh));
    }
    files.clear();
    for (const auto& e : fs::directory_iterator(folder + "/correctives", ec))
      if (e.path().extension() == ".obj") files.push_back(e.path().string());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      Corrective cr;
      cr.members = split_combination(fs::path(f).stem().string());
      for (const auto& m : cr.members) {
        const int i = rig.shape_index(m);
        if (i < 0) throw InvalidInputError(f + ": corrective member '" + m + "' has no shape in shapes/");
        cr.member_indices.push_back(i);
      }
      cr.delta = load_target(f);
      rig.correctives.push_back(std::move(cr));
    }
  }
  rig.plan();  // validates member sets
  return rig;
}

}  // namespace superpose::io
