#include "superpose/io/mesh_io.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <map>
#include <sstream>
#include <vector>

namespace superpose::io {
namespace {

std::string lower_ext(const std::string& path) {
  const auto dot = path.find_last_of('.');
  if (dot == std::string::npos) return {};
  std::string e = path.substr(dot + 1);
  for (auto& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

[[noreturn]] void fail(const std::string& name, const std::string& what) { throw IoError(name + ": " + what); }

// Builds the Mesh from collected vertices and polygons, validating as it goes.
struct Builder {
  std::string name;
  std::vector<double> v;                   // xyz
  std::vector<int> f;                      // triangle indices
  std::vector<double> uv;                  // uv pairs
  std::vector<int> fuv;                    // per-corner uv indices (parallel to f) or empty
  bool uv_consistent = true;

  void add_vertex(double x, double y, double z, const std::string& where) {
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z))
      fail(name, where + ": vertex " + std::to_string(v.size() / 3) + " has a non-finite coordinate (NaN or Inf)");
    v.push_back(x);
    v.push_back(y);
    v.push_back(z);
  }
  // Fans a polygon of vertex indices (already 0-based) into triangles.
  void add_polygon(const std::vector<int>& idx, const std::vector<int>* uvidx, const std::string& where) {
    if (idx.size() < 3) fail(name, where + ": face with " + std::to_string(idx.size()) + " vertices (at least 3 expected)");
    for (size_t k = 2; k < idx.size(); ++k) {
      f.push_back(idx[0]);
      f.push_back(idx[k - 1]);
      f.push_back(idx[k]);
      if (uvidx) {
        fuv.push_back((*uvidx)[0]);
        fuv.push_back((*uvidx)[k - 1]);
        fuv.push_back((*uvidx)[k]);
      } else {
        uv_consistent = false;
      }
    }
  }
  Mesh finish(const ReadMeshOptions& opt) {
    const int nv = static_cast<int>(v.size() / 3);
    Mesh m;
    m.V = Eigen::Map<const RowMatrix3d>(v.data(), nv, 3);
    const int nf = static_cast<int>(f.size() / 3);
    for (size_t i = 0; i < f.size(); ++i)
      if (f[i] < 0 || f[i] >= nv)
        fail(name, "face " + std::to_string(i / 3) + " uses vertex index " + std::to_string(f[i]) + ", out of range (the file has " +
                       std::to_string(nv) + " vertices)");
    m.F = Eigen::Map<const RowMatrix3i>(f.data(), nf, 3);
    if (!uv.empty() && uv_consistent && fuv.size() == f.size()) {
      const int nt = static_cast<int>(uv.size() / 2);
      for (size_t i = 0; i < fuv.size(); ++i)
        if (fuv[i] < 0 || fuv[i] >= nt) fail(name, "face " + std::to_string(i / 3) + " uses texture index out of range");
      m.UV = Eigen::Map<const RowMatrix2d>(uv.data(), nt, 2);
      m.FUV = Eigen::Map<const RowMatrix3i>(fuv.data(), nf, 3);
    }
    if (nv == 0 && !opt.allow_empty) fail(name, "no vertices (empty mesh)");
    if (nf == 0 && !opt.allow_empty) fail(name, "no faces (expected a triangle mesh)");
    if (opt.compute_normals) compute_normals(m);
    return m;
  }
};

// ---- a small tokenizer over a memory buffer ----
struct Cursor {
  const char* p;
  const char* end;
  int line = 1;
  bool at_end() const { return p >= end; }
  void skip_spaces() {
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
  }
  void skip_ws() {
    while (p < end && std::isspace(static_cast<unsigned char>(*p))) {
      if (*p == '\n') ++line;
      ++p;
    }
  }
  void next_line() {
    while (p < end && *p != '\n') ++p;
    if (p < end) {
      ++p;
      ++line;
    }
  }
  std::string_view token() {
    skip_spaces();
    const char* b = p;
    while (p < end && !std::isspace(static_cast<unsigned char>(*p))) ++p;
    return {b, static_cast<size_t>(p - b)};
  }
  std::string_view token_ws() {
    skip_ws();
    const char* b = p;
    while (p < end && !std::isspace(static_cast<unsigned char>(*p))) ++p;
    return {b, static_cast<size_t>(p - b)};
  }
};

bool parse_double(std::string_view s, double& out) {
  if (s.empty()) return false;
  const char* b = s.data();
  if (*b == '+') ++b;
  auto r = std::from_chars(b, s.data() + s.size(), out);
  if (r.ec == std::errc::result_out_of_range) {
    out = std::numeric_limits<double>::infinity();
    return r.ptr == s.data() + s.size();
  }
  if (r.ec != std::errc() || r.ptr != s.data() + s.size()) {
    // from_chars does not read "nan"/"inf" in every spelling; accept them so they are reported as non-finite.
    std::string t(s);
    for (auto& c : t) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (t == "nan" || t == "-nan" || t == "+nan") { out = std::nan(""); return true; }
    if (t == "inf" || t == "+inf" || t == "infinity") { out = std::numeric_limits<double>::infinity(); return true; }
    if (t == "-inf" || t == "-infinity") { out = -std::numeric_limits<double>::infinity(); return true; }
    return false;
  }
  return true;
}

bool parse_long(std::string_view s, long long& out) {
  if (s.empty()) return false;
  const char* b = s.data();
  if (*b == '+') ++b;
  auto r = std::from_chars(b, s.data() + s.size(), out);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

std::string at_line(int line) { return "line " + std::to_string(line); }

}  // namespace

// ------------------------------------------------------------------------------------------ OBJ
Mesh parse_obj(const std::string& data, const std::string& name, const ReadMeshOptions& options) {
  Builder b{name, {}, {}, {}, {}, true};
  Cursor c{data.data(), data.data() + data.size()};
  std::vector<int> idx, tidx;
  while (!c.at_end()) {
    const int line = c.line;
    const std::string_view kw = c.token();
    if (kw == "v") {
      double x[3];
      for (double& xi : x) {
        const auto t = c.token();
        if (!parse_double(t, xi)) fail(name, at_line(line) + ": bad vertex coordinate '" + std::string(t) + "'");
      }
      b.add_vertex(x[0], x[1], x[2], at_line(line));
    } else if (kw == "vt") {
      double x[2];
      for (double& xi : x) {
        const auto t = c.token();
        if (!parse_double(t, xi)) fail(name, at_line(line) + ": bad texture coordinate '" + std::string(t) + "'");
      }
      b.uv.push_back(x[0]);
      b.uv.push_back(x[1]);
    } else if (kw == "f") {
      idx.clear();
      tidx.clear();
      bool all_uv = true;
      for (;;) {
        const auto t = c.token();
        if (t.empty()) break;
        const size_t s1 = t.find('/');
        long long vi = 0;
        if (!parse_long(t.substr(0, s1), vi) || vi == 0)
          fail(name, at_line(line) + ": bad face index '" + std::string(t) + "'");
        const long long nv = static_cast<long long>(b.v.size() / 3);
        const long long v0 = vi < 0 ? nv + vi : vi - 1;
        if (v0 < 0 || v0 >= nv)
          fail(name, at_line(line) + ": face index " + std::to_string(vi) + " out of range (" + std::to_string(nv) +
                         " vertices so far)");
        idx.push_back(static_cast<int>(v0));
        long long ti = 0;
        if (s1 != std::string_view::npos) {
          const auto rest = t.substr(s1 + 1);
          const size_t s2 = rest.find('/');
          const auto ts = rest.substr(0, s2);
          if (!ts.empty()) {
            if (!parse_long(ts, ti) || ti == 0) fail(name, at_line(line) + ": bad texture index in '" + std::string(t) + "'");
            const long long nt = static_cast<long long>(b.uv.size() / 2);
            ti = ti < 0 ? nt + ti : ti - 1;
            if (ti < 0 || ti >= nt) fail(name, at_line(line) + ": texture index out of range in '" + std::string(t) + "'");
            tidx.push_back(static_cast<int>(ti));
          } else {
            all_uv = false;
          }
        } else {
          all_uv = false;
        }
      }
      b.add_polygon(idx, all_uv && tidx.size() == idx.size() ? &tidx : nullptr, at_line(line));
    }
    // vn, g, o, s, usemtl, mtllib, comments: ignored (normals are recomputed).
    c.next_line();
  }
  return b.finish(options);
}

// ------------------------------------------------------------------------------------------ PLY
namespace {
enum class PlyType { i8, u8, i16, u16, i32, u32, f32, f64 };
bool ply_type(const std::string& s, PlyType& t) {
  static const std::map<std::string, PlyType> m = {
      {"char", PlyType::i8},    {"int8", PlyType::i8},     {"uchar", PlyType::u8},   {"uint8", PlyType::u8},
      {"short", PlyType::i16},  {"int16", PlyType::i16},   {"ushort", PlyType::u16}, {"uint16", PlyType::u16},
      {"int", PlyType::i32},    {"int32", PlyType::i32},   {"uint", PlyType::u32},   {"uint32", PlyType::u32},
      {"float", PlyType::f32},  {"float32", PlyType::f32}, {"double", PlyType::f64}, {"float64", PlyType::f64}};
  const auto it = m.find(s);
  if (it == m.end()) return false;
  t = it->second;
  return true;
}
size_t ply_size(PlyType t) {
  switch (t) {
    case PlyType::i8: case PlyType::u8: return 1;
    case PlyType::i16: case PlyType::u16: return 2;
    case PlyType::i32: case PlyType::u32: case PlyType::f32: return 4;
    case PlyType::f64: return 8;
  }
  return 1;
}
struct PlyProperty {
  std::string name;
  PlyType type = PlyType::f32;
  bool is_list = false;
  PlyType count_type = PlyType::u8;
};
struct PlyElement {
  std::string name;
  long long count = 0;
  std::vector<PlyProperty> props;
};
template <typename T>
T load_le(const char* p, bool swap) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  if (swap) {
    char* b = reinterpret_cast<char*>(&v);
    std::reverse(b, b + sizeof(T));
  }
  return v;
}
double read_binary(const char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::i8: return static_cast<double>(load_le<int8_t>(p, false));
    case PlyType::u8: return static_cast<double>(load_le<uint8_t>(p, false));
    case PlyType::i16: return static_cast<double>(load_le<int16_t>(p, swap));
    case PlyType::u16: return static_cast<double>(load_le<uint16_t>(p, swap));
    case PlyType::i32: return static_cast<double>(load_le<int32_t>(p, swap));
    case PlyType::u32: return static_cast<double>(load_le<uint32_t>(p, swap));
    case PlyType::f32: return static_cast<double>(load_le<float>(p, swap));
    case PlyType::f64: return load_le<double>(p, swap);
  }
  return 0;
}
}  // namespace

