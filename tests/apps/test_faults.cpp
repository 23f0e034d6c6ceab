// The fault table of docs/robustness.md, the rows that need a fit, an alignment or the process itself: faces
// that a scanner writes but a surface has no use for, empty scans, scans in other units, markers that are
// missing, swapped, duplicated or off, a scan beside the face, another person, the wrong expression, an output
// folder that cannot be written, a full disk and Ctrl-C. Each case starts from the small copy of datasets/ict-demo
// (tests/support/small_session.hpp) and runs the superpose binary; what must hold is the exit code, a message
// naming the file or capture and the problem, and that an earlier rig in the output folder survives intact.
#include "superpose/io/json_util.hpp"
#include "superpose/io/markers_io.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/mesh/rigid.hpp"
#include "superpose/solver/fit_rig.hpp"
#include "support/fixtures.hpp"
#include "support/small_session.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <fcntl.h>
#include <filesystem>
#include <functional>
#include <iterator>
#include <map>
#include <set>
#include <string>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>
#include <vector>

namespace fs = std::filesystem;
using nlohmann::json;
using namespace superpose;
using test::slurp;
using test::spit;

namespace {

struct Proc {
  int code = -1;  // exit code; 128 + signal when killed by one
  std::string out, err;
};

// `superpose ARGS` through sh, stdout and stderr in files of `dir`; `prefix` runs in the shell first
// (e.g. a ulimit).
Proc run(const std::string& args, const std::string& dir, const std::string& prefix = "") {
  const std::string out = dir + "/stdout.txt", err = dir + "/stderr.txt";
  const std::string cmd = prefix + (prefix.empty() ? "" : "; ") + "exec " + SUPERPOSE_BINARY + " " + args + " >'" + out +
                          "' 2>'" + err + "'";
  const int st = std::system(cmd.c_str());
  Proc r;
  r.code = WIFSIGNALED(st) ? 128 + WTERMSIG(st) : WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

bool has(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// Every file under `root` with its bytes, by relative path.
std::map<std::string, std::string> tree(const std::string& root) {
  std::map<std::string, std::string> t;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) t[fs::relative(e.path(), root).string()] = slurp(e.path().string());
  return t;
}

// Leftovers of a staged output beside `out`: .NAME.partial-PID (and .old).
std::vector<std::string> partials_beside(const std::string& out) {
  std::vector<std::string> found;
  const fs::path p(out);
  const std::string prefix = "." + p.filename().string() + ".partial";
  for (const auto& e : fs::directory_iterator(p.parent_path()))
    if (e.path().filename().string().rfind(prefix, 0) == 0) found.push_back(e.path().string());
  return found;
}

Mesh read_scan(const std::string& d, const std::string& name) { return io::read_ply(d + "/scans/" + name + ".ply"); }
void write_scan(const std::string& d, const std::string& name, const Mesh& m) {
  io::WriteMeshOptions o;
  o.normals = false;
  io::write_ply(d + "/scans/" + name + ".ply", m, o);
}
MarkerSet read_scan_markers(const std::string& d, const std::string& name) {
  return io::read_markers(d + "/scans/" + name + ".markers.json");
}
void write_scan_markers(const std::string& d, const std::string& name, const MarkerSet& m) {
  io::write_markers(d + "/scans/" + name + ".markers.json", m);
}

// Another face for capture `name`: its scan and markers stretched 8 % across and squashed 6 % in depth about
// its markers' centre.
void make_another_person(const std::string& d, const std::string& name) {
  Mesh m = read_scan(d, name);
  MarkerSet mk = read_scan_markers(d, name);
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& [n, p] : mk) c += p;
  c /= static_cast<double>(mk.size());
  const Eigen::Vector3d s(1.08, 1.0, 0.94);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    m.V.row(i) = (c + s.cwiseProduct(m.V.row(i).transpose() - c)).transpose();
  for (auto& [n, p] : mk) p = c + s.cwiseProduct(p - c);
  write_scan(d, name, m);
  write_scan_markers(d, name, mk);
}

// The scan_to_neutral pose of a capture in an alignment.json.
Eigen::Matrix4d pose_of(const std::string& alignment_json, const std::string& capture) {
  const json j = io::read_json(alignment_json);
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = j["scans"][capture]["scan_to_neutral"][static_cast<size_t>(r)][static_cast<size_t>(c)];
  return M;
}

// Largest distance between a mesh's vertices moved by two poses.
double pose_difference_mm(const Mesh& m, const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  double worst = 0;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Eigen::Vector4d p(m.V(i, 0), m.V(i, 1), m.V(i, 2), 1.0);
    worst = std::max(worst, ((a - b) * p).head<3>().norm());
  }
  return worst;
}

// Largest vertex distance between the same target of two rigs.
double target_difference_mm(const std::string& rig_a, const std::string& rig_b, const std::string& file) {
  const Mesh a = io::read_obj(rig_a + "/" + file), b = io::read_obj(rig_b + "/" + file);
  EXPECT_EQ(a.V.rows(), b.V.rows());
  if (a.V.rows() != b.V.rows()) return 1e9;
  return (a.V - b.V).rowwise().norm().maxCoeff();
}

// RMS over the vertices of the distance between the same target of two rigs.
double target_rms_mm(const std::string& rig_a, const std::string& rig_b, const std::string& file) {
  const Mesh a = io::read_obj(rig_a + "/" + file), b = io::read_obj(rig_b + "/" + file);
  EXPECT_EQ(a.V.rows(), b.V.rows());
  if (a.V.rows() != b.V.rows() || a.V.rows() == 0) return 1e9;
  return std::sqrt((a.V - b.V).rowwise().squaredNorm().mean());
}

const char* kFitArgs = " --export none --no-report --threads 2";

