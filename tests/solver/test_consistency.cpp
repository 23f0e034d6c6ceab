// solver::check_identity on captures built from the ict-demo template (its FACS regions come from the
// template's landmarks): scans of the same face with expression motion, more noise or holes pass; the same
// scans of a face 8 % wider and 6 % shallower are flagged, named, and measured in noise sigmas.
#include "superpose/io/markers_io.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/solver/consistency.hpp"
#include "superpose/solver/validate.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <functional>
#include <random>
#include <string>
#include <vector>

using namespace superpose;

namespace {

constexpr double kNoise = 0.1;       // mm per axis on the scans
constexpr double kFitSigma = 0.05;   // what the fit would report for such scans (about half the axis noise)

struct Demo {
  Mesh neutral;
  TemplateMarkers markers;
};

const Demo& demo() {
  static const Demo d = [] {
    const std::string dir = std::string(SUPERPOSE_DATASETS) + "/ict-demo";
    Demo x;
    x.neutral = io::read_obj(dir + "/template.obj");
    x.markers = io::read_template_markers(dir + "/template.markers.json", x.neutral.num_vertices());
    return x;
  }();
  return d;
}

Eigen::Vector3d at(const char* marker) { return demo().neutral.vertex(demo().markers.at(marker)); }

// A capture: the neutral moved by `motion`, with noise, in its own frame (a random head pose), and the
// pose that brings it back.
solver::CaptureData capture(const std::string& name, Activations activations, unsigned seed, double noise,
                            const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& motion = {}) {
  Mesh m = demo().neutral;
  if (motion) test::displace(m, [&](const Eigen::Vector3d& p) { return motion(p); });
  test::add_noise(m, noise, seed);
  std::mt19937 rng(seed);
  const RigidTransform T = test::random_rigid(rng, 8.0, 20.0);  // scan -> neutral
  m.V = T.inverse().apply(m.V);
  solver::CaptureData c;
  c.name = name;
  c.activations = std::move(activations);
  c.scan.name = name;
  c.scan.mesh = m;
  c.pose = T;
  return c;
}

// Another face: stretched 8 % across and squashed 6 % in depth about the face's centre, as the fault
// test does with a real scan.
Eigen::Vector3d other_person(const Eigen::Vector3d& p) {
  const Eigen::Vector3d c = 0.5 * (at("eye_outer_L") + at("eye_outer_R"));
  const Eigen::Vector3d across = (at("eye_outer_L") - at("eye_outer_R")).normalized();
  Eigen::Vector3d depth = at("nose_tip") - c;
  depth = (depth - depth.dot(across) * across).normalized();
  const Eigen::Vector3d q = p - c;
  return 0.08 * q.dot(across) * across - 0.06 * q.dot(depth) * depth;
}

// Large expression motion: 6 mm at the left mouth corner, 5 mm over the brows, 4 mm on the nose.
Eigen::Vector3d big_motion(const Eigen::Vector3d& p) {
  const Eigen::Vector3d out = (at("nose_tip") - 0.5 * (at("eye_outer_L") + at("eye_outer_R"))).normalized();
  return test::bump(p, at("mouth_corner_L"), 25.0, 6.0 * out) + test::bump(p, at("brow_mid_L"), 30.0, -5.0 * out) +
         test::bump(p, at("brow_mid_R"), 30.0, -5.0 * out) + test::bump(p, at("nose_tip"), 20.0, 4.0 * out);
}

const solver::IdentityMeasure& measure_of(const std::vector<solver::IdentityMeasure>& ms, const std::string& name) {
  for (const auto& m : ms)
    if (m.capture == name) return m;
  static const solver::IdentityMeasure none;
  ADD_FAILURE() << "no measure for " << name;
  return none;
}

}  // namespace

