// Validation: distances against brute force, holes excluded in both directions, thresholds flag a
// wrong shape, face regions from landmarks, holdout wiring, and the ict-demo ground-truth rig.
#include "bench/gt_rig.hpp"
#include "superpose/io/markers_io.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/closest_point.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/topology.hpp"
#include "superpose/solver/validate.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

using namespace superpose;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The true surfaces of the synthetic face: a wavy 20 x 20 mm sheet with two bumps for two muscles and
// a third where they combine (the interference a corrective holds).
Eigen::Vector3d base(const Eigen::Vector3d& p) { return {p.x(), p.y(), 0.8 * std::sin(p.x() / 3.0) * std::cos(p.y() / 4.0)}; }
Eigen::Vector3d bump_l(const Eigen::Vector3d& p) { return test::bump(p, {6, 10, 0}, 5.0, {0, 0, 1.5}); }
Eigen::Vector3d bump_r(const Eigen::Vector3d& p) { return test::bump(p, {14, 10, 0}, 5.0, {0, 0, 1.2}); }
Eigen::Vector3d bump_c(const Eigen::Vector3d& p) { return test::bump(p, {10, 10, 0}, 4.0, {0, 0, 0.8}); }

Eigen::Vector3d truth(const Eigen::Vector3d& p, double wl, double wr) {
  return base(p) + wl * bump_l(p) + wr * bump_r(p) + wl * wr * bump_c(p);
}

TemplateMarkers sheet_markers(int n) {
  // Landmarks on the sheet's grid (index j * n + i); the reach is set so that every vertex is "face".
  auto at = [n](int i, int j) { return j * n + i; };
  return {{"eye_outer_L", at(n - 1, n - 1)}, {"eye_outer_R", at(0, n - 1)}, {"nose_tip", at(n / 2, n / 2)},
          {"mouth_corner_L", at(n - 4, 3)},  {"mouth_corner_R", at(3, 3)},  {"chin", at(n / 2, 0)},
          {"brow_mid_L", at(n - 4, n - 2)},  {"brow_mid_R", at(3, n - 2)}};
}

solver::RegionOptions all_face() {
  solver::RegionOptions o;
  o.max_distance_factor = 10.0;
  return o;
}

// The rig: the sheet sampled on a 21 x 21 grid.
Rig sheet_rig(double wrong_l = 1.0) {
  const int n = 21;
  Rig rig;
  rig.neutral = test::make_grid(n, n, 1.0);
  RowMatrix3d L(rig.neutral.V.rows(), 3), R(rig.neutral.V.rows(), 3), C(rig.neutral.V.rows(), 3);
  for (Eigen::Index i = 0; i < rig.neutral.V.rows(); ++i) {
    const Eigen::Vector3d p = rig.neutral.V.row(i).transpose();
    L.row(i) = wrong_l * bump_l(p).transpose();
    R.row(i) = bump_r(p).transpose();
    C.row(i) = bump_c(p).transpose();
    rig.neutral.V.row(i) = base(p).transpose();
  }
  compute_normals(rig.neutral);
  rig.shapes = {{"AU12_L", "Lip Corner Puller Left", L}, {"AU12_R", "Lip Corner Puller Right", R}};
  Corrective c;
  c.members = {"AU12_L", "AU12_R"};
  c.member_indices = {0, 1};
  c.delta = C;
  rig.correctives = {c};
  return rig;
}

// A scan of the true surface at (wl, wr): another, jittered and larger sampling, noisy, in its own
// frame (T applied), with `hole_radius` > 0 cutting a hole at (15, 4).
Scan sheet_scan(const std::string& name, double wl, double wr, unsigned seed, const RigidTransform& T,
                double noise = 0.02, double hole_radius = 0.0) {
  Mesh m = test::make_grid(37, 37, 0.75);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> jit(-0.2, 0.2);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    Eigen::Vector3d p = m.V.row(i).transpose() + Eigen::Vector3d(-3.5, -3.5, 0);
    p += Eigen::Vector3d(jit(rng), jit(rng), 0);
    m.V.row(i) = truth(p, wl, wr).transpose();
  }
  if (hole_radius > 0) test::cut_hole(m, truth({15, 4, 0}, wl, wr), hole_radius);
  if (noise > 0) test::add_noise(m, noise, seed + 1000);
  Scan s;
  s.name = name;
  s.mesh = m;
  transform_mesh(s.mesh, T);
  if (wl > 0) s.activations["AU12_L"] = wl;
  if (wr > 0) s.activations["AU12_R"] = wr;
  return s;
}