// One clean fit and one clean alignment of the small session, shared by the cases that compare with them
// or need an earlier rig in the output folder.
class Faults : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    clean_ = new std::string(test::make_small_session("faults-clean"));
    const Proc f = run("fit " + *clean_ + "/session.json --out " + *clean_ + "/rig" + kFitArgs, *clean_);
    ASSERT_EQ(f.code, 0) << f.err;
    const Proc a = run("align " + *clean_ + "/session.json --out " + *clean_ + "/align --threads 2", *clean_);
    ASSERT_EQ(a.code, 0) << a.err;
  }
  static void TearDownTestSuite() {
    fs::remove_all(*clean_);
    delete clean_;
    clean_ = nullptr;
  }
  static const std::string& clean() { return *clean_; }
  static std::string clean_rig() { return *clean_ + "/rig"; }
  // A folder holding a copy of the clean rig as `rig`, the output of the next run.
  static std::string earlier_rig_in(const std::string& dir) {
    fs::copy(clean_rig(), dir + "/rig", fs::copy_options::recursive);
    return dir + "/rig";
  }

 private:
  static std::string* clean_;
};
std::string* Faults::clean_ = nullptr;

}  // namespace

// ---------------------------------------------------------------------------------------------- meshes

TEST_F(Faults, ZeroAreaAndDuplicateFacesInAScanFitAsTheCleanScan) {
  const std::string d = test::make_small_session("faults-degenerate");
  Mesh m = read_scan(d, "AU01_R");
  const Eigen::Index nf = m.F.rows();
  // Every 20th face gets a collapsed twin (two corners on one vertex) and a copy; a few sliver faces of three
  // collinear points are added on new vertices.
  std::vector<Eigen::RowVector3i> extra;
  for (Eigen::Index f = 0; f < nf; f += 20) {
    extra.emplace_back(m.F(f, 0), m.F(f, 0), m.F(f, 1));
    extra.push_back(m.F.row(f));
  }
  const Eigen::Index nv = m.V.rows();
  m.V.conservativeResize(nv + 3, 3);
  const Eigen::RowVector3d a = m.V.row(0), b = m.V.row(1);
  m.V.row(nv) = a;
  m.V.row(nv + 1) = 0.5 * (a + b);
  m.V.row(nv + 2) = b;
  extra.emplace_back(static_cast<int>(nv), static_cast<int>(nv + 1), static_cast<int>(nv + 2));
  m.F.conservativeResize(nf + static_cast<Eigen::Index>(extra.size()), 3);
  for (size_t i = 0; i < extra.size(); ++i) m.F.row(nf + static_cast<Eigen::Index>(i)) = extra[i];
  write_scan(d, "AU01_R", m);

  const Proc r = run("fit " + d + "/session.json --out " + d + "/rig" + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  // Read as they were, the collapsed and repeated faces moved the shapes by up to 2 mm and the neutral by 1 mm
  // (their edges read as borders); the reader drops them and says so.
  const std::string dropped = "warning: " + d + "/scans/AU01_R.ply: dropped " + std::to_string(extra.size() / 2) +
                              " faces with a repeated vertex and " + std::to_string(extra.size() / 2) +
                              " faces that repeat an earlier face (of " + std::to_string(m.F.rows()) + " triangles)";
  EXPECT_TRUE(has(r.err, dropped)) << r.err;
  const Rig rig = io::read_rig(d + "/rig");
  EXPECT_TRUE(rig.neutral.V.allFinite());
  for (const std::string f : {"shapes/AU01_R.obj", "shapes/AU01_L.obj", "correctives/AU01_L+AU01_R.obj", "neutral.obj"}) {
    const double diff = target_difference_mm(clean_rig(), d + "/rig", f);
    EXPECT_LT(diff, 0.05) << f << " moved by " << diff << " mm with degenerate and duplicate faces in the scan";
  }
  fs::remove_all(d);
}

TEST_F(Faults, DegenerateAndNonManifoldTemplateGivesAFiniteRigAndAWarning) {
  const std::string d = test::make_small_session("faults-template");
  // A fin (a third face on an edge two faces already share) and two faces of zero area on existing vertices.
  ASSERT_TRUE(test::add_fin_to_template(d + "/template.obj"));
  std::string obj = slurp(d + "/template.obj");
  obj += "f 1 1 2\nf 5 6 5\n";
  spit(d + "/template.obj", obj);
  const Proc r = run("fit " + d + "/session.json --out " + d + "/rig" + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, "warning: " + d + "/template.obj: the template is not a manifold surface (")) << r.err;
  EXPECT_TRUE(has(r.err, "warning: " + d + "/template.obj: dropped 2 faces with a repeated vertex (of ")) << r.err;
  const Rig rig = io::read_rig(d + "/rig");
  EXPECT_TRUE(rig.neutral.V.allFinite());
  for (const auto& s : rig.shapes) EXPECT_TRUE(s.delta.allFinite()) << s.name;
  for (const auto& c : rig.correctives) EXPECT_TRUE(c.delta.allFinite());
  fs::remove_all(d);
}

TEST_F(Faults, EmptyScansWithAValidHeader) {
  const std::string d = test::make_small_session("faults-empty");
  spit(d + "/scans/AU01_L.ply",
       "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
       "element face 0\nproperty list uchar int vertex_indices\nend_header\n");
  Proc r = run("info " + d + "/session.json", d);
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_TRUE(has(r.err, d + "/scans/AU01_L.ply: no vertices (empty mesh)")) << r.err;
  // A point cloud: vertices and no faces.
  spit(d + "/scans/AU01_L.ply",
       "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
       "element face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n");
  r = run("fit " + d + "/session.json --out " + d + "/rig" + kFitArgs, d);
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_TRUE(has(r.err, d + "/scans/AU01_L.ply: no faces (expected a triangle mesh, not a point cloud)")) << r.err;
  EXPECT_FALSE(fs::exists(d + "/rig"));
  EXPECT_TRUE(partials_beside(d + "/rig").empty());
  fs::remove_all(d);
}

// ---------------------------------------------------------------------------------------------- units

