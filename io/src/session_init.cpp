#include "superpose/io/session_init.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/markers_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/facs.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>

namespace fs = std::filesystem;

namespace superpose::io {

namespace {

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string trim(const std::string& s) {
  size_t b = 0, e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return s.substr(b, e - b);
}

bool parse_number(const std::string& text, double& out) {
  if (text.empty()) return false;
  char* end = nullptr;
  errno = 0;
  out = std::strtod(text.c_str(), &end);
  return end == text.c_str() + text.size() && errno != ERANGE;
}

[[noreturn]] void fail_at(const std::string& file, int line, const std::string& what) {
  throw IoError(file + ":" + std::to_string(line) + ": " + what);
}

void add_marker(MarkerSet& m, const std::string& file, int line, const std::string& name, const std::string* xyz) {
  Eigen::Vector3d p;
  for (int k = 0; k < 3; ++k) {
    double v = 0;
    if (!parse_number(xyz[k], v) || !std::isfinite(v))
      fail_at(file, line, "marker '" + name + "': " + "xyz"[k] + std::string(" = '") + xyz[k] +
                              "' is not a finite number");
    p[k] = v;
  }
  if (!m.emplace(name, p).second) fail_at(file, line, "marker '" + name + "' appears twice");
}

int line_of(const std::string& text, size_t pos) {
  return 1 + static_cast<int>(std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(pos), '\n'));
}

const std::vector<std::string> kMeshExtensions = {".ply", ".obj", ".off", ".stl"};

// Sort key of a canonical FACS name: code, then none < left < right.
std::pair<int, int> shape_key(const std::string& name) {
  const auto p = parse_shape_name(name);
  if (!p) return {1 << 20, 0};
  return {p->code, static_cast<int>(p->side)};
}

std::string marker_candidates_text(const std::string& stem) {
  return stem + ".markers.json, " + stem + ".markers.csv/.txt, " + stem + ".csv/.txt or " + stem + ".pp";
}

// The markers file beside a scan, or "" (preference order as documented in the header).
std::string find_markers(const fs::path& folder, const std::string& stem, std::vector<std::string>& others) {
  const std::vector<std::string> names = {stem + ".markers.json", stem + ".markers.csv", stem + ".markers.txt",
                                          stem + ".markers.pp",   stem + ".pp",          stem + ".csv",
                                          stem + ".txt"};
  std::string found;
  for (const auto& n : names) {
    const fs::path p = folder / n;
    std::error_code ec;
    if (!fs::is_regular_file(p, ec)) continue;
    if (found.empty()) found = p.string();
    else others.push_back(p.filename().string());
  }
  return found;
}

}  // namespace

std::vector<std::string> parse_capture_name(const std::string& stem) {
  std::vector<std::string> out;
  std::set<std::string> seen;
  for (const auto& part : split_combination(stem)) {
    const std::string c = canonical_shape_name(part);
    if (c.empty() || !seen.insert(c).second) return {};
    out.push_back(c);
  }
  return out;
}

bool is_neutral_name(const std::string& stem) {
  const std::string s = lower(trim(stem));
  return s == "neutral" || s == "rest" || s == "default";
}

MarkerSet parse_point_list(const std::string& text, const std::string& name) {
  MarkerSet m;
  std::istringstream in(text);
  std::string raw;
  int line = 0;
  bool first_data = true;
  while (std::getline(in, raw)) {
    ++line;
    if (!raw.empty() && raw.back() == '\r') raw.pop_back();
    const std::string t = trim(raw);
    if (t.empty() || t[0] == '#') continue;
    // Fields separated by commas, semicolons, tabs or spaces.
    std::vector<std::string> f;
    const bool delimited = t.find_first_of(",;") != std::string::npos;
    if (delimited) {
      std::string cur;
      for (char c : t) {
        if (c == ',' || c == ';') { f.push_back(trim(cur)); cur.clear(); }
        else cur += c;
      }
      f.push_back(trim(cur));
      while (!f.empty() && f.back().empty()) f.pop_back();
    } else {
      std::istringstream ls(t);
      std::string w;
      while (ls >> w) f.push_back(w);
    }
    double dummy = 0;
    if (first_data && f.size() == 4 && !parse_number(f[1], dummy) && !parse_number(f[2], dummy) && !parse_number(f[3], dummy)) {
      first_data = false;  // a header line such as "name,x,y,z"
      continue;
    }
    first_data = false;
    if (f.size() != 4)
      fail_at(name, line, "expected 'name x y z' (4 fields), found " + std::to_string(f.size()) + ": '" + t + "'");
    if (f[0].empty()) fail_at(name, line, "empty marker name");
    add_marker(m, name, line, f[0], &f[1]);
  }
  if (m.empty()) throw IoError(name + ": no markers (expected lines 'name x y z')");
  return m;
}

