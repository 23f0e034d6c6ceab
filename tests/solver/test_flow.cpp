// The flow prior (solver/flow_prior.hpp): skin motion along the surface from shape images.
#include "superpose/mesh/geometry.hpp"
#include "superpose/solver/fit_rig.hpp"
#include "superpose/solver/flow_prior.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace superpose {
namespace {

// A textured height field: small bumps of both signs scattered over a 100 mm square (the
// features a face's curvature images show), fixed by the seed.
struct Texture {
  std::vector<Eigen::Vector3d> bumps;  // x, y, height
  explicit Texture(unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> pos(0.0, 100.0), height(-1.2, 1.2);
    for (int k = 0; k < 220; ++k) bumps.emplace_back(pos(rng), pos(rng), height(rng));
  }
  double operator()(double x, double y) const {
    double z = 0;
    for (const auto& b : bumps) {
      const double d2 = (x - b.x()) * (x - b.x()) + (y - b.y()) * (y - b.y());
      if (d2 < 16.0) z += b.z() * std::pow(1.0 - d2 / 16.0, 2);  // radius 4 mm
    }
    return z;
  }
};

const Eigen::Vector2d kCentre(50, 50);
constexpr double kSlideMm = 6.0, kSlideRadius = 35.0;

// The slide along the skin: material point (x, y) moves by slide(x, y) in +x.
double slide(double x, double y) {
  const double d = (Eigen::Vector2d(x, y) - kCentre).norm();
  return d < kSlideRadius ? kSlideMm * std::pow(1.0 - (d / kSlideRadius) * (d / kSlideRadius), 2) : 0.0;
}

// A scan of the textured surface on its own grid (spacing 1.3 mm), the skin slid or not, with noise.
Mesh scan_of(const Texture& h, bool slid, double noise, unsigned seed) {
  Mesh m = test::make_grid(78, 78, 1.3);
  test::displace(m, [&](const Eigen::Vector3d& p) {
    return Eigen::Vector3d(slid ? slide(p.x(), p.y()) : 0.0, 0.0, h(p.x(), p.y()));
  });
  test::add_noise(m, noise, seed);
  return m;
}

Mesh model_of(const Texture& h) {
  Mesh m = test::make_grid(51, 51, 2.0);
  test::displace(m, [&](const Eigen::Vector3d& p) { return Eigen::Vector3d(0, 0, h(p.x(), p.y())); });
  return m;
}

TEST(FlowPrior, FindsSkinSlidingAlongItselfWhereClosestPointsCannot) {
  const Texture h(5);
  const Mesh model = model_of(h);
  const solver::FlowPrior prior(model, scan_of(h, false, 0.1, 1), {}, {});
  ASSERT_FALSE(prior.empty());
  EXPECT_GT(prior.view().z(), 0.99);  // the surface faces +z
  const Mesh slid = scan_of(h, true, 0.1, 2);
  const solver::FlowTargets t = prior.targets(slid.V, slid.F);
  // Deterministic: the same scan gives the same predictions to the last bit.
  const solver::FlowTargets again = prior.targets(slid.V, slid.F);
  ASSERT_EQ(again.size(), t.size());
  for (size_t q = 0; q < t.size(); ++q) {
    EXPECT_EQ(again.vertex[q], t.vertex[q]);
    EXPECT_EQ((again.position[q] - t.position[q]).cwiseAbs().maxCoeff(), 0.0);
  }
  double e_in = 0, e_out = 0, m_in = 0;
  int n_in = 0, n_out = 0;
  for (size_t q = 0; q < t.size(); ++q) {
    const Eigen::Vector3d p = model.V.row(t.vertex[q]).transpose();
    const Eigen::Vector3d truth(slide(p.x(), p.y()), 0, 0);
    const Eigen::Vector3d predicted = t.position[q] - p;
    const double d = (p.head<2>() - kCentre).norm();
    if (d < 15) {
      e_in += (predicted - truth).squaredNorm();
      m_in += truth.norm();
      ++n_in;
    } else if (d > kSlideRadius + 5 && p.x() > 8 && p.x() < 92 && p.y() > 8 && p.y() < 92) {
      e_out += (predicted - truth).squaredNorm();
      ++n_out;
    }
    EXPECT_GT(t.confidence[q], 0.0);
    EXPECT_LE(t.confidence[q], 1.0);
  }
  ASSERT_GT(n_in, 100);
  ASSERT_GT(n_out, 100);
  e_in = std::sqrt(e_in / n_in);
  e_out = std::sqrt(e_out / n_out);
  std::printf("flow: slide of %.1f mm (mean within 15 mm) found to %.2f mm RMS; static skin %.2f mm RMS (%d / %d targets)\n", m_in / n_in,
              e_in, e_out, n_in, n_out);
  // A closest-point pairing sees none of this slide (the surface is the same plane): the
  // predicted motion must carry most of it, and static skin must stay near still.
  EXPECT_LT(e_in, 0.25 * m_in / n_in);
  EXPECT_LT(e_out, 0.5);
}

TEST(FlowPrior, SignificanceKeepsTheMotionAndDropsTheFlowsNoise) {
  const Texture h(9);
  const Mesh model = model_of(h);
  const solver::FlowPrior prior(model, scan_of(h, false, 0.15, 1), {}, {});
  std::vector<solver::FlowTargets> targets;
  for (unsigned c = 0; c < 5; ++c) {
    const Mesh s = scan_of(h, c == 2, 0.15, 10 + c);  // capture 2 slides, the others are static
    targets.push_back(prior.targets(s.V, s.F));
  }
  std::vector<size_t> before;
  for (const auto& t : targets) before.push_back(t.size());
  solver::keep_significant_flow(targets, model.V, 5.0, 2.0);
  std::printf("kept of each capture's predictions:");
  for (unsigned c = 0; c < 5; ++c) std::printf(" %zu / %zu", targets[c].size(), before[c]);
  std::printf(" (capture 2 slides)\n");
  // The flow's rare outliers on static skin: under 1 % survive.
  for (unsigned c = 0; c < 5; ++c) {
    if (c == 2) continue;
    EXPECT_LT(targets[c].size(), before[c] / 100 + 1) << "static capture " << c;
  }
  const size_t before_slide = before[2];
  // What is kept of the sliding capture is the slide: its truth moves more than 2 mm.
  ASSERT_GT(targets[2].size(), before_slide / 10);
  int wrong = 0;
  for (size_t q = 0; q < targets[2].size(); ++q) {
    const Eigen::Vector3d p = model.V.row(targets[2].vertex[q]).transpose();
    if (slide(p.x(), p.y()) < 1.0) ++wrong;
  }
  EXPECT_LT(wrong, static_cast<int>(targets[2].size() / 50 + 1));
}

TEST(FlowPrior, NoNeutralScanOrNoFacingSkinGivesNoTargets) {
  const Texture h(3);
  const Mesh model = model_of(h);
  EXPECT_TRUE(solver::FlowPrior(model, Mesh(), {}, {}).empty());
  std::vector<char> none(static_cast<size_t>(model.num_vertices()), 0);
  const solver::FlowPrior blind(model, scan_of(h, false, 0.1, 1), {}, none);
  const Mesh s = scan_of(h, true, 0.1, 2);
  EXPECT_EQ(blind.targets(s.V, s.F).size(), 0u);
}

// The fit with the flow: a textured skin slides 6 mm along itself in one capture of five (the
// others hold still, so the flow's noise is measurable). Closest points see no motion at all (the
// slid surface is the same height field up to the texture's shift); the flow's targets carry it.
TEST(FlowPrior, FitRecoversASlideThatClosestPointsMiss) {
  const Texture h(21);
  const Mesh neutral = model_of(h);
  Scan neutral_scan;
  neutral_scan.name = "neutral";
  neutral_scan.mesh = scan_of(h, false, 0.1, 1);
  Session s;
  const std::vector<std::string> names = {"AU01_L", "AU01_R", "AU09", "AU04_L", "AU04_R"};
  std::vector<solver::CaptureData> caps;
  for (size_t k = 0; k < names.size(); ++k) {
    s.shapes.push_back({names[k], names[k]});
    solver::CaptureData c;
    c.name = names[k];
    c.activations = {{names[k], 1.0}};
    c.scan.name = names[k];
    c.scan.mesh = scan_of(h, names[k] == "AU09", 0.1, 30 + static_cast<unsigned>(k));
    caps.push_back(c);
  }
  auto error = [&](const Rig& rig) {  // RMS delta error of AU09 within 20 mm of the slide's centre
    return test::delta_rms_within(neutral, rig.shapes[2].delta, kCentre, 20.0, [&](int v) {
      return Eigen::Vector3d(slide(neutral.V(v, 0), neutral.V(v, 1)), 0, 0);
    });
  };
  solver::RigFitOptions o;
  o.refine_neutral = false;
  const solver::RigFitResult with = solver::fit_rig(neutral, neutral_scan, s, caps, o);
  solver::RigFitOptions off = o;
  off.flow_weight = 0;
  const solver::RigFitResult without = solver::fit_rig(neutral, neutral_scan, s, caps, off);
  const double e = error(with.rig), e_off = error(without.rig);
  double still = 0;  // the static muscles' largest motion
  for (size_t k = 0; k < names.size(); ++k)
    if (k != 2) still = std::max(still, with.rig.shapes[k].delta.rowwise().norm().maxCoeff());
  std::printf("textured slide of %.1f mm: AU09 delta RMS error %.2f mm with the flow, %.2f without; static muscles move at most %.2f mm\n",
              kSlideMm, e, e_off, still);
  EXPECT_LT(e, 0.5 * e_off);
  EXPECT_LT(e, 1.5);
  EXPECT_LT(still, 1.0);
}

}  // namespace
}  // namespace superpose