TEST_F(Faults, ScanInCentimetresOrMetresInAMillimetreSessionIsRefused) {
  for (const auto& [units, factor] : std::vector<std::pair<std::string, double>>{{"cm", 0.1}, {"m", 0.001}}) {
    SCOPED_TRACE(units);
    const std::string d = test::make_small_session("faults-units");
    Mesh m = read_scan(d, "AU01_L");
    m.V *= factor;
    write_scan(d, "AU01_L", m);
    MarkerSet mk = read_scan_markers(d, "AU01_L");
    for (auto& [name, p] : mk) p *= factor;
    write_scan_markers(d, "AU01_L", mk);
    // info lists it among what looks wrong.
    const Proc i = run("info " + d + "/session.json", d);
    EXPECT_EQ(i.code, 0) << i.err;
    EXPECT_TRUE(has(i.out, "capture AU01_L: its markers are ")) << i.out;
    EXPECT_TRUE(has(i.out, "times the neutral's size (a scan in other units?")) << i.out;
    // and so does info --json, with the scale it measured.
    const Proc ij = run("info --json " + d + "/session.json", d);
    EXPECT_EQ(ij.code, 0) << ij.err;
    const json report = json::parse(ij.out);
    bool listed = false;
    for (const auto& p : report["looks_wrong"]) listed = listed || has(p.get<std::string>(), "capture AU01_L: its markers are ");
    EXPECT_TRUE(listed) << report["looks_wrong"].dump();
    for (const auto& c : report["captures"])
      EXPECT_NEAR(c["marker_scale_to_neutral"].get<double>(), c["name"] == "AU01_L" ? factor : 1.0, 0.02 * (c["name"] == "AU01_L" ? factor : 1.0))
          << c["name"];
    // fit refuses it before fitting anything, naming the capture and its markers file; an earlier rig stays.
    const std::string out = earlier_rig_in(d);
    const auto before = tree(out);
    const Proc f = run("fit " + d + "/session.json --out " + out + kFitArgs, d);
    EXPECT_EQ(f.code, 3) << f.err;
    EXPECT_TRUE(has(f.err, d + "/scans/AU01_L.markers.json: capture AU01_L: its marker distances are ")) << f.err;
    EXPECT_TRUE(has(f.err, "in other units than the session (mm)")) << f.err;
    EXPECT_EQ(tree(out), before);
    EXPECT_TRUE(partials_beside(out).empty());
    fs::remove_all(d);
  }
}

// ---------------------------------------------------------------------------------------------- markers

TEST_F(Faults, MarkersMissingSwappedDuplicatedOrOffDoNotMoveThePose) {
  const Mesh scan = read_scan(clean(), "AU01_L");
  const Eigen::Matrix4d clean_pose = pose_of(clean() + "/align/alignment.json", "AU01_L");
  struct Case {
    const char* name;
    std::function<void(MarkerSet&)> breakit;
  };
  const std::vector<Case> cases = {
      {"half the markers missing",
       [](MarkerSet& m) {
         int k = 0;
         for (auto it = m.begin(); it != m.end();) it = (k++ % 2) ? m.erase(it) : std::next(it);
       }},
      {"two markers swapped",
       [](MarkerSet& m) {
         std::swap(m.at("mk_forehead_L"), m.at("mk_forehead_R"));
       }},
      {"one marker placed on another (duplicated position)",
       [](MarkerSet& m) { m.at("mk_temple_L") = m.at("mk_forehead_C"); }},
      {"one marker 50 mm off", [](MarkerSet& m) { m.at("mk_nose_bridge") += Eigen::Vector3d(50, 0, 0); }},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string d = test::make_small_session("faults-markers");
    MarkerSet m = read_scan_markers(d, "AU01_L");
    ASSERT_GE(m.size(), 6u);
    c.breakit(m);
    write_scan_markers(d, "AU01_L", m);
    const Proc r = run("align " + d + "/session.json --out " + d + "/align --threads 2", d);
    ASSERT_EQ(r.code, 0) << r.err;
    const double diff = pose_difference_mm(scan, clean_pose, pose_of(d + "/align/alignment.json", "AU01_L"));
    EXPECT_LT(diff, 0.05) << c.name << ": the pose moved by " << diff << " mm\n" << r.err;
    fs::remove_all(d);
  }
}

// ---------------------------------------------------------------------------------------------- captures

TEST_F(Faults, AScanFarNoisierThanTheOthersIsFlaggedAndTheCleanOnesAreNot) {
  // alignment.json carries each capture's noise as the alignment sees it; one scan with 0.4 mm of
  // extra noise scatters several times the others' and is flagged, the rest are not.
  const json clean_j = io::read_json(clean() + "/align/alignment.json");
  for (const auto& [name, a] : clean_j["scans"].items()) {
    const double noise = a["noise_mm"], rms = a["rms_mm"];
    EXPECT_GT(noise, 0.5 * rms) << name;
    EXPECT_LT(noise, 1.5 * rms) << name;
    EXPECT_TRUE(a["flags"].empty()) << name << ": " << a["flags"].dump();
  }
  const std::string d = test::make_small_session("faults-noisier");
  Mesh m = read_scan(d, "AU01_R");
  test::add_noise(m, 0.4, 5);
  write_scan(d, "AU01_R", m);
  const Proc r = run("align " + d + "/session.json --out " + d + "/align --threads 2", d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, "AU01_R")) << r.err;
  const json j = io::read_json(d + "/align/alignment.json");
  for (const auto& [name, a] : j["scans"].items()) {
    bool scatters = false;
    for (const auto& f : a["flags"]) scatters = scatters || f.get<std::string>().find("static skin scatters") != std::string::npos;
    EXPECT_EQ(scatters, name == "AU01_R") << name << ": noise " << a["noise_mm"] << ", " << a["flags"].dump();
  }
  fs::remove_all(d);
}

TEST_F(Faults, ARaggedScanBorderIsWeighedDownAndRecorded) {
  // One scan's border ring gets 1 mm of extra noise per axis (the next ring 0.5): its two rings
  // weigh by their noise (fitting.md section 2), the progress line names it and rig.json records
  // it for that capture only. The clean scans' borders pull fully. (What the weights buy is
  // measured on the synthetic head in test_fit and on ict-dev's ragged-border copy.)
  const json clean_j = io::read_json(clean_rig() + "/rig.json");
  for (const auto& c : clean_j["residuals"]["captures"]) EXPECT_EQ(c.value("scan_border_rings", -1), 0) << c.dump();
  EXPECT_EQ(clean_j["fit"]["neutral"].value("scan_border_rings", -1), 0);
  const std::string d = test::make_small_session("faults-ragged");
  Mesh m = read_scan(d, "AU01_R");
  test::roughen_border(m, 1.0, 6);
  write_scan(d, "AU01_R", m);
  const Proc r = run("fit " + d + "/session.json --out " + d + "/rig" + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, "scans have borders rougher than their inside") && has(r.err, "AU01_R (2)")) << r.err;
  const json j = io::read_json(d + "/rig/rig.json");
  for (const auto& c : j["residuals"]["captures"])
    EXPECT_EQ(c.value("scan_border_rings", -1), c.value("name", std::string()) == "AU01_R" ? 2 : 0) << c.dump();
  EXPECT_TRUE(io::read_rig(d + "/rig").neutral.V.allFinite());
  fs::remove_all(d);
}