Mesh parse_ply(const std::string& data, const std::string& name, const ReadMeshOptions& options) {
  if (data.compare(0, 3, "ply") != 0) fail(name, "not a PLY file (missing 'ply' magic)");
  const size_t header_end = data.find("end_header");
  if (header_end == std::string::npos) fail(name, "PLY header has no 'end_header'");
  size_t body = data.find('\n', header_end);
  if (body == std::string::npos) fail(name, "PLY header is not terminated by a newline");
  ++body;
  std::istringstream hs(data.substr(0, header_end));
  std::string line, format;
  std::vector<PlyElement> elements;
  int hline = 0;
  while (std::getline(hs, line)) {
    ++hline;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::string kw;
    ls >> kw;
    if (kw == "format") {
      ls >> format;
    } else if (kw == "element") {
      PlyElement e;
      std::string count;
      ls >> e.name >> count;
      long long n = 0;
      if (!parse_long(count, n) || n < 0) fail(name, "PLY header line " + std::to_string(hline) + ": bad element count '" + count + "'");
      e.count = n;
      elements.push_back(e);
    } else if (kw == "property") {
      if (elements.empty()) fail(name, "PLY header line " + std::to_string(hline) + ": property before any element");
      PlyProperty p;
      std::string t;
      ls >> t;
      if (t == "list") {
        std::string ct, it;
        ls >> ct >> it >> p.name;
        p.is_list = true;
        if (!ply_type(ct, p.count_type) || !ply_type(it, p.type))
          fail(name, "PLY header line " + std::to_string(hline) + ": unknown list types '" + ct + " " + it + "'");
      } else {
        ls >> p.name;
        if (!ply_type(t, p.type)) fail(name, "PLY header line " + std::to_string(hline) + ": unknown property type '" + t + "'");
      }
      elements.back().props.push_back(p);
    }
  }
  const bool ascii = format == "ascii";
  const bool be = format == "binary_big_endian";
  if (!ascii && !be && format != "binary_little_endian") fail(name, "unknown PLY format '" + format + "'");
  const bool swap = be;  // this machine is little-endian (checked at build time below)
  static_assert(sizeof(float) == 4 && sizeof(double) == 8, "IEEE floats expected");

  Builder b{name, {}, {}, {}, {}, true};
  const PlyElement* vertex_el = nullptr;
  for (const auto& e : elements)
    if (e.name == "vertex") vertex_el = &e;
  if (!vertex_el) fail(name, "PLY header has no 'vertex' element");
  int ix = -1, iy = -1, iz = -1;
  for (size_t i = 0; i < vertex_el->props.size(); ++i) {
    if (vertex_el->props[i].name == "x") ix = static_cast<int>(i);
    if (vertex_el->props[i].name == "y") iy = static_cast<int>(i);
    if (vertex_el->props[i].name == "z") iz = static_cast<int>(i);
  }
  if (ix < 0 || iy < 0 || iz < 0) fail(name, "PLY vertex element lacks x, y or z");
  // Guard against a header that claims more data than could exist (avoids huge allocations).
  const size_t remaining = data.size() - body;
  for (const auto& e : elements) {
    size_t min_bytes = 0;
    for (const auto& p : e.props) min_bytes += p.is_list ? ply_size(p.count_type) : ply_size(p.type);
    if (ascii) min_bytes = std::max<size_t>(1, e.props.size());  // at least one char per value
    if (min_bytes > 0 && static_cast<unsigned long long>(e.count) > remaining / min_bytes + 1)
      fail(name, "PLY header claims " + std::to_string(e.count) + " " + e.name + " entries but the file holds at most " +
                     std::to_string(remaining / min_bytes) + " (truncated file or wrong count)");
  }
  b.v.reserve(static_cast<size_t>(vertex_el->count) * 3);
  std::vector<int> poly;
  if (ascii) {
    Cursor c{data.data() + body, data.data() + data.size()};
    for (const auto& e : elements) {
      for (long long r = 0; r < e.count; ++r) {
        double xyz[3] = {0, 0, 0};
        poly.clear();
        for (size_t pi = 0; pi < e.props.size(); ++pi) {
          const auto& p = e.props[pi];
          if (p.is_list) {
            const auto t = c.token_ws();
            long long n = 0;
            if (!parse_long(t, n) || n < 0 || n > 1000000)
              fail(name, "PLY " + e.name + " " + std::to_string(r) + ": bad list count '" + std::string(t) + "'");
            for (long long k = 0; k < n; ++k) {
              const auto ti = c.token_ws();
              long long vi = 0;
              if (!parse_long(ti, vi)) {
                if (ti.empty()) fail(name, "PLY data ends inside " + e.name + " " + std::to_string(r) + " (truncated file)");
                fail(name, "PLY " + e.name + " " + std::to_string(r) + ": bad index '" + std::string(ti) + "'");
              }
              if (e.name == "face" && (p.name == "vertex_indices" || p.name == "vertex_index")) {
                if (vi < 0 || vi >= vertex_el->count)
                  fail(name, "face " + std::to_string(r) + " uses vertex index " + std::to_string(vi) + ", out of range (" +
                                 std::to_string(vertex_el->count) + " vertices)");
                poly.push_back(static_cast<int>(vi));
              }
            }
          } else {
            const auto t = c.token_ws();
            double x = 0;
            if (!parse_double(t, x)) {
              if (t.empty()) fail(name, "PLY data ends inside " + e.name + " " + std::to_string(r) + " (truncated file)");
              fail(name, "PLY " + e.name + " " + std::to_string(r) + ": bad value '" + std::string(t) + "'");
            }
            if (&e == vertex_el) {
              if (static_cast<int>(pi) == ix) xyz[0] = x;
              if (static_cast<int>(pi) == iy) xyz[1] = x;
              if (static_cast<int>(pi) == iz) xyz[2] = x;
            }
          }
        }
        if (&e == vertex_el) b.add_vertex(xyz[0], xyz[1], xyz[2], "vertex " + std::to_string(r));
        if (e.name == "face") b.add_polygon(poly, nullptr, "face " + std::to_string(r));
      }
    }
  } else {
    const char* p = data.data() + body;
    const char* end = data.data() + data.size();
    for (const auto& e : elements) {
      // Fast path: a vertex element of fixed-size properties.
      for (long long r = 0; r < e.count; ++r) {
        double xyz[3] = {0, 0, 0};
        poly.clear();
        for (size_t pi = 0; pi < e.props.size(); ++pi) {
          const auto& pr = e.props[pi];
          if (pr.is_list) {
            const size_t cs = ply_size(pr.count_type);
            if (p + cs > end) fail(name, "binary PLY data ends inside " + e.name + " " + std::to_string(r) + " (truncated file)");
            const double nd = read_binary(p, pr.count_type, swap);
            p += cs;
            if (nd < 0 || nd > 1000000) fail(name, "PLY " + e.name + " " + std::to_string(r) + ": bad list count");
            const auto n = static_cast<long long>(nd);
            const size_t is = ply_size(pr.type);
            if (p + static_cast<size_t>(n) * is > end)
              fail(name, "binary PLY data ends inside " + e.name + " " + std::to_string(r) + " (truncated file)");
            const bool is_index = e.name == "face" && (pr.name == "vertex_indices" || pr.name == "vertex_index");
            for (long long k = 0; k < n; ++k) {
              const double vi = read_binary(p, pr.type, swap);
              p += is;
              if (is_index) {
                if (!(vi >= 0 && vi < static_cast<double>(vertex_el->count)))
                  fail(name, "face " + std::to_string(r) + " uses vertex index " + std::to_string(static_cast<long long>(vi)) +
                                 ", out of range (" + std::to_string(vertex_el->count) + " vertices)");
                poly.push_back(static_cast<int>(vi));
              }
            }
          } else {
            const size_t s = ply_size(pr.type);
            if (p + s > end) fail(name, "binary PLY data ends inside " + e.name + " " + std::to_string(r) + " (truncated file)");
            if (&e == vertex_el) {
              const double x = read_binary(p, pr.type, swap);
              if (static_cast<int>(pi) == ix) xyz[0] = x;
              if (static_cast<int>(pi) == iy) xyz[1] = x;
              if (static_cast<int>(pi) == iz) xyz[2] = x;
            }
            p += s;
          }
        }
        if (&e == vertex_el) b.add_vertex(xyz[0], xyz[1], xyz[2], "vertex " + std::to_string(r));
        if (e.name == "face") b.add_polygon(poly, nullptr, "face " + std::to_string(r));
      }
    }
  }
  return b.finish(options);
}

