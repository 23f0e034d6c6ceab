// The flow prior (solver/flow_prior.hpp): skin motion along the surface from shape images.
#include "superpose/mesh/geometry.hpp"
#include "superpose/solver/consistency.hpp"
#include "superpose/solver/fit_rig.hpp"
#include "superpose/solver/flow_prior.hpp"
#include "superpose/solver/validate.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>

namespace superpose {
namespace {

// A textured height field: small bumps of both signs scattered over a 100 mm square (the
// features a face's curvature images show), fixed by the seed.
struct Texture {
  std::vector<Eigen::Vector3d> bumps;  // x, y, height
  explicit Texture(unsigned seed, double size_mm = 100.0) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> pos(0.0, size_mm), height(-1.2, 1.2);
    const int n = static_cast<int>(std::lround(220.0 * size_mm * size_mm / 1e4));
    for (int k = 0; k < n; ++k) bumps.emplace_back(pos(rng), pos(rng), height(rng));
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

// A scan of the textured surface on its own grid (spacing 1.3 mm), material point (x, y) slid by
// slid_by(x, y) in +x, with noise.
Mesh scan_of(const Texture& h, const std::function<double(double, double)>& slid_by, double noise, unsigned seed, int n = 78) {
  Mesh m = test::make_grid(n, n, 1.3);
  test::displace(m, [&](const Eigen::Vector3d& p) { return Eigen::Vector3d(slid_by(p.x(), p.y()), 0.0, h(p.x(), p.y())); });
  test::add_noise(m, noise, seed);
  return m;
}

// ... slid by slide() or not.
Mesh scan_of(const Texture& h, bool slid, double noise, unsigned seed) {
  return scan_of(h, [&](double x, double y) { return slid ? slide(x, y) : 0.0; }, noise, seed);
}

Mesh model_of(const Texture& h, int n = 51) {
  Mesh m = test::make_grid(n, n, 2.0);
  test::displace(m, [&](const Eigen::Vector3d& p) { return Eigen::Vector3d(0, 0, h(p.x(), p.y())); });
  return m;
}

// The neutral scan of the textured skin: nothing slid, 0.1 mm noise.
Scan neutral_scan_of(const Texture& h, int n = 78) {
  Scan scan;
  scan.name = "neutral";
  scan.mesh = scan_of(h, [](double, double) { return 0.0; }, 0.1, 1, n);
  return scan;
}

// A smooth bump of height 1 at c, zero beyond `radius`.
double bell(const Eigen::Vector2d& p, const Eigen::Vector2d& c, double radius) {
  const double d = (p - c).norm() / radius;
  return d < 1 ? std::pow(1.0 - d * d, 2) : 0.0;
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

TEST(FlowPrior, ACorrectivesTargetIsKeptWithinHalfItsMembersMotionAndDroppedBeyond) {
  // The members' sum moved this vertex 4 mm up; interference of up to half that is believed, in
  // any direction, and a mismatch farther from the sum than that is not.
  const Eigen::Vector3d rest(10, 20, 30), base = rest + Eigen::Vector3d(0, 0, 4);
  const Eigen::Vector3d along(0.6, 0.8, 0), back(0, 0, -1);
  EXPECT_TRUE(solver::flow_within_motion(base + 1.9 * along, base, rest, 0.5, 1.0));
  EXPECT_FALSE(solver::flow_within_motion(base + 2.1 * along, base, rest, 0.5, 1.0));
  EXPECT_TRUE(solver::flow_within_motion(base + 1.9 * back, base, rest, 0.5, 1.0));
  EXPECT_FALSE(solver::flow_within_motion(base + 12.0 * along, base, rest, 0.5, 1.0));  // a lip matched to the wrong line
  // Where the sum barely moves, the floor sets the scale: 0.5 x 1 mm.
  const Eigen::Vector3d still = rest + Eigen::Vector3d(0.1, 0, 0);
  EXPECT_TRUE(solver::flow_within_motion(still + 0.45 * along, still, rest, 0.5, 1.0));
  EXPECT_FALSE(solver::flow_within_motion(still + 0.55 * along, still, rest, 0.5, 1.0));
  // The share scales the bound.
  EXPECT_TRUE(solver::flow_within_motion(base + 2.9 * along, base, rest, 0.75, 1.0));
  EXPECT_FALSE(solver::flow_within_motion(base + 3.1 * along, base, rest, 0.75, 1.0));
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
  const Scan neutral_scan = neutral_scan_of(h);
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


// Two actions slide overlapping patches of the textured skin 4 mm along +x; their combination
// slides 2.5 mm further where they overlap (interference along the skin, which closest points
// cannot see). The corrective takes it from the combination's flow targets, which lie within half
// the members' motion of their sum; without them it cannot, nor with a bound that believes almost
// no interference (share 0.05).
TEST(FlowPrior, ACorrectiveTakesInterferenceAlongTheSkinFromItsCapturesFlow) {
  const Texture h(33);
  const Mesh neutral = model_of(h);
  const Scan neutral_scan = neutral_scan_of(h);
  const Eigen::Vector2d ca(40, 50), cb(60, 50), mid(50, 50);
  auto a = [&](double x, double y) { return 4.0 * bell({x, y}, ca, 35.0); };
  auto b = [&](double x, double y) { return 4.0 * bell({x, y}, cb, 35.0); };
  auto extra = [&](double x, double y) { return 2.5 * bell({x, y}, mid, 14.0); };
  Session s;
  // Most captures hold this skin still, as on a face, so that the flow's noise there is measurable.
  const std::vector<std::string> names = {"AU01_L", "AU01_R", "AU04_L", "AU04_R", "AU09", "AU10_L", "AU10_R", "AU15_L", "AU15_R"};
  for (const auto& n : names) s.shapes.push_back({n, n});
  s.correctives = {{"AU01_L", "AU01_R"}};
  std::vector<solver::CaptureData> caps;
  for (size_t k = 0; k <= names.size(); ++k) {
    solver::CaptureData c;
    std::function<double(double, double)> f = [](double, double) { return 0.0; };
    if (k < names.size()) {
      c.name = names[k];
      c.activations = {{names[k], 1.0}};
      if (k == 0) f = a;
      if (k == 1) f = b;
    } else {
      c.name = "AU01_L+AU01_R";
      c.activations = {{"AU01_L", 1.0}, {"AU01_R", 1.0}};
      f = [&](double x, double y) { return a(x, y) + b(x, y) + extra(x, y); };
    }
    c.scan.name = c.name;
    c.scan.mesh = scan_of(h, f, 0.1, 50 + static_cast<unsigned>(k));
    caps.push_back(c);
  }
  auto error = [&](const Rig& rig) {  // the corrective's RMS error within 12 mm of the overlap's centre
    return test::delta_rms_within(neutral, rig.correctives[0].delta, mid, 12.0, [&](int v) {
      return Eigen::Vector3d(extra(neutral.V(v, 0), neutral.V(v, 1)), 0, 0);
    });
  };
  // The flow's own part, with the corrective's attenuation prior (RigFitOptions::
  // corrective_attenuation_weight) off: that prior extrapolates a corrective's motion along the
  // skin from its motion across it, which on this bumpy texture is the slide's shadow, and it
  // spreads the narrow extra slide over the whole overlap (docs/fitting.md, Known gaps: 0.63 ->
  // 0.76 mm here at its default weight). With it on (last) the flow still carries the
  // interference.
  solver::RigFitOptions o;
  o.refine_neutral = false;
  o.refine_combination_poses = false;
  o.corrective_attenuation_weight = 0;
  const double e = error(solver::fit_rig(neutral, neutral_scan, s, caps, o).rig);
  solver::RigFitOptions off = o;
  off.flow_correctives = false;
  const double e_off = error(solver::fit_rig(neutral, neutral_scan, s, caps, off).rig);
  solver::RigFitOptions tight = o;
  tight.corrective_flow_share = 0.05;
  const double e_tight = error(solver::fit_rig(neutral, neutral_scan, s, caps, tight).rig);
  solver::RigFitOptions defaults = o;
  defaults.corrective_attenuation_weight = solver::RigFitOptions{}.corrective_attenuation_weight;
  const double e_default = error(solver::fit_rig(neutral, neutral_scan, s, caps, defaults).rig);
  solver::RigFitOptions defaults_off = defaults;
  defaults_off.flow_correctives = false;
  const double e_default_off = error(solver::fit_rig(neutral, neutral_scan, s, caps, defaults_off).rig);
  std::printf("interference of 2.5 mm along the skin: corrective RMS error %.2f mm with its flow, %.2f without, %.2f with a 0.05 bound; "
              "with the attenuation prior too %.2f with the flow, %.2f without\n",
              e, e_off, e_tight, e_default, e_default_off);
  EXPECT_LT(e, 0.6 * e_off);
  EXPECT_LT(e, 0.6 * e_tight);
  EXPECT_GT(e_tight, 0.8 * e_off);
  EXPECT_LT(e_default, 0.8 * e_default_off);
}

// AU09's capture slides the skin around `centre` by 6 mm and, 100 mm away, a patch around
// `apart` by 4 mm; the other four muscles' captures are still.
struct SlideApart {
  const Texture h{21, 150.0};
  const Eigen::Vector2d centre{40, 40}, apart{112, 112};
  const std::vector<std::string> names = {"AU01_L", "AU01_R", "AU09", "AU04_L", "AU04_R"};
  Mesh neutral = model_of(h, 76);
  Scan neutral_scan = neutral_scan_of(h, 116);
  Session s;
  SlideApart() {
    for (const auto& n : names) s.shapes.push_back({n, n});
  }
  static double still(double, double) { return 0.0; }
  double action(double x, double y) const { return 6.0 * bell({x, y}, centre, 22.0); }
  double slid_by(double x, double y) const { return action(x, y) + 4.0 * bell({x, y}, apart, 10.0); }
  // With the second motion or without it.
  std::vector<solver::CaptureData> captures(bool second) const {
    std::vector<solver::CaptureData> caps;
    for (size_t k = 0; k < names.size(); ++k) {
      solver::CaptureData c;
      c.name = names[k];
      c.activations = {{names[k], 1.0}};
      c.scan.name = names[k];
      std::function<double(double, double)> f = still;
      if (names[k] == "AU09") f = [&](double x, double y) { return second ? slid_by(x, y) : action(x, y); };
      c.scan.mesh = scan_of(h, f, 0.1, 30 + static_cast<unsigned>(k), 116);
      caps.push_back(c);
    }
    return caps;
  }
  double motion_apart(const Rig& rig) const {  // AU09's largest motion within 15 mm of the patch apart
    double m = 0;
    for (int v = 0; v < neutral.num_vertices(); ++v)
      if ((neutral.V.row(v).head<2>().transpose() - apart).norm() < 15) m = std::max(m, rig.shapes[2].delta.row(v).norm());
    return m;
  }
};

TEST(FlowPrior, TargetsThatMoveSkinApartFromTheActionAreDroppedAndTheMuscleFittedAgain) {
  // AU09's capture slides the skin around (40, 40) by 6 mm, and also a patch 100 mm away, around
  // (112, 112), by 4 mm. The second motion stands in for what the flow read where it matched a
  // scan hole's edge (ict-dev's AU04_L at the mouth corner; a hole alone does not mislead the flow
  // on this texture: its predictions there stay under 2 mm and are not kept). Closest points
  // barely see a slide; the flow's targets do, and pull that patch along. The fit must find the
  // patch apart from the action, drop the capture's targets there and fit AU09 again with that
  // skin held still, as if the second motion had not been there.
  const SlideApart w;
  const Mesh& neutral = w.neutral;
  const Eigen::Vector2d centre = w.centre, apart = w.apart;
  const std::vector<std::string>& names = w.names;
  const Session& s = w.s;
  const Scan& neutral_scan = w.neutral_scan;
  auto action = [&](double x, double y) { return w.action(x, y); };
  std::vector<solver::CaptureData> caps = w.captures(true), clean_caps = w.captures(false);
  solver::RigFitOptions o;
  o.refine_neutral = false;
  solver::RigFitOptions off = o;
  off.refit_stray_motion = false;
  const solver::RigFitResult with = solver::fit_rig(neutral, neutral_scan, s, caps, o);
  const solver::RigFitResult without = solver::fit_rig(neutral, neutral_scan, s, caps, off);
  // The same action without the second motion: no stray patch, nothing to refit.
  const solver::RigFitResult clean = solver::fit_rig(neutral, neutral_scan, s, clean_caps, o);
  auto motion_apart = [&](const Rig& rig) { return w.motion_apart(rig); };
  auto action_error = [&](const Rig& rig) {  // AU09's RMS delta error within 15 mm of its action's centre
    return test::delta_rms_within(neutral, rig.shapes[2].delta, centre, 15.0,
                                  [&](int v) { return Eigen::Vector3d(action(neutral.V(v, 0), neutral.V(v, 1)), 0, 0); });
  };
  auto action_difference = [&](const Rig& a, const Rig& b) {  // RMS of AU09's delta difference there
    return test::delta_rms_within(neutral, a.shapes[2].delta - b.shapes[2].delta, centre, 15.0, [](int) { return Eigen::Vector3d::Zero(); });
  };
  // Without the refit the flow's pull shows as stray motion of AU09, and nothing else is flagged.
  const std::vector<solver::StrayMotionFlag> before = solver::check_stray_motion(without.rig, {}, 0.1);
  ASSERT_EQ(before.size(), 1u);
  EXPECT_EQ(before[0].shape, "AU09");
  EXPECT_GT(before[0].motion_mm, 1.0);
  // The flagged patch is the second motion's (a 10 mm bell, 100 mm from the action), with the
  // pulled field's tail: 18.4 mm from its centre at most since the stiff levels converge further
  // (level_convergence_mm 0.005), 15 before.
  int in_patch = 0;
  for (int v : before[0].patch) in_patch += (neutral.V.row(v).head<2>().transpose() - apart).norm() < 20;
  EXPECT_EQ(in_patch, static_cast<int>(before[0].patch.size()));
  // The refit: recorded for AU09 alone, with the first fit's stray motion and the targets it dropped.
  ASSERT_EQ(with.stray_motion_refits.size(), 1u);
  const solver::StrayMotionRefit& r = with.stray_motion_refits[0];
  EXPECT_EQ(r.shape, "AU09");
  EXPECT_EQ(r.motion_mm, before[0].motion_mm);  // the same first fit, to the bit
  EXPECT_GT(r.dropped_flow_targets, 0);
  for (size_t k = 0; k < names.size(); ++k) {
    if (k == 2) continue;
    EXPECT_EQ((with.rig.shapes[k].delta - without.rig.shapes[k].delta).cwiseAbs().maxCoeff(), 0.0) << names[k];
  }
  // After it the patch stays (nearly) still, and the action is the one fitted from a capture
  // without the second motion (the first fit's differs from it: the stiff levels' path changes).
  const double apart_on = motion_apart(with.rig), apart_off = motion_apart(without.rig);
  const double diff_on = action_difference(with.rig, clean.rig), diff_off = action_difference(without.rig, clean.rig);
  std::printf("motion apart from the action %.2f mm without the refit, %.2f with (%d targets dropped); the action's delta error %.3f / %.3f "
              "mm (%.3f without the second motion), %.3f / %.3f mm RMS from that fit's\n",
              apart_off, apart_on, r.dropped_flow_targets, action_error(without.rig), action_error(with.rig), action_error(clean.rig), diff_off,
              diff_on);
  EXPECT_TRUE(clean.stray_motion_refits.empty());
  EXPECT_TRUE(solver::check_stray_motion(with.rig, {}, 0.1).empty());
  EXPECT_LT(apart_on, 0.5);
  EXPECT_LT(diff_on, 0.05);
}

TEST(FlowPrior, TargetsOutsideTheFaceAreNotTaken) {
  // The same captures, with template markers that place the face around AU09's action: the patch
  // apart lies outside it, where a real head has the neck, the scalp or the sides of the head,
  // whose smooth shape image leaves the flow to follow whatever else moves in the image (the
  // held-out-like copy of ict-dev: 12.6 mm predicted for a lone neck vertex in a brow lowerer).
  const SlideApart w;
  auto at = [&](double x, double y) {
    int best = 0;
    for (int v = 1; v < w.neutral.num_vertices(); ++v)
      if ((w.neutral.V.row(v).head<2>() - Eigen::RowVector2d(x, y)).norm() < (w.neutral.V.row(best).head<2>() - Eigen::RowVector2d(x, y)).norm()) best = v;
    return best;
  };
  const TemplateMarkers markers = {{"eye_outer_R", at(25, 58)},    {"eye_inner_R", at(35, 58)},    {"eye_inner_L", at(45, 58)},
                                   {"eye_outer_L", at(55, 58)},    {"nose_tip", at(40, 42)},       {"mouth_corner_R", at(30, 28)},
                                   {"mouth_corner_L", at(50, 28)}, {"chin", at(40, 15)}};
  const std::vector<int> region = solver::face_regions(w.neutral, markers);
  int apart_inside = 0, centre_inside = 0, centre_all = 0;
  for (int v = 0; v < w.neutral.num_vertices(); ++v) {
    const Eigen::Vector2d p = w.neutral.V.row(v).head<2>().transpose();
    if ((p - w.apart).norm() < 15) apart_inside += region[static_cast<size_t>(v)] >= 0;
    if ((p - w.centre).norm() < 15) {
      centre_inside += region[static_cast<size_t>(v)] >= 0;
      ++centre_all;
    }
  }
  ASSERT_EQ(apart_inside, 0);  // the fixture: the patch apart is outside the face, the action inside
  ASSERT_EQ(centre_inside, centre_all);
  solver::RigFitOptions o;
  o.refine_neutral = false;
  o.refit_stray_motion = false;  // what the flow alone does
  o.template_markers = markers;
  solver::RigFitOptions everywhere = o;
  everywhere.flow_face_only = false;
  std::vector<solver::CaptureData> caps = w.captures(true);
  const solver::RigFitResult face = solver::fit_rig(w.neutral, w.neutral_scan, w.s, caps, o);
  const solver::RigFitResult all = solver::fit_rig(w.neutral, w.neutral_scan, w.s, caps, everywhere);
  // The action is the one fitted from a capture without the second motion.
  std::vector<solver::CaptureData> clean_caps = w.captures(false);
  const solver::RigFitResult clean = solver::fit_rig(w.neutral, w.neutral_scan, w.s, clean_caps, everywhere);
  const double difference = test::delta_rms_within(w.neutral, face.rig.shapes[2].delta - clean.rig.shapes[2].delta, w.centre, 15.0,
                                                   [](int) { return Eigen::Vector3d::Zero(); });
  std::printf("AU09's motion apart from its action: %.2f mm with the flow everywhere, %.2f on the face only; its action %.3f mm RMS "
              "from the fit without the second motion\n",
              w.motion_apart(all.rig), w.motion_apart(face.rig), difference);
  EXPECT_GT(w.motion_apart(all.rig), 1.0);
  EXPECT_LT(w.motion_apart(face.rig), 0.5);
  EXPECT_LT(difference, 0.05);
}

}  // namespace
}  // namespace superpose