TEST(CheckIdentity, TheSamePersonPassesAndAnotherPersonIsFlagged) {
  std::vector<solver::CaptureData> caps;
  caps.push_back(capture("AU12_L", {{"AU12_L", 1.0}}, 1, kNoise, [](const Eigen::Vector3d& p) {
    const Eigen::Vector3d out = (at("nose_tip") - at("nasion")).normalized();
    return test::bump(p, at("mouth_corner_L"), 25.0, 6.0 * out);
  }));
  // Holes over the left temple and the scalp: no data there, and no false matches over them.
  for (const char* where : {"mk_temple_L", "mk_scalp_C"})
    test::cut_hole(caps.back().scan.mesh, caps.back().pose.inverse().apply(at(where)), 25.0);
  caps.push_back(capture("AU04_L+AU04_R+AU09+AU12_L", {{"AU04_L", 1}, {"AU04_R", 1}, {"AU09", 1}, {"AU12_L", 1}}, 2, kNoise,
                         big_motion));
  caps.push_back(capture("AU01_R", {{"AU01_R", 1.0}}, 3, 3 * kNoise));  // three times the noise
  caps.push_back(capture("AU01_L", {{"AU01_L", 1.0}}, 4, kNoise, other_person));
  caps.push_back(capture("AU17", {{"AU17", 1.0}}, 5, kNoise, other_person));
  caps.back().use = false;  // left out already: not judged
  caps.push_back(capture("smile", {{"smile", 1.0}}, 6, kNoise, other_person));  // not a FACS name: the outside only
  // A scan with no static skin at all (only the mouth and chin): not judged.
  caps.push_back(capture("AU20_L", {{"AU20_L", 1.0}}, 7, kNoise, other_person));
  {
    const Eigen::Vector3d mouth = at("lower_lip_mid");
    test::remove_faces_where(caps.back().scan.mesh, [&](const Eigen::Vector3d& p) {
      return (caps.back().pose.apply(p) - mouth).norm() > 30.0;
    });
  }

  std::vector<solver::IdentityMeasure> ms;
  const auto flags = solver::check_identity(demo().neutral, demo().markers, caps, kFitSigma, {}, 2, &ms);
  ASSERT_EQ(ms.size(), caps.size());
  for (const char* same : {"AU12_L", "AU04_L+AU04_R+AU09+AU12_L", "AU01_R"}) {
    const auto& m = measure_of(ms, same);
    EXPECT_TRUE(m.judged) << same;
    EXPECT_LT(m.sigmas, 2.0) << same << ": " << m.quantile_mm << " mm";
    EXPECT_GT(m.data_share, 0.8) << same;
  }
  // Brows, nose and mouth moved: only the outside of the face is static skin.
  EXPECT_EQ(measure_of(ms, "AU04_L+AU04_R+AU09+AU12_L").static_regions, "outside the face");
  EXPECT_EQ(measure_of(ms, "AU12_L").static_regions, "outside the face, brows, eyes");
  EXPECT_EQ(measure_of(ms, "AU01_R").static_regions, "outside the face, cheeks, mouth, chin");
  EXPECT_GT(measure_of(ms, "AU01_L").sigmas, 15.0);
  EXPECT_GT(measure_of(ms, "smile").sigmas, 15.0);
  EXPECT_EQ(measure_of(ms, "smile").static_regions, "outside the face");
  EXPECT_FALSE(measure_of(ms, "AU17").judged);
  EXPECT_FALSE(measure_of(ms, "AU20_L").judged);
  EXPECT_LT(measure_of(ms, "AU20_L").data_share, 0.2);
  {
    // The holes are no data: at most the static skin farther than 20 mm (the hole's radius less a template
    // edge) from their centres has a match.
    const auto region = solver::face_regions(demo().neutral, demo().markers);
    const Eigen::VectorXd area = vertex_areas(demo().neutral.V, demo().neutral.F);
    double all = 0, away = 0;
    for (int v = 0; v < demo().neutral.num_vertices(); ++v) {
      const int r = region[static_cast<size_t>(v)];
      if (r >= 0 && r != static_cast<int>(FaceRegion::brows) && r != static_cast<int>(FaceRegion::eyes)) continue;
      all += area(v);
      const Eigen::Vector3d p = demo().neutral.vertex(v);
      if ((p - at("mk_temple_L")).norm() > 20.0 && (p - at("mk_scalp_C")).norm() > 20.0) away += area(v);
    }
    EXPECT_LE(measure_of(ms, "AU12_L").data_share, away / all + 0.005);
    EXPECT_LT(measure_of(ms, "AU12_L").data_share, 0.97);
  }

  ASSERT_EQ(flags.size(), 2u);
  EXPECT_EQ(flags[0].capture, "AU01_L");
  EXPECT_EQ(flags[1].capture, "smile");
  EXPECT_DOUBLE_EQ(flags[0].noise_sigma_mm, kFitSigma);
  const std::string& r = flags[0].reason;
  EXPECT_NE(r.find("its scan does not match the neutral where none of its actions moves skin (outside the face, cheeks, "
                   "mouth, chin"), std::string::npos) << r;
  EXPECT_NE(r.find("times the scan noise (0.050 mm)"), std::string::npos) << r;
  EXPECT_NE(r.find("is capture AU01_L a scan of another person?"), std::string::npos) << r;

  // The same on one thread.
  std::vector<solver::IdentityMeasure> ms1;
  const auto flags1 = solver::check_identity(demo().neutral, demo().markers, caps, kFitSigma, {}, 1, &ms1);
  ASSERT_EQ(flags1.size(), flags.size());
  for (size_t i = 0; i < ms.size(); ++i) EXPECT_EQ(ms1[i].quantile_mm, ms[i].quantile_mm) << ms[i].capture;
}