// ------------------------------------------------------------------------------------------ OFF
Mesh parse_off(const std::string& data, const std::string& name, const ReadMeshOptions& options) {
  Cursor c{data.data(), data.data() + data.size()};
  auto tok = [&]() {
    for (;;) {
      c.skip_ws();
      if (c.p < c.end && *c.p == '#') {
        c.next_line();
        continue;
      }
      return c.token_ws();
    }
  };
  const auto magic = tok();
  if (magic != "OFF") fail(name, "not an OFF file (missing 'OFF' header)");
  long long nv = 0, nf = 0, ne = 0;
  if (!parse_long(tok(), nv) || !parse_long(tok(), nf) || !parse_long(tok(), ne) || nv < 0 || nf < 0)
    fail(name, "OFF header: bad vertex/face/edge counts");
  if (static_cast<unsigned long long>(nv) > data.size() || static_cast<unsigned long long>(nf) > data.size())
    fail(name, "OFF header claims more vertices or faces than the file can hold (truncated or wrong count)");
  Builder b{name, {}, {}, {}, {}, true};
  for (long long i = 0; i < nv; ++i) {
    double x[3];
    for (double& xi : x) {
      const auto t = tok();
      if (t.empty()) fail(name, "OFF data ends inside vertex " + std::to_string(i) + " (truncated file)");
      if (!parse_double(t, xi)) fail(name, "OFF vertex " + std::to_string(i) + ": bad coordinate '" + std::string(t) + "'");
    }
    b.add_vertex(x[0], x[1], x[2], "vertex " + std::to_string(i));
    c.next_line();  // colours etc.
  }
  std::vector<int> poly;
  for (long long i = 0; i < nf; ++i) {
    long long n = 0;
    const auto t = tok();
    if (t.empty()) fail(name, "OFF data ends inside face " + std::to_string(i) + " (truncated file)");
    if (!parse_long(t, n) || n < 0 || n > 1000000) fail(name, "OFF face " + std::to_string(i) + ": bad vertex count");
    poly.clear();
    for (long long k = 0; k < n; ++k) {
      long long vi = 0;
      const auto ti = tok();
      if (!parse_long(ti, vi)) fail(name, "OFF face " + std::to_string(i) + ": bad index '" + std::string(ti) + "' (truncated file?)");
      if (vi < 0 || vi >= nv)
        fail(name, "face " + std::to_string(i) + " uses vertex index " + std::to_string(vi) + ", out of range (" + std::to_string(nv) +
                       " vertices)");
      poly.push_back(static_cast<int>(vi));
    }
    b.add_polygon(poly, nullptr, "face " + std::to_string(i));
    c.next_line();
  }
  return b.finish(options);
}

