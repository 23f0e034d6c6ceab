// The rig fit gives the same rig whatever the number of threads: every parallel loop of fit_rig
// writes only its own slots, so one thread and two (and two again) agree to the last bits.
// A capture left out (use = false, as in validate --holdout) is part of the fixture.
#include "superpose/solver/fit_rig.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

using namespace superpose;

namespace {
const Eigen::Vector3d kA = test::head_surface_point(1.2, 1.2);
const Eigen::Vector3d kB = test::head_surface_point(1.2, 1.6);
const Eigen::Vector3d kC = test::head_surface_point(0.6, 3.5);
Eigen::Vector3d delta_a(const Eigen::Vector3d& p) { return test::bump(p, kA, 35.0, 2.5 * kA.normalized()); }
Eigen::Vector3d delta_b(const Eigen::Vector3d& p) { return test::bump(p, kB, 35.0, 2.0 * kB.normalized()); }
Eigen::Vector3d delta_c(const Eigen::Vector3d& p) { return test::bump(p, kC, 30.0, 1.5 * kC.normalized()); }
Eigen::Vector3d corr_ab(const Eigen::Vector3d& p) {
  const Eigen::Vector3d c = 0.5 * (kA + kB);
  return test::bump(p, c, 18.0, -1.2 * c.normalized());
}

Mesh scan_of(const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& expression, unsigned seed) {
  Mesh m = test::make_head(40, 80, seed, 0.3);
  test::displace(m, expression);
  test::add_noise(m, 0.05, seed + 100);
  return m;
}

double max_abs_difference(const RowMatrix3d& a, const RowMatrix3d& b) {
  EXPECT_EQ(a.rows(), b.rows());
  return a.rows() == b.rows() && a.rows() > 0 ? (a - b).cwiseAbs().maxCoeff() : 0.0;
}
}  // namespace

TEST(FitRig, SameRigOnOneAndTwoThreads) {
  const Mesh neutral = test::make_head(24, 48, 0, 0.0);
  Scan neutral_scan;
  neutral_scan.name = "neutral";
  neutral_scan.mesh = scan_of([](const Eigen::Vector3d&) { return Eigen::Vector3d::Zero(); }, 1);
  for (int v = 0; v < neutral.num_vertices(); v += 97) neutral_scan.markers["lm_" + std::to_string(v)] = neutral.V.row(v).transpose();
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}, {"AU04_L", "c"}};
  s.correctives = {{"AU01_L", "AU02_L"}, {"AU02_L", "AU04_L"}};
  auto capture = [&](const std::string& name, Activations act, std::function<Eigen::Vector3d(const Eigen::Vector3d&)> f,
                     unsigned seed, bool use) {
    solver::CaptureData c;
    c.name = name;
    c.activations = std::move(act);
    c.scan.name = name;
    c.scan.mesh = scan_of(f, seed);
    c.scan.markers = neutral_scan.markers;
    c.pose = RigidTransform::identity();
    c.use = use;
    return c;
  };
  std::vector<solver::CaptureData> caps;
  caps.push_back(capture("AU01_L", {{"AU01_L", 1.0}}, delta_a, 2, true));
  caps.push_back(capture("AU02_L", {{"AU02_L", 1.0}}, delta_b, 3, true));
  caps.push_back(capture("AU04_L", {{"AU04_L", 1.0}}, delta_c, 4, true));
  caps.push_back(capture("AU01_L+AU02_L", {{"AU01_L", 1.0}, {"AU02_L", 1.0}},
                         [](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_b(p) + corr_ab(p); }, 5, true));
  caps.push_back(capture("AU02_L+AU04_L", {{"AU02_L", 1.0}, {"AU04_L", 1.0}},
                         [](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_b(p) + delta_c(p); }, 6, true));
  // Left out, as the holdout refit leaves a capture out.
  caps.push_back(capture("AU01_L+AU04_L", {{"AU01_L", 1.0}, {"AU04_L", 1.0}},
                         [](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_c(p); }, 7, false));

  auto fit = [&](int threads) {
    std::vector<solver::CaptureData> c = caps;  // the fit refines the poses in place
    solver::RigFitOptions o;
    o.threads = threads;
    return solver::fit_rig(neutral, neutral_scan, s, c, o);
  };
  const solver::RigFitResult r_one = fit(1), r_two = fit(2), r_again = fit(2);
  const Rig &one = r_one.rig, &two = r_two.rig, &again = r_again.rig;
  // The reports of the fits later ones replaced (the correctives' first sweep at least) come in
  // the same order with the same work whatever the threads.
  auto summary = [](const solver::RigFitResult& r) {
    std::vector<std::pair<std::string, int>> out;
    for (const auto& f : r.superseded) out.emplace_back(f.name, f.iterations);
    return out;
  };
  EXPECT_GE(r_one.superseded.size(), 2u);
  EXPECT_EQ(summary(r_one), summary(r_two));
  EXPECT_EQ(summary(r_two), summary(r_again));
  ASSERT_EQ(one.shapes.size(), 3u);
  ASSERT_EQ(one.correctives.size(), 2u);
  double worst = max_abs_difference(one.neutral.V, two.neutral.V);
  worst = std::max(worst, max_abs_difference(two.neutral.V, again.neutral.V));
  for (size_t k = 0; k < one.shapes.size(); ++k) {
    worst = std::max(worst, max_abs_difference(one.shapes[k].delta, two.shapes[k].delta));
    worst = std::max(worst, max_abs_difference(two.shapes[k].delta, again.shapes[k].delta));
  }
  for (size_t k = 0; k < one.correctives.size(); ++k) {
    worst = std::max(worst, max_abs_difference(one.correctives[k].delta, two.correctives[k].delta));
    worst = std::max(worst, max_abs_difference(two.correctives[k].delta, again.correctives[k].delta));
  }
  EXPECT_LE(worst, 1e-9) << "mm, largest difference of a rig delta between thread counts or runs";
  // The fit did something: the muscles moved.
  EXPECT_GT(one.shapes[0].delta.rowwise().norm().maxCoeff(), 1.0);
}