solver::AlignmentResult exact_alignment(const std::string& name, const RigidTransform& T) {
  solver::AlignmentResult a;
  a.name = name;
  a.scan_to_neutral = T.inverse();
  a.rms_mm = 0.01;
  a.inlier_fraction = 1.0;
  a.stop = solver::IcpStop::converged;
  return a;
}

// Brute-force closest face: the distance, whether the closest face is "bad" (per `bad`), and whether
// faces tied at the minimum disagree on that (then either answer is right).
struct Brute {
  double distance = 0.0;
  bool bad = false;
  bool ambiguous = false;
};
template <class Bad>
Brute brute_closest(const Eigen::Vector3d& p, const RowMatrix3d& V, const RowMatrix3i& F, Bad bad) {
  std::vector<double> d(static_cast<size_t>(F.rows()));
  double best = std::numeric_limits<double>::infinity();
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const Eigen::Vector3d q = closest_point_on_triangle(p, V.row(F(f, 0)).transpose(), V.row(F(f, 1)).transpose(),
                                                        V.row(F(f, 2)).transpose());
    d[static_cast<size_t>(f)] = (p - q).norm();
    best = std::min(best, d[static_cast<size_t>(f)]);
  }
  Brute b;
  b.distance = best;
  bool any_bad = false, any_good = false;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    if (d[static_cast<size_t>(f)] <= best + 1e-9) (bad(static_cast<int>(f)) ? any_bad : any_good) = true;
  b.bad = any_bad && !any_good;
  b.ambiguous = any_bad && any_good;
  return b;
}

}  // namespace

TEST(DistanceStats, KnownValuesAndNoData) {
  const solver::DistanceStats s = solver::distance_stats({3.0, kNaN, 1.0, 2.0, 4.0, 0.0});
  EXPECT_EQ(s.count, 5);
  EXPECT_DOUBLE_EQ(s.mean_mm, 2.0);
  EXPECT_DOUBLE_EQ(s.rms_mm, std::sqrt(30.0 / 5.0));
  EXPECT_DOUBLE_EQ(s.max_mm, 4.0);
  EXPECT_DOUBLE_EQ(s.p95_mm, 3.8);  // numpy.percentile([0,1,2,3,4], 95)
  const solver::DistanceStats e = solver::distance_stats({kNaN});
  EXPECT_EQ(e.count, 0);
  EXPECT_TRUE(std::isnan(e.rms_mm));
}