// ------------------------------------------------------------------------------------------ STL
Mesh parse_stl(const std::string& data, const std::string& name, const ReadMeshOptions& options) {
  Builder b{name, {}, {}, {}, {}, true};
  std::map<std::array<double, 3>, int> weld;
  auto vertex_id = [&](double x, double y, double z, const std::string& where) {
    const std::array<double, 3> k{x, y, z};
    const auto it = weld.find(k);
    if (it != weld.end()) return it->second;
    b.add_vertex(x, y, z, where);
    const int id = static_cast<int>(b.v.size() / 3) - 1;
    weld.emplace(k, id);
    return id;
  };
  const bool maybe_binary = data.size() >= 84;
  uint32_t ntri = 0;
  if (maybe_binary) std::memcpy(&ntri, data.data() + 80, 4);
  const bool binary = maybe_binary && 84 + static_cast<size_t>(ntri) * 50 == data.size();
  if (binary) {
    for (uint32_t t = 0; t < ntri; ++t) {
      const char* p = data.data() + 84 + static_cast<size_t>(t) * 50 + 12;
      std::vector<int> tri;
      for (int k = 0; k < 3; ++k) {
        float x[3];
        std::memcpy(x, p + 12 * k, 12);
        tri.push_back(vertex_id(x[0], x[1], x[2], "facet " + std::to_string(t)));
      }
      b.add_polygon(tri, nullptr, "facet " + std::to_string(t));
    }
    return b.finish(options);
  }
  if (data.compare(0, 5, "solid") != 0) {
    if (maybe_binary)
      fail(name, "binary STL claims " + std::to_string(ntri) + " triangles (" + std::to_string(84 + static_cast<size_t>(ntri) * 50) +
                     " bytes) but the file has " + std::to_string(data.size()) + " bytes (truncated file)");
    fail(name, "not an STL file (neither 'solid' nor a binary header)");
  }
  Cursor c{data.data(), data.data() + data.size()};
  std::vector<int> tri;
  int facet = 0;
  for (;;) {
    const auto t = c.token_ws();
    if (t.empty()) break;
    if (t == "vertex") {
      double x[3];
      for (double& xi : x) {
        const auto s = c.token_ws();
        if (!parse_double(s, xi)) fail(name, at_line(c.line) + ": bad vertex coordinate '" + std::string(s) + "'");
      }
      tri.push_back(vertex_id(x[0], x[1], x[2], at_line(c.line)));
    } else if (t == "endfacet") {
      b.add_polygon(tri, nullptr, "facet " + std::to_string(facet++));
      tri.clear();
    }
  }
  if (!tri.empty()) fail(name, "ASCII STL ends inside a facet (truncated file)");
  return b.finish(options);
}