MarkerSet parse_picked_points(const std::string& text, const std::string& name) {
  if (text.find("<PickedPoints") == std::string::npos)
    throw IoError(name + ": not a MeshLab picked-points file (no <PickedPoints> element)");
  MarkerSet m;
  size_t pos = 0;
  while ((pos = text.find("<point", pos)) != std::string::npos) {
    const size_t after = pos + 6;
    if (after < text.size() && !std::isspace(static_cast<unsigned char>(text[after])) && text[after] != '/' &&
        text[after] != '>') {
      pos = after;  // another element, e.g. <pointSet>
      continue;
    }
    const int line = line_of(text, pos);
    const size_t end = text.find('>', after);
    if (end == std::string::npos) fail_at(name, line, "<point> element is not closed");
    const std::string body = text.substr(after, end - after);
    std::map<std::string, std::string> attr;
    size_t i = 0;
    while (i < body.size()) {
      while (i < body.size() && (std::isspace(static_cast<unsigned char>(body[i])) || body[i] == '/')) ++i;
      if (i >= body.size()) break;
      const size_t eq = body.find('=', i);
      if (eq == std::string::npos) fail_at(name, line, "attribute without a value in <point" + body + ">");
      const std::string key = trim(body.substr(i, eq - i));
      size_t q = eq + 1;
      while (q < body.size() && std::isspace(static_cast<unsigned char>(body[q]))) ++q;
      if (q >= body.size() || (body[q] != '"' && body[q] != '\''))
        fail_at(name, line, "attribute '" + key + "' is not quoted in <point" + body + ">");
      const size_t close = body.find(body[q], q + 1);
      if (close == std::string::npos) fail_at(name, line, "attribute '" + key + "' is not closed");
      attr[key] = body.substr(q + 1, close - q - 1);
      i = close + 1;
    }
    pos = end;
    if (attr.count("active") && trim(attr["active"]) == "0") continue;  // unticked in MeshLab
    for (const char* k : {"name", "x", "y", "z"})
      if (!attr.count(k)) fail_at(name, line, std::string("<point> without the '") + k + "' attribute");
    const std::string xyz[3] = {trim(attr["x"]), trim(attr["y"]), trim(attr["z"])};
    const std::string n = trim(attr["name"]);
    if (n.empty()) fail_at(name, line, "<point> with an empty name");
    add_marker(m, name, line, n, xyz);
  }
  if (m.empty()) throw IoError(name + ": no active <point> elements");
  return m;
}

MarkerSet read_marker_file(const std::string& path) {
  const std::string l = lower(path);
  if (ends_with(l, ".json")) return read_markers(path);
  const std::string text = read_file(path);
  if (ends_with(l, ".pp")) return parse_picked_points(text, path);
  return parse_point_list(text, path);
}

Units guess_units(const MarkerSet& markers, double head_size_mm, double* spread) {
  double d = 0;
  for (auto a = markers.begin(); a != markers.end(); ++a)
    for (auto b = std::next(a); b != markers.end(); ++b) d = std::max(d, (a->second - b->second).norm());
  if (spread) *spread = d;
  if (d <= 0) return Units::mm;
  Units best = Units::mm;
  double best_err = 1e300;
  for (Units u : {Units::mm, Units::cm, Units::m}) {
    const double err = std::abs(std::log(d * millimetres_per_unit(u) / head_size_mm));
    if (err < best_err) { best_err = err; best = u; }
  }
  return best;
}

