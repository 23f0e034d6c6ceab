// A small valid copy of datasets/ict-demo for tests that break one thing at a time: the template, the
// neutral and three captures (AU01_L, AU01_R, AU01_L+AU01_R) with the corrective AU01_L+AU01_R.
#pragma once
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "support/fixtures.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <utility>
#include <sstream>
#include <string>
#include <vector>

namespace superpose::test {

inline std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

inline void spit(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

inline std::string demo_dir() { return std::string(SUPERPOSE_DATASETS) + "/ict-demo"; }

inline const std::vector<std::string>& small_session_captures() {
  static const std::vector<std::string> keep = {"AU01_L", "AU01_R", "AU01_L+AU01_R"};
  return keep;
}

// The small session in a fresh folder (test::temp_dir(tag)); returns the folder.
inline std::string make_small_session(const std::string& tag = "broken") {
  namespace fs = std::filesystem;
  using nlohmann::json;
  const std::string demo = demo_dir();
  const auto& keep = small_session_captures();
  const std::string d = temp_dir(tag);
  fs::create_directories(d + "/scans");
  fs::copy_file(demo + "/template.obj", d + "/template.obj");
  fs::copy_file(demo + "/template.markers.json", d + "/template.markers.json");
  std::vector<std::string> files = {"neutral"};
  files.insert(files.end(), keep.begin(), keep.end());
  for (const std::string& n : files) {
    fs::copy_file(demo + "/scans/" + n + ".ply", d + "/scans/" + n + ".ply");
    fs::copy_file(demo + "/scans/" + n + ".markers.json", d + "/scans/" + n + ".markers.json");
  }
  json j = io::read_json(demo + "/session.json");
  json shapes = json::array(), scans = json::array();
  for (const auto& s : j["shapes"])
    if (s["name"] == "AU01_L" || s["name"] == "AU01_R") shapes.push_back(s);
  for (const auto& s : j["scans"])
    if (std::find(keep.begin(), keep.end(), s["name"].get<std::string>()) != keep.end()) scans.push_back(s);
  j["shapes"] = shapes;
  j["scans"] = scans;
  j["correctives"] = json::parse(R"([["AU01_L", "AU01_R"]])");
  spit(d + "/session.json", j.dump(1));
  return d;
}

// Appends a fin to an OBJ template: one more face on an edge that two of its faces already share (a
// non-manifold edge). Returns false when the template has no such edge.
inline bool add_fin_to_template(const std::string& obj_path) {
  const Mesh t = io::read_obj(obj_path);
  std::map<std::pair<int, int>, int> uses;
  for (Eigen::Index f = 0; f < t.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) ++uses[std::minmax(t.F(f, k), t.F(f, (k + 1) % 3))];
  for (const auto& [e, n] : uses) {
    if (n != 2) continue;
    const Eigen::Vector3d tip = 0.5 * (t.vertex(e.first) + t.vertex(e.second)) + Eigen::Vector3d(0, 0, 5);
    std::string s = slurp(obj_path);
    s += "v " + io::format_double(tip.x()) + " " + io::format_double(tip.y()) + " " + io::format_double(tip.z()) + "\n";
    s += "f " + std::to_string(e.first + 1) + " " + std::to_string(e.second + 1) + " " + std::to_string(t.num_vertices() + 1) + "\n";
    spit(obj_path, s);
    return true;
  }
  return false;
}

}  // namespace superpose::test