Mesh read_obj(const std::string& path, const ReadMeshOptions& o) { return parse_obj(read_file(path), path, o); }
Mesh read_ply(const std::string& path, const ReadMeshOptions& o) { return parse_ply(read_file(path), path, o); }
Mesh read_off(const std::string& path, const ReadMeshOptions& o) { return parse_off(read_file(path), path, o); }
Mesh read_stl(const std::string& path, const ReadMeshOptions& o) { return parse_stl(read_file(path), path, o); }

Mesh read_mesh(const std::string& path, const ReadMeshOptions& o) {
  const std::string e = lower_ext(path);
  if (e == "obj") return read_obj(path, o);
  if (e == "ply") return read_ply(path, o);
  if (e == "off") return read_off(path, o);
  if (e == "stl") return read_stl(path, o);
  throw IoError(path + ": unknown mesh format '." + e + "' (expected .obj, .ply, .off or .stl)");
}

// ------------------------------------------------------------------------------------------ writers
std::string format_double(double x) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, x);
  return std::string(buf, r.ptr);
}

void write_obj(const std::string& path, const Mesh& m, const WriteMeshOptions& opt) {
  write_file_atomic(path, [&](std::ostream& o) {
    std::string s;
    s.reserve(static_cast<size_t>(m.V.rows()) * 90 + static_cast<size_t>(m.F.rows()) * 40);
    if (!opt.comment.empty()) s += "# " + opt.comment + "\n";
    char buf[32];
    auto num = [&](double x) {
      const auto r = std::to_chars(buf, buf + sizeof buf, x);
      s.append(buf, r.ptr);
    };
    for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
      s += "v ";
      num(m.V(i, 0)); s += ' '; num(m.V(i, 1)); s += ' '; num(m.V(i, 2)); s += '\n';
    }
    const bool normals = opt.normals && m.has_normals();
    const bool uvs = opt.uvs && m.has_uvs();
    if (uvs)
      for (Eigen::Index i = 0; i < m.UV.rows(); ++i) {
        s += "vt "; num(m.UV(i, 0)); s += ' '; num(m.UV(i, 1)); s += '\n';
      }
    if (normals)
      for (Eigen::Index i = 0; i < m.N.rows(); ++i) {
        s += "vn "; num(m.N(i, 0)); s += ' '; num(m.N(i, 1)); s += ' '; num(m.N(i, 2)); s += '\n';
      }
    for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
      s += 'f';
      for (int k = 0; k < 3; ++k) {
        s += ' ';
        s += std::to_string(m.F(f, k) + 1);
        if (uvs || normals) {
          s += '/';
          if (uvs) s += std::to_string(m.FUV(f, k) + 1);
          if (normals) { s += '/'; s += std::to_string(m.F(f, k) + 1); }
        }
      }
      s += '\n';
    }
    o.write(s.data(), static_cast<std::streamsize>(s.size()));
  });
}