TEST_F(Faults, ScanThatDoesNotOverlapTheNeutralIsRefused) {
  const std::string d = test::make_small_session("faults-overlap");
  Mesh m = read_scan(d, "AU01_R");
  m.V.col(0).array() += 400.0;  // the surface beside the face; the markers where they were
  write_scan(d, "AU01_R", m);
  const std::string out = earlier_rig_in(d);
  const auto before = tree(out);
  const Proc r = run("fit " + d + "/session.json --out " + out + kFitArgs, d);
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_TRUE(has(r.err, "warning: alignment of AU01_R: ICP found too few correspondences (does the scan overlap the neutral?)"))
      << r.err;
  EXPECT_TRUE(has(r.err, "superpose: error: 1 capture off the neutral:\n  " + d +
                             "/scans/AU01_R.ply: capture AU01_R: the scan does not overlap the neutral")) << r.err;
  EXPECT_EQ(tree(out), before);
  EXPECT_TRUE(partials_beside(out).empty());
  fs::remove_all(d);
}

// Another face (make_another_person) as capture AU01_L. The alignment warns; the fit names the capture and its file (its scan does not match the neutral where
// AU01_L moves no skin), lists it in rig.json identity_flags and, with --drop-bad, leaves it out: the shapes
// fitted from the other captures stay close to the clean fit.
TEST_F(Faults, ScanOfAnotherPersonIsFlaggedAndDroppedWithDropBad) {
  const std::string d = test::make_small_session("faults-person");
  make_another_person(d, "AU01_L");
  Proc r = run("align " + d + "/session.json --out " + d + "/align --threads 2", d);
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, "warning: alignment of AU01_L: ")) << r.err;
  EXPECT_FALSE(has(r.err, "warning: alignment of AU01_R: ")) << r.err;

  const std::string flagged = "warning: capture AU01_L (" + d + "/scans/AU01_L.ply): its scan does not match the neutral "
                              "where none of its actions moves skin (outside the face, cheeks, mouth, chin";
  // Without --drop-bad: a warning, the capture is still used.
  r = run("fit " + d + "/session.json --out " + d + "/rig" + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, flagged)) << r.err;
  EXPECT_TRUE(has(r.err, "is capture AU01_L a scan of another person? (--drop-bad leaves it out)")) << r.err;
  EXPECT_FALSE(has(r.err, "capture AU01_R (")) << r.err;
  EXPECT_FALSE(has(r.err, "capture AU01_L+AU01_R (")) << r.err;
  json rig = io::read_json(d + "/rig/rig.json");
  ASSERT_EQ(rig["identity_flags"].size(), 1u) << rig["identity_flags"].dump();
  const json& f = rig["identity_flags"][0];
  EXPECT_EQ(f["capture"], "AU01_L");
  EXPECT_EQ(f["file"], d + "/scans/AU01_L.ply");
  EXPECT_GT(f["static_misfit_sigmas"].get<double>(), 10.0) << f.dump();  // the same person stays under 2.2
  EXPECT_GT(f["static_misfit_mm"].get<double>(), 0.5) << f.dump();
  EXPECT_TRUE(rig["dropped_captures"].empty());

  // With --drop-bad: named, dropped, and the rest of the rig is the clean one's.
  r = run("fit " + d + "/session.json --out " + d + "/rig-drop --drop-bad" + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, flagged)) << r.err;
  EXPECT_TRUE(has(r.err, "is capture AU01_L a scan of another person? (dropped)")) << r.err;
  EXPECT_TRUE(has(r.out, "dropped: AU01_L (left out of the fit by --drop-bad)")) << r.out;
  rig = io::read_json(d + "/rig-drop/rig.json");
  EXPECT_EQ(rig["dropped_captures"], json::array({"AU01_L"})) << rig["dropped_captures"].dump();
  EXPECT_EQ(rig["identity_flags"].size(), 1u);
  // RMS over the vertices to the clean fit (scan noise 0.15 mm per axis). Measured 2026-12-14: the neutral
  // 0.070 mm with AU01_L dropped / 0.195 mm with it used, AU01_R 0.061 / 0.191, AU01_L (when dropped, fitted
  // from AU01_L+AU01_R alone) 0.20 / 3.2 mm; with session 4's stiff phase AU01_R 0.066 / 0.189, AU01_L 0.24 / 5.8.
  // Since the neutral refinement's consensus over the neutral scan's holes (results 2026-12-15.2; it
  // needs 3 captures that agree) the clean fit refines those holes from its three captures and the
  // refit with two cannot: neutral 0.129 / 0.211, AU01_R 0.107 / 0.203, AU01_L 0.22 / 4.4.
  // Since the chord lift (results 2026-12-20.7) the other person's scan harms the neutral less and
  // the gap of the holes stays: neutral 0.145 / 0.186, AU01_R 0.115 / 0.184, AU01_L 0.26 / 4.6.
  for (const std::string file : {"neutral.obj", "shapes/AU01_R.obj", "shapes/AU01_L.obj"}) {
    const double kept = target_rms_mm(clean_rig(), d + "/rig-drop", file), used = target_rms_mm(clean_rig(), d + "/rig", file);
    std::printf("%s: %.3f mm RMS from the clean fit with AU01_L dropped, %.3f mm with it used\n", file.c_str(), kept, used);
    EXPECT_LT(kept, file == "shapes/AU01_L.obj" ? 0.5 : 0.16) << file;
    if (file != "shapes/AU01_L.obj") {
      EXPECT_LT(kept, (file == "neutral.obj" ? 0.85 : 0.75) * used) << file;
    }
    if (file == "shapes/AU01_L.obj") {
      EXPECT_GT(used, 1.0) << "the other person's scan no longer harms AU01_L?";
    }
  }
  // The clean session raises no identity flag.
  const auto clean_json = io::read_json(clean_rig() + "/rig.json");
  EXPECT_TRUE(clean_json["identity_flags"].empty()) << clean_json["identity_flags"].dump();
  fs::remove_all(d);

  // The same face as the combination capture: no shape of its own for check_activations to judge; this check
  // names it.
  const std::string e = test::make_small_session("faults-person-combination");
  make_another_person(e, "AU01_L+AU01_R");
  r = run("fit " + e + "/session.json --out " + e + "/rig --drop-bad" + kFitArgs, e);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, "warning: capture AU01_L+AU01_R (" + e + "/scans/AU01_L+AU01_R.ply): its scan does not match the "
                         "neutral where none of its actions moves skin")) << r.err;
  EXPECT_TRUE(has(r.out, "dropped: AU01_L+AU01_R (left out of the fit by --drop-bad)")) << r.out;
  rig = io::read_json(e + "/rig/rig.json");
  EXPECT_EQ(rig["dropped_captures"], json::array({"AU01_L+AU01_R"})) << rig["dropped_captures"].dump();
  EXPECT_TRUE(rig["activation_flags"].empty()) << rig["activation_flags"].dump();
  for (const std::string file : {"shapes/AU01_L.obj", "shapes/AU01_R.obj"})
    EXPECT_LT(target_rms_mm(clean_rig(), e + "/rig", file), 0.15) << file;  // 0.11 since the hole consensus (above)
  fs::remove_all(e);
}

