#include "superpose/io/gltf_read.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/mesh/errors.hpp"

#include <cstdint>
#include <cstring>
#include <map>

using nlohmann::json;

namespace superpose::io {
namespace {

uint32_t u32_at(const std::string& s, size_t at) {
  uint32_t x;
  std::memcpy(&x, s.data() + at, 4);
  return x;
}

struct Reader {
  const json& doc;
  const std::string& bin;
  const std::string& name;

  [[noreturn]] void fail(const std::string& what) const { throw IoError(name + ": " + what); }

  const json& at(const char* array, int i) const {
    if (!doc.contains(array) || !doc[array].is_array() || i < 0 || static_cast<size_t>(i) >= doc[array].size())
      fail(std::string(array) + "[" + std::to_string(i) + "]: no such entry");
    return doc[array][static_cast<size_t>(i)];
  }
  static int comp_size(int ct) { return ct == 5126 || ct == 5125 ? 4 : ct == 5123 || ct == 5122 ? 2 : ct == 5121 || ct == 5120 ? 1 : 0; }
  static int num_comps(const std::string& t) { return t == "SCALAR" ? 1 : t == "VEC2" ? 2 : t == "VEC3" ? 3 : t == "VEC4" ? 4 : 0; }

  double component(const char* p, int ct) const {
    switch (ct) {
      case 5126: { float f; std::memcpy(&f, p, 4); return f; }
      case 5125: { uint32_t u; std::memcpy(&u, p, 4); return u; }
      case 5123: { uint16_t u; std::memcpy(&u, p, 2); return u; }
      case 5121: return static_cast<unsigned char>(*p);
      default: fail("unsupported componentType " + std::to_string(ct));
    }
  }
  // Reads `count` elements of `comps` components from bufferView bv at byteOffset off.
  void read_view(int bv, size_t off, int ct, int comps, size_t count, std::vector<double>& out, const std::string& what) const {
    const json& v = at("bufferViews", bv);
    if (v.value("buffer", 0) != 0) fail(what + ": only the GLB buffer 0 is supported");
    const size_t vo = v.value("byteOffset", size_t{0}), vl = v.at("byteLength").get<size_t>();
    const size_t es = static_cast<size_t>(comp_size(ct) * comps);
    const size_t stride = v.value("byteStride", es);
    if (count > 0 && off + stride * (count - 1) + es > vl) fail(what + ": runs past the end of bufferView " + std::to_string(bv));
    if (vo + vl > bin.size()) fail("bufferViews[" + std::to_string(bv) + "]: runs past the end of the BIN chunk");
    out.resize(count * static_cast<size_t>(comps));
    for (size_t i = 0; i < count; ++i)
      for (int k = 0; k < comps; ++k)
        out[i * static_cast<size_t>(comps) + static_cast<size_t>(k)] =
            component(bin.data() + vo + off + i * stride + static_cast<size_t>(k * comp_size(ct)), ct);
  }
  std::vector<double> accessor(int i, int want_comps) const {
    const std::string what = "accessors[" + std::to_string(i) + "]";
    const json& a = at("accessors", i);
    try {
      const int ct = a.at("componentType").get<int>();
      const int comps = num_comps(a.at("type").get<std::string>());
      if (!comp_size(ct)) fail(what + ": componentType " + std::to_string(ct) + " is not a glTF component type");
      if (comps != want_comps) fail(what + ": type " + a.at("type").get<std::string>() + ", expected " + std::to_string(want_comps) + " components");
      const size_t count = a.at("count").get<size_t>();
      std::vector<double> out(count * static_cast<size_t>(comps), 0.0);
      if (a.contains("bufferView")) read_view(a["bufferView"].get<int>(), a.value("byteOffset", size_t{0}), ct, comps, count, out, what);
      if (a.contains("sparse")) {
        const json& s = a["sparse"];
        const size_t sc = s.at("count").get<size_t>();
        std::vector<double> idx, val;
        read_view(s.at("indices").at("bufferView").get<int>(), s["indices"].value("byteOffset", size_t{0}),
                  s["indices"].at("componentType").get<int>(), 1, sc, idx, what + ".sparse.indices");
        read_view(s.at("values").at("bufferView").get<int>(), s["values"].value("byteOffset", size_t{0}), ct, comps, sc, val,
                  what + ".sparse.values");
        for (size_t j = 0; j < sc; ++j) {
          const size_t r = static_cast<size_t>(idx[j]);
          if (r >= count) fail(what + ".sparse.indices: index " + std::to_string(r) + " out of range (count " + std::to_string(count) + ")");
          for (int k = 0; k < comps; ++k) out[r * static_cast<size_t>(comps) + static_cast<size_t>(k)] = val[j * static_cast<size_t>(comps) + static_cast<size_t>(k)];
        }
      }
      return out;
    } catch (const json::exception& e) {
      fail(what + ": malformed (" + std::string(e.what()) + ")");
    }
  }
  RowMatrix3d vec3(int i, const Eigen::Vector3d& offset) const {
    const auto d = accessor(i, 3);
    RowMatrix3d M(static_cast<Eigen::Index>(d.size() / 3), 3);
    for (Eigen::Index r = 0; r < M.rows(); ++r)
      for (int k = 0; k < 3; ++k) M(r, k) = d[static_cast<size_t>(3 * r + k)] + offset(k);
    return M;
  }
};

}  // namespace

GltfMesh parse_glb(const std::string& s, const std::string& name) {
  if (s.size() < 20) throw IoError(name + ": " + std::to_string(s.size()) + " bytes, too short for a GLB header");
  if (u32_at(s, 0) != 0x46546C67u) throw IoError(name + ": bad magic (expected \"glTF\")");
  if (u32_at(s, 4) != 2) throw IoError(name + ": GLB version " + std::to_string(u32_at(s, 4)) + " (expected 2)");
  if (u32_at(s, 8) != s.size())
    throw IoError(name + ": header length " + std::to_string(u32_at(s, 8)) + " but the file has " + std::to_string(s.size()) + " bytes");
  const size_t jl = u32_at(s, 12);
  if (u32_at(s, 16) != 0x4E4F534Au) throw IoError(name + ": the first chunk is not JSON");
  if (20 + jl > s.size()) throw IoError(name + ": JSON chunk runs past the end of the file");
  std::string bin;
  const size_t bo = 20 + jl;
  if (bo + 8 <= s.size()) {
    const size_t bl = u32_at(s, bo);
    if (u32_at(s, bo + 4) != 0x004E4942u) throw IoError(name + ": the second chunk is not BIN");
    if (bo + 8 + bl > s.size()) throw IoError(name + ": BIN chunk runs past the end of the file");
    bin = s.substr(bo + 8, bl);
  }
  GltfMesh g;
  g.document = parse_json(s.substr(20, jl), name);
  const json& doc = g.document;
  Reader r{doc, bin, name};
  try {
    const json& mesh = r.at("meshes", 0);
    int node_index = -1;
    for (size_t i = 0; i < doc.value("nodes", json::array()).size(); ++i)
      if (doc["nodes"][i].value("mesh", -1) == 0) node_index = static_cast<int>(i);
    Eigen::Vector3d t = Eigen::Vector3d::Zero();
    if (node_index >= 0 && doc["nodes"][static_cast<size_t>(node_index)].contains("translation"))
      for (int k = 0; k < 3; ++k) t(k) = doc["nodes"][static_cast<size_t>(node_index)]["translation"][static_cast<size_t>(k)].get<double>();
    const json& prim = mesh.at("primitives").at(0);
    const json& attr = prim.at("attributes");
    if (!attr.contains("POSITION")) r.fail("meshes[0].primitives[0]: no POSITION attribute");
    g.V = r.vec3(attr["POSITION"].get<int>(), t);
    const Eigen::Index n = g.V.rows();
    if (attr.contains("NORMAL")) g.N = r.vec3(attr["NORMAL"].get<int>(), Eigen::Vector3d::Zero());
    if (attr.contains("TEXCOORD_0")) {
      const auto uv = r.accessor(attr["TEXCOORD_0"].get<int>(), 2);
      g.UV.resize(static_cast<Eigen::Index>(uv.size() / 2), 2);
      for (Eigen::Index i = 0; i < g.UV.rows(); ++i) g.UV.row(i) << uv[static_cast<size_t>(2 * i)], uv[static_cast<size_t>(2 * i + 1)];
    }
    if (prim.value("mode", 4) != 4) r.fail("meshes[0].primitives[0].mode: expected 4 (triangles)");
    if (!prim.contains("indices")) r.fail("meshes[0].primitives[0]: no indices");
    const auto idx = r.accessor(prim["indices"].get<int>(), 1);
    if (idx.size() % 3) r.fail("meshes[0].primitives[0].indices: count is not a multiple of 3");
    g.F.resize(static_cast<Eigen::Index>(idx.size() / 3), 3);
    for (size_t i = 0; i < idx.size(); ++i) {
      if (idx[i] >= static_cast<double>(n)) r.fail("meshes[0].primitives[0].indices: vertex " + std::to_string(idx[i]) + " out of range");
      g.F(static_cast<Eigen::Index>(i / 3), static_cast<Eigen::Index>(i % 3)) = static_cast<int>(idx[i]);
    }
    for (const auto& tg : prim.value("targets", json::array())) {
      if (!tg.contains("POSITION")) r.fail("meshes[0].primitives[0].targets: a target without POSITION");
      g.position_deltas.push_back(r.vec3(tg["POSITION"].get<int>(), Eigen::Vector3d::Zero()));
      if (g.position_deltas.back().rows() != n) r.fail("meshes[0].primitives[0].targets: a POSITION count differs from the base's");
      g.normal_deltas.push_back(tg.contains("NORMAL") ? r.vec3(tg["NORMAL"].get<int>(), Eigen::Vector3d::Zero()) : RowMatrix3d());
    }
    g.extras = mesh.value("extras", json::object());
    if (g.extras.contains("targetNames")) g.target_names = g.extras["targetNames"].get<std::vector<std::string>>();
    if (!g.target_names.empty() && g.target_names.size() != g.position_deltas.size())
      r.fail("meshes[0].extras.targetNames: " + std::to_string(g.target_names.size()) + " names for " +
             std::to_string(g.position_deltas.size()) + " targets");
  } catch (const json::exception& e) {
    throw IoError(name + ": malformed glTF JSON (" + std::string(e.what()) + ")");
  }
  return g;
}

GltfMesh read_glb(const std::string& path) { return parse_glb(read_file(path), path); }

RowMatrix3d evaluate_glb(const GltfMesh& g, const Activations& weights, bool correctives) {
  if (!g.extras.contains("superpose")) throw InvalidInputError("glTF: mesh.extras.superpose is missing (not a superpose rig)");
  const json& sp = g.extras["superpose"];
  std::map<std::string, int> target;
  for (size_t i = 0; i < g.target_names.size(); ++i) target[g.target_names[i]] = static_cast<int>(i);
  auto target_of = [&](const std::string& n) {
    auto it = target.find(n);
    if (it == target.end()) throw InvalidInputError("glTF: no morph target named '" + n + "'");
    return it->second;
  };
  std::vector<double> w(g.position_deltas.size(), 0.0);
  std::map<std::string, bool> is_shape;
  for (const auto& s : sp.at("shapes")) is_shape[s.at("name").get<std::string>()] = true;
  for (const auto& [n, x] : weights) {
    if (!is_shape.count(n)) throw InvalidInputError("glTF: '" + n + "' is not a muscle target");
    w[static_cast<size_t>(target_of(n))] = x;
  }
  if (correctives) {
    std::map<std::string, const json*> by_name;
    for (const auto& c : sp.at("correctives")) by_name[c.at("name").get<std::string>()] = &c;
    std::map<std::string, bool> done;
    for (const auto& cn : sp.at("corrective_order")) {
      const std::string name = cn.get<std::string>();
      if (!by_name.count(name)) throw InvalidInputError("glTF: corrective_order names unknown corrective '" + name + "'");
      const json& d = by_name[name]->at("driver");
      const bool product = d.at("kind").get<std::string>() == "product";
      double v = product ? 1.0 : 1e300;
      for (const auto& in : d.at("inputs")) {
        double x;
        if (in.contains("shape")) x = w[static_cast<size_t>(target_of(in["shape"].get<std::string>()))];
        else {
          const std::string o = in.at("corrective").get<std::string>();
          if (!done.count(o)) throw InvalidInputError("glTF: corrective " + name + " reads " + o + " before it is computed");
          x = w[static_cast<size_t>(target_of(o))];
        }
        v = product ? v * x : std::min(v, x);
      }
      w[static_cast<size_t>(target_of(name))] = d.at("inputs").empty() ? 0.0 : v;
      done[name] = true;
    }
  }
  RowMatrix3d X = g.V;
  for (size_t t = 0; t < w.size(); ++t)
    if (w[t] != 0.0) X += w[t] * g.position_deltas[t];
  const double s = sp.value("metres_per_unit", 1.0);
  X /= s;
  // Back to the rig's vertex order: split copies carry the same position.
  const int nv = sp.value("vertex_count", static_cast<int>(X.rows()));
  if (!sp.contains("vertex_map")) {
    if (X.rows() != nv) throw InvalidInputError("glTF: vertex_count differs from the POSITION count and no vertex_map is given");
    return X;
  }
  const auto map = sp["vertex_map"].get<std::vector<int>>();
  if (static_cast<Eigen::Index>(map.size()) != X.rows()) throw InvalidInputError("glTF: vertex_map length differs from the POSITION count");
  RowMatrix3d out = RowMatrix3d::Zero(nv, 3);
  for (size_t o = 0; o < map.size(); ++o) {
    if (map[o] < 0 || map[o] >= nv) throw InvalidInputError("glTF: vertex_map entry out of range");
    out.row(map[o]) = X.row(static_cast<Eigen::Index>(o));
  }
  return out;
}

}  // namespace superpose::io