void write_ply(const std::string& path, const Mesh& m, const WriteMeshOptions& opt) {
  write_file_atomic(path, [&](std::ostream& o) {
    const bool normals = opt.normals && m.has_normals();
    std::ostringstream h;
    h << "ply\nformat binary_little_endian 1.0\n";
    if (!opt.comment.empty()) h << "comment " << opt.comment << "\n";
    h << "element vertex " << m.V.rows() << "\nproperty double x\nproperty double y\nproperty double z\n";
    if (normals) h << "property float nx\nproperty float ny\nproperty float nz\n";
    h << "element face " << m.F.rows() << "\nproperty list uchar int vertex_indices\nend_header\n";
    const std::string hs = h.str();
    std::string s = hs;
    const size_t vsize = 24 + (normals ? 12 : 0);
    s.reserve(hs.size() + static_cast<size_t>(m.V.rows()) * vsize + static_cast<size_t>(m.F.rows()) * 13);
    for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
      for (int k = 0; k < 3; ++k) {
        const double x = m.V(i, k);
        s.append(reinterpret_cast<const char*>(&x), 8);
      }
      if (normals)
        for (int k = 0; k < 3; ++k) {
          const float x = static_cast<float>(m.N(i, k));
          s.append(reinterpret_cast<const char*>(&x), 4);
        }
    }
    for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
      s.push_back(3);
      for (int k = 0; k < 3; ++k) {
        const int32_t x = m.F(f, k);
        s.append(reinterpret_cast<const char*>(&x), 4);
      }
    }
    o.write(s.data(), static_cast<std::streamsize>(s.size()));
  });
}

void write_mesh(const std::string& path, const Mesh& mesh, const WriteMeshOptions& options) {
  const std::string e = lower_ext(path);
  if (e == "obj") return write_obj(path, mesh, options);
  if (e == "ply") return write_ply(path, mesh, options);
  throw IoError(path + ": cannot write format '." + e + "' (expected .obj or .ply)");
}

}  // namespace superpose::io