Session init_session(const std::string& scan_folder, const std::string& template_mesh, const std::string& template_markers,
                     const InitOptions& opt, InitReport* report) {
  InitReport local;
  InitReport& rep = report ? *report : local;
  rep = InitReport{};
  std::error_code ec;
  if (!fs::is_directory(scan_folder, ec)) throw InvalidInputError(scan_folder + ": not a folder of scans");
  const fs::path folder = fs::absolute(scan_folder).lexically_normal();
  const fs::path folder_clean = folder.filename().empty() ? folder.parent_path() : folder;
  std::vector<std::string> problems;
  for (const auto* p : {&template_mesh, &template_markers})
    if (!fs::is_regular_file(*p, ec)) problems.push_back(*p + ": template file does not exist");

  // Scan files, sorted by name for a stable reading order.
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(folder)) {
    if (!e.is_regular_file()) continue;
    const std::string ext = lower(e.path().extension().string());
    if (std::find(kMeshExtensions.begin(), kMeshExtensions.end(), ext) != kMeshExtensions.end()) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());

  Session s;
  s.folder = opt.session_folder.empty() ? folder_clean.string()
                                        : fs::absolute(opt.session_folder).lexically_normal().string();
  // Named after the folder, or after its parent for a folder called "scans" (as batch names its actor).
  s.name = opt.name;
  if (s.name.empty()) {
    s.name = folder_clean.filename().string();
    if (lower(s.name) == "scans" && !folder_clean.parent_path().filename().empty())
      s.name = folder_clean.parent_path().filename().string();
  }
  s.rule = opt.rule;
  s.template_mesh_path = fs::absolute(template_mesh).lexically_normal().string();
  s.template_markers_path = fs::absolute(template_markers).lexically_normal().string();
  const std::string conv_folder = opt.converted_markers_folder.empty() ? (fs::path(s.folder) / "markers").string()
                                                                       : opt.converted_markers_folder;

  struct Found {
    std::string file, stem, mesh, markers;
    std::vector<std::string> members;
  };
  std::vector<Found> neutrals, captures;
  std::map<std::string, std::string> by_name;  // capture name -> file
  for (const auto& f : files) {
    Found c;
    c.file = f.filename().string();
    c.stem = f.stem().string();
    c.mesh = f.string();
    std::vector<std::string> others;
    c.markers = find_markers(folder, c.stem, others);
    if (is_neutral_name(c.stem)) {
      neutrals.push_back(c);
    } else {
      c.members = parse_capture_name(c.stem);
      if (c.members.empty()) {
        rep.needs_activations.push_back({c.file, suggest_shape_names(c.stem)});
        std::string sug;
        for (const auto& x : rep.needs_activations.back().suggestions) sug += (sug.empty() ? "" : ", ") + x;
        rep.assumptions.push_back(c.file + ": not a FACS name or '+' combination; left out of the session (add it with "
                                  "its activations by hand" + (sug.empty() ? std::string(")") : "; closest FACS names: " + sug + ")"));
        continue;
      }
      const std::string cname = corrective_name(c.members);
      if (by_name.count(cname)) {
        problems.push_back(c.file + ": names the same capture '" + cname + "' as " + by_name[cname]);
        continue;
      }
      by_name[cname] = c.file;
      if (cname != c.stem) rep.assumptions.push_back(c.file + ": read as capture '" + cname + "'");
      captures.push_back(c);
    }
    if (c.markers.empty()) problems.push_back(c.file + ": no markers beside it (looked for " + marker_candidates_text(c.stem) + ")");
    else if (!others.empty()) {
      std::string o;
      for (const auto& x : others) o += (o.empty() ? "" : ", ") + x;
      rep.assumptions.push_back(c.file + ": markers from " + fs::path(c.markers).filename().string() + " (ignored: " + o + ")");
    }
  }
  if (neutrals.empty())
    problems.push_back(folder.string() + ": no neutral scan (expected a file named neutral, rest or default, e.g. neutral.ply)");
  if (neutrals.size() > 1) {
    std::string n;
    for (const auto& x : neutrals) n += (n.empty() ? "" : ", ") + x.file;
    problems.push_back(folder.string() + ": several neutral scans (" + n + "); keep one");
  }
  if (captures.empty() && rep.needs_activations.empty())
    problems.push_back(folder.string() + ": no expression scans (.ply, .obj, .off or .stl named by FACS shapes)");
  if (!problems.empty()) {
    std::string msg = "cannot build a session from " + folder.string() + ":";
    for (const auto& p : problems) msg += "\n  " + p;
    throw InvalidInputError(msg);
  }

  // Markers: JSON ones are used in place; the others are converted.
  auto markers_path = [&](const Found& c) {
    if (ends_with(lower(c.markers), ".json")) return c.markers;
    const MarkerSet m = read_marker_file(c.markers);
    make_directories(conv_folder);
    const std::string out = (fs::path(conv_folder) / (c.stem + ".markers.json")).string();
    write_markers(out, m);
    rep.converted_markers.push_back(out);
    rep.assumptions.push_back(fs::path(c.markers).filename().string() + ": " + std::to_string(m.size()) +
                              " markers converted to " + out);
    return out;
  };
  const Found& n = neutrals.front();
  if (lower(n.stem) != "neutral") rep.assumptions.push_back(n.file + ": taken as the neutral");
  s.neutral.name = "neutral";
  s.neutral.mesh_path = n.mesh;
  s.neutral.markers_path = markers_path(n);

  // Units from the neutral's markers.
  const MarkerSet nm = read_marker_file(s.neutral.markers_path);
  double spread = 0;
  const Units guessed = guess_units(nm, opt.head_size_mm, &spread);
  rep.marker_spread = spread;
  if (opt.units) {
    s.units = *opt.units;
    rep.assumptions.push_back("units: " + to_string(s.units) + " (given)");
  } else {
    s.units = guessed;
    rep.units_guessed = true;
    char b[200];
    std::snprintf(b, sizeof b, "units: %s, guessed: the neutral's markers span %.4g file units, %.0f mm in %s (a head is about %.0f mm)",
                  to_string(guessed).c_str(), spread, spread * millimetres_per_unit(guessed), to_string(guessed).c_str(),
                  opt.head_size_mm);
    rep.assumptions.push_back(nm.size() < 2 ? "units: mm, assumed (fewer than two neutral markers to measure)" : std::string(b));
  }
  rep.units = s.units;

  // Order: single actions in shape order, then combinations by size and file name.
  std::stable_sort(captures.begin(), captures.end(), [](const Found& a, const Found& b) {
    if (a.members.size() != b.members.size()) return a.members.size() < b.members.size();
    if (a.members.size() == 1) return shape_key(a.members[0]) < shape_key(b.members[0]);
    return false;  // already in file-name order
  });
  std::set<std::string> shape_names;
  for (const auto& c : captures) shape_names.insert(c.members.begin(), c.members.end());
  std::vector<std::string> shapes(shape_names.begin(), shape_names.end());
  std::sort(shapes.begin(), shapes.end(), [](const std::string& a, const std::string& b) { return shape_key(a) < shape_key(b); });
  for (const auto& sh : shapes) {
    s.shapes.push_back({sh, facs_label(sh)});
    bool own = false;
    for (const auto& c : captures) own = own || (c.members.size() == 1 && c.members[0] == sh);
    if (!own) rep.assumptions.push_back(sh + ": no capture of its own; fitted from the combinations that contain it");
  }
  std::set<std::set<std::string>> member_sets;
  for (const auto& c : captures) {
    ScanRef r;
    r.name = corrective_name(c.members);
    r.mesh_path = c.mesh;
    r.markers_path = markers_path(c);
    for (const auto& m : c.members) r.activations[m] = 1.0;
    s.scans.push_back(r);
    if (c.members.size() < 2) continue;
    if (!member_sets.insert(std::set<std::string>(c.members.begin(), c.members.end())).second) {
      rep.assumptions.push_back(c.file + ": same members as an earlier combination; no second corrective proposed");
      continue;
    }
    s.correctives.push_back(c.members);
  }
  rep.assumptions.push_back(std::to_string(s.scans.size()) + " captures at full intensity (activations 1.0), " +
                            std::to_string(s.shapes.size()) + " shapes, " + std::to_string(s.correctives.size()) +
                            " correctives proposed (one per combination capture), rule " + to_string(s.rule));
  return s;
}

}  // namespace superpose::io
