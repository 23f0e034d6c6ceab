// Test fixture of tests/apps/test_viewer.mjs: writes the ict-demo ground-truth rig as a rig folder
// (io::write_rig_files) plus, for one capture, an "aligned scan" (the ground-truth rig evaluated
// at that capture, as a point PLY) and a residual file (per-vertex distance in mm of that
// evaluation from the neutral), and expected.json: weight sets with superpose's own corrective
// activations (ActivationPlan::activations), evaluated vertices (evaluate) and their normals
// (vertex_normals) to compare the page with.
// rig/alignment.json holds every capture's true pose (ict-demo gt/rigid), as fit writes its poses:
// `view --session` then shows the session's own scans, posed, for the captures without aligned/.
//
//   view_fixture OUT_DIR
#include "io/export_test_util.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/geometry.hpp"

#include <cstdio>
#include <exception>
#include <random>
#include <stdexcept>

using nlohmann::json;
using namespace superpose;

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: view_fixture OUT_DIR\n");
    return 2;
  }
  try {
    const std::string out = argv[1];
    const Rig& rig = test::demo_gt_rig();
    io::write_rig_files(out + "/rig", rig);
    const ActivationPlan plan = rig.plan();

    // The overlay capture: the first one with two members (a corrective is active).
    const Session session = io::read_session(std::string(SUPERPOSE_DATASETS) + "/ict-demo/session.json");
    std::string capture;
    Activations capture_w;
    for (const auto& sc : session.scans) {
      if (sc.activations.size() >= 2) {
        capture = sc.name;
        capture_w = sc.activations;
        break;
      }
    }
    if (capture.empty()) throw std::runtime_error("session.json: no capture with two activations");
    const RowMatrix3d x = evaluate(rig, capture_w);
    Mesh scan;
    scan.V = x;  // points only: the page shows a point overlay
    io::make_directories(out + "/rig/aligned");
    io::write_ply(out + "/rig/aligned/" + capture + ".ply", scan);
    // A second capture whose aligned scan is a mesh (faces) and has no residual file: view computes
    // the residual itself (the rig evaluated there lies on that scan: distances ~0).
    std::string mesh_capture;
    for (const auto& sc : session.scans) {
      if (sc.activations.size() == 1) {
        mesh_capture = sc.name;
        Mesh s2 = rig.neutral;
        s2.V = evaluate(rig, sc.activations);
        io::write_ply(out + "/rig/aligned/" + sc.name + ".ply", s2);
        std::printf("%s\n", sc.name.c_str());
        break;
      }
    }
    // The poses, as fit writes them (alignment.json beside the rig), from the demo's ground truth.
    json poses = json::object();
    std::string posed;
    size_t posed_vertices = 0;
    for (const auto& sc : session.scans) {
      const json g = io::read_json(std::string(SUPERPOSE_DATASETS) + "/ict-demo/gt/rigid/" + sc.name + ".json");
      poses[sc.name] = {{"scan_to_neutral", g.at("scan_to_neutral_scan")}};
      if (posed.empty() && sc.name != capture && sc.activations.size() >= 2) {
        posed = sc.name;
        posed_vertices = static_cast<size_t>(io::read_mesh(sc.mesh_path).num_vertices());
      }
    }
    io::write_json(out + "/rig/alignment.json",
                   json{{"convention", "p_neutral = M[:3,:3] p_scan + M[:3,3] (row-major 4x4)"}, {"scans", poses}});
    json dist = json::array();
    for (Eigen::Index i = 0; i < x.rows(); ++i) dist.push_back((x.row(i) - rig.neutral.V.row(i)).norm());
    io::make_directories(out + "/rig/residuals");
    io::write_json(out + "/rig/residuals/" + capture + ".json", json{{"distances_mm", dist}});

    // Weight sets: fractional random weights (every corrective has a non-trivial activation).
    std::mt19937 gen(7);
    std::uniform_real_distribution<double> u(0.05, 0.95);
    json cases = json::array();
    const int probe[] = {0, 1000, 4000, static_cast<int>(rig.neutral.V.rows()) - 1};
    for (int k = 0; k < 4; ++k) {
      Eigen::VectorXd w(static_cast<Eigen::Index>(rig.shapes.size()));
      json wj = json::object();
      for (size_t s = 0; s < rig.shapes.size(); ++s) {
        w[static_cast<Eigen::Index>(s)] = u(gen);
        wj[rig.shapes[s].name] = w[static_cast<Eigen::Index>(s)];
      }
      const Eigen::VectorXd a = plan.activations(w);
      json aj = json::object();
      for (size_t c = 0; c < rig.correctives.size(); ++c) aj[rig.correctives[c].name()] = a[static_cast<Eigen::Index>(c)];
      const RowMatrix3d xe = evaluate(rig, plan, w);
      // The normals of the evaluated mesh (area-weighted, as the exporter computes the neutral's):
      // the page computes them itself (the viewer's .glb has no normal deltas).
      const RowMatrix3d ne = vertex_normals(xe, rig.neutral.F);
      json vj = json::object(), nj = json::object();
      for (int i : probe) {
        vj[std::to_string(i)] = {xe(i, 0), xe(i, 1), xe(i, 2)};
        nj[std::to_string(i)] = {ne(i, 0), ne(i, 1), ne(i, 2)};
      }
      cases.push_back({{"weights", wj}, {"activations", aj}, {"vertices_mm", vj}, {"normals", nj}});
    }
    // The same rig under the other rules: hierarchical drivers read smaller correctives (the
    // evaluation order matters), min drivers take the lowest member weight.
    json rules = json::object();
    for (Rule r : {Rule::hierarchical, Rule::min}) {
      Rig other = rig;
      other.rule = r;
      const std::string dir = out + "/rig-" + to_string(r);
      io::write_rig_files(dir, other);
      const ActivationPlan p = other.plan();
      json rc = json::array();
      for (const auto& c : cases) {
        Eigen::VectorXd w(static_cast<Eigen::Index>(rig.shapes.size()));
        for (size_t s = 0; s < rig.shapes.size(); ++s) w[static_cast<Eigen::Index>(s)] = c["weights"][rig.shapes[s].name];
        const Eigen::VectorXd a = p.activations(w);
        json aj = json::object();
        for (size_t k = 0; k < rig.correctives.size(); ++k) aj[rig.correctives[k].name()] = a[static_cast<Eigen::Index>(k)];
        rc.push_back({{"weights", c["weights"]}, {"activations", aj}});
      }
      rules[to_string(r)] = {{"rig", dir}, {"cases", rc}};
    }
    io::write_json(out + "/expected.json", json{{"capture", capture}, {"mesh_capture", mesh_capture}, {"posed_capture", posed}, {"posed_vertices", posed_vertices},
                                                {"units", rig.units}, {"rule", to_string(rig.rule)},
                                                {"cases", cases}, {"rules", rules}});
    std::printf("%s\n", capture.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "view_fixture: %s\n", e.what());
    return 1;
  }
}