TEST(Validate, DistancesEqualBruteForceInBothDirections) {
  const Rig rig = sheet_rig();
  std::mt19937 rng(7);
  const RigidTransform T = test::random_rigid(rng, 25, 40);
  std::vector<Scan> scans = {sheet_scan("AU12_L+AU12_R", 1.0, 0.7, 11, T, 0.05, 2.5)};
  solver::ValidateOptions o;
  o.regions = all_face();
  o.max_distance_mm = 0.6;  // some far points drop out too
  o.threads = 1;
  const auto res = solver::validate(rig, scans, Scan(), sheet_markers(21), o, {exact_alignment(scans[0].name, T)});
  ASSERT_EQ(res.captures.size(), 1u);
  const auto& c = res.captures[0];
  EXPECT_TRUE(c.correctives_active);

  const RowMatrix3d S = res.alignment[0].scan_to_neutral.apply(scans[0].mesh.V);
  const RowMatrix3i& SF = scans[0].mesh.F;
  const auto scan_border = boundary_vertices(static_cast<int>(S.rows()), SF);
  const RowMatrix3d X = evaluate(rig, scans[0].activations);
  const auto rig_border = boundary_vertices(static_cast<int>(X.rows()), rig.neutral.F);

  // rig -> scan, vertex by vertex.
  int ambiguous = 0, valid = 0, far = 0;
  std::vector<double> brute_r2s(static_cast<size_t>(X.rows()), kNaN);
  for (Eigen::Index i = 0; i < X.rows(); ++i) {
    const Brute b = brute_closest(X.row(i).transpose(), S, SF, [&](int f) {
      return scan_border[static_cast<size_t>(SF(f, 0))] || scan_border[static_cast<size_t>(SF(f, 1))] ||
             scan_border[static_cast<size_t>(SF(f, 2))];
    });
    const double got = c.rig_to_scan_distance[static_cast<size_t>(i)];
    if (b.ambiguous && b.distance <= o.max_distance_mm) {
      ++ambiguous;
      if (std::isfinite(got)) {
        EXPECT_NEAR(got, b.distance, 1e-9);
      }
      brute_r2s[static_cast<size_t>(i)] = got;
      continue;
    }
    const bool ok = !b.bad && b.distance <= o.max_distance_mm;
    far += b.distance > o.max_distance_mm ? 1 : 0;
    ASSERT_EQ(std::isfinite(got), ok) << "rig vertex " << i << " brute " << b.distance << " bad " << b.bad;
    if (ok) {
      EXPECT_NEAR(got, b.distance, 1e-9) << "rig vertex " << i;
      brute_r2s[static_cast<size_t>(i)] = b.distance;
      ++valid;
    }
  }
  EXPECT_GT(valid, 300);
  EXPECT_GT(far, 0);             // the max distance took effect
  EXPECT_LT(ambiguous, 20);
  const auto bs = solver::distance_stats(brute_r2s);
  EXPECT_EQ(c.rig_to_scan.count, bs.count);
  EXPECT_NEAR(c.rig_to_scan.rms_mm, bs.rms_mm, 1e-12);
  EXPECT_NEAR(c.rig_to_scan.p95_mm, bs.p95_mm, 1e-12);
  EXPECT_NEAR(c.rig_to_scan.max_mm, bs.max_mm, 1e-12);

  // scan -> rig over the rig's face, skipping scan border vertices.
  std::vector<double> brute_s2r;
  int s2r_ambiguous = 0;
  for (Eigen::Index i = 0; i < S.rows(); ++i) {
    if (scan_border[static_cast<size_t>(i)]) continue;
    const Brute b = brute_closest(S.row(i).transpose(), X, rig.neutral.F, [&](int f) {
      for (int k = 0; k < 3; ++k)
        if (rig_border[static_cast<size_t>(rig.neutral.F(f, k))] || res.vertex_region[static_cast<size_t>(rig.neutral.F(f, k))] < 0)
          return true;
      return false;
    });
    if (b.ambiguous && b.distance <= o.max_distance_mm) ++s2r_ambiguous;
    else if (!b.bad && b.distance <= o.max_distance_mm) brute_s2r.push_back(b.distance);
  }
  const auto bs2 = solver::distance_stats(brute_s2r);
  ASSERT_EQ(s2r_ambiguous, 0) << "tie on the rig border: choose another seed";
  EXPECT_GT(bs2.count, 500);
  EXPECT_EQ(c.scan_to_rig.count, bs2.count);
  EXPECT_NEAR(c.scan_to_rig.rms_mm, bs2.rms_mm, 1e-12);
  EXPECT_NEAR(c.scan_to_rig.p95_mm, bs2.p95_mm, 1e-12);
  EXPECT_NEAR(c.scan_to_rig.max_mm, bs2.max_mm, 1e-12);

  // The pure sum misses the combination bump: farther from the scan.
  EXPECT_GT(c.rig_to_scan_pure.rms_mm, 2 * c.rig_to_scan.rms_mm);
  // Deterministic whatever the thread count.
  o.threads = 2;
  const auto res2 = solver::validate(rig, scans, Scan(), sheet_markers(21), o, {exact_alignment(scans[0].name, T)});
  EXPECT_EQ(res2.captures[0].rig_to_scan.rms_mm, c.rig_to_scan.rms_mm);
  EXPECT_EQ(res2.captures[0].scan_to_rig.rms_mm, c.scan_to_rig.rms_mm);
}

