#include "export_test_util.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/facs.hpp"
#include "support/fixtures.hpp"

#include <array>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <random>
#include <stdexcept>

namespace fs = std::filesystem;
using nlohmann::json;

namespace superpose::test {

const Rig& demo_gt_rig() {
  static const Rig rig = [] {
    const std::string ds = std::string(SUPERPOSE_DATASETS) + "/ict-demo";
    io::ReadMeshOptions ro;
    ro.compute_normals = false;
    ro.allow_empty = true;  // gt meshes are vertex lists
    const Mesh tmpl = io::read_obj(ds + "/template.obj", ro);
    Rig r;
    r.neutral = tmpl;
    r.neutral.V = io::read_obj(ds + "/gt/neutral.obj", ro).V;
    const json s = io::read_json(ds + "/session.json");
    auto pos = [&](const std::string& f) {
      const RowMatrix3d V = io::read_obj(f, ro).V;
      if (V.rows() != r.neutral.V.rows()) throw std::runtime_error(f + ": vertex count differs from the neutral's");
      return V;
    };
    for (const auto& sh : s.at("shapes")) {
      Shape x;
      x.name = sh.at("name").get<std::string>();
      x.label = sh.value("label", x.name);
      x.delta = pos(ds + "/gt/shapes/" + x.name + ".obj") - r.neutral.V;
      r.shapes.push_back(std::move(x));
    }
    for (const auto& c : s.at("correctives")) {
      Corrective x;
      x.members = c.get<std::vector<std::string>>();
      for (const auto& m : x.members) x.member_indices.push_back(r.shape_index(m));
      x.delta = pos(ds + "/gt/correctives/" + x.name() + ".obj") - r.neutral.V;
      r.correctives.push_back(std::move(x));
    }
    r.rule = Rule::product;
    return r;
  }();
  return rig;
}

std::vector<Activations> demo_cases(const Rig& rig, int random_cases) {
  const json s = io::read_json(std::string(SUPERPOSE_DATASETS) + "/ict-demo/session.json");
  std::vector<Activations> out;
  for (const auto& sc : s.at("scans")) out.push_back(sc.at("activations").get<Activations>());
  const size_t n = out.size();
  for (size_t i = 0; i < n; ++i) {
    Activations a = out[i];
    for (auto& [k, v] : a) v *= 0.6;
    out.push_back(a);
  }
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int i = 0; i < random_cases; ++i) {
    Activations a;
    for (const auto& sh : rig.shapes) a[sh.name] = u(rng);
    out.push_back(a);
  }
  return out;
}

Rig synthetic_rig(const std::vector<std::string>& names, const std::vector<std::vector<std::string>>& correctives, bool uvs,
                  Rule rule, int n) {
  Rig r;
  r.neutral = make_grid(n, n, 2.0);
  r.neutral.V.col(2) = (r.neutral.V.col(0).array() * 0.05).sin() * 3.0;
  r.neutral.V.rowwise() += Eigen::RowVector3d(812.3, -1204.7, 1530.2);  // far from the origin, as scans are
  const int nv = r.neutral.num_vertices();
  if (uvs) {
    // Per-corner UVs with a seam down the middle column: corners of faces right of it use a shifted copy.
    r.neutral.UV.resize(2 * nv, 2);
    for (int i = 0; i < nv; ++i) {
      r.neutral.UV.row(i) << r.neutral.V(i, 0) / 100.0, r.neutral.V(i, 1) / 100.0;
      r.neutral.UV.row(nv + i) = r.neutral.UV.row(i) + Eigen::RowVector2d(0.5, 0.0);
    }
    r.neutral.FUV = r.neutral.F;
    const double mid = r.neutral.V.col(0).mean();
    for (int f = 0; f < r.neutral.num_faces(); ++f) {
      const double cx = (r.neutral.V(r.neutral.F(f, 0), 0) + r.neutral.V(r.neutral.F(f, 1), 0) + r.neutral.V(r.neutral.F(f, 2), 0)) / 3;
      if (cx > mid)
        for (int k = 0; k < 3; ++k) r.neutral.FUV(f, k) += nv;
    }
  }
  const Eigen::Vector3d lo = r.neutral.V.colwise().minCoeff(), hi = r.neutral.V.colwise().maxCoeff();
  for (size_t k = 0; k < names.size(); ++k) {
    Shape s;
    s.name = names[k];
    const std::string l = facs_label(s.name);
    s.label = l.empty() ? "Synthetic " + s.name : l;
    const double t = (static_cast<double>(k) + 0.5) / static_cast<double>(names.size());
    const Eigen::Vector3d c(lo.x() + t * (hi.x() - lo.x()), lo.y() + (0.3 + 0.4 * t) * (hi.y() - lo.y()), lo.z());
    s.delta = RowMatrix3d::Zero(nv, 3);
    for (int i = 0; i < nv; ++i) {
      Eigen::Vector3d q = r.neutral.vertex(i);
      q.z() = c.z();
      s.delta.row(i) = bump(q, c, 6.0, Eigen::Vector3d(0.3, -0.2, 1.0 + 0.1 * static_cast<double>(k))).transpose();
    }
    r.shapes.push_back(std::move(s));
  }
  for (size_t c = 0; c < correctives.size(); ++c) {
    Corrective x;
    x.members = correctives[c];
    for (const auto& m : x.members) x.member_indices.push_back(r.shape_index(m));
    x.delta = RowMatrix3d::Zero(nv, 3);
    for (int i = 0; i < nv; ++i) {
      double w = 1.0;
      for (int m : x.member_indices) w *= std::min(1.0, 2.0 * r.shapes[static_cast<size_t>(m)].delta.row(i).norm());
      x.delta.row(i) << -0.25 * w, 0.125 * w * static_cast<double>(c + 1), -0.5 * w;
    }
    r.correctives.push_back(std::move(x));
  }
  r.rule = rule;
  return r;
}

int run_command(const std::string& command, std::string* output, bool with_stderr) {
  const std::string cmd = command + (with_stderr ? " 2>&1" : "");
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return -1;
  std::array<char, 4096> buf{};
  std::string out;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int st = ::pclose(p);
  if (output) *output = out;
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

bool on_path(const std::string& exe) { return run_command("command -v " + exe + " >/dev/null") == 0; }

void write_cases(const std::string& path, const std::vector<Activations>& cases) {
  json j = json::array();
  for (const auto& c : cases) j.push_back(c);
  io::write_json(path, j);
}

std::vector<RowMatrix3d> read_f64_cases(const std::string& path, size_t cases, Eigen::Index rows) {
  const std::string b = io::read_file(path);
  const size_t per = static_cast<size_t>(rows) * 3 * sizeof(double);
  if (b.size() != per * cases)
    throw std::runtime_error(path + ": " + std::to_string(b.size()) + " bytes, expected " + std::to_string(per * cases));
  std::vector<RowMatrix3d> out(cases, RowMatrix3d(rows, 3));
  for (size_t c = 0; c < cases; ++c) std::memcpy(out[c].data(), b.data() + c * per, per);
  return out;
}

}  // namespace superpose::test