// ---------------------------------------------------------------------------------------------- outputs

TEST_F(Faults, UnwritableOutputFolder) {
  const std::string d = test::make_small_session("faults-unwritable");
  spit(d + "/a-file", "x");
  Proc r = run("fit " + d + "/session.json --out " + d + "/a-file/rig" + kFitArgs, d);
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_TRUE(has(r.err, d + "/a-file: cannot create folder")) << r.err;
  // A file system nobody can create files in (root ignores permission bits, so a chmod would not do).
  r = run("fit " + d + "/session.json --out /proc/superpose-fault-test" + kFitArgs, d);
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_TRUE(has(r.err, "/proc/superpose-fault-test: cannot create output folder beside it")) << r.err;
  fs::remove_all(d);
}

TEST_F(Faults, FullDiskFailsWithoutTouchingTheEarlierRig) {
  // RLIMIT_FSIZE of 64 KiB with SIGXFSZ ignored: a write past it fails with EFBIG as on a full disk; the
  // first mesh of the rig is bigger than that.
  const std::string d = test::make_small_session("faults-full");
  const std::string out = earlier_rig_in(d);
  const auto before = tree(out);
  const Proc r = run("fit " + d + "/session.json --out " + out + kFitArgs, d, "trap '' XFSZ; ulimit -f 64");
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_TRUE(has(r.err, "superpose: error: ")) << r.err;
  EXPECT_TRUE(has(r.err, "write failed (File too large)")) << r.err;
  EXPECT_TRUE(has(r.err, d + "/.rig.partial-")) << "the message names the file: " << r.err;
  EXPECT_EQ(tree(out), before);
  EXPECT_TRUE(partials_beside(out).empty());
  fs::remove_all(d);
}

TEST_F(Faults, CtrlCMidFitExits130AndKeepsTheEarlierRig) {
  // SIGINT at three points: while aligning, while fitting the neutral, while fitting the muscles.
  for (const std::string after : {"[align 1/", "[align] done", "[neutral]"}) {
    SCOPED_TRACE(after);
    const std::string d = test::make_small_session("faults-sigint");
    const std::string out = earlier_rig_in(d);
    const auto before = tree(out);
    const std::string log = d + "/log.txt";
    const std::string session = d + "/session.json";
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      ::execl(SUPERPOSE_BINARY, SUPERPOSE_BINARY, "fit", session.c_str(), "--out", out.c_str(), "--export", "none",
              "--no-report", "--threads", "2", static_cast<char*>(nullptr));
      ::_exit(127);
    }
    int st = 0;
    bool exited = false;
    const auto t0 = std::chrono::steady_clock::now();
    while (!has(slurp(log), after)) {
      if (::waitpid(pid, &st, WNOHANG) == pid) {
        exited = true;
        break;
      }
      ASSERT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(300));
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    ASSERT_FALSE(exited) << "the fit ended before '" << after << "':\n" << slurp(log);
    ::kill(pid, SIGINT);
    ASSERT_EQ(::waitpid(pid, &st, 0), pid);
    ASSERT_TRUE(WIFEXITED(st)) << "killed by signal " << WTERMSIG(st);
    const std::string text = slurp(log);
    EXPECT_EQ(WEXITSTATUS(st), 130) << text;
    EXPECT_TRUE(has(text, "superpose: error: interrupted; outputs of this run were not put in place")) << text;
    EXPECT_EQ(tree(out), before) << "the earlier rig changed";
    EXPECT_TRUE(partials_beside(out).empty());
    fs::remove_all(d);
  }
}

// ------------------------------------------------------------------------------ wrong expression