TEST(Validate, HolesAreExcludedFromBothDirections) {
  // Two parallel planes 0.5 mm apart: every distance with data is exactly 0.5 unless a hole leaks in.
  const int n = 31;
  Rig rig;
  rig.neutral = test::make_grid(n, n, 1.0);
  test::cut_hole(rig.neutral, {8, 8, 0}, 3.2);  // an "eye": the rig's own hole
  TemplateMarkers markers = {{"nose_tip", 0}, {"chin", static_cast<int>(rig.neutral.V.rows()) - 1}};
  Scan scan;
  scan.name = "AU09";
  scan.activations = {};
  scan.mesh = test::make_grid(45, 45, 0.8);
  scan.mesh.V.col(0).array() -= 2.6;
  scan.mesh.V.col(1).array() -= 2.6;
  scan.mesh.V.col(2).array() += 0.5;
  test::cut_hole(scan.mesh, {20, 20, 0.5}, 4.0);  // a scan hole elsewhere
  solver::ValidateOptions o;
  o.regions = all_face();
  o.threads = 1;
  const auto res = solver::validate(rig, {scan}, Scan(), markers, o, {exact_alignment("AU09", RigidTransform())});
  const auto& c = res.captures[0];
  EXPECT_NEAR(c.rig_to_scan.max_mm, 0.5, 1e-9);
  EXPECT_NEAR(c.rig_to_scan.rms_mm, 0.5, 1e-9);
  EXPECT_NEAR(c.scan_to_rig.max_mm, 0.5, 1e-9);
  EXPECT_NEAR(c.scan_to_rig.rms_mm, 0.5, 1e-9);
  EXPECT_GT(c.scan_to_rig.count, 800);
  // Rig vertices over the scan hole have no data; those away from it do.
  int over_hole = 0, over_hole_data = 0;
  for (Eigen::Index i = 0; i < rig.neutral.V.rows(); ++i) {
    const double r = (rig.neutral.V.row(i) - Eigen::RowVector3d(20, 20, 0)).norm();
    if (r < 3.0) {
      ++over_hole;
      over_hole_data += std::isfinite(c.rig_to_scan_distance[static_cast<size_t>(i)]) ? 1 : 0;
    }
  }
  EXPECT_GT(over_hole, 20);
  EXPECT_EQ(over_hole_data, 0);
  // Coverage misses about the hole's area (pi 4^2 plus a ring of triangles) of the 30 x 30 sheet.
  EXPECT_LT(c.coverage, 1.0 - M_PI * 16 / 900.0);
  EXPECT_GT(c.coverage, 0.85);
  // With the holes "filled" (the rig and scan without holes) nothing is excluded: the count rises.
  Rig full = rig;
  full.neutral = test::make_grid(n, n, 1.0);
  const auto res_full = solver::validate(full, {scan}, Scan(), markers, o, {exact_alignment("AU09", RigidTransform())});
  EXPECT_GT(res_full.captures[0].scan_to_rig.count, c.scan_to_rig.count);
}

