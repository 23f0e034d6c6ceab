#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/markers.hpp"
#include "superpose/solver/align.hpp"
#include "superpose/solver/fit_rig.hpp"
#include "support/fixtures.hpp"

#include <functional>

#include <gtest/gtest.h>

using namespace superpose;

TEST(Umeyama, RecoversSimilarityExactly) {
  std::mt19937 rng(1);
  RigidTransform T = test::random_rigid(rng, 40, 100);
  T.scale = 1.7;
  std::vector<Eigen::Vector3d> src, dst;
  std::uniform_real_distribution<double> u(-50, 50);
  for (int i = 0; i < 8; ++i) {
    src.emplace_back(u(rng), u(rng), u(rng));
    dst.push_back(T.apply(src.back()));
  }
  const RigidTransform E = solver::umeyama(src, dst, std::vector<double>(8, 1.0), true);
  EXPECT_NEAR(E.scale, 1.7, 1e-12);
  EXPECT_LT((E.matrix() - T.matrix()).norm(), 1e-9);
}

TEST(Umeyama, CollinearAndTooFewPointsAreErrors) {
  std::vector<Eigen::Vector3d> a = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, b = a;
  EXPECT_THROW(solver::umeyama(a, b, {1, 1, 1}, false, "scan 'x'"), InvalidInputError);
  EXPECT_THROW(solver::umeyama({{0, 0, 0}, {1, 0, 0}}, {{0, 0, 0}, {1, 0, 0}}, {1, 1}, false), InvalidInputError);
}

namespace {
// A head-like scan with physical markers on the rigid cap.
struct Fixture {
  Scan neutral;
  Scan moved;
  RigidTransform truth;  // moved-scan frame -> neutral frame
};
MarkerSet cap_markers(const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& f) {
  MarkerSet m;
  const std::pair<const char*, Eigen::Vector2d> at[] = {{"mk_scalp_C", {0.15, 0.3}}, {"mk_temple_L", {1.1, 0.4}},
                                                        {"mk_temple_R", {1.1, 2.8}}, {"mk_forehead_C", {0.9, 1.5}},
                                                        {"mk_nose_bridge", {1.45, 1.6}}};
  for (const auto& [name, tp] : at) m[name] = f(test::head_surface_point(tp.x(), tp.y()));
  return m;
}
Fixture make_fixture(unsigned seed, double noise, bool expression, double hole_radius, double outliers, bool flip) {
  Fixture fx;
  fx.neutral.name = "neutral";
  fx.neutral.mesh = test::make_head(60, 120, seed, 0.3);
  if (noise > 0) test::add_noise(fx.neutral.mesh, noise, seed + 1);
  fx.neutral.markers = cap_markers([](const Eigen::Vector3d& p) { return p; });
  Mesh m = test::make_head(55, 110, seed + 2, 0.3);  // its own topology
  const Eigen::Vector3d face_c = test::head_surface_point(1.5, 1.6);
  if (expression)  // about 30 % of the surface moves by up to 4 mm
    test::displace(m, [&](const Eigen::Vector3d& p) { return test::bump(p, face_c, 75.0, Eigen::Vector3d(0, 4.0, -2.0)); });
  if (hole_radius > 0) test::cut_hole(m, test::head_surface_point(0.8, 0.9), hole_radius);
  if (noise > 0) test::add_noise(m, noise, seed + 3);
  std::mt19937 rng(seed);
  fx.truth = test::random_rigid(rng, 8.0, 20.0);
  const RigidTransform to_scan = fx.truth.inverse();
  transform_mesh(m, to_scan);
  if (outliers > 0) {  // replace a share of vertices by points off the surface
    std::uniform_real_distribution<double> u(-15, 15);
    std::uniform_real_distribution<double> pick(0, 1);
    for (int i = 0; i < m.num_vertices(); ++i)
      if (pick(rng) < outliers) m.V.row(i) += Eigen::RowVector3d(u(rng), u(rng), u(rng));
  }
  if (flip)
    for (int f = 0; f < m.num_faces(); ++f) std::swap(m.F(f, 1), m.F(f, 2));
  compute_normals(m);
  fx.moved.name = "capture";
  fx.moved.mesh = m;
  fx.moved.markers = cap_markers([&](const Eigen::Vector3d& p) { return to_scan.apply(p); });
  return fx;
}
double error_over_face(const Fixture& fx, const RigidTransform& est) {
  return transform_difference(est, fx.truth, fx.truth.inverse().apply(fx.neutral.mesh.V)).mean;
}
}  // namespace