// The scans of AU01_L and AU01_R exchanged (the side mislabelled): each fitted action moves the
// other side of the face; the fit names both, and --drop-bad leaves them out of the rig.
TEST_F(Faults, CapturesOfTheOtherSideAreFlaggedAndDroppedWithDropBad) {
  const std::string d = test::make_small_session("faults-side");
  fs::rename(d + "/scans/AU01_L.ply", d + "/scans/tmp.ply");
  fs::rename(d + "/scans/AU01_R.ply", d + "/scans/AU01_L.ply");
  fs::rename(d + "/scans/tmp.ply", d + "/scans/AU01_R.ply");
  fs::rename(d + "/scans/AU01_L.markers.json", d + "/scans/tmp.markers.json");
  fs::rename(d + "/scans/AU01_R.markers.json", d + "/scans/AU01_L.markers.json");
  fs::rename(d + "/scans/tmp.markers.json", d + "/scans/AU01_R.markers.json");
  const Proc r = run("fit " + d + "/session.json --out " + d + "/rig --drop-bad" + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, "warning: capture AU01_L: AU01_L moves the actor's right side more")) << r.err;
  EXPECT_TRUE(has(r.err, "warning: capture AU01_R: AU01_R moves the actor's left side more")) << r.err;
  EXPECT_TRUE(has(r.out, "dropped: AU01_L (left out of the fit by --drop-bad)")) << r.out;
  const auto rig = io::read_json(d + "/rig/rig.json");
  ASSERT_TRUE(rig.contains("dropped_captures")) << rig.dump();
  EXPECT_EQ(rig["dropped_captures"].size(), 2u);
  EXPECT_EQ(rig["activation_flags"].size(), 2u);
  // The clean session raises no flag.
  const auto clean_json = io::read_json(clean_rig() + "/rig.json");
  EXPECT_TRUE(clean_json["activation_flags"].empty()) << clean_json["activation_flags"].dump();
  // The stray-motion check's list is recorded with every field (on this sparse session the first
  // muscle fits move skin apart from their actions; the refit holds it still, so the list may be
  // empty: Faults.KeepStrayMotionLeavesTheFirstFitsAndIsRecorded, docs/robustness.md).
  ASSERT_TRUE(clean_json.contains("stray_motion_flags") && clean_json["stray_motion_flags"].is_array()) << clean_json.dump();
  for (const auto& f : clean_json["stray_motion_flags"]) {
    EXPECT_TRUE(f["shape"] == "AU01_L" || f["shape"] == "AU01_R") << f.dump();
    EXPECT_GT(f["motion_mm"].get<double>(), 0.5) << f.dump();
    EXPECT_GT(f["distance_mm"].get<double>(), 20.0) << f.dump();
    EXPECT_NE(f["reason"].get<std::string>().find(f["shape"].get<std::string>() + " also moves skin by"), std::string::npos) << f.dump();
  }
  // The muscles fitted again with a stray patch held still are recorded, each with what was held
  // and the flow targets it lost (RigFitOptions::refit_stray_motion; the list may be empty).
  ASSERT_TRUE(clean_json["fit"].contains("stray_motion_refits") && clean_json["fit"]["stray_motion_refits"].is_array()) << clean_json["fit"].dump();
  // How each field's fit ended, one entry per muscle action and per corrective in rig order.
  const json& fields = clean_json["fit"]["fields"];
  ASSERT_EQ(fields["muscles"].size(), clean_json["shapes"].size()) << fields.dump();
  ASSERT_EQ(fields["correctives"].size(), clean_json["correctives"].size()) << fields.dump();
  for (const char* kind : {"muscles", "correctives"})
    for (size_t i = 0; i < fields[kind].size(); ++i) {
      const json& f = fields[kind][i];
      EXPECT_EQ(f["name"], clean_json[std::string(kind) == "muscles" ? "shapes" : "correctives"][i]["name"]) << f.dump();
      EXPECT_GE(f["iterations"].get<int>(), 1) << f.dump();
      EXPECT_LE(f["stiff_iterations"].get<int>(), f["iterations"].get<int>()) << f.dump();
      EXPECT_FALSE(f["captures"].empty()) << f.dump();
      EXPECT_GT(f["data_rms_mm"].get<double>(), 0.0) << f.dump();
      EXPECT_LT(f["data_rms_mm"].get<double>(), 1.0) << f.dump();
      const double last = f["last_move_mm"].get<double>();
      if (f["stop"] == "converged") {
        EXPECT_LT(last, 2e-3) << f.dump();  // RigFitOptions::convergence_mm
      } else {
        EXPECT_EQ(f["stop"], "max_iterations") << f.dump();
      }
      EXPECT_GE(last, 0.0) << f.dump();
      EXPECT_LE(f["last_move_p95_mm"].get<double>(), last) << f.dump();
      // A corrective's attenuation prior (the sweeps after the first) as it was last estimated.
      if (std::string(kind) == "correctives") {
        ASSERT_TRUE(f.contains("attenuation")) << f.dump();
        const json& a = f["attenuation"];
        std::printf("%s: attenuation %s\n", f["name"].get<std::string>().c_str(), a.dump().c_str());
        EXPECT_LE(std::abs(a["beta"].get<double>()), 1.0) << f.dump();
        EXPECT_LE(std::abs(a["gamma"].get<double>()), 1.0) << f.dump();
        EXPECT_GE(a["r2"].get<double>(), 0.0) << f.dump();
        EXPECT_LE(a["r2"].get<double>(), 1.0) << f.dump();
        // The bundled data's brow pair takes back a share of its members' motion (ict-dev's AU01
        // pair: beta 0.18, gamma 0.01, r^2 0.82; this session 0.17, 0.004, 0.73).
        EXPECT_GT(a["beta"].get<double>(), 0.05) << f.dump();
        EXPECT_GT(a["r2"].get<double>(), 0.5) << f.dump();
      } else {
        EXPECT_FALSE(f.contains("attenuation")) << f.dump();
      }
    }
  for (const auto& refit : clean_json["fit"]["stray_motion_refits"]) {
    EXPECT_GT(refit["held_vertices"].get<int>(), 0) << refit.dump();
    EXPECT_TRUE(refit["dropped_flow_targets"].is_number_integer()) << refit.dump();
    EXPECT_GE(refit["rounds"].get<int>(), 1) << refit.dump();
    EXPECT_GT(refit["motion_mm"].get<double>(), 0.5) << refit.dump();
    EXPECT_FALSE(refit["where"].get<std::string>().empty()) << refit.dump();
  }
  fs::remove_all(d);
}

