// Internal: rig data inside the Blender and Maya scripts. Numbers travel as base64 of
// little-endian float64 / int32 arrays (decoded by the preamble's _f64/_i32): exact, and a
// 10 MB script of Python list literals would take seconds just to compile.
#pragma once
#include "superpose/mesh/mesh.hpp"
#include "superpose/mesh/rig.hpp"

#include <cstdint>
#include <cstring>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace superpose::io::detail {

// Python definitions the data lines below need.
inline const char* py_preamble() {
  return "import base64\nimport sys\nfrom array import array\n\n\n"
         "def _decode(code, text):\n"
         "    a = array(code)\n"
         "    a.frombytes(base64.b64decode(text))\n"
         "    if sys.byteorder == \"big\":\n"
         "        a.byteswap()\n"
         "    return a\n\n\n"
         "def _f64(text):\n    return _decode(\"d\", text)\n\n\n"
         "def _i32(text):\n    return _decode(\"i\", text)\n\n\n";
}

// A Python string literal (JSON string syntax is valid Python).
inline std::string py_str(const std::string& s) { return nlohmann::json(s).dump(); }

inline void base64(std::string& out, const unsigned char* p, size_t n) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  size_t i = 0;
  for (; i + 2 < n; i += 3) {
    const uint32_t v = (uint32_t{p[i]} << 16) | (uint32_t{p[i + 1]} << 8) | p[i + 2];
    out += t[v >> 18];
    out += t[(v >> 12) & 63];
    out += t[(v >> 6) & 63];
    out += t[v & 63];
  }
  if (i < n) {
    const uint32_t v = (uint32_t{p[i]} << 16) | (i + 1 < n ? uint32_t{p[i + 1]} << 8 : 0u);
    out += t[v >> 18];
    out += t[(v >> 12) & 63];
    out += i + 1 < n ? t[(v >> 6) & 63] : '=';
    out += '=';
  }
}

// `_f64("...")` / `_i32("...")` (little-endian, as every platform superpose builds on).
inline void py_f64(std::string& out, const std::vector<double>& v) {
  out += "_f64(\"";
  base64(out, reinterpret_cast<const unsigned char*>(v.data()), v.size() * sizeof(double));
  out += "\")";
}
inline void py_i32(std::string& out, const std::vector<int32_t>& v) {
  out += "_i32(\"";
  base64(out, reinterpret_cast<const unsigned char*>(v.data()), v.size() * sizeof(int32_t));
  out += "\")";
}

// Rows of M minus `offset`, flattened x0 y0 z0 x1 ...
inline void py_vec3_rows(std::string& out, const RowMatrix3d& M, const Eigen::RowVector3d& offset) {
  std::vector<double> v(static_cast<size_t>(M.rows()) * 3);
  for (Eigen::Index i = 0; i < M.rows(); ++i)
    for (int k = 0; k < 3; ++k) v[static_cast<size_t>(3 * i + k)] = M(i, k) - offset(k);
  py_f64(out, v);
}

// A sparse delta: "(_i32(indices), _f64(deltas))" over the rows that are not exactly zero.
inline void py_sparse_delta(std::string& out, const RowMatrix3d& D) {
  std::vector<int32_t> idx;
  std::vector<double> val;
  for (Eigen::Index i = 0; i < D.rows(); ++i) {
    if (D(i, 0) == 0.0 && D(i, 1) == 0.0 && D(i, 2) == 0.0) continue;
    idx.push_back(static_cast<int32_t>(i));
    for (int k = 0; k < 3; ++k) val.push_back(D(i, k));
  }
  out += '(';
  py_i32(out, idx);
  out += ", ";
  py_f64(out, val);
  out += ')';
}

inline void py_int_list(std::string& out, const RowMatrix3i& F) {
  std::vector<int32_t> v(static_cast<size_t>(F.rows()) * 3);
  for (Eigen::Index i = 0; i < F.rows(); ++i)
    for (int k = 0; k < 3; ++k) v[static_cast<size_t>(3 * i + k)] = F(i, k);
  py_i32(out, v);
}

// Per-corner UVs (face order, 2 per corner), or "None".
inline void py_corner_uvs(std::string& out, const Mesh& m) {
  if (!m.has_uvs()) {
    out += "None";
    return;
  }
  std::vector<double> v;
  v.reserve(static_cast<size_t>(m.F.rows()) * 6);
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int t = m.FUV(f, k);
      v.push_back(m.UV(t, 0));
      v.push_back(m.UV(t, 1));
    }
  py_f64(out, v);
}


// The rig's data block of a DCC script: META (json), VERTS relative to `centre` (the offset lives
// on the scene object; `centre_note` says where), FACES, per-corner UVS, and DELTAS: shapes, then
// correctives in `corrective_order`.
inline void py_rig_data(std::string& s, const Rig& rig, const nlohmann::json& meta, const Eigen::Vector3d& centre,
                        const std::vector<int>& corrective_order, const std::string& centre_note) {
  s += py_preamble();
  s += "META = json.loads(" + py_str(meta.dump()) + ")\n";
  s += "# neutral, relative to META['centre'] (" + centre_note + "), rig units\nVERTS = ";
  py_vec3_rows(s, rig.neutral.V, centre.transpose());
  s += "\nFACES = ";
  py_int_list(s, rig.neutral.F);
  s += "\n# per face corner\nUVS = ";
  py_corner_uvs(s, rig.neutral);
  s += "\n# per target (META shapes, then META correctives): (vertex indices, deltas)\nDELTAS = [\n";
  for (const auto& sh : rig.shapes) {
    py_sparse_delta(s, sh.delta);
    s += ",\n";
  }
  for (int c : corrective_order) {
    py_sparse_delta(s, rig.correctives[static_cast<size_t>(c)].delta);
    s += ",\n";
  }
  s += "]\n";
}

}  // namespace superpose::io::detail