TEST(Align, AnExpressionScansFacialLandmarksDoNotPoseIt) {
  // Five physical markers on the rigid cap, and six facial landmarks that moved with the
  // expression by 6-9 mm: a majority a robust fit would follow. The markers alone pose the scan.
  Fixture fx = make_fixture(9, 0.0, true, 0, 0, false);
  const RigidTransform to_scan = fx.truth.inverse();
  for (int k = 0; k < 6; ++k) {
    const Eigen::Vector3d p = test::head_surface_point(1.4 + 0.05 * k, 1.2 + 0.15 * k);
    const std::string name = "lm_" + std::to_string(k);
    fx.neutral.markers[name] = p;
    fx.moved.markers[name] = to_scan.apply(Eigen::Vector3d(p + Eigen::Vector3d(6.0 + 0.5 * k, -3.0, 2.0)));
  }
  const std::vector<std::string> used = rigid_marker_names(fx.moved.markers, fx.neutral.markers);
  ASSERT_EQ(used.size(), 5u);
  for (const auto& n : used) EXPECT_TRUE(is_physical_marker(n)) << n;
  solver::AlignOptions o;
  o.refine_with_icp = false;
  const solver::AlignmentTarget target(fx.neutral.mesh, fx.neutral.markers, 2);
  const auto r = solver::align_scan(fx.moved, target, o);
  EXPECT_EQ(r.markers_used.size(), 5u);
  EXPECT_LT(error_over_face(fx, r.scan_to_neutral), 1e-6);
  // With fewer than three physical markers shared, every shared name counts (a session whose
  // rigid markers are not named mk_*): two physical ones and the six landmarks.
  MarkerSet few = fx.moved.markers;
  few.erase("mk_scalp_C");
  few.erase("mk_temple_L");
  few.erase("mk_temple_R");
  EXPECT_EQ(rigid_marker_names(few, fx.neutral.markers).size(), 8u);
}

TEST(Align, ExactRecoveryOnNoiseFreeData) {
  // Same surface, same sampling: the markers alone are exact, ICP must not move away.
  Fixture fx = make_fixture(5, 0.0, false, 0, 0, false);
  fx.moved.mesh = fx.neutral.mesh;
  transform_mesh(fx.moved.mesh, fx.truth.inverse());
  const solver::AlignmentTarget target(fx.neutral.mesh, fx.neutral.markers, 2);
  const auto r = solver::align_scan(fx.moved, target);
  EXPECT_LT(error_over_face(fx, r.scan_to_neutral), 1e-9);
  EXPECT_LT(error_over_face(fx, r.marker_transform), 1e-9);
}