TEST(CheckIdentity, TheThresholdScalesWithTheNoise) {
  // Scans three times as noisy as the session says: still the same person. A session whose noise estimate is
  // tiny (noise-free data) uses the floor, so a scan at that floor's noise is not flagged either.
  std::vector<solver::CaptureData> caps = {capture("AU01_L", {{"AU01_L", 1.0}}, 11, 3 * kNoise)};
  std::vector<solver::IdentityMeasure> ms;
  EXPECT_TRUE(solver::check_identity(demo().neutral, demo().markers, caps, kFitSigma, {}, 2, &ms).empty());
  EXPECT_LT(ms[0].sigmas, 3.0);
  caps = {capture("AU01_L", {{"AU01_L", 1.0}}, 12, 0.04)};
  EXPECT_TRUE(solver::check_identity(demo().neutral, demo().markers, caps, 0.0, {}, 2, &ms).empty());
  EXPECT_GT(ms[0].sigmas, 0.0);
  // No landmarks to place the regions: nothing is judged.
  caps = {capture("AU01_L", {{"AU01_L", 1.0}}, 13, kNoise, other_person)};
  EXPECT_TRUE(solver::check_identity(demo().neutral, {{"mk_temple_L", 0}}, caps, kFitSigma, {}, 2, &ms).empty());
  EXPECT_FALSE(ms[0].judged);
}

namespace {
// A shape of the demo template whose delta is `motion` at every vertex.
Shape shape_of(const std::string& name, const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& motion) {
  Shape s;
  s.name = name;
  s.delta = RowMatrix3d::Zero(demo().neutral.num_vertices(), 3);
  for (int v = 0; v < demo().neutral.num_vertices(); ++v) s.delta.row(v) = motion(demo().neutral.vertex(v)).transpose();
  return s;
}
Eigen::Vector3d outwards() { return (at("nose_tip") - 0.5 * (at("eye_outer_L") + at("eye_outer_R"))).normalized(); }
}  // namespace

