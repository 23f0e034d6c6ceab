#include "superpose/io/mesh_io.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"

#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <sstream>
#include <string_view>
#include <system_error>
#include <unordered_map>
#include <vector>

namespace fs = std::filesystem;

namespace superpose::io {
namespace {

std::string lower_ext(const std::string& path) {
  std::string e = fs::path(path).extension().string();
  if (!e.empty()) e.erase(0, 1);
  for (auto& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

[[noreturn]] void fail(const std::string& name, const std::string& what) { throw IoError(name + ": " + what); }

// Reads a whole file in one go (the readers parse from memory).
std::string read_bytes(const std::string& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) fail(path, "is a folder, expected a mesh file");
  std::unique_ptr<FILE, int (*)(FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!f) fail(path, "cannot open (" + std::error_code(errno, std::generic_category()).message() + ")");
  std::string s;
  if (std::fseek(f.get(), 0, SEEK_END) == 0) {
    const long size = std::ftell(f.get());
    if (size > 0 && std::fseek(f.get(), 0, SEEK_SET) == 0) {
      s.resize(static_cast<size_t>(size));
      const size_t got = std::fread(&s[0], 1, s.size(), f.get());
      if (got != s.size()) {
        if (std::ferror(f.get())) fail(path, "read failed (" + std::error_code(errno, std::generic_category()).message() + ")");
        s.resize(got);
      }
      return s;
    }
    std::rewind(f.get());
  }
  char buf[65536];  // not seekable (a pipe): read in chunks
  for (size_t got; (got = std::fread(buf, 1, sizeof buf, f.get())) > 0;) s.append(buf, got);
  if (std::ferror(f.get())) fail(path, "read failed (" + std::error_code(errno, std::generic_category()).message() + ")");
  return s;
}

// Where in the file something is; the text is only built when there is something to report.
struct Where {
  const char* kind;  // "line", "vertex", "face", "facet"
  long long n;
  std::string str() const { return std::string(kind) + " " + std::to_string(n); }
};

std::string triple(double x, double y, double z) {
  return "(" + format_double(x) + ", " + format_double(y) + ", " + format_double(z) + ")";
}

// Builds the Mesh from collected vertices and polygons, validating as it goes.
struct Builder {
  explicit Builder(std::string n) : name(std::move(n)) {}
  std::string name;
  std::vector<double> v;                   // xyz
  std::vector<int> f;                      // triangle indices
  std::vector<double> uv;                  // uv pairs
  std::vector<int> fuv;                    // per-corner uv indices (parallel to f) or empty
  bool uv_consistent = true;
  size_t dropped = 0;                      // degenerate or repeated triangles removed by finish()

  void add_vertex(double x, double y, double z, const Where& where) {
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z))
      fail(name, (std::strcmp(where.kind, "vertex") == 0 ? where.str() : where.str() + ": vertex " + std::to_string(v.size() / 3)) +
                     " has a non-finite coordinate (NaN or Inf) " + triple(x, y, z));
    v.push_back(x);
    v.push_back(y);
    v.push_back(z);
  }
  // Fans a polygon of vertex indices (already 0-based and range-checked) into triangles.
  void add_polygon(const int* idx, size_t n, const int* uvidx, const Where& where) {
    if (n < 3) fail(name, where.str() + ": a face with " + std::to_string(n) + " vertices (at least 3 expected)");
    for (size_t k = 2; k < n; ++k) {
      f.push_back(idx[0]);
      f.push_back(idx[k - 1]);
      f.push_back(idx[k]);
      if (uvidx) {
        fuv.push_back(uvidx[0]);
        fuv.push_back(uvidx[k - 1]);
        fuv.push_back(uvidx[k]);
      } else {
        uv_consistent = false;
      }
    }
  }
  void add_polygon(const std::vector<int>& idx, const std::vector<int>* uvidx, const Where& where) {
    add_polygon(idx.data(), idx.size(), uvidx ? uvidx->data() : nullptr, where);
  }
  // Removes triangles with a repeated vertex index (no surface: they read as a border edge) and repeats of an
  // earlier triangle on the same three vertices (in any order), keeping the first; both skew what is a border
  // and how the surface is sampled. Says what it removed through opt.warnings.
  void drop_degenerate_faces(bool with_uv, size_t nv, const ReadMeshOptions& opt) {
    const size_t nf = f.size() / 3;
    std::vector<char> drop(nf, 0);
    std::vector<std::array<int, 3>> key(nf);
    size_t repeated = 0, duplicate = 0;
    // Bucket the triangles by their smallest vertex (a counting sort, linear), then compare within a bucket.
    std::vector<int> start(nv + 1, 0);
    for (size_t i = 0; i < nf; ++i) {
      std::array<int, 3> k = {f[3 * i], f[3 * i + 1], f[3 * i + 2]};
      if (k[0] == k[1] || k[1] == k[2] || k[0] == k[2]) {
        drop[i] = 1;
        ++repeated;
        continue;
      }
      std::sort(k.begin(), k.end());
      key[i] = k;
      ++start[static_cast<size_t>(k[0]) + 1];
    }
    for (size_t j = 0; j < nv; ++j) start[j + 1] += start[j];
    std::vector<int> fill(start.begin(), start.end() - 1);
    std::vector<int> order(static_cast<size_t>(start[nv]));
    for (size_t i = 0; i < nf; ++i)
      if (!drop[i]) order[static_cast<size_t>(fill[static_cast<size_t>(key[i][0])]++)] = static_cast<int>(i);
    auto by_key = [&](int a, int b) {
      const auto& ka = key[static_cast<size_t>(a)];
      const auto& kb = key[static_cast<size_t>(b)];
      return ka != kb ? ka < kb : a < b;
    };
    for (size_t j = 0; j < nv; ++j) {
      const auto b = order.begin() + start[j], e = order.begin() + start[j + 1];
      if (e - b < 2) continue;
      std::sort(b, e, by_key);  // equal keys together, the first copy in the file first: it stays
      for (auto it = b + 1; it != e; ++it)
        if (key[static_cast<size_t>(*it)] == key[static_cast<size_t>(*(it - 1))]) {
          drop[static_cast<size_t>(*it)] = 1;
          ++duplicate;
        }
    }
    if (repeated + duplicate == 0) return;
    dropped = repeated + duplicate;
    size_t out = 0;
    for (size_t i = 0; i < nf; ++i) {
      if (drop[i]) continue;
      for (int c = 0; c < 3; ++c) {
        f[3 * out + static_cast<size_t>(c)] = f[3 * i + static_cast<size_t>(c)];
        if (with_uv) fuv[3 * out + static_cast<size_t>(c)] = fuv[3 * i + static_cast<size_t>(c)];
      }
      ++out;
    }
    f.resize(3 * out);
    if (with_uv) fuv.resize(3 * out);
    if (opt.warnings) {
      std::string w = name + ": dropped";
      if (repeated) w += " " + std::to_string(repeated) + (repeated == 1 ? " face" : " faces") + " with a repeated vertex";
      if (repeated && duplicate) w += " and";
      if (duplicate)
        w += " " + std::to_string(duplicate) + (duplicate == 1 ? " face that repeats" : " faces that repeat") + " an earlier face";
      w += " (of " + std::to_string(nf) + " triangles)";
      opt.warnings->push_back(w);
    }
  }
  Mesh finish(const ReadMeshOptions& opt) {
    const int nv = static_cast<int>(v.size() / 3);
    Mesh m;
    m.V = Eigen::Map<const RowMatrix3d>(v.data(), nv, 3);
    std::vector<double>().swap(v);
    for (size_t i = 0; i < f.size(); ++i)
      if (f[i] < 0 || f[i] >= nv)
        fail(name, "face " + std::to_string(i / 3) + " uses vertex index " + std::to_string(f[i]) + ", out of range (the file has " +
                       std::to_string(nv) + " vertices)");
    const bool with_uv = !uv.empty() && uv_consistent && fuv.size() == f.size();
    if (opt.drop_degenerate_faces) drop_degenerate_faces(with_uv, static_cast<size_t>(nv), opt);
    const int nf = static_cast<int>(f.size() / 3);
    m.F = Eigen::Map<const RowMatrix3i>(f.data(), nf, 3);
    if (with_uv && nf > 0) {
      const int nt = static_cast<int>(uv.size() / 2);
      for (size_t i = 0; i < fuv.size(); ++i)
        if (fuv[i] < 0 || fuv[i] >= nt) fail(name, "face " + std::to_string(i / 3) + " uses a texture index out of range");
      m.UV = Eigen::Map<const RowMatrix2d>(uv.data(), nt, 2);
      m.FUV = Eigen::Map<const RowMatrix3i>(fuv.data(), nf, 3);
    }
    if (nv == 0 && !opt.allow_empty) fail(name, "no vertices (empty mesh)");
    if (nf == 0 && !opt.allow_empty)
      fail(name, dropped ? "no faces left once the " + std::to_string(dropped) + " with a repeated vertex or repeating another were dropped"
                         : std::string("no faces (expected a triangle mesh, not a point cloud)"));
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
    const void* nl = std::memchr(p, '\n', static_cast<size_t>(end - p));
    if (nl) {
      p = static_cast<const char*>(nl) + 1;
      ++line;
    } else {
      p = end;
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
    // Overflow reads as Inf (reported as non-finite), underflow as zero or a denormal.
    const std::string t(b, s.data() + s.size());
    out = std::strtod(t.c_str(), nullptr);
    return r.ptr == s.data() + s.size();
  }
  if (r.ec != std::errc() || r.ptr != s.data() + s.size()) {
    // from_chars does not read "nan"/"inf" in every spelling; accept them so they are reported as non-finite.
    std::string t(s);
    for (auto& c : t) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (t == "nan" || t == "-nan" || t == "+nan" || t == "nan(ind)" || t == "-nan(ind)") {
      out = std::nan("");
      return true;
    }
    if (t == "inf" || t == "+inf" || t == "infinity" || t == "1.#inf") {
      out = std::numeric_limits<double>::infinity();
      return true;
    }
    if (t == "-inf" || t == "-infinity" || t == "-1.#inf") {
      out = -std::numeric_limits<double>::infinity();
      return true;
    }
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

std::string show(std::string_view t) {
  std::string s(t.substr(0, 40));
  for (auto& c : s)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
  return "'" + s + (t.size() > 40 ? "...'" : "'");
}

bool looks_binary(const std::string& data) {
  return std::memchr(data.data(), '\0', std::min<size_t>(data.size(), 4096)) != nullptr;
}

}  // namespace

// ------------------------------------------------------------------------------------------ OBJ
Mesh parse_obj(const std::string& data, const std::string& name, const ReadMeshOptions& options) {
  if (data.empty() && !options.allow_empty) fail(name, "empty file (0 bytes)");
  if (looks_binary(data)) fail(name, "binary data in what should be a text OBJ file (wrong extension, or a corrupt file)");
  Builder b(name);
  Cursor c{data.data(), data.data() + data.size()};
  std::vector<int> idx, tidx;
  long long other_lines = 0;  // lines that are not OBJ statements
  while (!c.at_end()) {
    const int line = c.line;
    const std::string_view kw = c.token();
    if (kw == "v") {
      double x[3];
      for (int k = 0; k < 3; ++k) {
        const auto t = c.token();
        if (t.empty())
          fail(name, "line " + std::to_string(line) + ": a vertex with " + std::to_string(k) + " coordinates (x y z expected)");
        if (!parse_double(t, x[k])) fail(name, "line " + std::to_string(line) + ": bad vertex coordinate " + show(t));
      }
      b.add_vertex(x[0], x[1], x[2], Where{"line", line});
    } else if (kw == "vt") {
      double x[2] = {0, 0};
      for (int k = 0; k < 2; ++k) {
        const auto t = c.token();
        if (t.empty() && k == 1) break;  // "vt u": v defaults to 0
        if (!parse_double(t, x[k])) fail(name, "line " + std::to_string(line) + ": bad texture coordinate " + show(t));
      }
      b.uv.push_back(x[0]);
      b.uv.push_back(x[1]);
    } else if (kw == "f") {
      idx.clear();
      tidx.clear();
      bool all_uv = true;
      for (;;) {
        const auto t = c.token();
        if (t.empty() || t[0] == '#') break;
        const size_t s1 = t.find('/');
        long long vi = 0;
        if (!parse_long(t.substr(0, s1), vi) || vi == 0)
          fail(name, "line " + std::to_string(line) + ": bad face index " + show(t) + " (1-based or negative expected)");
        const long long nv = static_cast<long long>(b.v.size() / 3);
        const long long v0 = vi < 0 ? nv + vi : vi - 1;
        if (v0 < 0 || v0 >= nv)
          fail(name, "line " + std::to_string(line) + ": face index " + std::to_string(vi) + " out of range (" +
                         std::to_string(nv) + " vertices defined so far)");
        idx.push_back(static_cast<int>(v0));
        if (s1 == std::string_view::npos) {
          all_uv = false;
          continue;
        }
        const auto rest = t.substr(s1 + 1);
        const size_t s2 = rest.find('/');
        const auto ts = rest.substr(0, s2);
        if (ts.empty()) {
          all_uv = false;
        } else {
          long long ti = 0;
          if (!parse_long(ts, ti) || ti == 0) fail(name, "line " + std::to_string(line) + ": bad texture index in " + show(t));
          const long long nt = static_cast<long long>(b.uv.size() / 2);
          const long long t0 = ti < 0 ? nt + ti : ti - 1;
          if (t0 < 0 || t0 >= nt)
            fail(name, "line " + std::to_string(line) + ": texture index " + std::to_string(ti) + " out of range in " + show(t) +
                           " (" + std::to_string(nt) + " texture coordinates defined so far)");
          tidx.push_back(static_cast<int>(t0));
        }
        if (s2 != std::string_view::npos) {  // the normal index: checked for syntax only (normals are recomputed)
          long long ni = 0;
          const auto ns = rest.substr(s2 + 1);
          if (!ns.empty() && (!parse_long(ns, ni) || ni == 0))
            fail(name, "line " + std::to_string(line) + ": bad normal index in " + show(t));
        }
      }
      b.add_polygon(idx, all_uv && tidx.size() == idx.size() ? &tidx : nullptr, Where{"line", line});
    } else if (!kw.empty() && kw[0] != '#') {
      static const char* const known[] = {"vn", "vp", "g", "o", "s", "l", "p", "usemtl", "mtllib", "cstype", "deg", "bmat",
                                          "step", "curv", "curv2", "surf", "parm", "trim", "hole", "scrv", "sp", "end",
                                          "con", "mg", "bevel", "c_interp", "d_interp", "lod", "shadow_obj", "trace_obj",
                                          "ctech", "stech", "maplib", "usemap", "call", "csh"};
      bool k = false;
      for (const char* s : known)
        if (kw == s) {
          k = true;
          break;
        }
      if (!k) ++other_lines;
    }
    c.next_line();
  }
  if (b.v.empty() && other_lines > 0)
    fail(name, "no vertex ('v') lines, and " + std::to_string(other_lines) +
                   " lines are not OBJ statements (not an OBJ file, or a corrupt one)");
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
  int index_list = -1;  // for "face": the vertex_indices property
};
template <typename T>
T load(const char* p, bool swap) {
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
    case PlyType::i8: return static_cast<double>(load<int8_t>(p, false));
    case PlyType::u8: return static_cast<double>(load<uint8_t>(p, false));
    case PlyType::i16: return static_cast<double>(load<int16_t>(p, swap));
    case PlyType::u16: return static_cast<double>(load<uint16_t>(p, swap));
    case PlyType::i32: return static_cast<double>(load<int32_t>(p, swap));
    case PlyType::u32: return static_cast<double>(load<uint32_t>(p, swap));
    case PlyType::f32: return static_cast<double>(load<float>(p, swap));
    case PlyType::f64: return load<double>(p, swap);
  }
  return 0;
}
bool is_integer_type(PlyType t) { return t != PlyType::f32 && t != PlyType::f64; }

struct PlyHeader {
  std::string format;
  std::vector<PlyElement> elements;
  size_t body = 0;
};

PlyHeader parse_ply_header(const std::string& data, const std::string& name) {
  if (data.empty()) fail(name, "empty file (0 bytes)");
  if (data.compare(0, 3, "ply") != 0 || (data.size() > 3 && data[3] != '\n' && data[3] != '\r'))
    fail(name, "not a PLY file (it does not start with the 'ply' magic line)");
  PlyHeader h;
  size_t pos = data.find('\n');
  int hline = 1;
  bool ended = false;
  while (pos != std::string::npos && pos + 1 < data.size()) {
    const size_t b = pos + 1;
    const size_t e = data.find('\n', b);
    std::string line = data.substr(b, (e == std::string::npos ? data.size() : e) - b);
    ++hline;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    pos = e;
    const std::string where = "PLY header line " + std::to_string(hline) + ": ";
    std::istringstream ls(line);
    std::string kw;
    ls >> kw;
    if (kw == "end_header") {
      if (e == std::string::npos) fail(name, where + "'end_header' is not followed by a newline (truncated file)");
      h.body = e + 1;
      ended = true;
      break;
    }
    if (kw.empty() || kw == "comment" || kw == "obj_info") continue;
    if (kw == "format") {
      std::string version;
      ls >> h.format >> version;
      if (h.format != "ascii" && h.format != "binary_little_endian" && h.format != "binary_big_endian")
        fail(name, where + "unknown PLY format " + show(h.format) + " (ascii, binary_little_endian or binary_big_endian expected)");
    } else if (kw == "element") {
      PlyElement el;
      std::string count;
      ls >> el.name >> count;
      long long n = 0;
      if (el.name.empty() || !parse_long(count, n) || n < 0)
        fail(name, where + "bad element line " + show(line) + " (element NAME COUNT expected)");
      if (n > INT_MAX / 3) fail(name, where + "element " + el.name + " count " + count + " is too large");
      el.count = n;
      h.elements.push_back(el);
    } else if (kw == "property") {
      if (h.elements.empty()) fail(name, where + "property before any element");
      PlyProperty p;
      std::string t;
      ls >> t;
      if (t == "list") {
        std::string ct, it;
        ls >> ct >> it >> p.name;
        p.is_list = true;
        if (!ply_type(ct, p.count_type) || !ply_type(it, p.type))
          fail(name, where + "unknown list types " + show(ct + " " + it));
        if (!is_integer_type(p.count_type)) fail(name, where + "a list count of floating-point type " + show(ct));
      } else {
        ls >> p.name;
        if (!ply_type(t, p.type)) fail(name, where + "unknown property type " + show(t));
      }
      if (p.name.empty()) fail(name, where + "property without a name");
      h.elements.back().props.push_back(p);
    } else {
      fail(name, where + "unknown header keyword " + show(kw));
    }
  }
  if (!ended) fail(name, "PLY header has no 'end_header' line (truncated file, or not a PLY file)");
  if (h.format.empty()) fail(name, "PLY header has no 'format' line");
  return h;
}
}  // namespace

Mesh parse_ply(const std::string& data, const std::string& name, const ReadMeshOptions& options) {
  PlyHeader h = parse_ply_header(data, name);
  const bool ascii = h.format == "ascii";
  const bool swap = h.format == "binary_big_endian";  // this machine is little-endian
  static_assert(sizeof(float) == 4 && sizeof(double) == 8, "IEEE floats expected");

  PlyElement* vertex_el = nullptr;
  PlyElement* face_el = nullptr;
  for (auto& e : h.elements) {
    if (e.name == "vertex") {
      if (vertex_el) fail(name, "PLY header has two 'vertex' elements");
      vertex_el = &e;
    }
    if (e.name == "face") {
      if (face_el) fail(name, "PLY header has two 'face' elements");
      face_el = &e;
    }
  }
  if (!vertex_el) fail(name, "PLY header has no 'vertex' element");
  int ix = -1, iy = -1, iz = -1;
  for (size_t i = 0; i < vertex_el->props.size(); ++i) {
    const auto& p = vertex_el->props[i];
    int* slot = p.name == "x" ? &ix : p.name == "y" ? &iy : p.name == "z" ? &iz : nullptr;
    if (!slot) continue;
    if (p.is_list) fail(name, "PLY vertex property " + p.name + " is a list (a number expected)");
    *slot = static_cast<int>(i);
  }
  if (ix < 0 || iy < 0 || iz < 0) fail(name, "PLY vertex element lacks an x, y or z property");
  if (face_el) {
    for (size_t i = 0; i < face_el->props.size(); ++i)
      if (face_el->props[i].is_list && (face_el->props[i].name == "vertex_indices" || face_el->props[i].name == "vertex_index"))
        face_el->index_list = static_cast<int>(i);
    if (face_el->index_list < 0) fail(name, "PLY face element has no 'vertex_indices' list property");
    if (!is_integer_type(face_el->props[static_cast<size_t>(face_el->index_list)].type))
      fail(name, "PLY face vertex_indices are of floating-point type (integers expected)");
  }
  const long long nverts = vertex_el->count;
  const std::string counts = "the header declares " + std::to_string(nverts) + " vertices" +
                             (face_el ? " and " + std::to_string(face_el->count) + " faces" : std::string());

  // A header that claims more than the data can hold: say so before allocating anything.
  const size_t remaining = data.size() - h.body;
  {
    unsigned long long need = 0;
    for (const auto& e : h.elements) {
      unsigned long long row = 0;
      for (const auto& p : e.props) {
        // A value and a separator in ascii, the count alone for a list: a loose bound, so that a short file
        // is reported where it ends, and only an absurd count here.
        if (ascii) row += 2;
        else row += p.is_list ? ply_size(p.count_type) : ply_size(p.type);
      }
      need += row * static_cast<unsigned long long>(e.count);
    }
    if (ascii && need > 0) need -= 1;  // the last value needs no separator
    if (need > remaining)
      fail(name, counts + ", which need at least " + std::to_string(need) + " bytes of data, but only " +
                     std::to_string(remaining) + " bytes follow the header (truncated file, or counts too large)");
  }
  Builder b(name);
  b.v.reserve(static_cast<size_t>(nverts) * 3);
  if (face_el) b.f.reserve(static_cast<size_t>(face_el->count) * 3);
  std::vector<int> poly;

  if (ascii) {
    Cursor c{data.data() + h.body, data.data() + data.size()};
    for (const auto& e : h.elements) {
      const bool is_v = &e == vertex_el, is_f = &e == face_el;
      if (e.props.empty()) continue;  // nothing to read, whatever its count
      for (long long r = 0; r < e.count; ++r) {
        double xyz[3] = {0, 0, 0};
        poly.clear();
        for (size_t pi = 0; pi < e.props.size(); ++pi) {
          const auto& p = e.props[pi];
          const auto t = c.token_ws();
          if (t.empty())
            fail(name, "PLY data ends inside " + e.name + " " + std::to_string(r) + " (truncated file, or " + counts + ")");
          if (p.is_list) {
            long long n = 0;
            if (!parse_long(t, n) || n < 0 || n > 1000000)
              fail(name, "PLY " + e.name + " " + std::to_string(r) + ": bad list count " + show(t));
            const bool idx = is_f && static_cast<int>(pi) == e.index_list;
            for (long long k = 0; k < n; ++k) {
              const auto ti = c.token_ws();
              if (ti.empty())
                fail(name, "PLY data ends inside " + e.name + " " + std::to_string(r) + " (truncated file, or " + counts + ")");
              long long vi = 0;
              double dv = 0;
              if (idx ? !parse_long(ti, vi) : !parse_double(ti, dv))
                fail(name, "PLY " + e.name + " " + std::to_string(r) + ": bad list value " + show(ti));
              if (idx) {
                if (vi < 0 || vi >= nverts)
                  fail(name, "face " + std::to_string(r) + " uses vertex index " + std::to_string(vi) + ", out of range (" +
                                 std::to_string(nverts) + " vertices)");
                poly.push_back(static_cast<int>(vi));
              }
            }
          } else {
            double x = 0;
            if (!parse_double(t, x)) fail(name, "PLY " + e.name + " " + std::to_string(r) + ": bad value " + show(t));
            if (is_v) {
              if (static_cast<int>(pi) == ix) xyz[0] = x;
              if (static_cast<int>(pi) == iy) xyz[1] = x;
              if (static_cast<int>(pi) == iz) xyz[2] = x;
            }
          }
        }
        if (is_v) b.add_vertex(xyz[0], xyz[1], xyz[2], Where{"vertex", r});
        if (is_f) b.add_polygon(poly, nullptr, Where{"face", r});
      }
    }
    c.skip_ws();
    if (!c.at_end()) {
      const long long line = 1 + std::count(data.data(), c.p, '\n');
      fail(name, "PLY data continues after the last element, at line " + std::to_string(line) + " (" + counts +
                     ", and the file holds more)");
    }
    return b.finish(options);
  }

  const char* p = data.data() + h.body;
  const char* const end = data.data() + data.size();
  auto truncated = [&](const PlyElement& e, long long r) {
    fail(name, "binary PLY data ends inside " + e.name + " " + std::to_string(r) + " (truncated file, or " + counts + ")");
  };
  for (const auto& e : h.elements) {
    const bool is_v = &e == vertex_el, is_f = &e == face_el;
    if (e.props.empty()) continue;  // nothing to read, whatever its count
    bool fixed = true;
    size_t stride = 0;
    for (const auto& pr : e.props) {
      fixed = fixed && !pr.is_list;
      stride += ply_size(pr.type);
    }
    if (is_v && fixed) {
      // Fast path: fixed-size vertex rows, xyz read at known offsets.
      const size_t have = static_cast<size_t>(end - p) / std::max<size_t>(stride, 1);
      if (have < static_cast<size_t>(e.count)) truncated(e, static_cast<long long>(have));
      size_t off[3] = {0, 0, 0};
      const int which[3] = {ix, iy, iz};
      for (int k = 0; k < 3; ++k)
        for (int i = 0; i < which[k]; ++i) off[k] += ply_size(e.props[static_cast<size_t>(i)].type);
      const PlyType tx = e.props[static_cast<size_t>(ix)].type, ty = e.props[static_cast<size_t>(iy)].type,
                    tz = e.props[static_cast<size_t>(iz)].type;
      const bool all_f32 = !swap && tx == PlyType::f32 && ty == PlyType::f32 && tz == PlyType::f32;
      b.v.resize(static_cast<size_t>(e.count) * 3);
      double* out = b.v.data();
      for (long long r = 0; r < e.count; ++r, p += stride, out += 3) {
        if (all_f32) {
          float x, y, z;
          std::memcpy(&x, p + off[0], 4);
          std::memcpy(&y, p + off[1], 4);
          std::memcpy(&z, p + off[2], 4);
          out[0] = x;
          out[1] = y;
          out[2] = z;
        } else {
          out[0] = read_binary(p + off[0], tx, swap);
          out[1] = read_binary(p + off[1], ty, swap);
          out[2] = read_binary(p + off[2], tz, swap);
        }
        if (!std::isfinite(out[0]) || !std::isfinite(out[1]) || !std::isfinite(out[2])) {
          b.v.resize(static_cast<size_t>(r) * 3);
          b.add_vertex(out[0], out[1], out[2], Where{"vertex", r});
        }
      }
      continue;
    }
    if (is_f && e.props.size() == 1) {
      // Fast path: faces that hold only their index list.
      const auto& pr = e.props[0];
      const size_t cs = ply_size(pr.count_type), is = ply_size(pr.type);
      const bool int_idx = !swap && (pr.type == PlyType::i32 || pr.type == PlyType::u32);
      int tri[64];
      for (long long r = 0; r < e.count; ++r) {
        if (static_cast<size_t>(end - p) < cs) truncated(e, r);
        const double nd = pr.count_type == PlyType::u8 ? static_cast<double>(static_cast<uint8_t>(*p)) : read_binary(p, pr.count_type, swap);
        p += cs;
        if (nd < 0 || nd > 1000000)
          fail(name, "PLY face " + std::to_string(r) + ": bad list count " + std::to_string(static_cast<long long>(nd)) +
                         " (corrupt data, or " + counts + ")");
        const size_t n = static_cast<size_t>(nd);
        if (static_cast<size_t>(end - p) / is < n) truncated(e, r);
        if (n > 64) poly.resize(n);
        int* dst = n <= 64 ? tri : poly.data();
        for (size_t k = 0; k < n; ++k, p += is) {
          long long vi;
          if (int_idx) {
            if (pr.type == PlyType::i32) {
              int32_t x;
              std::memcpy(&x, p, 4);
              vi = x;
            } else {
              uint32_t x;
              std::memcpy(&x, p, 4);
              vi = x;
            }
          } else {
            vi = static_cast<long long>(read_binary(p, pr.type, swap));
          }
          if (vi < 0 || vi >= nverts)
            fail(name, "face " + std::to_string(r) + " uses vertex index " + std::to_string(vi) + ", out of range (" +
                           std::to_string(nverts) + " vertices)");
          dst[k] = static_cast<int>(vi);
        }
        if (n == 3) {
          b.f.insert(b.f.end(), dst, dst + 3);
          b.uv_consistent = false;
        } else if (n < 3) {
          fail(name, "face " + std::to_string(r) + " has " + std::to_string(n) + " vertices (at least 3 expected; corrupt data, or " +
                         counts + ")");
        } else {
          b.add_polygon(dst, n, nullptr, Where{"face", r});
        }
      }
      continue;
    }
    // General rows: any mix of numbers and lists.
    for (long long r = 0; r < e.count; ++r) {
      double xyz[3] = {0, 0, 0};
      poly.clear();
      for (size_t pi = 0; pi < e.props.size(); ++pi) {
        const auto& pr = e.props[pi];
        if (pr.is_list) {
          const size_t cs = ply_size(pr.count_type);
          if (static_cast<size_t>(end - p) < cs) truncated(e, r);
          const double nd = read_binary(p, pr.count_type, swap);
          p += cs;
          if (nd < 0 || nd > 1000000)
            fail(name, "PLY " + e.name + " " + std::to_string(r) + ": bad list count " +
                           std::to_string(static_cast<long long>(nd)) + " (corrupt data, or " + counts + ")");
          const auto n = static_cast<size_t>(nd);
          const size_t is = ply_size(pr.type);
          if (static_cast<size_t>(end - p) / is < n) truncated(e, r);
          const bool idx = is_f && static_cast<int>(pi) == e.index_list;
          for (size_t k = 0; k < n; ++k, p += is) {
            if (!idx) continue;
            const auto vi = static_cast<long long>(read_binary(p, pr.type, swap));
            if (vi < 0 || vi >= nverts)
              fail(name, "face " + std::to_string(r) + " uses vertex index " + std::to_string(vi) + ", out of range (" +
                             std::to_string(nverts) + " vertices)");
            poly.push_back(static_cast<int>(vi));
          }
        } else {
          const size_t s = ply_size(pr.type);
          if (static_cast<size_t>(end - p) < s) truncated(e, r);
          if (is_v) {
            const double x = read_binary(p, pr.type, swap);
            if (static_cast<int>(pi) == ix) xyz[0] = x;
            if (static_cast<int>(pi) == iy) xyz[1] = x;
            if (static_cast<int>(pi) == iz) xyz[2] = x;
          }
          p += s;
        }
      }
      if (is_v) b.add_vertex(xyz[0], xyz[1], xyz[2], Where{"vertex", r});
      if (is_f) b.add_polygon(poly, nullptr, Where{"face", r});
    }
  }
  while (p < end && (*p == '\n' || *p == '\r' || *p == ' ')) ++p;
  if (p < end)
    fail(name, std::to_string(end - p) + " bytes of data after the last element (" + counts +
                   ", and the file holds more: wrong counts, or junk appended)");
  return b.finish(options);
}

// ------------------------------------------------------------------------------------------ OFF
Mesh parse_off(const std::string& data, const std::string& name, const ReadMeshOptions& options) {
  if (data.empty()) fail(name, "empty file (0 bytes)");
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
  const std::string magic(tok());
  // OFF with optional prefixes: ST (texture coordinates), C (colours), N (normals) after x y z on each vertex line.
  const bool ok_magic = magic == "OFF" || magic == "COFF" || magic == "NOFF" || magic == "CNOFF" || magic == "STOFF" ||
                        magic == "STCOFF" || magic == "STNOFF" || magic == "STCNOFF";
  if (!ok_magic) {
    if (looks_binary(data)) fail(name, "not an OFF file (binary data, no 'OFF' header)");
    fail(name, "not an OFF file (it starts with " + show(magic) + ", 'OFF' expected)");
  }
  long long nv = 0, nf = 0, ne = 0;
  const auto tv = tok(), tf = tok(), te = tok();
  if (tv == "BINARY") fail(name, "binary OFF is not supported (convert it to PLY)");
  if (!parse_long(tv, nv) || !parse_long(tf, nf) || !parse_long(te, ne) || nv < 0 || nf < 0)
    fail(name, "OFF header: bad counts " + show(std::string(tv) + " " + std::string(tf) + " " + std::string(te)) +
                   " (vertices faces edges expected)");
  const std::string counts = "the header declares " + std::to_string(nv) + " vertices and " + std::to_string(nf) + " faces";
  // At least "x y z\n" (6 bytes) a vertex and two bytes a face: a loose bound that only catches absurd counts (a short
  // file is reported where it ends).
  const size_t rest = static_cast<size_t>(c.end - c.p);
  if (nv > INT_MAX / 3 || nf > INT_MAX / 3 || static_cast<unsigned long long>(nv) * 6 + static_cast<unsigned long long>(nf) * 2 > rest + 1)
    fail(name, counts + ", more than the " + std::to_string(rest) + " bytes of data can hold (truncated file, or counts too large)");
  Builder b(name);
  b.v.reserve(static_cast<size_t>(nv) * 3);
  for (long long i = 0; i < nv; ++i) {
    double x[3];
    for (double& xi : x) {
      const auto t = tok();
      if (t.empty()) fail(name, "OFF data ends inside vertex " + std::to_string(i) + " (truncated file, or " + counts + ")");
      if (!parse_double(t, xi)) fail(name, "OFF vertex " + std::to_string(i) + ": bad coordinate " + show(t));
    }
    b.add_vertex(x[0], x[1], x[2], Where{"vertex", i});
    c.next_line();  // colours, normals, texture coordinates
  }
  std::vector<int> poly;
  for (long long i = 0; i < nf; ++i) {
    long long n = 0;
    const auto t = tok();
    if (t.empty()) fail(name, "OFF data ends inside face " + std::to_string(i) + " (truncated file, or " + counts + ")");
    if (!parse_long(t, n) || n < 0 || n > 1000000) fail(name, "OFF face " + std::to_string(i) + ": bad vertex count " + show(t));
    poly.clear();
    for (long long k = 0; k < n; ++k) {
      long long vi = 0;
      const auto ti = tok();
      if (ti.empty()) fail(name, "OFF data ends inside face " + std::to_string(i) + " (truncated file, or " + counts + ")");
      if (!parse_long(ti, vi)) fail(name, "OFF face " + std::to_string(i) + ": bad index " + show(ti));
      if (vi < 0 || vi >= nv)
        fail(name, "face " + std::to_string(i) + " uses vertex index " + std::to_string(vi) + ", out of range (" + std::to_string(nv) +
                       " vertices)");
      poly.push_back(static_cast<int>(vi));
    }
    b.add_polygon(poly, nullptr, Where{"face", i});
    c.next_line();  // colours
  }
  // Edges are not listed in practice; anything else after the faces means the counts are wrong.
  const auto extra = tok();
  if (!extra.empty() && ne == 0)
    fail(name, "OFF data continues after the last face, at line " + std::to_string(c.line) + " (" + counts + ")");
  return b.finish(options);
}

// ------------------------------------------------------------------------------------------ STL
namespace {
struct Vec3Hash {
  size_t operator()(const std::array<double, 3>& k) const {
    size_t h = 1469598103934665603ull;
    for (double x : k) {
      if (x == 0.0) x = 0.0;  // -0 and +0 weld
      uint64_t u;
      std::memcpy(&u, &x, 8);
      h = (h ^ u) * 1099511628211ull;
      h ^= h >> 29;
    }
    return h;
  }
};
}  // namespace

Mesh parse_stl(const std::string& data, const std::string& name, const ReadMeshOptions& options) {
  if (data.empty()) fail(name, "empty file (0 bytes)");
  Builder b(name);
  std::unordered_map<std::array<double, 3>, int, Vec3Hash> weld;
  // STL repeats each corner per facet: identical positions are welded into one vertex.
  auto vertex_id = [&](double x, double y, double z, const Where& where) {
    b.add_vertex(x, y, z, where);  // reports NaN/Inf before they reach the hash map
    const int id = static_cast<int>(b.v.size() / 3) - 1;
    const auto ins = weld.emplace(std::array<double, 3>{x == 0.0 ? 0.0 : x, y == 0.0 ? 0.0 : y, z == 0.0 ? 0.0 : z}, id);
    if (!ins.second) {
      b.v.resize(b.v.size() - 3);
      return ins.first->second;
    }
    return id;
  };
  const bool maybe_binary = data.size() >= 84;
  uint32_t ntri = 0;
  if (maybe_binary) std::memcpy(&ntri, data.data() + 80, 4);
  const unsigned long long expect = 84ull + 50ull * ntri;
  const bool binary = maybe_binary && expect == data.size();
  if (binary) {
    weld.reserve(static_cast<size_t>(ntri));
    for (uint32_t t = 0; t < ntri; ++t) {
      const char* p = data.data() + 84 + static_cast<size_t>(t) * 50 + 12;
      int tri[3];
      for (int k = 0; k < 3; ++k) {
        float x[3];
        std::memcpy(x, p + 12 * k, 12);
        tri[k] = vertex_id(x[0], x[1], x[2], Where{"facet", t});
      }
      b.add_polygon(tri, 3, nullptr, Where{"facet", t});
    }
    return b.finish(options);
  }
  const bool text = !looks_binary(data);
  if (data.compare(0, 5, "solid") != 0 || !text) {
    if (maybe_binary)
      fail(name, "binary STL header declares " + std::to_string(ntri) + " triangles (" + std::to_string(expect) +
                     " bytes) but the file has " + std::to_string(data.size()) + " bytes (truncated file, or a wrong count)");
    fail(name, "not an STL file (" + std::to_string(data.size()) + " bytes: neither an ASCII 'solid' nor an 84-byte binary header)");
  }
  Cursor c{data.data(), data.data() + data.size()};
  c.next_line();  // "solid NAME"
  std::vector<int> tri;
  long long facet = 0;
  bool in_facet = false;
  for (;;) {
    const auto t = c.token_ws();
    if (t.empty()) break;
    if (t == "facet") {
      if (in_facet) fail(name, "line " + std::to_string(c.line) + ": 'facet' inside facet " + std::to_string(facet) + " (missing 'endfacet')");
      in_facet = true;
      tri.clear();
    } else if (t == "vertex") {
      if (!in_facet) fail(name, "line " + std::to_string(c.line) + ": 'vertex' outside a facet");
      double x[3];
      for (double& xi : x) {
        const auto s = c.token_ws();
        if (!parse_double(s, xi)) fail(name, "line " + std::to_string(c.line) + ": bad vertex coordinate " + show(s));
      }
      tri.push_back(vertex_id(x[0], x[1], x[2], Where{"line", c.line}));
    } else if (t == "endfacet") {
      if (!in_facet) fail(name, "line " + std::to_string(c.line) + ": 'endfacet' without 'facet'");
      if (tri.size() != 3)
        fail(name, "facet " + std::to_string(facet) + " (line " + std::to_string(c.line) + ") has " + std::to_string(tri.size()) +
                       " vertices (STL facets are triangles)");
      b.add_polygon(tri, nullptr, Where{"facet", facet++});
      in_facet = false;
    }
  }
  if (in_facet) fail(name, "ASCII STL ends inside facet " + std::to_string(facet) + " (truncated file)");
  if (facet == 0 && !options.allow_empty) fail(name, "ASCII STL with no facets");
  return b.finish(options);
}

Mesh read_obj(const std::string& path, const ReadMeshOptions& o) { return parse_obj(read_bytes(path), path, o); }
Mesh read_ply(const std::string& path, const ReadMeshOptions& o) { return parse_ply(read_bytes(path), path, o); }
Mesh read_off(const std::string& path, const ReadMeshOptions& o) { return parse_off(read_bytes(path), path, o); }
Mesh read_stl(const std::string& path, const ReadMeshOptions& o) { return parse_stl(read_bytes(path), path, o); }

Mesh read_mesh(const std::string& path, const ReadMeshOptions& o) {
  const std::string e = lower_ext(path);
  if (e == "obj") return read_obj(path, o);
  if (e == "ply") return read_ply(path, o);
  if (e == "off") return read_off(path, o);
  if (e == "stl") return read_stl(path, o);
  if (e.empty()) fail(path, "no file extension, so no mesh format (expected .obj, .ply, .off or .stl)");
  fail(path, "unknown mesh format '." + e + "' (expected .obj, .ply, .off or .stl)");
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