TEST(Align, RecoversMotionWithNoiseExpressionHolesOutliersAndFlippedNormals) {
  struct Case {
    const char* what;
    double noise;
    bool expression;
    double hole;
    double outliers;
    bool flip;
    double tolerance_mm;
  };
  const Case cases[] = {{"noise", 0.15, false, 0, 0, false, 0.03},
                        {"expression on 30 % of the surface", 0.15, true, 0, 0, false, 0.06},
                        {"a 25 mm hole", 0.15, true, 25, 0, false, 0.06},
                        {"20 % outliers", 0.15, true, 0, 0.2, false, 0.08},
                        {"flipped normals", 0.15, true, 0, 0, true, 0.06}};
  for (const Case& c : cases) {
    const Fixture fx = make_fixture(11, c.noise, c.expression, c.hole, c.outliers, c.flip);
    const solver::AlignmentTarget target(fx.neutral.mesh, fx.neutral.markers, 2);
    const auto r = solver::align_scan(fx.moved, target);
    EXPECT_LT(error_over_face(fx, r.scan_to_neutral), c.tolerance_mm) << c.what << " (seed 11)";
    EXPECT_EQ(r.normals_flipped, c.flip) << c.what;
    // A clean capture must not be flagged (with 20 % outliers a low-inlier flag is fair).
    if (c.outliers == 0) {
      EXPECT_TRUE(r.flags.empty()) << c.what << ": " << (r.flags.empty() ? "" : r.flags[0]);
    }
  }
}

TEST(Align, ASurfacePoseFarFromTheMarkersIsFlagged) {
  // The capture's markers all off its surface by the same shift (as when the action moves most of
  // the scanned surface and the surface's pose is the wrong one, or markers that slipped): the
  // pose stays the surface's, and a disagreement of 2 mm is flagged while 0.5 mm (markers riding
  // a raised brow, about 0.9 mm on the bundled data) is not.
  for (const double shift : {0.5, 2.0}) {
    Fixture fx = make_fixture(11, 0.15, false, 0, 0, false);
    for (auto& [name, p] : fx.moved.markers) p += shift * Eigen::Vector3d(0.6, 0.0, 0.8);
    const solver::AlignmentTarget target(fx.neutral.mesh, fx.neutral.markers, 2);
    const auto r = solver::align_scan(fx.moved, target);
    bool flagged = false;
    for (const auto& f : r.flags) flagged = flagged || f.find("away from the marker alignment") != std::string::npos;
    EXPECT_LT(error_over_face(fx, r.scan_to_neutral), 0.05) << shift;
    EXPECT_NEAR(r.marker_shift_mm, shift, 0.1 * shift + 0.05);
    EXPECT_EQ(flagged, shift > 1.0) << shift << " mm: " << r.marker_shift_mm;
  }
}

TEST(Align, InvariantToVertexOrderAndCommutesWithRigidMotion) {
  const Fixture fx = make_fixture(21, 0.15, true, 0, 0, false);
  const solver::AlignmentTarget target(fx.neutral.mesh, fx.neutral.markers, 2);
  const auto r = solver::align_scan(fx.moved, target);
  Scan permuted = fx.moved;
  test::permute_vertices(permuted.mesh, 99);
  const auto rp = solver::align_scan(permuted, target);
  EXPECT_LT(transform_difference(rp.scan_to_neutral, r.scan_to_neutral, fx.moved.mesh.V).max, 1e-9);
  // Move the scan by G: the answer must become T G^-1 (up to the noise-level effect of resampling).
  std::mt19937 rng(4);
  const RigidTransform G = test::random_rigid(rng, 10, 30);
  Scan moved = fx.moved;
  transform_mesh(moved.mesh, G);
  for (auto& [n, p] : moved.markers) p = G.apply(p);
  const auto rg = solver::align_scan(moved, target);
  // Both are estimates of the same pose from differently sampled noisy points: each within the
  // noise-tied tolerance of the truth, and so within it of each other.
  const RigidTransform back = rg.scan_to_neutral * G;
  EXPECT_LT(error_over_face(fx, back), 0.06);
  EXPECT_LT(error_over_face(fx, r.scan_to_neutral), 0.06);
  EXPECT_LT(transform_difference(back, r.scan_to_neutral, fx.moved.mesh.V).mean, 0.06);
}

