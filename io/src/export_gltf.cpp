#include "superpose/io/export_gltf.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/export_common.hpp"
#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/geometry.hpp"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>

using nlohmann::json;

namespace superpose::io {
namespace {

constexpr int kFloat = 5126, kUShort = 5123, kUInt = 5125;
constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;

class Builder {
 public:
  std::string bin;
  json views = json::array();
  json accessors = json::array();

  void align4() {
    while (bin.size() % 4) bin.push_back('\0');
  }
  int view(const void* data, size_t bytes, int target) {
    align4();
    json v{{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", bytes}};
    if (target) v["target"] = target;
    bin.append(static_cast<const char*>(data), bytes);
    views.push_back(v);
    return static_cast<int>(views.size()) - 1;
  }
  int accessor(json a) {
    accessors.push_back(std::move(a));
    return static_cast<int>(accessors.size()) - 1;
  }
};

using Vec3fList = std::vector<float>;  // 3 per vertex

json min_max(const Vec3fList& v, bool want_max) {
  float m[3];
  for (int k = 0; k < 3; ++k) m[k] = want_max ? -std::numeric_limits<float>::infinity() : std::numeric_limits<float>::infinity();
  for (size_t i = 0; i < v.size(); i += 3)
    for (int k = 0; k < 3; ++k) m[k] = want_max ? std::max(m[k], v[i + static_cast<size_t>(k)]) : std::min(m[k], v[i + static_cast<size_t>(k)]);
  if (v.empty()) return json::array({0.0, 0.0, 0.0});
  return json::array({static_cast<double>(m[0]), static_cast<double>(m[1]), static_cast<double>(m[2])});
}

// A VEC3 float accessor of n vertices: dense, sparse (indices of the non-zero entries) or empty
// (all zeros) by what the data holds. min/max (POSITION) are over the values as stored.
int vec3_accessor(Builder& b, const Vec3fList& v, bool with_bounds, bool allow_sparse, double sparse_ratio, int n) {
  std::vector<uint32_t> nz;
  for (int i = 0; i < n; ++i) {
    const float* p = &v[3 * static_cast<size_t>(i)];
    if (p[0] != 0.0f || p[1] != 0.0f || p[2] != 0.0f) nz.push_back(static_cast<uint32_t>(i));
  }
  json a{{"componentType", kFloat}, {"count", n}, {"type", "VEC3"}};
  if (with_bounds) {
    a["min"] = min_max(v, false);
    a["max"] = min_max(v, true);
  }
  if (allow_sparse && nz.empty()) return b.accessor(a);  // no bufferView: all zeros
  if (allow_sparse && static_cast<double>(nz.size()) <= sparse_ratio * n) {
    std::vector<float> vals;
    vals.reserve(nz.size() * 3);
    for (uint32_t i : nz)
      for (int k = 0; k < 3; ++k) vals.push_back(v[3 * i + static_cast<size_t>(k)]);
    json idx;
    if (n <= 65535) {
      std::vector<uint16_t> s(nz.begin(), nz.end());
      idx = {{"bufferView", b.view(s.data(), s.size() * 2, 0)}, {"componentType", kUShort}};
    } else {
      idx = {{"bufferView", b.view(nz.data(), nz.size() * 4, 0)}, {"componentType", kUInt}};
    }
    a["sparse"] = {{"count", nz.size()}, {"indices", idx}, {"values", {{"bufferView", b.view(vals.data(), vals.size() * 4, 0)}}}};
    return b.accessor(a);
  }
  a["bufferView"] = b.view(v.data(), v.size() * 4, kArrayBuffer);
  return b.accessor(a);
}

Vec3fList to_float(const RowMatrix3d& M, const std::vector<int>& map, const Eigen::Vector3d& offset, double scale) {
  Vec3fList out(map.size() * 3);
  for (size_t o = 0; o < map.size(); ++o)
    for (int k = 0; k < 3; ++k)
      out[3 * o + static_cast<size_t>(k)] = static_cast<float>((M(map[o], k) - offset(k)) * scale);
  return out;
}

Vec3fList unit_normals(const RowMatrix3d& N, const std::vector<int>& map) {
  Vec3fList out(map.size() * 3);
  for (size_t o = 0; o < map.size(); ++o) {
    Eigen::Vector3d n = N.row(map[o]).transpose();
    if (!(n.norm() > 0.5)) n = Eigen::Vector3d::UnitZ();  // isolated vertex
    n.normalize();
    for (int k = 0; k < 3; ++k) out[3 * o + static_cast<size_t>(k)] = static_cast<float>(n(k));
  }
  return out;
}

}  // namespace

std::string gltf_bytes(const Rig& rig, const GltfExportOptions& opt) {
  check_exportable(rig);
  const ActivationPlan plan = rig.plan();
  const double scale = metres_per_unit(rig.units);
  const Eigen::Vector3d centre = export_centre(rig);
  const Mesh& m = rig.neutral;
  SplitVertices sv = opt.uvs ? split_uv_seams(m) : split_uv_seams(Mesh{m.V, m.F, {}, {}, {}});
  const int n = static_cast<int>(sv.vertex_map.size());

  Builder b;
  json attributes;
  const Vec3fList pos = to_float(m.V, sv.vertex_map, centre, scale);
  attributes["POSITION"] = vec3_accessor(b, pos, true, false, 0.0, n);
  const RowMatrix3d N0 = vertex_normals(m.V, m.F);
  Vec3fList nrm_base;
  if (opt.normals) {
    nrm_base = unit_normals(N0, sv.vertex_map);
    attributes["NORMAL"] = vec3_accessor(b, nrm_base, false, false, 0.0, n);
  }
  if (sv.uv.rows() > 0) {
    std::vector<float> uv(static_cast<size_t>(n) * 2);
    for (int o = 0; o < n; ++o) {
      uv[2 * static_cast<size_t>(o)] = static_cast<float>(sv.uv(o, 0));
      uv[2 * static_cast<size_t>(o) + 1] = static_cast<float>(1.0 - sv.uv(o, 1));  // glTF's v runs downwards
    }
    attributes["TEXCOORD_0"] = b.accessor({{"bufferView", b.view(uv.data(), uv.size() * 4, kArrayBuffer)},
                                           {"componentType", kFloat}, {"count", n}, {"type", "VEC2"}});
  }
  std::vector<uint32_t> idx(static_cast<size_t>(sv.F.rows()) * 3);
  for (Eigen::Index f = 0; f < sv.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) idx[3 * static_cast<size_t>(f) + static_cast<size_t>(k)] = static_cast<uint32_t>(sv.F(f, k));
  const int indices = b.accessor({{"bufferView", b.view(idx.data(), idx.size() * 4, kElementArrayBuffer)},
                                  {"componentType", kUInt}, {"count", idx.size()}, {"type", "SCALAR"}});

  json targets = json::array(), names = json::array(), weights = json::array();
  auto add_target = [&](const std::string& name, const RowMatrix3d& delta) {
    json t;
    const Vec3fList d = to_float(delta, sv.vertex_map, Eigen::Vector3d::Zero(), scale);
    t["POSITION"] = vec3_accessor(b, d, true, true, opt.sparse_ratio, n);
    if (opt.normals && opt.target_normals) {
      const Vec3fList nt = unit_normals(vertex_normals(m.V + delta, m.F), sv.vertex_map);
      Vec3fList dn(nt.size());
      for (size_t i = 0; i < nt.size(); ++i) dn[i] = nt[i] - nrm_base[i];
      t["NORMAL"] = vec3_accessor(b, dn, false, true, opt.sparse_ratio, n);
    }
    targets.push_back(t);
    names.push_back(name);
    weights.push_back(0.0);
  };
  json shapes = json::array(), correctives = json::array();
  for (size_t k = 0; k < rig.shapes.size(); ++k) {
    add_target(rig.shapes[k].name, rig.shapes[k].delta);
    const auto region = facs_region(rig.shapes[k].name);
    shapes.push_back({{"name", rig.shapes[k].name}, {"label", rig.shapes[k].label}, {"target", k},
                      {"region", region ? to_string(*region) : "other"}});
  }
  for (size_t c = 0; c < rig.correctives.size(); ++c) {
    add_target(rig.correctives[c].name(), rig.correctives[c].delta);
    correctives.push_back({{"name", rig.correctives[c].name()}, {"members", rig.correctives[c].members},
                           {"target", rig.shapes.size() + c}, {"driver", driver_json(rig, plan, static_cast<int>(c))}});
  }
  json order = json::array();
  for (int c : plan.evaluation_order) order.push_back(rig.correctives[static_cast<size_t>(c)].name());

  json prim{{"attributes", attributes}, {"indices", indices}, {"mode", 4}};
  if (!targets.empty()) prim["targets"] = targets;
  json mesh{{"name", "superpose_rig"}, {"primitives", json::array({prim})}};
  if (!targets.empty()) mesh["weights"] = weights;
  json sp{{"schema", "superpose.gltf/1"},
          {"units", rig.units},
          {"metres_per_unit", scale},
          {"centre", {centre.x(), centre.y(), centre.z()}},
          {"frame", "neutral scan (positions relative to centre, scaled to metres; centre on the node translation)"},
          {"rule", to_string(rig.rule)},
          {"evaluation", "x(w) = neutral + sum_k w_k target_k + sum_c a_c(w) target_c; a_c by its driver, "
                         "in corrective_order (product or min of the inputs)"},
          {"shapes", shapes},
          {"correctives", correctives},
          {"corrective_order", order},
          {"vertex_count", m.num_vertices()}};
  if (!sv.identity()) sp["vertex_map"] = sv.vertex_map;
  mesh["extras"] = {{"targetNames", names}, {"superpose", sp}};
  json node{{"name", "superpose_rig"}, {"mesh", 0},
            {"translation", {centre.x() * scale, centre.y() * scale, centre.z() * scale}}};

  json animations = json::array();
  if (!opt.animation.empty() && !targets.empty()) {
    std::vector<float> times, values;
    json keys = json::array();
    for (size_t i = 0; i < opt.animation.size(); ++i) {
      times.push_back(static_cast<float>(i));
      const Eigen::VectorXd w = rig.weights(opt.animation[i].second);
      const Eigen::VectorXd a = plan.activations(w);
      for (Eigen::Index k = 0; k < w.size(); ++k) values.push_back(static_cast<float>(w(k)));
      for (Eigen::Index c = 0; c < a.size(); ++c) values.push_back(static_cast<float>(a(c)));
      keys.push_back(opt.animation[i].first);
    }
    const int in = b.accessor({{"bufferView", b.view(times.data(), times.size() * 4, 0)}, {"componentType", kFloat},
                               {"count", times.size()}, {"type", "SCALAR"},
                               {"min", {static_cast<double>(times.front())}}, {"max", {static_cast<double>(times.back())}}});
    const int outp = b.accessor({{"bufferView", b.view(values.data(), values.size() * 4, 0)}, {"componentType", kFloat},
                                 {"count", values.size()}, {"type", "SCALAR"}});
    animations.push_back({{"name", "captures"},
                          {"samplers", json::array({json{{"input", in}, {"output", outp}, {"interpolation", "STEP"}}})},
                          {"channels", json::array({json{{"sampler", 0}, {"target", {{"node", 0}, {"path", "weights"}}}}})},
                          {"extras", {{"keyframes", keys}, {"seconds_per_keyframe", 1.0}}}});
  }

  b.align4();
  json doc{{"asset", {{"version", "2.0"}, {"generator", opt.generator}}},
           {"scene", 0},
           {"scenes", json::array({json{{"nodes", json::array({0})}}})},
           {"nodes", json::array({node})},
           {"meshes", json::array({mesh})},
           {"accessors", b.accessors},
           {"bufferViews", b.views},
           {"buffers", json::array({json{{"byteLength", b.bin.size()}}})}};
  if (!animations.empty()) doc["animations"] = animations;
  std::string js = doc.dump();
  while (js.size() % 4) js.push_back(' ');
  auto u32 = [](std::string& s, uint32_t x) {
    char c[4];
    std::memcpy(c, &x, 4);  // glb is little-endian, as is every platform superpose builds on
    s.append(c, 4);
  };
  std::string out;
  out.reserve(12 + 8 + js.size() + 8 + b.bin.size());
  u32(out, 0x46546C67u);  // "glTF"
  u32(out, 2);
  u32(out, static_cast<uint32_t>(12 + 8 + js.size() + 8 + b.bin.size()));
  u32(out, static_cast<uint32_t>(js.size()));
  u32(out, 0x4E4F534Au);  // "JSON"
  out += js;
  u32(out, static_cast<uint32_t>(b.bin.size()));
  u32(out, 0x004E4942u);  // "BIN\0"
  out += b.bin;
  return out;
}

void write_gltf(const std::string& path, const Rig& rig, const GltfExportOptions& options) {
  write_text_atomic(path, gltf_bytes(rig, options));
}

}  // namespace superpose::io