TEST(Validate, UnseenShareIsTheFaceNoCaptureCovers) {
  // A 30 x 30 mm sheet and two captures of a plane 0.5 mm over it (within the coverage distance):
  // both miss a disc of radius 4 at (10, 10); only the second misses another at (20, 20).
  const int n = 31;
  Rig rig;
  rig.neutral = test::make_grid(n, n, 1.0);
  const TemplateMarkers markers = {{"nose_tip", 0}, {"chin", static_cast<int>(rig.neutral.V.rows()) - 1}};
  auto plane = [](const std::string& name, std::vector<Eigen::Vector3d> holes) {
    Scan scan;
    scan.name = name;
    scan.mesh = test::make_grid(45, 45, 0.8);
    scan.mesh.V.col(0).array() -= 2.6;
    scan.mesh.V.col(1).array() -= 2.6;
    scan.mesh.V.col(2).array() += 0.5;
    for (const auto& h : holes) test::cut_hole(scan.mesh, h + Eigen::Vector3d(0, 0, 0.5), 4.0);
    return scan;
  };
  const Eigen::Vector3d a(10, 10, 0), b(20, 20, 0);
  solver::ValidateOptions o;
  o.regions = all_face();
  o.threads = 1;
  const std::vector<solver::AlignmentResult> exact2 = {exact_alignment("AU09", RigidTransform()),
                                                       exact_alignment("AU10_L", RigidTransform())};
  const auto both = solver::validate(rig, {plane("AU09", {a}), plane("AU10_L", {a, b})}, Scan(), markers, o, exact2);
  ASSERT_EQ(both.unseen.size(), static_cast<size_t>(rig.neutral.V.rows()));
  for (Eigen::Index i = 0; i < rig.neutral.V.rows(); ++i) {
    const Eigen::Vector3d p = rig.neutral.V.row(i).transpose();
    if ((p - a).norm() < 3.0) {
      EXPECT_TRUE(both.unseen[static_cast<size_t>(i)]) << "vertex " << i << " lies in the hole both scans have";
    }
    if ((p - a).norm() > 6.0) {
      EXPECT_FALSE(both.unseen[static_cast<size_t>(i)]) << "vertex " << i << " is covered by some scan";
    }
  }
  // About the shared hole's area of the 900 mm^2 sheet (the hole's rim has no data either).
  const double share = both.summary.unseen_share;
  EXPECT_GT(share, M_PI * 9 / 900.0);
  EXPECT_LT(share, M_PI * 36 / 900.0);
  ASSERT_FALSE(both.summary.unseen_share_by_region.empty());
  double by_region_max = 0.0;
  for (const auto& [r, x] : both.summary.unseen_share_by_region) {
    EXPECT_GE(x, 0.0);
    EXPECT_LE(x, 1.0);
    by_region_max = std::max(by_region_max, x);
  }
  EXPECT_GE(by_region_max, share - 1e-12);  // some region holds at least the face's share
  // The second capture alone leaves both holes unseen: about twice the share.
  const auto one = solver::validate(rig, {plane("AU10_L", {a, b})}, Scan(), markers, o, {exact2[1]});
  EXPECT_NEAR(one.summary.unseen_share, 2 * share, 0.25 * share);
  // Complete scans leave nothing unseen.
  const auto none = solver::validate(rig, {plane("AU09", {}), plane("AU10_L", {})}, Scan(), markers, o, exact2);
  EXPECT_EQ(none.summary.unseen_share, 0.0);
  EXPECT_EQ(std::count(none.unseen.begin(), none.unseen.end(), true), 0);
}