TEST(Align, BadMarkersAreErrorsNamingTheScan) {
  Fixture fx = make_fixture(3, 0.0, false, 0, 0, false);
  const solver::AlignmentTarget target(fx.neutral.mesh, fx.neutral.markers, 2);
  Scan two = fx.moved;
  two.markers.erase("mk_scalp_C");
  two.markers.erase("mk_temple_L");
  two.markers.erase("mk_temple_R");
  try {
    solver::align_scan(two, target);
    FAIL() << "expected an error";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("capture"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("at least three"), std::string::npos) << e.what();
  }
  Scan collinear = fx.moved;
  collinear.markers = {{"mk_scalp_C", {0, 0, 0}}, {"mk_temple_L", {1, 0, 0}}, {"mk_temple_R", {2, 0, 0}}};
  Scan ncol = fx.neutral;
  ncol.markers = collinear.markers;
  const solver::AlignmentTarget t2(fx.neutral.mesh, ncol.markers, 2);
  EXPECT_THROW(solver::align_scan(collinear, t2), InvalidInputError);
}

TEST(Align, PoseErrorScalesWithTheNoiseNotFaster) {
  // The static-skin window is a fixed width in mm; unless it is floored by the noise of the
  // neighbourhood means it weighs the noise itself, and static skin loses its weight as the noise
  // grows. ICP's pose error over a fixed sample should grow in proportion to the noise.
  double err[3] = {0, 0, 0};
  const double noise[3] = {0.15, 0.3, 0.45};
  for (int n = 0; n < 3; ++n) {
    for (unsigned seed : {21u, 22u, 23u}) {
      const Fixture fx = make_fixture(seed, noise[n], true, 0, 0, false);
      const solver::AlignmentTarget target(fx.neutral.mesh, fx.neutral.markers, 2);
      err[n] += error_over_face(fx, solver::align_scan(fx.moved, target).scan_to_neutral) / 3.0;
    }
  }
  // Measured: 0.036, 0.058, 0.064 mm; with window_noise_factor = 0 (the window alone) 0.034,
  // 0.060, 0.125 mm, faster than the noise.
  EXPECT_LT(err[0], 0.05);
  EXPECT_LT(err[2], 0.1);
  EXPECT_LT(err[2], (noise[2] / noise[0]) * err[0]) << err[0] << " at " << noise[0] << " mm noise";
}

TEST(Align, ANoisySessionIsNotFlaggedButAMismatchedCaptureIs) {
  // 0.45 mm noise on both scans puts the static residual above the absolute 0.5 mm bar; the flag
  // must follow the scans' own noise, and still catch a capture whose static skin disagrees.
  const Fixture noisy = make_fixture(31, 0.45, true, 0, 0, false);
  const solver::AlignmentTarget target(noisy.neutral.mesh, noisy.neutral.markers, 2);
  const auto r = solver::align_scan(noisy.moved, target);
  EXPECT_GT(r.rms_mm, 0.5);
  EXPECT_NEAR(r.rms_mm / r.noise_mm, 1.0, 0.3);
  for (const auto& f : r.flags) EXPECT_EQ(f.find("residual too high"), std::string::npos) << f;
  EXPECT_LT(error_over_face(noisy, r.scan_to_neutral), 0.1);

  // Among captures of the same session, one whose surface is rippled by 1.5 mm at a 12 mm
  // wavelength (finer than the coherent-motion window's neighbourhoods, so it reads as noise).
  std::vector<Scan> scans;
  for (unsigned seed : {41u, 42u, 43u, 44u}) scans.push_back(make_fixture(seed, 0.15, true, 0, 0, false).moved);
  test::displace(scans[2].mesh, [](const Eigen::Vector3d& p) {
    return Eigen::Vector3d(0, 0, 1.5 * std::sin(p.x() * 2 * M_PI / 12.0) * std::sin(p.y() * 2 * M_PI / 12.0));
  });
  const Fixture base = make_fixture(41, 0.15, true, 0, 0, false);
  const auto all = solver::align_scans(scans, base.neutral, {});
  for (size_t i = 0; i < all.size(); ++i) {
    bool flagged = false;
    for (const auto& f : all[i].flags) flagged = flagged || f.find("scatters") != std::string::npos;
    EXPECT_EQ(flagged, i == 2) << "capture " << i << ": noise " << all[i].noise_mm;
  }
}