// Not a fault, but it needs the suite's clean fit to compare with: --joint-refinement (the sweeps
// after the first also refit the muscles with the correctives) reaches the solver, moves the
// shapes, and rig.json records it; the default fit records three sweeps without it.
TEST_F(Faults, JointRefinementReachesTheFitAndIsRecorded) {
  const std::string d = test::temp_dir("faults-joint");
  const Proc r = run("fit " + clean() + "/session.json --out " + d + "/rig --joint-refinement" + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  const json joint = io::read_json(d + "/rig/rig.json")["fit"];
  const json plain = io::read_json(clean_rig() + "/rig.json")["fit"];
  EXPECT_EQ(joint.value("corrective_sweeps", 0), 3);
  EXPECT_TRUE(joint.value("joint_refinement", false));
  EXPECT_EQ(plain.value("corrective_sweeps", 0), 3);
  EXPECT_FALSE(plain.value("joint_refinement", true));
  EXPECT_EQ(plain.value("corrective_overlap_members", 0), 2);  // where a corrective may live
  // The attenuation prior's model: bunching out of the skin, and a prediction over the holes.
  EXPECT_TRUE(plain.value("corrective_bulge_term", false)) << plain.dump();
  EXPECT_TRUE(plain.value("corrective_model_in_holes", false)) << plain.dump();
  // Correctives continued into the skin no capture sees: on, and the fit found such skin (the
  // small session's template reaches past its scans' borders).
  ASSERT_TRUE(plain.contains("corrective_continue_unseen") && plain["corrective_continue_unseen"].is_object()) << plain.dump();
  EXPECT_TRUE(plain["corrective_continue_unseen"].value("on", false));
  EXPECT_GT(plain["corrective_continue_unseen"].value("unseen_vertices", 0), 0) << plain.dump();
  // The fields' membrane share as fitted (RigFitOptions::field_membrane).
  EXPECT_DOUBLE_EQ(plain.value("field_membrane", -1.0), solver::RigFitOptions{}.field_membrane) << plain.dump();
  // The neutral refinement's smoothing length, chosen from the scans' noise as the alignment
  // measured it (RigFitOptions::neutral_smoothness_per_noise).
  ASSERT_TRUE(plain.contains("neutral_refinement") && plain["neutral_refinement"].is_object()) << plain.dump();
  const double noise = plain["neutral_refinement"].value("scan_noise_mm", -1.0);
  EXPECT_GT(noise, 0.0);
  EXPECT_NEAR(plain["neutral_refinement"].value("smoothness_mm", -1.0), std::max(0.8, 5.0 * noise), 1e-9);
  // The muscles were refitted from the combination too, so they moved (0.54 mm RMS per vertex,
  // mostly along the skin; whether that is better is measured on ict-dev, docs/fitting.md). A
  // flag that never reached the solver leaves them bit-identical: fits are deterministic.
  const double moved = target_difference_mm(clean_rig(), d + "/rig", "shapes/AU01_L.obj");
  EXPECT_GT(moved, 1e-3);
  std::printf("joint refinement moved AU01_L by %.4f mm RMS\n", moved);
  fs::remove_all(d);
}

// Not a fault either: --keep-stray-motion leaves every muscle as its first fit left it (no stray
// patch held still) and rig.json records it; on this sparse session the default fit holds stray
// skin still in some muscles, whose shapes then differ, and the others are the same to the bit.
TEST_F(Faults, KeepStrayMotionLeavesTheFirstFitsAndIsRecorded) {
  const std::string d = test::temp_dir("faults-keep-stray");
  const Proc r = run("fit " + clean() + "/session.json --out " + d + "/rig --keep-stray-motion" + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_FALSE(has(r.err, "held still")) << r.err;
  const json kept = io::read_json(d + "/rig/rig.json");
  const json plain = io::read_json(clean_rig() + "/rig.json");
  EXPECT_FALSE(kept["fit"].value("stray_motion_refit", true));
  EXPECT_TRUE(plain["fit"].value("stray_motion_refit", false));
  EXPECT_TRUE(kept["fit"]["stray_motion_refits"].empty());
  const json& refits = plain["fit"]["stray_motion_refits"];
  ASSERT_FALSE(refits.empty()) << "the default fit held nothing still on this session: the test shows nothing";
  std::set<std::string> refitted;
  for (const auto& x : refits) refitted.insert(x["shape"].get<std::string>());
  for (const auto& shape : plain["shapes"]) {
    const std::string name = shape["name"].get<std::string>();
    const double diff = target_difference_mm(clean_rig(), d + "/rig", "shapes/" + name + ".obj");
    if (refitted.count(name)) {
      EXPECT_GT(diff, 1e-3) << name;
    } else {
      EXPECT_EQ(diff, 0.0) << name;
    }
  }
  std::printf("the default fit held stray skin still in %zu muscles; stray-motion warnings %zu with it, %zu without\n", refits.size(),
              plain["stray_motion_flags"].size(), kept["stray_motion_flags"].size());
  // What the refit held still shows again as stray motion in the validation's check.
  EXPECT_GT(kept["stray_motion_flags"].size(), plain["stray_motion_flags"].size()) << kept["stray_motion_flags"].dump();
  // The default fit's report names each muscle fitted again, and the fit is the clean one to the bit.
  const Proc with_report = run("fit " + clean() + "/session.json --out " + d + "/reported --export none --threads 2", d);
  ASSERT_EQ(with_report.code, 0) << with_report.err;
  const json notes = io::read_json(d + "/reported/report/report.json")["notes"];
  for (const auto& name : refitted) {
    bool named = false;
    for (const auto& n : notes) named = named || (n.get<std::string>().rfind("shape " + name + ": its first fit moved skin", 0) == 0 &&
                                                  has(n.get<std::string>(), "held still"));
    EXPECT_TRUE(named) << name << " in " << notes.dump();
    EXPECT_EQ(target_difference_mm(clean_rig(), d + "/reported", "shapes/" + name + ".obj"), 0.0) << name;
  }
  fs::remove_all(d);
}

// Not a fault: --shapes-from RIG_DIR keeps that rig's neutral and muscle shapes and fits only the
// correctives. Against the suite's clean rig it gives that rig back: the kept files to the byte,
// the correctives as the whole fit left them: an OBJ file holds positions, so a kept delta comes
// back as shape minus neutral, off by rounding in the last bits, and the fit's discrete choices
// (supports, rejections) carry that to about 1e-3 mm here. A shape sculpted by hand (AU01_L at four fifths of its motion, in a rig folder without
// rig.json, refitted in place) stays as sculpted and the correctives it is a member of change. A
// kept rig that lacks a muscle of the session, one of another template, and the options that
// would refit the muscles are refused, naming what is wrong, and the rig in place survives.
TEST_F(Faults, ShapesFromKeepsTheMusclesAndFitsOnlyTheCorrectives) {
  const std::string d = test::temp_dir("faults-shapes-from");
  const Proc r = run("fit " + clean() + "/session.json --out " + d + "/rig --shapes-from " + clean_rig() + kFitArgs, d);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(has(r.err, "kept from " + clean_rig())) << r.err;
  EXPECT_FALSE(has(r.err, "[neutral]")) << r.err;
  const json plain = io::read_json(clean_rig() + "/rig.json");
  const json kept = io::read_json(d + "/rig/rig.json");
  EXPECT_EQ(kept["fit"].value("shapes_from", ""), clean_rig());
  EXPECT_EQ(kept["fit"]["neutral"].value("kept_from", ""), clean_rig());
  EXPECT_TRUE(kept["residuals"]["neutral_rms_mm"].is_null());
  EXPECT_TRUE(plain["fit"]["shapes_from"].is_null());
  EXPECT_EQ(slurp(clean_rig() + "/neutral.obj"), slurp(d + "/rig/neutral.obj"));
  std::vector<std::string> shapes;
  for (const auto& shape : plain["shapes"]) shapes.push_back(shape["name"].get<std::string>());
  ASSERT_FALSE(shapes.empty());
  for (const auto& name : shapes) EXPECT_EQ(slurp(clean_rig() + "/shapes/" + name + ".obj"), slurp(d + "/rig/shapes/" + name + ".obj")) << name;
  ASSERT_FALSE(plain["correctives"].empty());
  double worst = 0;
  for (const auto& c : plain["correctives"]) {
    const std::string file = "correctives/" + c["name"].get<std::string>() + ".obj";
    worst = std::max(worst, target_difference_mm(clean_rig(), d + "/rig", file));
  }
  std::printf("--shapes-from the clean rig: correctives within %.2e mm of the whole fit's\n", worst);
  EXPECT_LT(worst, 0.01);

  // A sculpt, in a folder of OBJ files alone, refitted in place.
  const std::string sculpt = d + "/sculpt";
  fs::create_directories(sculpt + "/shapes");
  fs::copy_file(clean_rig() + "/neutral.obj", sculpt + "/neutral.obj");
  const Mesh neutral = io::read_obj(clean_rig() + "/neutral.obj");
  for (const auto& name : shapes) {
    Mesh m = io::read_obj(clean_rig() + "/shapes/" + name + ".obj");
    if (name == "AU01_L") m.V = neutral.V + 0.8 * (m.V - neutral.V);
    io::write_obj(sculpt + "/shapes/" + name + ".obj", m);
  }
  fs::copy_file(sculpt + "/shapes/AU01_L.obj", d + "/AU01_L.sculpted.obj");
  ASSERT_TRUE(std::find(shapes.begin(), shapes.end(), "AU12_L") == shapes.end());
  fs::copy_file(sculpt + "/shapes/AU01_L.obj", sculpt + "/shapes/AU12_L.obj");  // a shape the session does not have
  const Proc e = run("fit " + clean() + "/session.json --out " + sculpt + " --shapes-from " + sculpt + kFitArgs, d);
  ASSERT_EQ(e.code, 0) << e.err;
  EXPECT_TRUE(has(e.err, "warning: " + sculpt + "/shapes/AU12_L.obj: the session has no muscle action AU12_L; ignored")) << e.err;
  EXPECT_FALSE(fs::exists(sculpt + "/shapes/AU12_L.obj"));  // the refitted rig holds the session's shapes
  {
    const Mesh refitted = io::read_obj(sculpt + "/shapes/AU01_L.obj"), sculpted = io::read_obj(d + "/AU01_L.sculpted.obj");
    ASSERT_EQ(refitted.V.rows(), sculpted.V.rows());
    EXPECT_LT((refitted.V - sculpted.V).cwiseAbs().maxCoeff(), 1e-9);  // kept as sculpted, to the printed digits
  }
  int with_au01 = 0;
  for (const auto& c : plain["correctives"]) {
    const std::string name = c["name"].get<std::string>();
    const std::vector<std::string> members = c["members"].get<std::vector<std::string>>();
    if (std::find(members.begin(), members.end(), "AU01_L") == members.end()) continue;
    ++with_au01;
    EXPECT_GT(target_difference_mm(clean_rig(), sculpt, "correctives/" + name + ".obj"), 1e-3) << name;
  }
  EXPECT_GT(with_au01, 0) << "no corrective of the session has AU01_L: the sculpt shows nothing";

  // Refusals. The sculpted rig is the output folder each time and must survive them.
  const std::string other_shape = shapes.back();  // not AU01_L
  ASSERT_NE(other_shape, "AU01_L");
  fs::rename(sculpt + "/shapes/" + other_shape + ".obj", d + "/" + other_shape + ".obj");
  fs::remove(sculpt + "/rig.json");
  fs::remove_all(sculpt + "/correctives");  // (read_rig itself names a corrective whose member has no shape)
  const auto without = tree(sculpt);
  const Proc missing = run("fit " + clean() + "/session.json --out " + sculpt + " --shapes-from " + sculpt + kFitArgs, d);
  EXPECT_EQ(missing.code, 3) << missing.err;
  EXPECT_TRUE(has(missing.err, sculpt + "/shapes/" + other_shape + ".obj")) << missing.err;
  EXPECT_EQ(tree(sculpt), without);
  fs::rename(d + "/" + other_shape + ".obj", sculpt + "/shapes/" + other_shape + ".obj");
  // Another template: every file with one vertex more than the session's template.
  const std::string other = d + "/other";
  fs::create_directories(other + "/shapes");
  auto grown = [](Mesh m) {
    m.V.conservativeResize(m.V.rows() + 1, 3);
    m.V.row(m.V.rows() - 1) = m.V.row(0);
    return m;
  };
  io::write_obj(other + "/neutral.obj", grown(neutral));
  for (const auto& name : shapes) io::write_obj(other + "/shapes/" + name + ".obj", grown(io::read_obj(sculpt + "/shapes/" + name + ".obj")));
  const Proc wrong = run("fit " + clean() + "/session.json --out " + sculpt + " --shapes-from " + other + kFitArgs, d);
  EXPECT_EQ(wrong.code, 3) << wrong.err;
  EXPECT_TRUE(has(wrong.err, other + "/neutral.obj")) << wrong.err;
  EXPECT_TRUE(has(wrong.err, "vertices")) << wrong.err;
  for (const std::string opt : {" --symmetry 1", " --joint-refinement", " --keep-stray-motion"}) {
    const Proc u = run("fit " + clean() + "/session.json --out " + sculpt + " --shapes-from " + sculpt + opt + kFitArgs, d);
    EXPECT_EQ(u.code, 2) << opt << ": " << u.err;
    EXPECT_TRUE(has(u.err, "--shapes-from")) << u.err;
  }
  const auto restored = tree(sculpt);
  EXPECT_EQ(restored.size(), without.size() + 1);
  fs::remove_all(d);
}