TEST(Validate, ScanMissedCountsTheScanSamplesTheRigDoesNotReach) {
  // The rig a flat sheet; the scan the same sheet with a disc of radius 4 raised by 2 mm (a feature
  // the rig does not follow). The RMS averages the disc into the sheet; the missed share is the
  // disc's share of the scan samples with data.
  Rig rig;
  rig.neutral = test::make_grid(31, 31, 1.0);
  TemplateMarkers markers = {{"nose_tip", 0}, {"chin", static_cast<int>(rig.neutral.V.rows()) - 1}};
  Scan scan;
  scan.name = "AU12_L";
  scan.mesh = test::make_grid(45, 45, 0.8);
  scan.mesh.V.col(0).array() -= 2.6;
  scan.mesh.V.col(1).array() -= 2.6;
  const Eigen::RowVector2d centre(15.3, 14.7);
  int inner = 0, disc = 0;
  for (Eigen::Index i = 0; i < scan.mesh.V.rows(); ++i) {
    const double r = (scan.mesh.V.row(i).head<2>() - centre).norm();
    if (r < 4.0) {
      scan.mesh.V(i, 2) += 2.0;
      ++disc;
      inner += r < 3.0 ? 1 : 0;  // the disc's rim ring has tilted normals and may lose its data
    }
  }
  solver::ValidateOptions o;
  o.regions = all_face();
  o.threads = 1;
  const auto res = solver::validate(rig, {scan}, Scan(), markers, o, {exact_alignment("AU12_L", RigidTransform())});
  const auto& c = res.captures[0];
  ASSERT_GT(c.scan_to_rig.count, 900);
  EXPECT_DOUBLE_EQ(res.miss_mm, 1.0);
  EXPECT_GE(c.scan_missed, static_cast<double>(inner) / c.scan_to_rig.count);
  EXPECT_LE(c.scan_missed, static_cast<double>(disc) / c.scan_to_rig.count);
  EXPECT_GT(c.scan_missed, 0.03);
  EXPECT_EQ(c.scan_missed_pure, c.scan_missed);  // no corrective: the pure sum is the rig
  EXPECT_NEAR(c.scan_to_rig.max_mm, 2.0, 1e-9);
  EXPECT_LT(c.scan_to_rig.rms_mm, 0.6);  // the RMS alone does not say a feature is 2 mm off
  // The disc is 2 mm off: a 2.5 mm miss distance finds nothing, a 1.5 mm one the same as 1 mm.
  o.miss_mm = 2.5;
  const auto wide = solver::validate(rig, {scan}, Scan(), markers, o, {exact_alignment("AU12_L", RigidTransform())});
  EXPECT_EQ(wide.captures[0].scan_missed, 0.0);
  o.miss_mm = 1.5;
  EXPECT_EQ(solver::validate(rig, {scan}, Scan(), markers, o, {exact_alignment("AU12_L", RigidTransform())}).captures[0].scan_missed,
            c.scan_missed);
  // A limit on the missed share flags the capture over it, and only then.
  solver::Thresholds t;
  t.max_missed = 0.5 * c.scan_missed;
  const auto flagged = solver::check_thresholds(res, t);
  ASSERT_EQ(flagged.size(), 1u);
  EXPECT_EQ(flagged[0].capture, "AU12_L");
  EXPECT_NE(flagged[0].reason.find("scan missed by 1 mm"), std::string::npos) << flagged[0].reason;
  t.max_missed = 1.5 * c.scan_missed;
  EXPECT_TRUE(solver::check_thresholds(res, t).empty());
  o.miss_mm = 0.0;
  EXPECT_THROW(solver::validate(rig, {scan}, Scan(), markers, o, {exact_alignment("AU12_L", RigidTransform())}), InvalidInputError);
}

TEST(Validate, ThresholdsFlagAWrongShapeAndOnlyTheCapturesItDrives) {
  std::mt19937 rng(3);
  std::vector<Scan> scans;
  std::vector<solver::AlignmentResult> align;
  const std::vector<std::tuple<std::string, double, double>> caps = {
      {"AU12_L", 1.0, 0.0}, {"AU12_R", 0.0, 1.0}, {"AU12_L+AU12_R", 1.0, 1.0}};
  unsigned seed = 20;
  for (const auto& [name, wl, wr] : caps) {
    const RigidTransform T = test::random_rigid(rng, 10, 20);
    scans.push_back(sheet_scan(name, wl, wr, seed++, T));
    align.push_back(exact_alignment(name, T));
  }
  solver::ValidateOptions o;
  o.regions = all_face();
  solver::Thresholds th;
  th.max_rms_mm = 0.15;
  th.max_p95_mm = 0.3;
  const auto good = solver::validate(sheet_rig(), scans, Scan(), sheet_markers(21), o, align);
  for (const auto& c : good.captures) EXPECT_LT(c.rig_to_scan.rms_mm, 0.1) << c.name;
  EXPECT_TRUE(solver::check_thresholds(good, th).empty());
  const auto bad = solver::validate(sheet_rig(2.0), scans, Scan(), sheet_markers(21), o, align);
  const auto v = solver::check_thresholds(bad, th);
  std::set<std::string> flagged;
  for (const auto& x : v) flagged.insert(x.capture);
  EXPECT_EQ(flagged, (std::set<std::string>{"AU12_L", "AU12_L+AU12_R"}));
  ASSERT_FALSE(v.empty());
  EXPECT_NE(v[0].reason.find("mm >"), std::string::npos) << v[0].reason;
  EXPECT_EQ(bad.summary.worst_capture.rfind("AU12_L", 0), 0u);
  // Off limits flag nothing.
  EXPECT_TRUE(solver::check_thresholds(bad, solver::Thresholds()).empty());
}

