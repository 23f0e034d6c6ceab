#include "superpose/io/session_io.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/markers_io.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/parallel.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

namespace fs = std::filesystem;
using nlohmann::json;

namespace superpose::io {
namespace {

struct Problems {
  std::string file;
  std::vector<std::string> lines;
  void add(const std::string& field, const std::string& what) { lines.push_back(file + ": " + field + ": " + what); }
  void raise() const {
    if (lines.empty()) return;
    std::ostringstream s;
    s << lines.size() << (lines.size() == 1 ? " problem" : " problems") << " in the session:";
    for (const auto& l : lines) s << "\n  " << l;
    throw InvalidInputError(s.str());
  }
};

std::string resolve(const std::string& folder, const std::string& rel) {
  if (rel.empty()) return rel;
  const fs::path p(rel);
  return p.is_absolute() ? rel : (fs::path(folder) / p).lexically_normal().string();
}

bool get_string(const json& j, const std::string& key, const std::string& field, Problems& pr, std::string& out,
                bool required = true) {
  if (!j.is_object() || !j.contains(key)) {
    if (required) pr.add(field + key, "missing (expected a string)");
    return false;
  }
  if (!j[key].is_string()) {
    pr.add(field + key, "expected a string, got " + std::string(j[key].type_name()));
    return false;
  }
  out = j[key].get<std::string>();
  if (required && out.empty()) {
    pr.add(field + key, "empty");
    return false;
  }
  return true;
}

void check_file(const std::string& path, const std::string& field, Problems& pr, bool check) {
  if (!check || path.empty()) return;
  std::error_code ec;
  if (!fs::exists(path, ec)) pr.add(field, "file not found: " + path);
  else if (fs::is_directory(path, ec)) pr.add(field, "is a folder, expected a file: " + path);
}

void read_mesh_pair(const json& j, const std::string& field, const std::string& folder, Problems& pr, std::string& mesh,
                    std::string& markers, bool check) {
  if (!j.is_object()) {
    pr.add(field, "expected an object with \"mesh\" and \"markers\"");
    return;
  }
  if (get_string(j, "mesh", field + ".", pr, mesh)) {
    mesh = resolve(folder, mesh);
    check_file(mesh, field + ".mesh", pr, check);
  }
  if (get_string(j, "markers", field + ".", pr, markers)) {
    markers = resolve(folder, markers);
    check_file(markers, field + ".markers", pr, check);
  }
}

// Shape and capture names become file names (shapes/<AU>.obj, aligned/<capture>.ply): "" when usable, else why not.
std::string unusable_as_file_name(const std::string& n) {
  if (n == "." || n == "..") return "is not usable as a file name";
  for (char c : n) {
    if (c == '/' || c == '\\') return "contains '" + std::string(1, c) + "', which cannot appear in a file name";
    if (static_cast<unsigned char>(c) < 0x20) return "contains a control character";
  }
  if (n.find_first_not_of(" \t") == std::string::npos) return "is blank";
  if (n != n.substr(n.find_first_not_of(" \t"), n.find_last_not_of(" \t") - n.find_first_not_of(" \t") + 1))
    return "has leading or trailing spaces";
  return {};
}

}  // namespace

Session parse_session(const std::string& text, const std::string& file, const std::string& folder,
                      std::vector<std::string>* warnings, bool check_files) {
  const json j = parse_json(text, file);
  Problems pr{file, {}};
  Session s;
  s.file = file;
  s.folder = folder;
  if (!j.is_object()) {
    pr.add("(top level)", "expected an object");
    pr.raise();
  }
  static const std::set<std::string> known = {"name", "units", "rule", "template", "neutral", "shapes", "correctives",
                                              "scans", "description", "notes"};
  for (const auto& [k, v] : j.items())
    if (!known.count(k) && warnings) warnings->push_back(file + ": unknown field '" + k + "' ignored");
  if (!get_string(j, "name", "", pr, s.name, false) || s.name.empty())
    s.name = fs::path(folder).filename().string();
  std::string units = "mm";
  if (get_string(j, "units", "", pr, units, false)) {
    if (units == "mm") s.units = Units::mm;
    else if (units == "cm") s.units = Units::cm;
    else if (units == "m") s.units = Units::m;
    else pr.add("units", "unknown units '" + units + "' (expected mm, cm or m)");
  }
  std::string rule;
  if (get_string(j, "rule", "", pr, rule, false)) {
    try {
      s.rule = parse_rule(rule);
    } catch (const InvalidInputError& e) {
      pr.add("rule", e.what());
    }
  }
  if (!j.contains("template")) pr.add("template", "missing (expected {\"mesh\": ..., \"markers\": ...})");
  else read_mesh_pair(j["template"], "template", folder, pr, s.template_mesh_path, s.template_markers_path, check_files);
  if (!j.contains("neutral")) pr.add("neutral", "missing (expected {\"mesh\": ..., \"markers\": ...})");
  else read_mesh_pair(j["neutral"], "neutral", folder, pr, s.neutral.mesh_path, s.neutral.markers_path, check_files);
  s.neutral.name = "neutral";

  // shapes
  std::set<std::string> shape_names;
  if (!j.contains("shapes") || !j["shapes"].is_array()) {
    pr.add("shapes", "missing or not an array (expected [{\"name\": \"AU01_L\", \"label\": ...}, ...])");
  } else {
    for (size_t i = 0; i < j["shapes"].size(); ++i) {
      const json& e = j["shapes"][i];
      const std::string f = "shapes[" + std::to_string(i) + "]";
      ShapeDecl d;
      if (e.is_string()) {
        d.name = e.get<std::string>();
      } else if (!e.is_object()) {
        pr.add(f, "expected a shape name or {\"name\": ..., \"label\": ...}, got " + std::string(e.type_name()));
        continue;
      } else if (!get_string(e, "name", f + ".", pr, d.name)) {
        continue;
      }
      if (e.is_object()) get_string(e, "label", f + ".", pr, d.label, false);
      if (d.name.empty()) {
        pr.add(f + ".name", "empty");
        continue;
      }
      if (d.name.find('+') != std::string::npos) {
        pr.add(f + ".name", "'" + d.name + "' contains '+', which is reserved for combinations");
        continue;
      }
      if (const std::string why = unusable_as_file_name(d.name); !why.empty()) {
        pr.add(f + ".name", "'" + d.name + "' " + why);
        continue;
      }
      if (!shape_names.insert(d.name).second) {
        pr.add(f + ".name", "duplicate shape name '" + d.name + "'");
        continue;
      }
      const std::string facs = facs_label(d.name);
      if (facs.empty() && warnings)
        warnings->push_back(file + ": " + f + ".name: '" + d.name + "' is not a FACS action unit of the table (allowed)");
      if (d.label.empty()) d.label = facs.empty() ? d.name : facs;
      s.shapes.push_back(d);
    }
    if (j["shapes"].empty()) pr.add("shapes", "empty (at least one muscle action expected)");
  }

  // correctives
  if (j.contains("correctives")) {
    if (!j["correctives"].is_array()) {
      pr.add("correctives", "expected an array of member lists");
    } else {
      std::set<std::set<std::string>> seen;
      for (size_t i = 0; i < j["correctives"].size(); ++i) {
        const json& e = j["correctives"][i];
        const std::string f = "correctives[" + std::to_string(i) + "]";
        std::vector<std::string> members;
        if (e.is_string()) {
          members = split_combination(e.get<std::string>());
        } else if (e.is_array()) {
          bool ok = true;
          for (const auto& m : e) {
            if (!m.is_string()) { ok = false; break; }
            members.push_back(m.get<std::string>());
          }
          if (!ok) { pr.add(f, "expected an array of shape names"); continue; }
        } else {
          pr.add(f, "expected an array of shape names or an \"A+B\" string");
          continue;
        }
        if (members.size() < 2) { pr.add(f, "a corrective needs at least two members, got " + std::to_string(members.size())); continue; }
        std::set<std::string> set(members.begin(), members.end());
        if (set.size() != members.size()) { pr.add(f, "repeated member in " + corrective_name(members)); continue; }
        bool known_all = true;
        for (const auto& m : members)
          if (!shape_names.count(m)) { pr.add(f, "unknown shape '" + m + "' (not in shapes)"); known_all = false; }
        if (!known_all) continue;
        if (!seen.insert(set).second) { pr.add(f, "the corrective " + corrective_name(members) + " is declared twice"); continue; }
        s.correctives.push_back(members);
      }
    }
  }

  // scans
  std::set<std::string> scan_names;
  if (!j.contains("scans") || !j["scans"].is_array()) {
    pr.add("scans", "missing or not an array");
  } else {
    for (size_t i = 0; i < j["scans"].size(); ++i) {
      const json& e = j["scans"][i];
      const std::string f = "scans[" + std::to_string(i) + "]";
      if (!e.is_object()) { pr.add(f, "expected an object"); continue; }
      ScanRef r;
      if (!get_string(e, "name", f + ".", pr, r.name)) continue;
      const std::string fn = f + " (" + r.name + ")";
      if (const std::string why = unusable_as_file_name(r.name); !why.empty()) {
        pr.add(f + ".name", "'" + r.name + "' " + why);
        continue;
      }
      if (!scan_names.insert(r.name).second) { pr.add(fn + ".name", "duplicate scan name '" + r.name + "'"); continue; }
      if (get_string(e, "mesh", fn + ".", pr, r.mesh_path)) {
        r.mesh_path = resolve(folder, r.mesh_path);
        check_file(r.mesh_path, fn + ".mesh", pr, check_files);
      }
      if (get_string(e, "markers", fn + ".", pr, r.markers_path)) {
        r.markers_path = resolve(folder, r.markers_path);
        check_file(r.markers_path, fn + ".markers", pr, check_files);
      }
      if (!e.contains("activations") || !e["activations"].is_object()) {
        pr.add(fn + ".activations", "missing or not an object of shape: weight");
        continue;
      }
      if (warnings)
        for (const auto& [k, v] : e.items())
          if (k != "name" && k != "mesh" && k != "markers" && k != "activations" && k != "notes")
            warnings->push_back(file + ": " + fn + ": unknown field '" + k + "' ignored");
      const size_t before = pr.lines.size();
      for (const auto& [k, v] : e["activations"].items()) {
        if (!shape_names.count(k)) { pr.add(fn + ".activations." + k, "unknown shape (not in shapes)"); continue; }
        if (!v.is_number()) { pr.add(fn + ".activations." + k, "expected a number in [0, 1], got " + v.dump()); continue; }
        const double w = v.get<double>();
        if (!(w >= 0.0 && w <= 1.0)) { pr.add(fn + ".activations." + k, "weight " + v.dump() + " outside [0, 1]"); continue; }
        if (w > 0.0) r.activations[k] = w;
      }
      if (r.activations.empty() && pr.lines.size() == before) pr.add(fn + ".activations", "no muscle action is active (the neutral is given by \"neutral\")");
      s.scans.push_back(r);
    }
    if (j["scans"].empty()) pr.add("scans", "empty (at least one expression scan expected)");
  }
  if (!s.neutral.mesh_path.empty() && !s.template_mesh_path.empty() && s.neutral.mesh_path == s.template_mesh_path)
    pr.add("neutral.mesh", "is the template mesh itself; the neutral must be a scan");
  if (warnings) {
    // The same mesh named twice is almost always a copy-paste slip in the manifest.
    std::map<std::string, std::string> used{{s.neutral.mesh_path, "neutral"}};
    for (const auto& r : s.scans) {
      const auto ins = used.emplace(r.mesh_path, r.name);
      if (!ins.second)
        warnings->push_back(file + ": scans (" + r.name + ").mesh: the same file as " + ins.first->second + "'s (" + r.mesh_path + ")");
    }
  }
  pr.raise();
  return s;
}

Session read_session(const std::string& path_or_folder, std::vector<std::string>* warnings) {
  std::error_code ec;
  std::string path = path_or_folder;
  if (fs::is_directory(path_or_folder, ec)) {
    path = (fs::path(path_or_folder) / "session.json").string();
    if (!fs::is_regular_file(path, ec))
      throw InvalidInputError(path_or_folder + ": a folder without a session.json (expected a session.json, or a folder holding one; "
                              "`superpose init` builds one from a folder of scans)");
  }
  const std::string folder = fs::absolute(fs::path(path)).parent_path().lexically_normal().string();
  return parse_session(read_file(path), path, folder, warnings);
}

void write_session(const std::string& path, const Session& s) {
  const fs::path base = fs::absolute(fs::path(path)).parent_path();
  auto rel = [&](const std::string& p) { return fs::path(p).lexically_relative(base).generic_string(); };
  json j;
  j["name"] = s.name;
  j["units"] = to_string(s.units);
  j["rule"] = to_string(s.rule);
  j["template"] = {{"mesh", rel(s.template_mesh_path)}, {"markers", rel(s.template_markers_path)}};
  j["neutral"] = {{"mesh", rel(s.neutral.mesh_path)}, {"markers", rel(s.neutral.markers_path)}};
  j["shapes"] = json::array();
  for (const auto& d : s.shapes) j["shapes"].push_back({{"name", d.name}, {"label", d.label}});
  j["correctives"] = json::array();
  for (const auto& c : s.correctives) j["correctives"].push_back(c);
  j["scans"] = json::array();
  for (const auto& r : s.scans) {
    json a = json::object();
    for (const auto& [k, w] : r.activations) a[k] = w;
    j["scans"].push_back({{"name", r.name}, {"mesh", rel(r.mesh_path)}, {"markers", rel(r.markers_path)}, {"activations", a}});
  }
  write_json(path, j);
}

SessionData load_session(const Session& s, const LoadOptions& opt) {
  SessionData d;
  d.session = s;
  auto note = [&](const std::string& f) {
    if (opt.progress) opt.progress(f);
  };
  std::mutex progress_mutex;
  auto read_mesh_warning = [&](const std::string& path) {
    std::vector<std::string> warnings;
    ReadMeshOptions ro;
    ro.warnings = &warnings;
    Mesh m = read_mesh(path, ro);
    std::lock_guard<std::mutex> lock(progress_mutex);
    if (opt.warn)
      for (const auto& w : warnings) opt.warn(w);
    return m;
  };
  d.template_mesh = read_mesh_warning(s.template_mesh_path);
  note(s.template_mesh_path);
  d.template_markers = read_template_markers(s.template_markers_path, d.template_mesh.num_vertices());
  if (d.template_markers.size() < 3)
    throw InvalidInputError(s.template_markers_path + ": " + std::to_string(d.template_markers.size()) +
                            " markers; at least three are needed to place the template");
  // Neutral and scans in parallel; each slot written by one task. A dense scan is reduced as soon
  // as it is read, so at most one full-resolution scan per thread is held at a time.
  const int n = static_cast<int>(s.scans.size()) + 1;
  d.scans.resize(s.scans.size());
  d.scan_reductions.resize(static_cast<size_t>(n));
  // Each scan's share of the vertex budget (auto): the session stays within it without reading
  // ahead, whatever order the scans come in.
  const double share = opt.scan_vertex_budget / n;
  parallel_for(n, opt.threads, [&](int i) {
    check_interrupt();
    const ScanRef& r = i == 0 ? s.neutral : s.scans[static_cast<size_t>(i - 1)];
    Scan scan;
    scan.name = r.name;
    scan.activations = r.activations;
    scan.mesh = read_mesh_warning(r.mesh_path);
    scan.mesh = reduce_scan(std::move(scan.mesh), opt.scan_spacing, share, &d.scan_reductions[static_cast<size_t>(i)]);
    scan.markers = read_markers(r.markers_path);
    if (i == 0) d.neutral = std::move(scan);
    else d.scans[static_cast<size_t>(i - 1)] = std::move(scan);
    std::lock_guard<std::mutex> lock(progress_mutex);
    note(r.mesh_path);
  });
  {
    std::vector<double> used;
    for (const DecimateReport& r : d.scan_reductions)
      if (r.vertices_after != r.vertices_before) used.push_back(r.spacing);
    if (!used.empty()) {
      std::nth_element(used.begin(), used.begin() + static_cast<std::ptrdiff_t>(used.size() / 2), used.end());
      d.scan_spacing = used[used.size() / 2];
    }
  }
  const auto tm = shared_marker_names(d.neutral.markers, d.template_markers);
  if (tm.size() < 3)
    throw InvalidInputError(s.neutral.markers_path + ": the neutral's markers match " + std::to_string(tm.size()) +
                            " template markers of " + s.template_markers_path + "; at least three are needed");
  for (size_t i = 0; i < d.scans.size(); ++i) {
    const auto& sc = d.scans[i];
    const auto shared = shared_marker_names(sc.markers, d.neutral.markers);
    const auto with_template = shared_marker_names(sc.markers, d.template_markers);
    if (with_template.size() < 3)
      throw InvalidInputError(s.scans[i].markers_path + ": scan '" + sc.name + "' has markers matching " +
                              std::to_string(with_template.size()) + " template markers; at least three are needed");
    if (shared.size() < 3)
      throw InvalidInputError(s.scans[i].markers_path + ": scan '" + sc.name + "' shares " + std::to_string(shared.size()) +
                              " markers with the neutral; at least three are needed");
  }
  return d;
}

}  // namespace superpose::io