// The fit's captures from loaded scans: the copying and the taking make_captures give the same
// captures (scan, pose, the alignment's inlier share and noise); the taking one leaves the scans
// empty, so a session's scans are held once; a count mismatch is an error.
TEST(MakeCaptures, CopyingAndTakingGiveTheSameCaptures) {
  std::vector<Scan> scans(2);
  std::vector<solver::AlignmentResult> al(2);
  for (int i = 0; i < 2; ++i) {
    scans[static_cast<size_t>(i)].name = i == 0 ? "AU01_L" : "AU01_L+AU02_L";
    scans[static_cast<size_t>(i)].mesh = test::make_sphere(10.0 + i, 2);
    scans[static_cast<size_t>(i)].activations = i == 0 ? Activations{{"AU01_L", 1.0}} : Activations{{"AU01_L", 1.0}, {"AU02_L", 0.5}};
    al[static_cast<size_t>(i)].scan_to_neutral.translation = Eigen::Vector3d(i + 1.0, 0, 0);
    al[static_cast<size_t>(i)].inlier_fraction = 0.25 * (i + 1);
    al[static_cast<size_t>(i)].marker_shift_mm = 0.7 * (i + 1);
    al[static_cast<size_t>(i)].noise_mm = 0.1 * (i + 1);
  }
  const std::vector<solver::CaptureData> copied = solver::make_captures(scans, al);
  ASSERT_EQ(scans.size(), 2u);  // left as they were
  std::vector<Scan> taken_from = scans;
  const std::vector<solver::CaptureData> taken = solver::make_captures(std::move(taken_from), al);
  EXPECT_TRUE(taken_from.empty());
  ASSERT_EQ(copied.size(), 2u);
  ASSERT_EQ(taken.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    for (const auto* c : {&copied[i], &taken[i]}) {
      EXPECT_EQ(c->name, scans[i].name);
      EXPECT_EQ(c->activations, scans[i].activations);
      EXPECT_TRUE(c->scan.mesh.V == scans[i].mesh.V);
      EXPECT_TRUE(c->scan.mesh.F == scans[i].mesh.F);
      EXPECT_EQ(c->pose.translation, al[i].scan_to_neutral.translation);
      EXPECT_EQ(c->static_fraction, al[i].inlier_fraction);
      EXPECT_EQ(c->marker_shift_mm, al[i].marker_shift_mm);
      EXPECT_EQ(c->noise_mm, al[i].noise_mm);
      EXPECT_TRUE(c->use);
    }
  }
  al.pop_back();
  EXPECT_THROW(solver::make_captures(scans, al), InvalidInputError);
}

// The scan-to-model stride from the scan's density: every point until a model vertex has more than
// twice scan_points_per_vertex of them; a given stride is kept.
TEST(MakeCaptures, ScanToModelStrideFollowsTheScansDensity) {
  solver::RigFitOptions o;
  EXPECT_EQ(solver::scan_to_model_stride(o, 35000, 8060), 1);   // ict-dev: 4.3 points a template vertex
  EXPECT_EQ(solver::scan_to_model_stride(o, 64479, 8060), 1);   // 7.99
  EXPECT_EQ(solver::scan_to_model_stride(o, 64481, 8060), 2);   // 8.0
  EXPECT_EQ(solver::scan_to_model_stride(o, 92000, 8060), 2);   // 11.4
  EXPECT_EQ(solver::scan_to_model_stride(o, 527000, 8060), 16);  // 65
  EXPECT_EQ(solver::scan_to_model_stride(o, 100, 0), 25);       // no model: as against one vertex
  o.scan_to_model_stride = 3;
  EXPECT_EQ(solver::scan_to_model_stride(o, 35000, 8060), 3);
  o.scan_to_model_stride = 0;
  o.scan_points_per_vertex = 2.0;
  EXPECT_EQ(solver::scan_to_model_stride(o, 35000, 8060), 2);
}