TEST(Validate, HoldoutCallsTheRefitForEachCombinationCapture) {
  std::mt19937 rng(5);
  std::vector<Scan> scans;
  std::vector<solver::AlignmentResult> align;
  for (const auto& [name, wl, wr] : std::vector<std::tuple<std::string, double, double>>{
           {"AU12_L", 1.0, 0.0}, {"AU12_L+AU12_R", 1.0, 1.0}, {"AU12_R", 0.0, 1.0}}) {
    const RigidTransform T = test::random_rigid(rng, 10, 20);
    scans.push_back(sheet_scan(name, wl, wr, 40, T));
    align.push_back(exact_alignment(name, T));
  }
  solver::ValidateOptions o;
  o.regions = all_face();
  o.holdout = true;
  EXPECT_THROW(solver::validate(sheet_rig(), scans, Scan(), sheet_markers(21), o, align), SolverError);
  std::vector<std::string> calls;
  o.refit = [&](int index, const std::string& name) {
    calls.push_back(std::to_string(index) + ":" + name);
    Rig r = sheet_rig();
    r.correctives.clear();  // without the combination there is nothing to fit its corrective from
    return r;
  };
  const auto res = solver::validate(sheet_rig(), scans, Scan(), sheet_markers(21), o, align);
  EXPECT_EQ(calls, (std::vector<std::string>{"1:AU12_L+AU12_R"}));
  EXPECT_FALSE(res.captures[0].holdout.has_value());
  ASSERT_TRUE(res.captures[1].holdout.has_value());
  // The refit lacks the corrective: it predicts the capture as the pure sum does.
  EXPECT_NEAR(res.captures[1].holdout->rms_mm, res.captures[1].rig_to_scan_pure.rms_mm, 1e-9);
  EXPECT_GT(res.captures[1].holdout->rms_mm, res.captures[1].rig_to_scan.rms_mm);
  ASSERT_TRUE(res.summary.mean_holdout_rms_mm.has_value());
}

TEST(Validate, BadInputIsAnError) {
  const Rig rig = sheet_rig();
  std::vector<Scan> scans = {sheet_scan("AU12_L", 1.0, 0.0, 1, RigidTransform())};
  solver::ValidateOptions o;
  o.regions = all_face();
  EXPECT_THROW(solver::validate(rig, scans, Scan(), sheet_markers(21), o, {exact_alignment("other", RigidTransform())}),
               InvalidInputError);
  EXPECT_THROW(solver::validate(rig, scans, Scan(), sheet_markers(21), o,
                                {exact_alignment("AU12_L", RigidTransform()), exact_alignment("x", RigidTransform())}),
               InvalidInputError);
  scans[0].activations = {{"AU99", 1.0}};
  try {
    solver::validate(rig, scans, Scan(), sheet_markers(21), o, {exact_alignment("AU12_L", RigidTransform())});
    FAIL() << "expected InvalidInputError";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("AU12_L"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("AU99"), std::string::npos) << e.what();
  }
  EXPECT_THROW(solver::face_regions(rig.neutral, {{"nose_tip", 99999}}), InvalidInputError);
  EXPECT_THROW(solver::face_regions(rig.neutral, {{"mk_temple_L", 0}}), InvalidInputError);  // no facial landmark
}

// ----------------------------------------------------------------------------- ict-demo ground truth

class IctDemo : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string ds = std::string(SUPERPOSE_DATASETS) + "/ict-demo";
    data_ = new io::SessionData(io::load_session(io::read_session(ds + "/session.json")));
    // Through the rig files, as the validate command reads them.
    const std::string dir = test::temp_dir("gt-rig");
    io::write_rig_files(dir, bench::read_gt_rig(ds, data_->session));
    rig_ = new Rig(io::read_rig(dir));
  }
  static void TearDownTestSuite() {
    delete data_;
    delete rig_;
  }
  static io::SessionData* data_;
  static Rig* rig_;
};
io::SessionData* IctDemo::data_ = nullptr;
Rig* IctDemo::rig_ = nullptr;

