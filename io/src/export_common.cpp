#include "superpose/io/export_common.hpp"

#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"

#include <cmath>
#include <map>

namespace superpose::io {

void check_exportable(const Rig& rig) {
  const Eigen::Index n = rig.neutral.V.rows();
  if (n == 0 || rig.neutral.F.rows() == 0) throw InvalidInputError("rig: the neutral mesh is empty (expected vertices and faces)");
  if (!rig.neutral.V.allFinite()) throw InvalidInputError("rig: neutral: a vertex coordinate is not finite");
  if (rig.neutral.F.minCoeff() < 0 || rig.neutral.F.maxCoeff() >= n)
    throw InvalidInputError("rig: neutral: a face index is out of range (expected 0.." + std::to_string(n - 1) + ")");
  auto check = [&](const std::string& what, const RowMatrix3d& d) {
    if (d.rows() != n)
      throw InvalidInputError("rig: " + what + ": " + std::to_string(d.rows()) + " vertices, but the neutral has " +
                              std::to_string(n) + " (targets must share the template's topology)");
    if (!d.allFinite()) throw InvalidInputError("rig: " + what + ": a delta coordinate is not finite");
  };
  for (const auto& s : rig.shapes) check("shape " + s.name, s.delta);
  for (const auto& c : rig.correctives) check("corrective " + c.name(), c.delta);
  if (rig.neutral.has_uvs() && (rig.neutral.FUV.minCoeff() < 0 || rig.neutral.FUV.maxCoeff() >= rig.neutral.UV.rows()))
    throw InvalidInputError("rig: neutral: a face UV index is out of range");
}

Eigen::Vector3d export_centre(const Rig& rig) {
  const BoundingBox b = bounding_box(rig.neutral.V);
  const Eigen::Vector3d c = b.center();
  return Eigen::Vector3d(std::round(c.x()), std::round(c.y()), std::round(c.z()));
}

bool SplitVertices::identity() const {
  for (size_t i = 0; i < vertex_map.size(); ++i)
    if (vertex_map[i] != static_cast<int>(i)) return false;
  return true;
}

SplitVertices split_uv_seams(const Mesh& mesh) {
  SplitVertices s;
  const int nv = mesh.num_vertices();
  if (!mesh.has_uvs()) {
    s.vertex_map.resize(static_cast<size_t>(nv));
    for (int i = 0; i < nv; ++i) s.vertex_map[static_cast<size_t>(i)] = i;
    s.F = mesh.F;
    return s;
  }
  // First (vertex, uv) pair of a vertex keeps the vertex's index; later distinct UVs are appended.
  std::vector<int> first_uv(static_cast<size_t>(nv), -1);
  std::map<std::pair<int, int>, int> extra;
  s.vertex_map.resize(static_cast<size_t>(nv));
  for (int i = 0; i < nv; ++i) s.vertex_map[static_cast<size_t>(i)] = i;
  std::vector<int> uv_of(static_cast<size_t>(nv), -1);
  s.F.resize(mesh.F.rows(), 3);
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int v = mesh.F(f, k), t = mesh.FUV(f, k);
      int& fu = first_uv[static_cast<size_t>(v)];
      if (fu < 0 || fu == t) {
        fu = t;
        uv_of[static_cast<size_t>(v)] = t;
        s.F(f, k) = v;
        continue;
      }
      auto it = extra.find({v, t});
      if (it == extra.end()) {
        it = extra.emplace(std::make_pair(v, t), static_cast<int>(s.vertex_map.size())).first;
        s.vertex_map.push_back(v);
        uv_of.push_back(t);
      }
      s.F(f, k) = it->second;
    }
  s.uv.resize(static_cast<Eigen::Index>(s.vertex_map.size()), 2);
  for (size_t o = 0; o < s.vertex_map.size(); ++o) {
    const int t = uv_of[o];
    if (t >= 0) s.uv.row(static_cast<Eigen::Index>(o)) = mesh.UV.row(t);
    else s.uv.row(static_cast<Eigen::Index>(o)).setZero();
  }
  return s;
}

nlohmann::json driver_json(const Rig& rig, const ActivationPlan& plan, int c) {
  const Driver& d = plan.drivers[static_cast<size_t>(c)];
  nlohmann::json inputs = nlohmann::json::array();
  for (const auto& in : d.inputs)
    inputs.push_back(in.is_corrective ? nlohmann::json{{"corrective", rig.correctives[static_cast<size_t>(in.index)].name()}}
                                      : nlohmann::json{{"shape", rig.shapes[static_cast<size_t>(in.index)].name}});
  return {{"kind", d.kind == Driver::Kind::product ? "product" : "min"}, {"inputs", inputs}};
}

double metres_per_unit(const std::string& units) {
  if (units == "mm") return 0.001;
  if (units == "cm") return 0.01;
  if (units == "m") return 1.0;
  throw InvalidInputError("rig: units: '" + units + "' (expected mm, cm or m)");
}

}  // namespace superpose::io