TEST(CheckStrayMotion, AShapeThatAlsoMovesAnEyeCornerIsFlaggedWhereItsOwnMotionIsNot) {
  Rig rig;
  rig.neutral = demo().neutral;
  const Eigen::Vector3d out = outwards();
  // A chin raiser (8 mm at the chin) that also pulls 2 mm at the left eye's outer corner, as a fit
  // whose hidden eyelid skin paired with the eyelid's scan did.
  rig.shapes.push_back(shape_of("AU17", [&](const Eigen::Vector3d& p) -> Eigen::Vector3d {
    return test::bump(p, at("chin"), 25.0, 8.0 * out) + test::bump(p, at("eye_outer_L"), 8.0, 2.0 * out);
  }));
  // Clean actions: one patch; an unsided bilateral action (both mouth corners, 50 mm apart); a
  // sided one with a far motion below the threshold (0.15 x 6 mm).
  rig.shapes.push_back(shape_of("AU12_L", [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return test::bump(p, at("mouth_corner_L"), 20.0, 6.0 * out); }));
  rig.shapes.push_back(shape_of("AU20", [&](const Eigen::Vector3d& p) -> Eigen::Vector3d {
    return test::bump(p, at("mouth_corner_L"), 15.0, 4.0 * out) + test::bump(p, at("mouth_corner_R"), 15.0, 4.0 * out);
  }));
  rig.shapes.push_back(shape_of("AU15_L", [&](const Eigen::Vector3d& p) -> Eigen::Vector3d {
    return test::bump(p, at("mouth_corner_L"), 20.0, -6.0 * out) + test::bump(p, at("brow_mid_R"), 8.0, 0.8 * out);
  }));
  const auto flags = solver::check_stray_motion(rig, demo().markers, kNoise);
  ASSERT_EQ(flags.size(), 1u) << (flags.size() > 1 ? flags[1].reason : std::string());
  const auto& f = flags[0];
  EXPECT_EQ(f.shape, "AU17");
  EXPECT_NEAR(f.motion_mm, 2.0, 0.1);
  EXPECT_EQ(f.where, "eyes");
  EXPECT_EQ(f.main_region, "chin");
  EXPECT_GT(f.distance_mm, 25.0);
  EXPECT_GT(f.vertices, 3);
  EXPECT_NE(f.reason.find("AU17 also moves skin by 2."), std::string::npos) << f.reason;
  EXPECT_NE(f.reason.find("in the eyes"), std::string::npos) << f.reason;
  // The patch itself (fit_rig drops the flow's targets there): the eye corner's skin, none of the chin's.
  ASSERT_GE(f.patch.size(), static_cast<size_t>(f.vertices));
  const RowMatrix3d& V = rig.neutral.V;
  int corner = 0;
  (V.rowwise() - at("eye_outer_L").transpose()).rowwise().squaredNorm().minCoeff(&corner);
  EXPECT_NE(std::find(f.patch.begin(), f.patch.end(), corner), f.patch.end());
  for (int v : f.patch) {
    EXPECT_LT((V.row(v).transpose() - at("eye_outer_L")).norm(), (V.row(v).transpose() - at("chin")).norm()) << v;
    EXPECT_GT(rig.shapes[0].delta.row(v).norm(), 0.25) << v;
  }

  // The same bilateral motion under a sided name is two actions' worth of motion: flagged.
  rig.shapes.clear();
  rig.shapes.push_back(shape_of("AU20_L", [&](const Eigen::Vector3d& p) -> Eigen::Vector3d {
    return test::bump(p, at("mouth_corner_L"), 15.0, 4.0 * out) + test::bump(p, at("mouth_corner_R"), 15.0, 3.5 * out);
  }));
  const auto sided = solver::check_stray_motion(rig, demo().markers, kNoise);
  ASSERT_EQ(sided.size(), 1u);
  EXPECT_NEAR(sided[0].motion_mm, 3.5, 0.1);
  // From scans with 1 mm noise a 3.5 mm patch is within the speckle the noise leaves (4 sigmas).
  EXPECT_TRUE(solver::check_stray_motion(rig, demo().markers, 1.0).empty());
  EXPECT_EQ(solver::check_stray_motion(rig, demo().markers, 0.8).size(), 1u);

  // A brow lowerer (3 mm) whose fit spikes one chin vertex past its own peak (3.5 mm) and one at
  // the right mouth corner (2 mm): the spikes are stray, not the brow's motion; the flag names the
  // larger and carries both.
  rig.shapes.clear();
  int chin = 0, corner_r = 0;
  (V.rowwise() - at("chin").transpose()).rowwise().squaredNorm().minCoeff(&chin);
  (V.rowwise() - at("mouth_corner_R").transpose()).rowwise().squaredNorm().minCoeff(&corner_r);
  const Eigen::Vector3d spike = V.row(chin).transpose(), spike_r = V.row(corner_r).transpose();
  rig.shapes.push_back(shape_of("AU04_L", [&](const Eigen::Vector3d& p) -> Eigen::Vector3d {
    Eigen::Vector3d m = test::bump(p, at("brow_mid_L"), 20.0, -3.0 * out);
    if ((p - spike).norm() < 1e-9) m += 3.5 * out;
    if ((p - spike_r).norm() < 1e-9) m += 2.0 * out;
    return m;
  }));
  const auto spiked = solver::check_stray_motion(rig, demo().markers, kNoise);
  ASSERT_EQ(spiked.size(), 1u);
  EXPECT_EQ(spiked[0].main_region, "brows");
  EXPECT_EQ(spiked[0].where, "chin");
  EXPECT_EQ(spiked[0].patch, std::vector<int>{chin});
  EXPECT_EQ(spiked[0].all_patches, (std::vector<int>{std::min(chin, corner_r), std::max(chin, corner_r)}));
  EXPECT_NEAR(spiked[0].motion_mm, 3.5, 1e-9);
  EXPECT_NE(spiked[0].reason.find("which peaks at 3.00 mm"), std::string::npos) << spiked[0].reason;
}