TEST_F(IctDemo, RegionsFollowTheLandmarks) {
  const auto& m = data_->template_markers;
  const auto region = solver::face_regions(rig_->neutral, m);
  auto at = [&](const char* name) { return region[static_cast<size_t>(m.at(name))]; };
  EXPECT_EQ(at("nose_tip"), static_cast<int>(FaceRegion::nose));
  EXPECT_EQ(at("chin"), static_cast<int>(FaceRegion::chin));
  EXPECT_EQ(at("eye_outer_L"), static_cast<int>(FaceRegion::eyes));
  EXPECT_EQ(at("brow_mid_R"), static_cast<int>(FaceRegion::brows));
  EXPECT_EQ(at("mouth_corner_L"), static_cast<int>(FaceRegion::mouth));
  EXPECT_EQ(at("jaw_R"), static_cast<int>(FaceRegion::cheeks));
  EXPECT_EQ(at("mk_scalp_C"), -1);
  std::vector<int> count(6, 0);
  int outside = 0;
  for (int r : region) (r >= 0 ? count[static_cast<size_t>(r)] : outside)++;
  for (int r = 0; r < 6; ++r) EXPECT_GT(count[static_cast<size_t>(r)], 100) << to_string(static_cast<FaceRegion>(r));
  EXPECT_GT(outside, 300);  // the cranium and the sides of the head are not face
  const auto frame = solver::face_frame(rig_->neutral, m);
  const Eigen::Vector3d nose = rig_->neutral.vertex(m.at("nose_tip"));
  const Eigen::Vector3d eyes = 0.5 * (rig_->neutral.vertex(m.at("eye_outer_L")) + rig_->neutral.vertex(m.at("eye_outer_R")));
  EXPECT_GT(frame.forward.dot((nose - eyes).normalized()), 0.3);
  EXPECT_GT(frame.up.dot((eyes - rig_->neutral.vertex(m.at("chin"))).normalized()), 0.9);
  EXPECT_GT(frame.left.dot((rig_->neutral.vertex(m.at("eye_outer_L")) - eyes).normalized()), 0.99);
}

TEST_F(IctDemo, GroundTruthRigResidualsAreAboutTheScanNoise) {
  solver::ValidateOptions o;
  const auto res = solver::validate(*rig_, data_->scans, data_->neutral, data_->template_markers, o);
  ASSERT_EQ(res.captures.size(), 36u);
  // Scan noise 0.15 mm per axis: the distance of the true surface to the noisy scan is its normal
  // component, averaged over a triangle's corners (about 0.7 sigma), plus resampling and pose error.
  constexpr double kNoise = 0.15;
  double pure_minus_corrected = 0.0;
  for (const auto& c : res.captures) {
    EXPECT_GT(c.rig_to_scan.rms_mm, 0.4 * kNoise) << c.name;
    EXPECT_LT(c.rig_to_scan.rms_mm, 2.5 * kNoise) << c.name;
    EXPECT_GT(c.scan_to_rig.rms_mm, 0.4 * kNoise) << c.name;
    EXPECT_LT(c.scan_to_rig.rms_mm, 2.0 * kNoise) << c.name;
    EXPECT_GT(c.coverage, 0.7) << c.name;  // the scans have holes at the eyes and under the nose
    EXPECT_EQ(c.regions.size(), 6u);
    if (c.correctives_active) pure_minus_corrected += c.rig_to_scan_pure.rms_mm - c.rig_to_scan.rms_mm;
  }
  EXPECT_GT(pure_minus_corrected / 16, 0.05);  // the correctives matter on the combinations
  solver::Thresholds th;
  th.max_rms_mm = 0.4;
  EXPECT_TRUE(solver::check_thresholds(res, th).empty());

  // A deliberately wrong shape (AU12_L twice as strong) is flagged, on the captures that use it.
  Rig wrong = *rig_;
  wrong.shapes[static_cast<size_t>(wrong.shape_index("AU12_L"))].delta *= 2.0;
  const auto bad = solver::validate(wrong, data_->scans, data_->neutral, data_->template_markers, o, res.alignment);
  std::set<std::string> flagged;
  for (const auto& v : solver::check_thresholds(bad, th)) flagged.insert(v.capture);
  EXPECT_TRUE(flagged.count("AU12_L"));
  for (const auto& name : flagged) EXPECT_NE(name.find("AU12_L"), std::string::npos) << name;
  EXPECT_EQ(bad.summary.worst_capture.find("AU12_L") != std::string::npos, true) << bad.summary.worst_capture;
}
