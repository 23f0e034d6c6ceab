// The fitter on synthetic fixtures built in code: a known neutral deformation and known deltas on
// resampled, noisy, holed surfaces are recovered within tolerances tied to the noise.
#include "superpose/mesh/closest_point.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/kdtree.hpp"
#include "superpose/mesh/laplacian.hpp"
#include "superpose/mesh/topology.hpp"
#include "superpose/solver/consistency.hpp"
#include "superpose/solver/fit_neutral.hpp"
#include "superpose/solver/fit_rig.hpp"
#include "support/fixtures.hpp"

#include <Eigen/Eigenvalues>
#include <ceres/ceres.h>
#include <gtest/gtest.h>
#include <random>
#include <set>

using namespace superpose;

namespace {
constexpr double kNoise = 0.05;  // mm per axis on every synthetic scan

// The actor: the generic head deformed by a smooth identity field.
Eigen::Vector3d identity_field(const Eigen::Vector3d& p) {
  return test::bump(p, test::head_surface_point(1.3, 1.6), 60.0, Eigen::Vector3d(0, 0, 3.0)) +
         test::bump(p, test::head_surface_point(0.6, 4.0), 50.0, Eigen::Vector3d(-2.0, 0, 0));
}
const Eigen::Vector3d kCentreA = test::head_surface_point(1.2, 1.2);
const Eigen::Vector3d kCentreB = test::head_surface_point(1.2, 1.6);  // about 34 mm from A: they overlap
// Motions along the surface normal (roughly radial on this head), so the scans see them.
Eigen::Vector3d delta_a(const Eigen::Vector3d& p) { return test::bump(p, kCentreA, 35.0, 2.5 * kCentreA.normalized()); }
Eigen::Vector3d delta_b(const Eigen::Vector3d& p) { return test::bump(p, kCentreB, 35.0, 2.0 * kCentreB.normalized()); }
Eigen::Vector3d corrective_ab(const Eigen::Vector3d& p) {
  const Eigen::Vector3d c = 0.5 * (kCentreA + kCentreB);
  return test::bump(p, c, 18.0, -1.2 * c.normalized());
}
// A third action overlapping both, and the triple's corrective (the corrective sweep tests).
const Eigen::Vector3d kCentreC = test::head_surface_point(1.5, 1.4);
Eigen::Vector3d delta_c_abc(const Eigen::Vector3d& p) { return test::bump(p, kCentreC, 35.0, 2.0 * kCentreC.normalized()); }
Eigen::Vector3d corrective_abc_of(const Eigen::Vector3d& p) {
  const Eigen::Vector3d m = (kCentreA + kCentreB + kCentreC) / 3.0;
  return test::bump(p, m, 16.0, -1.4 * m.normalized());
}

// A scan of the actor in some expression: its own (finer) topology, noise, a hole.
Mesh scan_of(const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& expression, unsigned seed, bool hole,
             double noise = kNoise) {
  Mesh m = test::make_head(64, 128, seed, 0.3);
  test::displace(m, [&](const Eigen::Vector3d& p) { return identity_field(p); });
  test::displace(m, [&](const Eigen::Vector3d& p) { return expression(p - identity_field(p)); });
  if (hole) test::cut_hole(m, test::head_surface_point(0.9, 3.0), 14.0);
  test::add_noise(m, noise, seed + 100);
  return m;
}

// Symmetric-ish surface error: RMS distance of A's vertices to the true surface B.
double surface_rms(const RowMatrix3d& A, const Mesh& truth) {
  const MeshSurface s(truth.V, truth.F);
  double s2 = 0;
  for (Eigen::Index i = 0; i < A.rows(); ++i) s2 += s.closest(A.row(i).transpose()).squared_distance;
  return std::sqrt(s2 / static_cast<double>(A.rows()));
}

struct World {
  Mesh template_mesh = test::make_head(30, 60, 0, 0.0);
  TemplateMarkers template_markers;
  Scan neutral;
  Mesh true_neutral;  // the actor in template topology
};
World make_world(int rings = 30, int segments = 60) {
  World w;
  w.template_mesh = test::make_head(rings, segments, 0, 0.0);
  // Landmarks: a spread of template vertices, positioned on the actor.
  for (int v = 0; v < w.template_mesh.num_vertices(); v += 97) w.template_markers["lm_" + std::to_string(v)] = v;
  w.true_neutral = w.template_mesh;
  test::displace(w.true_neutral, [](const Eigen::Vector3d& p) { return identity_field(p); });
  w.neutral.name = "neutral";
  w.neutral.mesh = scan_of([](const Eigen::Vector3d&) { return Eigen::Vector3d::Zero(); }, 1, true);
  for (const auto& [n, v] : w.template_markers) w.neutral.markers[n] = w.true_neutral.V.row(v).transpose();
  return w;
}

// Full-weight captures of the actor, one per (activations, expression, scan seed); each named by
// its active shapes joined with '+', unposed, with the neutral's markers.
using Expression = std::function<Eigen::Vector3d(const Eigen::Vector3d&)>;
struct CaptureSpec {
  std::vector<std::string> active;
  Expression expression;
  unsigned seed;
};
std::vector<solver::CaptureData> full_weight_captures(const World& w, const std::vector<CaptureSpec>& specs, bool hole = false,
                                                      double noise = kNoise) {
  std::vector<solver::CaptureData> caps;
  for (const CaptureSpec& sp : specs) {
    solver::CaptureData cd;
    for (const std::string& a : sp.active) {
      cd.activations[a] = 1.0;
      cd.name += (cd.name.empty() ? "" : "+") + a;
    }
    cd.pose = RigidTransform::identity();
    cd.use = true;
    cd.scan.mesh = scan_of(sp.expression, sp.seed, hole, noise);
    cd.scan.name = cd.name;
    cd.scan.markers = w.neutral.markers;
    caps.push_back(std::move(cd));
  }
  return caps;
}
}  // namespace

TEST(FitNeutral, RecoversTheActorAndStaysSmoothOverAHole) {
  const World w = make_world();
  const solver::NeutralFitResult r = solver::fit_neutral(w.template_mesh, w.template_markers, w.neutral);
  const double err = surface_rms(r.neutral.V, w.true_neutral);
  EXPECT_LT(err, 2.0 * kNoise) << "seed 1";
  EXPECT_GT(r.coverage, 0.8);
  // Over the hole the template is neither dragged to the rim nor left behind: vertices inside it
  // stay within a small multiple of the noise of the true surface.
  const Eigen::Vector3d hc = test::head_surface_point(0.9, 3.0) + identity_field(test::head_surface_point(0.9, 3.0));
  double worst = 0;
  const MeshSurface truth(w.true_neutral.V, w.true_neutral.F);
  for (int v = 0; v < r.neutral.num_vertices(); ++v)
    if ((r.neutral.V.row(v).transpose() - hc).norm() < 10.0)
      worst = std::max(worst, std::sqrt(truth.closest(r.neutral.V.row(v).transpose()).squared_distance));
  EXPECT_LT(worst, 0.3);
}

TEST(FitRig, RecoversMusclesAndTheirCorrectiveUnderEachRule) {
  const World w = make_world();
  for (Rule rule : {Rule::product, Rule::hierarchical, Rule::min}) {
    Session s;
    s.rule = rule;
    s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}};
    s.correctives = {{"AU01_L", "AU02_L"}};
    std::vector<solver::CaptureData> caps(3);
    caps[0] = {"AU01_L", {{"AU01_L", 1.0}}, {}, RigidTransform::identity(), true};
    caps[0].scan.mesh = scan_of(delta_a, 2, false);
    caps[1] = {"AU02_L", {{"AU02_L", 1.0}}, {}, RigidTransform::identity(), true};
    caps[1].scan.mesh = scan_of(delta_b, 3, false);
    caps[2] = {"AU01_L+AU02_L", {{"AU01_L", 1.0}, {"AU02_L", 1.0}}, {}, RigidTransform::identity(), true};
    caps[2].scan.mesh = scan_of([](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_b(p) + corrective_ab(p); }, 4, false);
    for (auto& c : caps) {
      c.scan.name = c.name;
      c.scan.markers = w.neutral.markers;
    }
    // The neutral in template topology is exact at its vertices but its flat triangles miss the
    // scans' curved surface by the chord sag (~0.1 mm here); the neutral refinement fits that, as
    // in a real fit, so the deltas do not absorb it.
    solver::RigFitOptions o;
    o.refine_combination_poses = false;
    const solver::RigFitResult r = solver::fit_rig(w.true_neutral, w.neutral, s, caps, o);
    ASSERT_EQ(r.rig.correctives.size(), 1u);
    // Every capture is reproduced by the rig within the noise.
    for (size_t c = 0; c < caps.size(); ++c) {
      Mesh truth = w.true_neutral;
      const auto& a = caps[c].activations;
      test::displace(truth, [&](const Eigen::Vector3d& p) {
        const Eigen::Vector3d q = p - identity_field(p);
        Eigen::Vector3d d = Eigen::Vector3d::Zero();
        if (a.count("AU01_L")) d += delta_a(q);
        if (a.count("AU02_L")) d += delta_b(q);
        if (a.size() == 2) d += corrective_ab(q);
        return d;
      });
      EXPECT_LT(surface_rms(evaluate(r.rig, a), truth), 3.0 * kNoise) << caps[c].name << " rule " << to_string(rule);
    }
    // The corrective lives where both members move and is ~0 elsewhere.
    // (Away from the template's own open border: see the note in docs/fitting.md on border artefacts.)
    const RowMatrix3d& C = r.rig.correctives[0].delta;
    const std::vector<bool> rim = dilate(boundary_vertices(w.true_neutral.num_vertices(), w.true_neutral.F), w.true_neutral.F, 4);
    double far = 0;
    for (int v = 0; v < C.rows(); ++v) {
      const Eigen::Vector3d p = w.true_neutral.V.row(v).transpose();
      if (!rim[static_cast<size_t>(v)] && (p - kCentreA).norm() > 50 && (p - kCentreB).norm() > 50) far = std::max(far, C.row(v).norm());
    }
    EXPECT_LT(far, 0.05) << to_string(rule);
    double peak = 0;
    for (int v = 0; v < C.rows(); ++v) peak = std::max(peak, C.row(v).norm());
    EXPECT_GT(peak, 0.7) << to_string(rule);  // the true peak is 1.2 mm
  }
}

// RigFitOptions::corrective_attenuation_weight's estimate on a rig built by hand: a corrective that
// takes back a share of its base's motion (normal and along the skin) gives that share and r^2 = 1,
// and its target is the corrective itself; the base of a triple holds the pair it contains; a
// corrective whose normal part is not such a share gets r^2 near 0 and no weight.
TEST(FitRig, AttenuationEstimateFindsTheShareOfItsBaseACorrectiveTakesBack) {
  Rig rig;
  rig.neutral = test::make_grid(41, 41, 1.0);  // flat: every normal +-z
  const RowMatrix3d normals = vertex_normals(rig.neutral.V, rig.neutral.F);
  const int nv = rig.neutral.num_vertices();
  const std::vector<Eigen::Vector3d> centres = {{14, 20, 0}, {26, 20, 0}, {20, 27, 0}};
  const std::vector<Eigen::Vector3d> dirs = {{0.8, 0.3, 2.0}, {-0.5, 0.9, 1.5}, {0.2, -0.7, 1.8}};
  for (int k = 0; k < 3; ++k) {
    Shape sh;
    sh.name = "AU0" + std::to_string(k + 1) + "_L";
    sh.delta = RowMatrix3d::Zero(nv, 3);
    for (int v = 0; v < nv; ++v)
      sh.delta.row(v) = test::bump(rig.neutral.V.row(v).transpose(), centres[static_cast<size_t>(k)], 16.0, dirs[static_cast<size_t>(k)]).transpose();
    rig.shapes.push_back(sh);
  }
  auto corrective = [&](std::vector<int> m, RowMatrix3d delta) {
    Corrective c;
    for (int i : m) c.members.push_back(rig.shapes[static_cast<size_t>(i)].name);
    c.member_indices = std::move(m);
    c.delta = std::move(delta);
    rig.correctives.push_back(std::move(c));
  };
  const RowMatrix3d pair_base = rig.shapes[0].delta + rig.shapes[1].delta;
  corrective({0, 1}, -0.25 * pair_base);
  corrective({0, 1, 2}, -0.1 * (pair_base + rig.shapes[2].delta + rig.correctives[0].delta));
  solver::RigFitOptions o;
  o.corrective_attenuation_weight = 0.4;
  o.corrective_bulge_term = false;  // the share alone (the bunching term: the next test)
  const solver::AttenuationEstimate pair = solver::corrective_attenuation(rig, 0, normals, o);
  EXPECT_NEAR(pair.beta, 0.25, 1e-12);
  EXPECT_NEAR(pair.r2, 1.0, 1e-12);
  double reached = 0, max_weight = 0;
  int weighted = 0;
  for (int v = 0; v < nv; ++v) {
    max_weight = std::max(max_weight, pair.weight(v));
    if (pair.weight(v) > 0) {
      ++weighted;
      reached = std::max(reached, (pair.target.row(v) - rig.correctives[0].delta.row(v)).norm());
    } else {
      EXPECT_EQ(pair.target.row(v).norm(), 0.0);
    }
  }
  EXPECT_GT(weighted, 100);
  EXPECT_LT(reached, 1e-12);  // the corrective is its own attenuation: the target is itself
  EXPECT_NEAR(max_weight, 0.4, 1e-12);  // weight x r^2 x overlap, the overlap 1 where both move 0.5 mm
  const solver::AttenuationEstimate triple = solver::corrective_attenuation(rig, 1, normals, o);
  EXPECT_NEAR(triple.beta, 0.1, 1e-12);  // against the members and the pair they contain
  EXPECT_NEAR(triple.r2, 1.0, 1e-12);
  // In two steps (a fit re-estimates its prior as its delta changes, the base held): the base
  // taken with one delta, the estimate for another is the one-step estimate of the rig holding
  // that other delta, and the delta the base was taken with does not enter the base.
  const solver::AttenuationBase triple_base = solver::attenuation_base(rig, 1, normals, o);
  const RowMatrix3d other = -0.3 * (pair_base + rig.shapes[2].delta + rig.correctives[0].delta);
  const solver::AttenuationEstimate two_step = solver::attenuation_estimate(triple_base, other, normals, o);
  Rig moved = rig;
  moved.correctives[1].delta = other;
  const solver::AttenuationEstimate one_step = solver::corrective_attenuation(moved, 1, normals, o);
  EXPECT_NEAR(two_step.beta, 0.3, 1e-12);
  EXPECT_NEAR(two_step.beta, one_step.beta, 1e-12);
  EXPECT_LT((two_step.target - one_step.target).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((two_step.weight - one_step.weight).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((solver::attenuation_base(moved, 1, normals, o).base - triple_base.base).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_THROW(solver::attenuation_estimate(triple_base, other.topRows(10), normals, o), InvalidInputError);
  EXPECT_THROW(solver::attenuation_estimate(triple_base, other, normals.topRows(10), o), InvalidInputError);
  // The pair's corrective bulging out where the first member moves and in where the second does:
  // no share of the base explains it.
  RowMatrix3d odd = RowMatrix3d::Zero(nv, 3);
  for (int v = 0; v < nv; ++v) odd(v, 2) = (rig.neutral.V(v, 0) < 20 ? 1.0 : -1.0) * pair_base(v, 2) * 0.3;
  rig.correctives[0].delta = odd;
  const solver::AttenuationEstimate bulge = solver::corrective_attenuation(rig, 0, normals, o);
  EXPECT_LT(bulge.r2, 0.1) << bulge.beta;
  EXPECT_LT(bulge.weight.maxCoeff(), 0.04);
  EXPECT_THROW(solver::corrective_attenuation(rig, 2, normals, o), InvalidInputError);
  EXPECT_THROW(solver::corrective_attenuation(rig, 0, normals.topRows(10), o), InvalidInputError);
}

// RigFitOptions::corrective_bulge_term and corrective_model_in_holes on a rig built by hand: a
// corrective that takes back a share of its members' motion and pushes the skin out where they
// overlap gives both shares and r^2 = 1, and its target is itself. With the model in the holes,
// the shares come from the skin with data alone and the target's normal part in a hole is the
// model's, whatever the field holds there; without it the same hole corrupts the fit.
TEST(FitRig, BulgeTermAndModelInHolesRecoverAnOutwardBunchingHiddenInAHole) {
  Rig rig;
  rig.neutral = test::make_grid(41, 41, 1.0);  // flat: every normal +-z
  const RowMatrix3d normals = vertex_normals(rig.neutral.V, rig.neutral.F);
  const int nv = rig.neutral.num_vertices();
  const std::vector<Eigen::Vector3d> centres = {{15, 20, 0}, {25, 20, 0}};
  const std::vector<Eigen::Vector3d> dirs = {{2.0, 0.3, 0.6}, {0.4, 1.8, -0.5}};  // mostly along the skin
  for (int k = 0; k < 2; ++k) {
    Shape sh;
    sh.name = "AU1" + std::to_string(k) + "_L";
    sh.delta = RowMatrix3d::Zero(nv, 3);
    for (int v = 0; v < nv; ++v)
      sh.delta.row(v) = test::bump(rig.neutral.V.row(v).transpose(), centres[static_cast<size_t>(k)], 16.0, dirs[static_cast<size_t>(k)]).transpose();
    rig.shapes.push_back(sh);
  }
  Corrective c;
  c.members = {rig.shapes[0].name, rig.shapes[1].name};
  c.member_indices = {0, 1};
  c.delta = RowMatrix3d::Zero(nv, 3);
  rig.correctives.push_back(c);
  solver::RigFitOptions o;
  o.corrective_attenuation_weight = 0.5;
  o.corrective_bulge_term = true;
  o.corrective_model_in_holes = false;
  const solver::AttenuationBase base = solver::attenuation_base(rig, 0, normals, o);
  RowMatrix3d truth = -0.2 * base.base;
  for (int v = 0; v < nv; ++v) truth.row(v) += 0.3 * base.overlap(v) * base.base.row(v).norm() * normals.row(v);
  const auto target_error = [&](const solver::AttenuationEstimate& e, const std::vector<bool>& where) {
    double worst = 0;
    for (int v = 0; v < nv; ++v)
      if (e.weight(v) > 0 && (where.empty() || where[static_cast<size_t>(v)])) worst = std::max(worst, (e.target.row(v) - truth.row(v)).norm());
    return worst;
  };
  const solver::AttenuationEstimate both = solver::attenuation_estimate(base, truth, normals, o);
  EXPECT_NEAR(both.beta, 0.2, 1e-9);
  EXPECT_NEAR(both.gamma, 0.3, 1e-9);
  EXPECT_NEAR(both.r2, 1.0, 1e-9);
  EXPECT_LT(target_error(both, {}), 1e-9);
  // The share alone cannot explain the bunching.
  solver::RigFitOptions share_only = o;
  share_only.corrective_bulge_term = false;
  const solver::AttenuationEstimate one = solver::attenuation_estimate(base, truth, normals, share_only);
  EXPECT_EQ(one.gamma, 0.0);
  EXPECT_LT(one.r2, 0.9) << one.beta;
  // A hole over the overlap's middle, where the field (no data) holds nothing.
  std::vector<bool> observed(static_cast<size_t>(nv), true), hole(static_cast<size_t>(nv), false);
  RowMatrix3d field = truth;
  int in_hole = 0;
  for (int v = 0; v < nv; ++v)
    if ((rig.neutral.V.row(v).transpose() - Eigen::Vector3d(20, 20, 0)).norm() < 4.0 && base.overlap(v) >= 1.0) {
      observed[static_cast<size_t>(v)] = false;
      hole[static_cast<size_t>(v)] = true;
      field.row(v).setZero();
      ++in_hole;
    }
  ASSERT_GT(in_hole, 20);
  solver::RigFitOptions holes = o;
  holes.corrective_model_in_holes = true;
  const solver::AttenuationEstimate modelled = solver::attenuation_estimate(base, field, normals, holes, observed);
  EXPECT_NEAR(modelled.beta, 0.2, 1e-9);
  EXPECT_NEAR(modelled.gamma, 0.3, 1e-9);
  EXPECT_NEAR(modelled.r2, 1.0, 1e-9);
  EXPECT_LT(target_error(modelled, hole), 1e-9);  // the model's prediction, not the empty field
  EXPECT_LT(target_error(modelled, {}), 1e-9);
  const solver::AttenuationEstimate unmodelled = solver::attenuation_estimate(base, field, normals, o, observed);
  EXPECT_LT(unmodelled.r2, 0.99);
  EXPECT_GT(target_error(unmodelled, hole), 0.1);
  EXPECT_THROW(solver::attenuation_estimate(base, field, normals, holes, std::vector<bool>(10, true)), InvalidInputError);
}

// Two pairs and a triple with known correctives, captured at partial weights so that the rules
// give different activations: under each rule the truth is generated with that rule's own plan.
// The rig evaluated under its rule reproduces the captures and combinations no capture has within
// a tolerance tied to the noise, the correctives remove most of the pure sum's miss, and each
// corrective peaks where the truth does, with its sign and about its size.
TEST(FitRig, RecoversPairAndTripleCorrectivesUnderEachRule) {
  const World w = make_world();
  const Eigen::Vector3d cC = test::head_surface_point(1.5, 1.4);  // overlaps A and B
  auto delta_c = [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return test::bump(p, cC, 35.0, 2.0 * cC.normalized()); };
  const Eigen::Vector3d mBC = 0.5 * (kCentreB + cC), mABC = (kCentreA + kCentreB + cC) / 3.0;
  auto corrective_bc = [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return test::bump(p, mBC, 18.0, 1.8 * mBC.normalized()); };
  auto corrective_abc = [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return test::bump(p, mABC, 16.0, -1.6 * mABC.normalized()); };
  const std::vector<std::function<Eigen::Vector3d(const Eigen::Vector3d&)>> muscles = {delta_a, delta_b, delta_c};
  const std::vector<std::function<Eigen::Vector3d(const Eigen::Vector3d&)>> corrs = {corrective_ab, corrective_bc, corrective_abc};
  const std::vector<std::vector<int>> members = {{0, 1}, {1, 2}, {0, 1, 2}};
  const std::vector<std::string> names = {"AU01_L", "AU02_L", "AU04_L"};
  // Weights per capture: the singles, the pairs (one at partial weight), the triple at partial weights.
  const std::vector<std::vector<double>> weights = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0}, {0, 0.7, 1}, {1, 0.8, 0.9}};
  for (Rule rule : {Rule::product, Rule::hierarchical, Rule::min}) {
    const ActivationPlan plan = make_activation_plan(rule, 3, members);
    Session s;
    s.rule = rule;
    s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}, {"AU04_L", "c"}};
    s.correctives = {{"AU01_L", "AU02_L"}, {"AU02_L", "AU04_L"}, {"AU01_L", "AU02_L", "AU04_L"}};
    auto truth_delta = [&](const Eigen::VectorXd& wv, const Eigen::Vector3d& q) {
      const Eigen::VectorXd act = plan.activations(wv);
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      for (int k = 0; k < 3; ++k) d += wv(k) * muscles[static_cast<size_t>(k)](q);
      for (int k = 0; k < 3; ++k) d += act(k) * corrs[static_cast<size_t>(k)](q);
      return d;
    };
    std::vector<solver::CaptureData> caps;
    for (size_t c = 0; c < weights.size(); ++c) {
      const Eigen::VectorXd wv = Eigen::Map<const Eigen::VectorXd>(weights[c].data(), 3);
      solver::CaptureData cd;
      std::string name;
      for (int k = 0; k < 3; ++k)
        if (wv(k) > 0) {
          cd.activations[names[static_cast<size_t>(k)]] = wv(k);
          name += (name.empty() ? "" : "+") + names[static_cast<size_t>(k)];
        }
      cd.name = name;
      cd.pose = RigidTransform::identity();
      cd.use = true;
      cd.scan.mesh = scan_of([&](const Eigen::Vector3d& q) { return truth_delta(wv, q); }, static_cast<unsigned>(20 + c), false);
      cd.scan.name = name;
      cd.scan.markers = w.neutral.markers;
      caps.push_back(cd);
    }
    solver::RigFitOptions o;
    o.refine_combination_poses = false;
    const solver::RigFitResult r = solver::fit_rig(w.true_neutral, w.neutral, s, caps, o);
    ASSERT_EQ(r.rig.correctives.size(), 3u);
    // Each fitted corrective against the truth at the template's vertices, away from the
    // template's open border (see docs/fitting.md on border artefacts).
    const std::vector<bool> rim = dilate(boundary_vertices(w.true_neutral.num_vertices(), w.true_neutral.F), w.true_neutral.F, 4);
    const RowMatrix3d normals = vertex_normals(w.true_neutral.V, w.true_neutral.F);
    // The rig under its rule reproduces the captures and combinations no capture has, within the
    // noise, and the correctives remove most of what the pure sum misses.
    const ActivationPlan rig_plan = r.rig.plan();
    for (const std::vector<double>& wt : std::vector<std::vector<double>>{{1, 1, 0}, {0, 0.7, 1}, {1, 0.8, 0.9}, {0.5, 1, 0.6}, {0.9, 0.4, 1}}) {
      const Eigen::VectorXd wv = Eigen::Map<const Eigen::VectorXd>(wt.data(), 3);
      Mesh truth = w.true_neutral;
      test::displace(truth, [&](const Eigen::Vector3d& p) { return truth_delta(wv, p - identity_field(p)); });
      const MeshSurface ts(truth.V, truth.F);
      std::vector<bool> moves(static_cast<size_t>(truth.num_vertices()));  // where the expression moves the skin
      for (int v = 0; v < truth.num_vertices(); ++v) moves[static_cast<size_t>(v)] = (truth.V.row(v) - w.true_neutral.V.row(v)).norm() > 0.1;
      auto rms_off_rim = [&](const RowMatrix3d& X) {
        double e2 = 0;
        int n = 0;
        for (int v = 0; v < X.rows(); ++v)
          if (!rim[static_cast<size_t>(v)] && moves[static_cast<size_t>(v)]) {
            e2 += ts.closest(X.row(v).transpose()).squared_distance;
            ++n;
          }
        return std::sqrt(e2 / n);
      };
      const double with = rms_off_rim(evaluate(r.rig, rig_plan, wv));
      const double pure = rms_off_rim(evaluate(r.rig, rig_plan, wv, {false}));
      std::printf("rule %s weights %.1f %.1f %.1f: surface error %.4f mm, pure sum %.4f\n", to_string(rule).c_str(), wv(0), wv(1), wv(2), with, pure);
      // Where the skin moves (the template's open border aside): within 4 noise sigmas (the triple,
      // fitted at activations 0.56-0.72, measures 0.18 mm; the directly captured pair 0.085), and
      // the correctives take out at least a quarter of the pure sum's miss (measured: 34-78 %).
      EXPECT_LT(with, 4.0 * kNoise) << to_string(rule);
      EXPECT_LT(with, 0.75 * pure) << to_string(rule);
    }
    for (size_t k = 0; k < 3; ++k) {
      const int ci = r.rig.corrective_index([&] {
        std::vector<std::string> m;
        for (int i : members[k]) m.push_back(names[static_cast<size_t>(i)]);
        return m;
      }());
      ASSERT_GE(ci, 0);
      const RowMatrix3d& C = r.rig.correctives[static_cast<size_t>(ci)].delta;
      double e2 = 0, t2 = 0, far = 0, peak_t = 0, peak_f = 0, en2 = 0;
      int n = 0;
      for (int v = 0; v < C.rows(); ++v) {
        if (rim[static_cast<size_t>(v)]) continue;
        const Eigen::Vector3d p = w.true_neutral.V.row(v).transpose();
        const Eigen::Vector3d t = corrs[k](p - identity_field(p));
        const Eigen::Vector3d nv = normals.row(v).transpose();
        if (t.norm() > peak_t) {
          peak_t = t.norm();
          peak_f = C.row(v).dot(t.normalized());
        }
        if (t.norm() < 0.05) {
          far = std::max(far, C.row(v).norm());
          continue;
        }
        e2 += (C.row(v).transpose() - t).squaredNorm();
        en2 += std::pow(nv.dot(C.row(v).transpose() - t), 2);
        t2 += t.squaredNorm();
        ++n;
      }
      const double err = std::sqrt(e2 / n), mag = std::sqrt(t2 / n), errn = std::sqrt(en2 / n);
      std::printf("rule %s corrective %s: delta error %.4f mm RMS where it lives (normal part %.4f; truth %.4f), peak %.3f of %.3f, elsewhere at most %.3f\n", to_string(rule).c_str(),
                  r.rig.correctives[static_cast<size_t>(ci)].name().c_str(), err, errn, mag, peak_f, peak_t, far);
      // Printed, not asserted: per vertex, a corrective is only as good as its members' deltas,
      // whose motion along the skin the scans do not show (0.3 mm here; see docs/fitting.md). What
      // is asserted of the deltas is their sign and size where they peak.
      EXPECT_GT(peak_f, 0.6 * peak_t) << to_string(rule) << " " << k;
      EXPECT_LT(peak_f, 1.6 * peak_t) << to_string(rule) << " " << k;
    }
  }
}

// The second corrective sweep (RigFitOptions::corrective_sweeps, 3 by default) refits each
// corrective from every capture that activates it, starting from the first sweep's: the pair
// that the first sweep fitted from its own capture alone now also takes the triple's, and without
// the stiff phase (corrective_resweep_stiff) it runs only the final smoothing's iterations. The
// rig it gives is as close to the truth as the first sweep's.
TEST(FitRig, TheSecondCorrectiveSweepRefitsFromEveryCaptureWithoutTheStiffPhase) {
  const World w = make_world();
  auto sum = [&](std::initializer_list<Expression> parts) {
    std::vector<Expression> v(parts);
    return Expression([v](const Eigen::Vector3d& p) {
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      for (const Expression& e : v) d += e(p);
      return d;
    });
  };
  const Expression ab = sum({delta_a, delta_b, corrective_ab});
  const Expression abc = sum({delta_a, delta_b, delta_c_abc, corrective_ab, corrective_abc_of});
  const std::vector<solver::CaptureData> caps =
      full_weight_captures(w, {{{"AU01_L"}, delta_a, 40}, {{"AU02_L"}, delta_b, 41}, {{"AU04_L"}, delta_c_abc, 42},
                               {{"AU01_L", "AU02_L"}, ab, 43}, {{"AU01_L", "AU02_L", "AU04_L"}, abc, 44}});
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}, {"AU04_L", "c"}};
  s.correctives = {{"AU01_L", "AU02_L"}, {"AU01_L", "AU02_L", "AU04_L"}};
  auto fit = [&](int sweeps, bool stiff) {
    solver::RigFitOptions o;
    o.refine_combination_poses = false;
    o.corrective_sweeps = sweeps;
    o.corrective_resweep_stiff = stiff;
    std::vector<solver::CaptureData> c = caps;
    return solver::fit_rig(w.true_neutral, w.neutral, s, c, o);
  };
  const solver::RigFitResult one = fit(1, false), two = fit(2, false), two_stiff = fit(2, true);
  EXPECT_EQ(solver::RigFitOptions{}.corrective_sweeps, 3);
  EXPECT_FALSE(solver::RigFitOptions{}.corrective_resweep_stiff);
  const int pair = one.rig.corrective_index({"AU01_L", "AU02_L"});
  ASSERT_GE(pair, 0);
  const auto& r1 = one.correctives[static_cast<size_t>(pair)];
  const auto& r2 = two.correctives[static_cast<size_t>(pair)];
  const auto& r2s = two_stiff.correctives[static_cast<size_t>(pair)];
  EXPECT_EQ(r1.captures, std::vector<std::string>({"AU01_L+AU02_L"}));
  EXPECT_EQ(r2.captures, std::vector<std::string>({"AU01_L+AU02_L", "AU01_L+AU02_L+AU04_L"}));
  EXPECT_GT(r1.stiff_iterations, 0);
  EXPECT_EQ(r2.stiff_iterations, 0);
  EXPECT_LE(r2.iterations, solver::RigFitOptions{}.max_iterations);
  EXPECT_GT(r2s.stiff_iterations, 0);
  // The first sweep's fits are kept as superseded reports (for the totals of the field work).
  auto superseded = [&](const solver::RigFitResult& r, const std::string& name) {
    std::vector<const solver::FieldReport*> out;
    for (const auto& f : r.superseded)
      if (f.name == name) out.push_back(&f);
    return out;
  };
  EXPECT_TRUE(superseded(one, "AU01_L+AU02_L").empty());
  const auto first = superseded(two, "AU01_L+AU02_L");
  ASSERT_EQ(first.size(), 1u);
  EXPECT_EQ(first[0]->captures, r1.captures);
  EXPECT_EQ(first[0]->iterations, r1.iterations);
  // Against the truth, where the pair's corrective lives (the template's open border aside).
  const std::vector<bool> rim = dilate(boundary_vertices(w.true_neutral.num_vertices(), w.true_neutral.F), w.true_neutral.F, 4);
  auto error = [&](const solver::RigFitResult& r) {
    const RowMatrix3d& C = r.rig.correctives[static_cast<size_t>(pair)].delta;
    double e2 = 0;
    int n = 0;
    for (int v = 0; v < C.rows(); ++v) {
      if (rim[static_cast<size_t>(v)]) continue;
      const Eigen::Vector3d p = w.true_neutral.V.row(v).transpose();
      const Eigen::Vector3d t = corrective_ab(p - identity_field(p));
      if (t.norm() < 0.05) continue;
      e2 += (C.row(v).transpose() - t).squaredNorm();
      ++n;
    }
    return std::sqrt(e2 / n);
  };
  double mean1 = 0, mean2 = 0;
  for (size_t c = 3; c < caps.size(); ++c) {
    mean1 += one.captures[c].corrected_rms_mm / 2;
    mean2 += two.captures[c].corrected_rms_mm / 2;
  }
  std::printf("pair corrective error: one sweep %.4f, two %.4f, two with the stiff phase %.4f mm; combinations' residual %.4f -> %.4f mm\n",
              error(one), error(two), error(two_stiff), mean1, mean2);
  EXPECT_LT(error(two), 1.1 * error(one) + 0.01);
  EXPECT_LT(mean2, 1.05 * mean1);
}

// fit_correctives (superpose fit --shapes-from): with the neutral and the muscles of a whole fit
// kept, the correctives come out as the whole fit's (the same state enters the corrective stage),
// the muscles and the neutral stay to the bit, and no muscle is fitted. A muscle sculpted by hand
// (a fifth of AU01_L's motion taken out) is kept as sculpted, and the pair's corrective takes up
// what the sculpt took out of the combination where the two overlap, so the combination is fitted
// about as well as before where its corrective may live while the pure sum of the edited muscles
// misses it by more. A kept rig without one of the session's muscles is refused.
TEST(FitRig, CorrectivesAgainstKeptShapesMatchTheWholeFitAndTakeUpASculptedMuscle) {
  const World w = make_world();
  const Expression ab = [](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_b(p) + corrective_ab(p); };
  const std::vector<solver::CaptureData> caps =
      full_weight_captures(w, {{{"AU01_L"}, delta_a, 50}, {{"AU02_L"}, delta_b, 51}, {{"AU01_L", "AU02_L"}, ab, 52}});
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}};
  s.correctives = {{"AU01_L", "AU02_L"}};
  solver::RigFitOptions o;
  o.refine_combination_poses = false;
  std::vector<solver::CaptureData> c1 = caps, c2 = caps, c3 = caps;
  const solver::RigFitResult whole = solver::fit_rig(w.true_neutral, w.neutral, s, c1, o);
  const solver::RigFitResult again = solver::fit_correctives(whole.rig, w.neutral, s, c2, o);
  ASSERT_EQ(again.rig.shapes.size(), 2u);
  ASSERT_EQ(again.rig.correctives.size(), 1u);
  EXPECT_EQ((again.rig.neutral.V - whole.rig.neutral.V).cwiseAbs().maxCoeff(), 0.0);
  for (size_t k = 0; k < 2; ++k) {
    EXPECT_EQ((again.rig.shapes[k].delta - whole.rig.shapes[k].delta).cwiseAbs().maxCoeff(), 0.0) << k;
    EXPECT_EQ(again.muscles[k].stop, "kept");
    EXPECT_EQ(again.muscles[k].iterations, 0);
  }
  const RowMatrix3d& C = whole.rig.correctives[0].delta;
  const double corrective_peak = C.rowwise().norm().maxCoeff();
  const double same = (again.rig.correctives[0].delta - C).rowwise().norm().maxCoeff();
  std::printf("kept shapes: corrective within %.2e mm of the whole fit's (peak %.3f mm)\n", same, corrective_peak);
  EXPECT_GT(corrective_peak, 0.5);
  EXPECT_LT(same, 1e-9);

  // A sculpt: AU01_L at four fifths of its fitted motion.
  Rig sculpted = whole.rig;
  sculpted.shapes[0].delta *= 0.8;
  const solver::RigFitResult edited = solver::fit_correctives(sculpted, w.neutral, s, c3, o);
  EXPECT_EQ((edited.rig.shapes[0].delta - sculpted.shapes[0].delta).cwiseAbs().maxCoeff(), 0.0);
  // The combination against its true surface where both members move (the corrective's overlap).
  Mesh truth = w.true_neutral;
  test::displace(truth, [&](const Eigen::Vector3d& p) { return ab(p - identity_field(p)); });
  const MeshSurface ts(truth.V, truth.F);
  const Eigen::VectorXd both = Eigen::VectorXd::Ones(2);
  const std::vector<bool> rim = dilate(boundary_vertices(w.true_neutral.num_vertices(), w.true_neutral.F), w.true_neutral.F, 4);
  auto rms_where_both_move = [&](const Rig& rig, bool corrected) {
    const RowMatrix3d X = evaluate(rig, rig.plan(), both, {corrected});
    double e2 = 0;
    int n = 0;
    for (int v = 0; v < X.rows(); ++v) {
      if (rim[static_cast<size_t>(v)] || rig.shapes[0].delta.row(v).norm() < 0.5 || rig.shapes[1].delta.row(v).norm() < 0.5) continue;
      e2 += ts.closest(X.row(v).transpose()).squared_distance;
      ++n;
    }
    return std::sqrt(e2 / std::max(n, 1));
  };
  const double whole_err = rms_where_both_move(whole.rig, true), edited_err = rms_where_both_move(edited.rig, true);
  const double edited_pure = rms_where_both_move(edited.rig, false);
  std::printf("where both move: whole fit %.4f mm, sculpted + refitted corrective %.4f (its pure sum %.4f)\n", whole_err, edited_err, edited_pure);
  EXPECT_LT(edited_err, 4.0 * kNoise);
  EXPECT_LT(edited_err, 0.5 * edited_pure);
  EXPECT_GT((edited.rig.correctives[0].delta - C).rowwise().norm().maxCoeff(), 0.1);

  Rig partial = whole.rig;
  partial.shapes[1].name = "AU04_L";
  std::vector<solver::CaptureData> c4 = caps;
  EXPECT_THROW(solver::fit_correctives(partial, w.neutral, s, c4, o), InvalidInputError);
}

// The attenuation prior's target follows the corrective as the second sweep fits it
// (RigFitOptions::corrective_attenuation_follows_fit): re-estimated from the field at every
// iteration instead of held at the first sweep's estimate. The pair's own capture has a hole
// where its corrective peaks, so the first sweep (that capture alone) fills it and the second
// (with the triple's capture) sees it: the held prior pulls towards the first sweep's fill there,
// the following one does not. The synthetic members move along the normals, so the prior has
// little motion along the skin to lend and the two rigs differ by little; asserted is that the
// option reaches the fit, that the following prior ends no farther from what its own delta implies
// and no farther from the truth, and that the captures are fitted as well. The gain it was built
// for (ict-dev corrective deltas 0.391 -> 0.383 mm) is in docs/benchmarks.md, Fit, Session 32.
TEST(FitRig, TheAttenuationPriorFollowsTheCorrectiveAsItIsFitted) {
  const World w = make_world();
  const Expression ab = [](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_b(p) + corrective_ab(p); };
  const Expression abc = [ab](const Eigen::Vector3d& p) -> Eigen::Vector3d { return ab(p) + delta_c_abc(p) + corrective_abc_of(p); };
  std::vector<solver::CaptureData> caps =
      full_weight_captures(w, {{{"AU01_L"}, delta_a, 50}, {{"AU02_L"}, delta_b, 51}, {{"AU04_L"}, delta_c_abc, 52},
                               {{"AU01_L", "AU02_L"}, ab, 53}, {{"AU01_L", "AU02_L", "AU04_L"}, abc, 54}});
  // The pair's own capture has a hole where its corrective peaks: the first sweep fits the pair
  // from that capture alone and fills the hole; the second also has the triple's capture there.
  const Eigen::Vector3d mid = 0.5 * (kCentreA + kCentreB);
  test::cut_hole(caps[3].scan.mesh, mid + identity_field(mid) + ab(mid), 12.0);
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}, {"AU04_L", "c"}};
  s.correctives = {{"AU01_L", "AU02_L"}, {"AU01_L", "AU02_L", "AU04_L"}};
  solver::RigFitOptions o;
  o.refine_combination_poses = false;
  o.corrective_sweeps = 2;
  o.corrective_attenuation_weight = 1.0;
  // Without the model in the holes (RigFitOptions::corrective_model_in_holes): with it the held
  // prior's target over this hole is the model's prediction from the first sweep's skin with data
  // (the hole's rim), which here lands 0.616 mm off the truth against the following prior's 0.633
  // (whose second sweep sees the hole through the triple's capture): that option's own gain, not
  // this one's.
  o.corrective_model_in_holes = false;
  EXPECT_TRUE(solver::RigFitOptions{}.corrective_attenuation_follows_fit);
  auto fit = [&](bool follow) {
    solver::RigFitOptions of = o;
    of.corrective_attenuation_follows_fit = follow;
    std::vector<solver::CaptureData> c = caps;
    return solver::fit_rig(w.true_neutral, w.neutral, s, c, of);
  };
  const solver::RigFitResult follow = fit(true), held = fit(false);
  // How far each corrective's motion along the skin is from the prior its final delta implies,
  // weighted as the prior weighs it.
  auto mismatch = [&](const solver::RigFitResult& r, int k) {
    const RowMatrix3d normals = vertex_normals(r.rig.neutral.V, r.rig.neutral.F);
    const solver::AttenuationEstimate e = solver::corrective_attenuation(r.rig, k, normals, o);
    const RowMatrix3d& C = r.rig.correctives[static_cast<size_t>(k)].delta;
    double e2 = 0, ws = 0;
    for (int v = 0; v < C.rows(); ++v) {
      if (!(e.weight(v) > 0)) continue;
      const Eigen::RowVector3d n = normals.row(v);
      const Eigen::RowVector3d d = C.row(v) - e.target.row(v);
      e2 += e.weight(v) * (d - d.dot(n) * n).squaredNorm();
      ws += e.weight(v);
    }
    return ws > 0 ? std::sqrt(e2 / ws) : -1.0;
  };
  // The pair's error against the truth over the hole.
  auto hole_error = [&](const solver::RigFitResult& r) {
    const RowMatrix3d& C = r.rig.correctives[0].delta;
    double e2 = 0;
    int n = 0;
    for (int v = 0; v < C.rows(); ++v) {
      const Eigen::Vector3d p = w.true_neutral.V.row(v).transpose();
      const Eigen::Vector3d q = p - identity_field(p);
      if ((q - mid).norm() > 12.0) continue;
      e2 += (C.row(v).transpose() - corrective_ab(q)).squaredNorm();
      ++n;
    }
    return std::sqrt(e2 / std::max(n, 1));
  };
  std::printf("pair corrective over its capture's hole: %.4f mm off the truth following the fit, %.4f held\n", hole_error(follow),
              hole_error(held));
  for (int k = 0; k < 2; ++k) {
    const double mf = mismatch(follow, k), mh = mismatch(held, k);
    const double moved =
        (follow.rig.correctives[static_cast<size_t>(k)].delta - held.rig.correctives[static_cast<size_t>(k)].delta).cwiseAbs().maxCoeff();
    std::printf("%s: along the skin, off its own prior by %.4f mm following the fit, %.4f held; the two differ by up to %.4f mm\n",
                follow.rig.correctives[static_cast<size_t>(k)].name().c_str(), mf, mh, moved);
    EXPECT_GE(mf, 0.0) << k;  // the prior is active: it has weight somewhere
    EXPECT_LT(mf, mh + 0.002) << k;
    EXPECT_GT(moved, 1e-3) << k;  // the option reaches the fit
  }
  EXPECT_LT(hole_error(follow), hole_error(held) + 0.002);
  // And the rig fits its captures as well either way.
  for (size_t c = 3; c < caps.size(); ++c)
    EXPECT_LT(follow.captures[c].corrected_rms_mm, 1.05 * held.captures[c].corrected_rms_mm + 0.005) << caps[c].name;
}

// A higher-order corrective lives where any two of its members overlap, not only where all of
// them move: a chain A - B - C (A and C far apart, so no skin moves under all three) whose triple
// capture holds interference between A and B. Only the triple is declared, as a session with a
// five-way lip combination and no pair for two of its members. The pairwise overlap
// (RigFitOptions::overlap_members = 2, the default) takes the interference out; the all-members
// overlap has nowhere to put it. Away from the pairwise overlaps the corrective stays at zero.
TEST(FitRig, AHigherOrderCorrectiveLivesWhereAnyTwoMembersOverlap) {
  const World w = make_world();
  const Eigen::Vector3d cC = test::head_surface_point(1.2, 2.2);  // overlaps B, not A
  ASSERT_GT((cC - kCentreA).norm(), 2 * 35.0);
  ASSERT_LT((cC - kCentreB).norm(), 2 * 35.0 - 10.0);
  auto delta_c = [&](const Eigen::Vector3d& p) { return test::bump(p, cC, 35.0, 2.0 * cC.normalized()); };
  auto triple = [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_b(p) + delta_c(p) + corrective_ab(p); };
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}, {"AU04_L", "c"}};
  s.correctives = {{"AU01_L", "AU02_L", "AU04_L"}};
  std::vector<solver::CaptureData> caps = full_weight_captures(
      w, {{{"AU01_L"}, delta_a, 2}, {{"AU02_L"}, delta_b, 3}, {{"AU04_L"}, delta_c, 5}, {{"AU01_L", "AU02_L", "AU04_L"}, triple, 4}});
  Mesh truth = w.true_neutral;
  test::displace(truth, [&](const Eigen::Vector3d& p) { return triple(p - identity_field(p)); });
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(3);
  auto fit = [&](int overlap_members, double& surface, double& far) {
    solver::RigFitOptions o;
    o.refine_neutral = false;
    o.refine_combination_poses = false;
    o.overlap_members = overlap_members;
    const solver::RigFitResult r = solver::fit_rig(w.true_neutral, w.neutral, s, caps, o);
    // The rig's surface error where the interference lives (score.py's distance, from the rig's
    // vertices), and the corrective's largest motion outside its fitted members' pairwise overlap.
    const RowMatrix3d X = evaluate(r.rig, r.rig.plan(), ones);
    const MeshSurface ts(truth.V, truth.F);
    const RowMatrix3d& C = r.rig.correctives.at(0).delta;
    double e2 = 0;
    int n = 0;
    far = 0;
    for (int v = 0; v < C.rows(); ++v) {
      const Eigen::Vector3d p = w.true_neutral.V.row(v).transpose() - identity_field(w.true_neutral.V.row(v).transpose());
      if (corrective_ab(p).norm() > 0.1) {
        e2 += ts.closest(X.row(v).transpose()).squared_distance;
        ++n;
      }
      // Outside the fitted members' pairwise overlap: no two of them move by more than 0.1 mm.
      int moving = 0;
      for (const Shape& m : r.rig.shapes) moving += m.delta.row(v).norm() > 0.1;
      if (moving <= 1) far = std::max(far, C.row(v).norm());
    }
    surface = std::sqrt(e2 / std::max(n, 1));
    return r.rig.correctives.at(0).delta.rowwise().norm().maxCoeff();
  };
  double two_surface = 0, two_far = 0, all_surface = 0, all_far = 0;  // all_far: unused
  const double two_peak = fit(2, two_surface, two_far);
  const double all_peak = fit(0, all_surface, all_far);
  std::printf("pairwise overlap: triple's surface error %.4f mm, corrective peak %.3f (truth 1.2), %.4f where at most one member moves\n",
              two_surface, two_peak, two_far);
  std::printf("all-members overlap: %.4f mm, peak %.3f\n", all_surface, all_peak);
  EXPECT_LT(two_surface, 2.0 * kNoise);  // measured 0.077; the all-members overlap 0.947
  EXPECT_GT(all_surface, 4.0 * two_surface);
  EXPECT_GT(two_peak, 0.6 * 1.2);
  EXPECT_LT(two_peak, 1.6 * 1.2);
  // No skin where all three move: the prior holds it near zero everywhere, within a tenth of the
  // truth's peak (measured 0.102 with field_membrane 0.2, 0.09 with 0.3).
  EXPECT_LT(all_peak, 0.1 * 1.2);
  EXPECT_LT(two_far, kNoise);  // measured 0.007
}

TEST(FitRig, InterferenceAnalysisFindsAnUndeclaredPairAndIgnoresACleanOne) {
  const World w = make_world();
  const Eigen::Vector3d cC = test::head_surface_point(0.5, 4.5);
  auto delta_c = [&](const Eigen::Vector3d& p) { return test::bump(p, cC, 30.0, 1.5 * cC.normalized()); };
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}, {"AU04_L", "c"}};
  // Nothing declared: A+B interferes (corrective_ab), A+C does not overlap at all.
  std::vector<solver::CaptureData> caps = full_weight_captures(
      w, {{{"AU01_L"}, delta_a, 2},
          {{"AU02_L"}, delta_b, 3},
          {{"AU04_L"}, delta_c, 5},
          {{"AU01_L", "AU02_L"}, [](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_b(p) + corrective_ab(p); }, 4},
          {{"AU02_L", "AU04_L"}, [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_b(p) + delta_c(p); }, 6}});
  solver::RigFitOptions o;
  o.refine_neutral = false;
  o.refine_combination_poses = false;
  const solver::RigFitResult r = solver::fit_rig(w.true_neutral, w.neutral, s, caps, o);
  bool found_ab = false, found_bc = false;
  for (const auto& sg : r.suggestions) {
    const std::set<std::string> m(sg.members.begin(), sg.members.end());
    if (m == std::set<std::string>{"AU01_L", "AU02_L"} && !sg.declared) found_ab = true;
    if (m == std::set<std::string>{"AU02_L", "AU04_L"}) found_bc = true;
  }
  EXPECT_TRUE(found_ab);
  EXPECT_FALSE(found_bc);
  if (!found_ab || found_bc)
    for (const auto& sg : r.suggestions) std::printf("suggestion: %s\n", sg.text.c_str());
  for (const auto& c : r.captures) std::printf("capture %s pure %.3f corrected %.3f (noise %.3f)\n", c.name.c_str(), c.pure_sum_rms_mm, c.corrected_rms_mm, r.noise_sigma_mm);
}

// Declared correctives are judged against their standard error, not against one point's noise: a
// small real corrective (peak 0.2 mm, four times the noise; 0.08 mm RMS over the overlap, below
// the 0.15 mm of three point sigmas) is kept, a declared pair whose capture is the plain sum is
// reported as not needed, and the null corrective's delta is about the standard error the
// analysis predicts for it.
TEST(FitRig, InterferenceAnalysisTellsANeededDeclaredCorrectiveFromOneBelowTheNoise) {
  // A template as dense as the scans: on the usual 8 mm one the chords between its vertices sit
  // 0.08 mm inside the curved scan, more than the noise.
  const World w = make_world(60, 120);
  const Eigen::Vector3d cD = test::head_surface_point(1.4, 1.1);  // overlaps A, 25 mm away
  auto delta_d = [&](const Eigen::Vector3d& p) { return test::bump(p, cD, 35.0, 2.0 * cD.normalized()); };
  const Eigen::Vector3d mAB = 0.5 * (kCentreA + kCentreB);
  auto small_ab = [&](const Eigen::Vector3d& p) { return test::bump(p, mAB, 18.0, -0.2 * mAB.normalized()); };
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}, {"AU04_L", "d"}};
  s.correctives = {{"AU01_L", "AU02_L"}, {"AU01_L", "AU04_L"}};
  std::vector<solver::CaptureData> caps = full_weight_captures(
      w, {{{"AU01_L"}, delta_a, 2},
          {{"AU02_L"}, delta_b, 3},
          {{"AU04_L"}, delta_d, 5},
          {{"AU01_L", "AU02_L"}, [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_b(p) + small_ab(p); }, 4},
          {{"AU01_L", "AU04_L"}, [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_d(p); }, 6}});
  solver::RigFitOptions o;
  o.refine_neutral = false;
  o.refine_combination_poses = false;
  // The fixture's scans are sparse (15 mm^2 a point): at the default 1 mm smoothing a kernel holds
  // about one sample, and the standard error is one point's noise. At 3 mm it holds about ten.
  o.corrective_smoothness_mm = 3.0;
  const solver::RigFitResult r = solver::fit_rig(w.true_neutral, w.neutral, s, caps, o);
  for (const auto& sg : r.suggestions) std::printf("suggestion: %s\n", sg.text.c_str());
  // The scans' noise is measured on the scan's side: the fixture's 0.05 mm per axis is 0.05 mm
  // along the normal.
  EXPECT_NEAR(r.scan_noise_sigma_mm, kNoise, 0.3 * kNoise);
  const solver::InterferenceSuggestion* ab = nullptr;
  const solver::InterferenceSuggestion* ad = nullptr;
  for (const auto& sg : r.suggestions) {
    if (!sg.declared) continue;
    const std::set<std::string> m(sg.members.begin(), sg.members.end());
    if (m == std::set<std::string>{"AU01_L", "AU02_L"}) ab = &sg;
    if (m == std::set<std::string>{"AU01_L", "AU04_L"}) ad = &sg;
  }
  EXPECT_EQ(ab, nullptr) << "the 0.2 mm corrective was called unnecessary";
  ASSERT_NE(ad, nullptr) << "the plain-sum pair was not reported as unnecessary";
  // The null corrective is noise smoothed by the regulariser: its delta is of the order of the
  // standard error the analysis predicts (threshold / 3), neither far below nor above it.
  const double se = ad->threshold_mm / o.suggestion_threshold_sigmas;
  std::printf("null corrective: delta %.4f mm RMS, predicted standard error %.4f mm\n", ad->rms_mm, se);
  EXPECT_GT(ad->rms_mm, 0.5 * se);
  EXPECT_LT(ad->rms_mm, 2.8 * se);  // measured 2.1 (the null also takes up some of the members' misfit)
  // The bar counts the samples: well below three sigmas of one point.
  EXPECT_LT(ad->threshold_mm, 0.5 * o.suggestion_threshold_sigmas * kNoise);
}

// A field restricted to a support is the full solve where the field lives, and exactly zero
// outside; the workspace re-analyses when the support changes.
TEST(FieldSolver, SupportRestrictedSolveMatchesTheFullSolveForALocalField) {
  const Mesh grid = test::make_grid(60, 60, 2.0);
  const solver::FieldSolver solver(grid.V, grid.F);
  const int nv = grid.num_vertices();
  const Eigen::Vector3d centre = grid.V.row(30 * 60 + 30).transpose();
  solver::Correspondences c;
  c.target = grid.V;
  c.weight = Eigen::VectorXd::Ones(nv);
  c.residual = Eigen::VectorXd::Zero(nv);
  for (int v = 0; v < nv; ++v)
    c.target.row(v) += test::bump(grid.V.row(v).transpose(), centre, 20.0, Eigen::Vector3d(0, 0, 2.0)).transpose();
  std::vector<solver::FieldData> data(1);
  data[0].base = &grid.V;
  data[0].correspondences = &c;
  const Eigen::VectorXd mu = Eigen::VectorXd::Constant(1, 1e-4);
  const RowMatrix3d full = solver.solve(data, 3.0, mu);
  // Support: the bump's disc plus a margin of about twice the smoothing length.
  std::vector<int> support;
  for (int v = 0; v < nv; ++v)
    if ((grid.V.row(v).transpose() - centre).norm() < 20.0 + 8.0) support.push_back(v);
  ASSERT_LT(support.size(), static_cast<size_t>(nv) / 2);
  solver::FieldSolver::Workspace ws;
  const RowMatrix3d local = solver.solve(data, 3.0, mu, ws, support);
  std::vector<bool> inside(static_cast<size_t>(nv), false);
  for (int v : support) inside[static_cast<size_t>(v)] = true;
  double worst_inside = 0, worst_outside = 0;
  for (int v = 0; v < nv; ++v) {
    if (inside[static_cast<size_t>(v)]) worst_inside = std::max(worst_inside, (local.row(v) - full.row(v)).norm());
    else worst_outside = std::max(worst_outside, local.row(v).norm());
  }
  EXPECT_EQ(worst_outside, 0.0);
  EXPECT_LT(worst_inside, 0.02);  // of a 2 mm bump: the margin holds what the full field keeps out there
  EXPECT_GT(local.row(30 * 60 + 30).norm(), 1.9);
  // A different support (the whole mesh) in the same workspace is the full solve again.
  std::vector<int> all(static_cast<size_t>(nv));
  for (int v = 0; v < nv; ++v) all[static_cast<size_t>(v)] = v;
  EXPECT_LT((solver.solve(data, 3.0, mu, ws, all) - full).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(FieldSolver, ContinueFieldKeepsTheHeldSkinAndContinuesItIntoTheUnknownAtTheRegularisersMinimum) {
  // A flat grid: an affine field costs the regulariser nothing away from the border, so its
  // continuation into an interior disc is the same affine field; a bumped field's continuation is
  // the minimum of the stated energy over the disc (any change there costs more); a mask with no
  // held vertex gives zero; a mask of another size is refused.
  const Mesh grid = test::make_grid(40, 40, 2.0);
  const solver::FieldSolver solver(grid.V, grid.F, 0.2);
  const int nv = grid.num_vertices();
  const Eigen::Vector3d centre = grid.V.row(20 * 40 + 20).transpose();
  std::vector<bool> disc(static_cast<size_t>(nv), false);
  int inside = 0;
  for (int v = 0; v < nv; ++v)
    if ((grid.V.row(v).transpose() - centre).norm() < 12.0) {
      disc[static_cast<size_t>(v)] = true;
      ++inside;
    }
  ASSERT_GT(inside, 80);
  RowMatrix3d affine(nv, 3);
  for (int v = 0; v < nv; ++v) {
    const double x = grid.V(v, 0), y = grid.V(v, 1);
    affine.row(v) << 0.3 + 0.02 * x - 0.01 * y, -0.2 + 0.015 * y, 0.5 + 0.01 * x + 0.005 * y;
  }
  RowMatrix3d holed = affine;
  for (int v = 0; v < nv; ++v)
    if (disc[static_cast<size_t>(v)]) holed.row(v) << 5.0, -3.0, 2.0;  // whatever the disc held before
  const RowMatrix3d back = solver.continue_field(holed, disc, 2.0);
  EXPECT_LT((back - affine).cwiseAbs().maxCoeff(), 1e-6);

  RowMatrix3d bumped = affine;
  for (int v = 0; v < nv; ++v)
    bumped.row(v) += test::bump(grid.V.row(v).transpose(), centre + Eigen::Vector3d(10, 0, 0), 10.0, Eigen::Vector3d(0, 0, 1.5)).transpose();
  const RowMatrix3d cont = solver.continue_field(bumped, disc, 2.0);
  double held_change = 0;
  for (int v = 0; v < nv; ++v)
    if (!disc[static_cast<size_t>(v)]) held_change = std::max(held_change, (cont.row(v) - bumped.row(v)).norm());
  EXPECT_EQ(held_change, 0.0);
  const Eigen::VectorXd none = Eigen::VectorXd::Zero(1);
  const double e0 = solver.regulariser(cont, 2.0, none);
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0.0, 0.05);
  for (int trial = 0; trial < 5; ++trial) {
    RowMatrix3d other = cont;
    for (int v = 0; v < nv; ++v)
      if (disc[static_cast<size_t>(v)]) other.row(v) += Eigen::RowVector3d(g(rng), g(rng), g(rng));
    EXPECT_GT(solver.regulariser(other, 2.0, none), e0);
  }
  // The bumped field's own disc is not its continuation: the bump reaches into it.
  EXPECT_GT((cont - bumped).cwiseAbs().maxCoeff(), 0.05);

  const std::vector<bool> everything(static_cast<size_t>(nv), true);
  EXPECT_LT(solver.continue_field(bumped, everything, 2.0).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_THROW(solver.continue_field(bumped, std::vector<bool>(static_cast<size_t>(nv) - 1, false), 2.0), SolverError);
}

// Scan-to-model pairs that name their model face are added at that face's slots, found once;
// pairs that do not (face -1) or name a face whose corners are not theirs are looked up. All three
// must give the same field to the bit, on the whole mesh and on a support (whose slots are the
// restricted pattern's).
TEST(FieldSolver, ScanToModelPairsAddedAtTheirFacesSlotsGiveTheSameField) {
  Mesh grid = test::make_grid(24, 20, 2.0);
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int v = 0; v < grid.num_vertices(); ++v) grid.V(v, 2) += 0.3 * g(rng);
  const int nv = grid.num_vertices(), nf = static_cast<int>(grid.F.rows());
  const solver::FieldSolver fs(grid.V, grid.F, 0.3);
  solver::Correspondences c;
  c.target = grid.V;
  c.weight = Eigen::VectorXd::Constant(nv, 0.5);
  c.residual = Eigen::VectorXd::Zero(nv);
  solver::ScanToModel named, unnamed, misnamed;
  for (int k = 0; k < 400; ++k) {
    solver::BaryConstraint b;
    const int f = std::min(nf - 1, static_cast<int>(u(rng) * nf));
    const double b0 = u(rng), b1 = u(rng) * (1 - b0);
    const double bb[3] = {b0, b1, 1 - b0 - b1};
    for (int q = 0; q < 3; ++q) {
      b.v[q] = grid.F(f, q);
      b.b[q] = bb[q];
    }
    b.target = grid.V.row(b.v[0]).transpose() + Eigen::Vector3d(0.3 * g(rng), 0.3 * g(rng), 1.0 + 0.3 * g(rng));
    b.weight = 0.2 + u(rng);
    b.face = f;
    named.constraints.push_back(b);
    b.face = -1;
    unnamed.constraints.push_back(b);
    b.face = (f + 7) % nf;  // another face: its corners are not the pair's
    misnamed.constraints.push_back(b);
  }
  auto solve = [&](const solver::ScanToModel& s2m, const std::vector<int>& support) {
    std::vector<solver::FieldData> data(1);
    data[0] = {0.8, &grid.V, &c, &s2m, {}};
    solver::FieldSolver::Workspace ws;
    return fs.solve(data, 2.0, Eigen::VectorXd::Constant(1, 1e-3), ws, support);
  };
  std::vector<int> part;
  for (int v = 0; v < nv; ++v)
    if (grid.V(v, 0) < 24.0) part.push_back(v);
  ASSERT_GT(part.size(), 50u);
  ASSERT_LT(part.size(), static_cast<size_t>(nv) - 50);
  for (const std::vector<int>& support : {std::vector<int>{}, part}) {
    SCOPED_TRACE(support.empty() ? "whole mesh" : "support");
    const RowMatrix3d looked_up = solve(unnamed, support);
    EXPECT_GT(looked_up.rowwise().norm().maxCoeff(), 0.3);  // the pairs pull the field
    EXPECT_EQ((solve(named, support) - looked_up).cwiseAbs().maxCoeff(), 0.0);
    EXPECT_EQ((solve(misnamed, support) - looked_up).cwiseAbs().maxCoeff(), 0.0);
  }
}

// The field solve assembles its normal equations by hand; Ceres, minimising the energy written
// out term by term (autodiff, no hand-written derivatives), must find the same field and cost.
namespace {
struct FieldEnergy {
  const Mesh* mesh;
  const std::vector<solver::FieldData>* data;
  Eigen::MatrixXd reg;  // sqrt(lambda) M^-1/2 L (dense: the mesh is tiny)
  Eigen::MatrixXd memb; // sqrt(kappa) R with R^T R = -L (the membrane term; empty: none)
  Eigen::VectorXd sqrt_mu_m;
  int residuals = 0;
  template <typename T>
  bool operator()(T const* const* params, T* r) const {
    const int nv = mesh->num_vertices();
    const T* D = params[0];
    auto x = [&](const solver::FieldData& d, int v, int k) { return T(d.base->coeff(v, k)) + T(d.coefficient) * D[3 * v + k]; };
    int j = 0;
    for (const auto& d : *data) {
      for (int v = 0; v < nv; ++v) {
        const double s = std::sqrt(std::max(0.0, d.correspondences->weight(v)) * (*mass)(v));
        for (int k = 0; k < 3; ++k) r[j++] = T(s) * (x(d, v, k) - T(d.correspondences->target(v, k)));
      }
      for (const auto& c : d.scan_to_model->constraints)
        for (int k = 0; k < 3; ++k) {
          T xb = T(0);
          for (int q = 0; q < 3; ++q) xb += T(c.b[q]) * x(d, c.v[q], k);
          r[j++] = T(std::sqrt(c.weight)) * (xb - T(c.target(k)));
        }
      for (const auto& p : d.points)
        for (int k = 0; k < 3; ++k) r[j++] = T(std::sqrt(p.weight)) * (x(d, p.vertex, k) - T(p.position(k)));
    }
    for (int i = 0; i < nv; ++i)
      for (int k = 0; k < 3; ++k) {
        T s = T(0);
        for (int v = 0; v < nv; ++v)
          if (reg(i, v) != 0.0) s += T(reg(i, v)) * D[3 * v + k];
        r[j++] = s;
      }
    for (int i = 0; i < memb.rows(); ++i)
      for (int k = 0; k < 3; ++k) {
        T s = T(0);
        for (int v = 0; v < nv; ++v) s += T(memb(i, v)) * D[3 * v + k];
        r[j++] = s;
      }
    for (int v = 0; v < nv; ++v)
      for (int k = 0; k < 3; ++k) r[j++] = T(sqrt_mu_m(v)) * D[3 * v + k];
    return j == residuals;
  }
  const Eigen::VectorXd* mass = nullptr;
};
}  // namespace

TEST(FieldSolver, NormalEquationsMinimiseTheStatedEnergyAsCeresDoes) {
 // Without and with the membrane term.
 for (const double membrane : {0.0, 0.7}) {
  SCOPED_TRACE("membrane " + std::to_string(membrane));
  Mesh grid = test::make_grid(7, 6, 3.0);
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int v = 0; v < grid.num_vertices(); ++v) grid.V(v, 2) += 0.3 * g(rng);  // not flat
  const int nv = grid.num_vertices();
  const solver::FieldSolver fs(grid.V, grid.F, membrane);
  // Two captures: base + a D should meet noisy targets; a few vertices rejected; scan-to-model
  // constraints on random triangles; one landmark.
  RowMatrix3d base0 = grid.V, base1 = grid.V;
  for (int v = 0; v < nv; ++v) base1.row(v) += Eigen::RowVector3d(0.2 * g(rng), 0.2 * g(rng), 0.5);
  std::vector<solver::Correspondences> corr(2);
  std::vector<solver::ScanToModel> s2m(2);
  for (int c = 0; c < 2; ++c) {
    corr[c].target = grid.V + RowMatrix3d::Constant(nv, 3, 0.0);
    corr[c].weight.resize(nv);
    corr[c].residual = Eigen::VectorXd::Zero(nv);
    for (int v = 0; v < nv; ++v) {
      corr[c].target.row(v) += Eigen::RowVector3d(g(rng), g(rng), 1.0 + g(rng));
      corr[c].weight(v) = u(rng) < 0.2 ? 0.0 : u(rng);
    }
    for (int k = 0; k < 15; ++k) {
      solver::BaryConstraint b;
      const int f = static_cast<int>(u(rng) * static_cast<double>(grid.F.rows())) % static_cast<int>(grid.F.rows());
      double b0 = u(rng), b1 = u(rng) * (1 - b0);
      const double bb[3] = {b0, b1, 1 - b0 - b1};
      for (int q = 0; q < 3; ++q) {
        b.v[q] = grid.F(f, q);
        b.b[q] = bb[q];
      }
      b.target = Eigen::Vector3d(g(rng), g(rng), g(rng)) + grid.V.row(b.v[0]).transpose();
      b.weight = 2.0 * u(rng);
      s2m[c].constraints.push_back(b);
    }
  }
  std::vector<solver::FieldData> data(2);
  data[0] = {1.0, &base0, &corr[0], &s2m[0], {}};
  data[1] = {0.6, &base1, &corr[1], &s2m[1], {{5, Eigen::Vector3d(1, 2, 3), 4.0}}};
  Eigen::VectorXd mu(nv);
  for (int v = 0; v < nv; ++v) mu(v) = 0.01 + u(rng);
  const double l = 2.5;
  const RowMatrix3d D = fs.solve(data, l, mu);

  FieldEnergy e;
  e.mesh = &grid;
  e.data = &data;
  e.mass = &fs.vertex_areas();
  const Eigen::MatrixXd L = Eigen::MatrixXd(cotangent_laplacian(grid.V, grid.F));
  e.reg = std::pow(l, 2) * fs.vertex_areas().cwiseInverse().cwiseSqrt().asDiagonal() * L;
  e.sqrt_mu_m = (mu.array() * fs.vertex_areas().array()).sqrt().matrix();
  if (membrane > 0) {
    // -L is positive semi-definite: R = sqrt(Lambda) Q^T from its eigen-decomposition.
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(-L);
    const Eigen::VectorXd ev = es.eigenvalues().cwiseMax(0.0);
    e.memb = std::sqrt(membrane) * l * ev.cwiseSqrt().asDiagonal() * es.eigenvectors().transpose();
  }
  e.residuals = 2 * (3 * nv + 3 * 15) + 3 + 3 * nv + 3 * static_cast<int>(e.memb.rows()) + 3 * nv;
  auto* cost = new ceres::DynamicAutoDiffCostFunction<FieldEnergy, 8>(new FieldEnergy(e));
  cost->AddParameterBlock(3 * nv);
  cost->SetNumResiduals(e.residuals);
  std::vector<double> x(static_cast<size_t>(3 * nv), 0.0);
  ceres::Problem problem;
  problem.AddResidualBlock(cost, nullptr, x.data());
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.function_tolerance = so.gradient_tolerance = so.parameter_tolerance = 1e-16;
  so.max_num_iterations = 20;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  double worst = 0;
  for (int v = 0; v < nv; ++v)
    for (int k = 0; k < 3; ++k) worst = std::max(worst, std::abs(x[static_cast<size_t>(3 * v + k)] - D(v, k)));
  EXPECT_LT(worst, 1e-7) << "max |D_ceres - D_fieldsolver| over " << nv << " vertices";
  // Ceres' cost is half the sum of squares: the stated energy of data_energy() + regulariser().
  const double energy = solver::data_energy(fs, data, D) + fs.regulariser(D, l, mu);
  EXPECT_NEAR(2.0 * summary.final_cost, energy, 1e-8 * energy);
  // And the minimum is a minimum: any perturbation raises the energy.
  RowMatrix3d P = D;
  P(3, 1) += 1e-3;
  EXPECT_GT(solver::data_energy(fs, data, P) + fs.regulariser(P, l, mu), energy);
 }
}

// The membrane term fills a hole with a field bounded by its rim (a harmonic fill), where the
// bending term alone continues the rim's slopes into the hole and overshoots. Data: a ridge
// z = -|x| with a hole over its crest; the rim stands at -h on both sides.
// The rotation-aware membrane (FieldSolver::rotated_membrane_rhs): a field that turns the surface as
// a whole costs no membrane energy (the plain membrane charges it), the local step finds that
// turn at every vertex, and a solve with the rotations' right-hand side minimises the stated
// energy: data + bending + the rotated membrane + magnitude, with those rotations held.
TEST(FieldSolver, RotationAwareMembraneCostsNothingForATurnAndItsSolveMinimisesItsEnergy) {
  Mesh grid = test::make_grid(9, 8, 3.0);
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int v = 0; v < grid.num_vertices(); ++v) grid.V(v, 2) += 0.4 * g(rng);  // not flat
  const int nv = grid.num_vertices();
  const solver::FieldSolver fs(grid.V, grid.F, 0.7);
  const double l = 2.0;
  const Eigen::VectorXd zero_mu = Eigen::VectorXd::Zero(1);
  auto bending = [&](const RowMatrix3d& D) {
    double e = 0;
    for (int k = 0; k < 3; ++k) e += std::pow(l, 4) * D.col(k).dot(fs.bilaplacian() * D.col(k));
    return e;
  };
  // 1. A turn by 25 degrees about a tilted axis through the grid's centre, and a shift.
  const Eigen::Matrix3d R = Eigen::AngleAxisd(25.0 * M_PI / 180.0, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()).toRotationMatrix();
  const Eigen::RowVector3d centre = grid.V.colwise().mean();
  RowMatrix3d turn(nv, 3);
  for (int v = 0; v < nv; ++v)
    turn.row(v) = ((R - Eigen::Matrix3d::Identity()) * (grid.V.row(v) - centre).transpose()).transpose() + Eigen::RowVector3d(1.0, -2.0, 0.5);
  solver::FieldSolver::Rotations rot;
  fs.rotated_membrane_rhs(turn, l, &rot);
  ASSERT_EQ(rot.R.size(), static_cast<size_t>(nv));
  double worst_rotation = 0;
  for (const auto& Ri : rot.R) worst_rotation = std::max(worst_rotation, (Ri - R).norm());
  EXPECT_LT(worst_rotation, 1e-9);
  const double plain = fs.regulariser(turn, l, zero_mu) - bending(turn);
  const double rotated = fs.regulariser(turn, l, zero_mu, &rot) - bending(turn);
  EXPECT_GT(plain, 1.0);
  EXPECT_LT(std::abs(rotated), 1e-9 * plain);
  // 2. With rotations from some field held, the solve is the minimum of the stated energy.
  RowMatrix3d D0(nv, 3);
  for (int v = 0; v < nv; ++v)
    D0.row(v) = 0.3 * turn.row(v) + Eigen::RowVector3d(std::sin(grid.V(v, 0) / 7.0), 0.0, std::cos(grid.V(v, 1) / 5.0));
  solver::FieldSolver::Rotations held;
  const RowMatrix3d rhs = fs.rotated_membrane_rhs(D0, l, &held);
  solver::Correspondences corr;
  corr.target = grid.V;
  corr.weight.resize(nv);
  corr.residual = Eigen::VectorXd::Zero(nv);
  for (int v = 0; v < nv; ++v) {
    corr.target.row(v) += D0.row(v) + 0.5 * Eigen::RowVector3d(g(rng), g(rng), g(rng));
    corr.weight(v) = u(rng) < 0.3 ? 0.0 : u(rng);  // a part unseen: the regulariser decides there
  }
  const RowMatrix3d base = grid.V;
  const std::vector<solver::FieldData> data = {{1.0, &base, &corr, nullptr, {}}};
  const Eigen::VectorXd mu = Eigen::VectorXd::Constant(1, 1e-3);
  solver::FieldSolver::Workspace ws;
  const RowMatrix3d D = fs.solve(data, l, mu, ws, {}, &rhs);
  auto energy = [&](const RowMatrix3d& X) { return solver::data_energy(fs, data, X) + fs.regulariser(X, l, mu, &held); };
  const double e0 = energy(D);
  for (int trial = 0; trial < 5; ++trial) {
    RowMatrix3d dir(nv, 3);
    for (int v = 0; v < nv; ++v) dir.row(v) = Eigen::RowVector3d(g(rng), g(rng), g(rng));
    const double eps = 1e-4;
    const double ep = energy(D + eps * dir), em = energy(D - eps * dir);
    // The directional derivative vanishes at the minimum (relative to the curvature along dir).
    const double slope = (ep - em) / (2 * eps), curvature = (ep + em - 2 * e0) / (eps * eps);
    EXPECT_GT(curvature, 0.0);
    EXPECT_LT(std::abs(slope), 1e-5 * curvature) << "trial " << trial;
  }
  // And the plain solve (no rotations) is not that minimum: the rotations changed the answer.
  const RowMatrix3d Dplain = fs.solve(data, l, mu);
  EXPECT_GT((Dplain - D).norm(), 1e-3 * D.norm());
}

TEST(FieldSolver, MembraneTimesIsTheMembranesPullAndRegularisesTheStepWhenPassedToTheSolve) {
  Mesh grid = test::make_grid(12, 10, 2.5);
  std::mt19937 rng(17);
  std::normal_distribution<double> g(0.0, 1.0);
  for (int v = 0; v < grid.num_vertices(); ++v) grid.V(v, 2) += 0.3 * g(rng);  // not flat
  const int nv = grid.num_vertices();
  const double l = 3.0;
  const solver::FieldSolver fs(grid.V, grid.F, 0.4), bending_only(grid.V, grid.F, 0.0);
  const Eigen::VectorXd zero_mu = Eigen::VectorXd::Zero(1);
  RowMatrix3d D(nv, 3), P(nv, 3);
  for (int v = 0; v < nv; ++v)
    for (int k = 0; k < 3; ++k) {
      D(v, k) = g(rng);
      P(v, k) = g(rng);
    }
  // 1. Its value: D . (membrane l^2 S D) is the membrane term of the regulariser.
  const RowMatrix3d SD = fs.membrane_times(D, l, {});
  const double membrane = fs.regulariser(D, l, zero_mu) - bending_only.regulariser(D, l, zero_mu);
  EXPECT_GT(membrane, 1.0);
  EXPECT_NEAR((D.array() * SD.array()).sum(), membrane, 1e-9 * membrane);
  // 2. A share of 0 takes a vertex's edges out: a field living where the share is 0 pulls nowhere,
  //    and with share 1 on the rest the result is the full one wherever no 0-share vertex is near.
  std::vector<double> share(static_cast<size_t>(nv), 1.0);
  RowMatrix3d Dhalf = RowMatrix3d::Zero(nv, 3);
  for (int v = 0; v < nv; ++v)
    if (grid.V(v, 0) < 12.0) {
      share[static_cast<size_t>(v)] = 0.0;
      Dhalf.row(v) = D.row(v);
    }
  EXPECT_LT(fs.membrane_times(Dhalf, l, share).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_GT(fs.membrane_times(Dhalf, l, {}).cwiseAbs().maxCoeff(), 0.1);
  const RowMatrix3d part = fs.membrane_times(D, l, share);
  int compared = 0;
  for (int v = 0; v < nv; ++v)
    if (grid.V(v, 0) > 16.0) {
      EXPECT_LT((part.row(v) - SD.row(v)).norm(), 1e-9 * (1 + SD.row(v).norm())) << "vertex " << v;
      ++compared;
    }
  EXPECT_GT(compared, 20);
  // 3. Passed to the solve for P, the membrane regularises D - P: the solution is where
  //    l^4 K D + membrane l^2 S (D - P) + mu M D vanishes, and it is not the elastic solution.
  const Eigen::VectorXd mu = Eigen::VectorXd::Constant(1, 0.2);
  solver::FieldSolver::Workspace ws;
  const RowMatrix3d rhs = fs.membrane_times(P, l, {});
  const RowMatrix3d X = fs.solve({}, l, mu, ws, {}, &rhs);
  RowMatrix3d grad = fs.membrane_times(RowMatrix3d(X - P), l, {});
  for (int k = 0; k < 3; ++k) grad.col(k) += std::pow(l, 4) * (fs.bilaplacian() * X.col(k));
  for (int v = 0; v < nv; ++v) grad.row(v) += 0.2 * fs.vertex_areas()(v) * X.row(v);
  EXPECT_LT(grad.cwiseAbs().maxCoeff(), 1e-8 * rhs.cwiseAbs().maxCoeff());
  solver::FieldSolver::Workspace ws2;
  EXPECT_GT(X.cwiseAbs().maxCoeff(), 0.05);
  EXPECT_LT(fs.solve({}, l, mu, ws2, {}).cwiseAbs().maxCoeff(), 1e-12);  // elastic, no data: zero
}

TEST(FieldSolver, MembraneFillsAHoleWithinItsRimWhereBendingOvershoots) {
  const Mesh grid = test::make_grid(41, 21, 1.0);
  const int nv = grid.num_vertices();
  const double cx = 20.0, h = 6.0;
  solver::Correspondences c;
  c.target = grid.V;
  c.weight = Eigen::VectorXd::Ones(nv);
  c.residual = Eigen::VectorXd::Zero(nv);
  for (int v = 0; v < nv; ++v) {
    const double dx = std::abs(grid.V(v, 0) - cx);
    if (dx < h) c.weight(v) = 0.0;          // the hole
    else c.target(v, 2) += -dx;
  }
  std::vector<solver::FieldData> data(1);
  data[0].base = &grid.V;
  data[0].correspondences = &c;
  const Eigen::VectorXd mu = Eigen::VectorXd::Constant(1, 1e-6);
  // Highest point of the fill over the hole, relative to the fitted field's level at the rim.
  auto overshoot = [&](double membrane) {
    const solver::FieldSolver fs(grid.V, grid.F, membrane);
    const RowMatrix3d D = fs.solve(data, 1.0, mu);
    double top = -1e9, rim = -1e9;
    for (int v = 0; v < nv; ++v) {
      const double dx = std::abs(grid.V(v, 0) - cx);
      if (dx < h) top = std::max(top, D(v, 2));
      else if (dx < h + 1.5) rim = std::max(rim, D(v, 2));
    }
    return top - rim;
  };
  // Bending alone: the slopes meet above the rim (a cubic through the rim's values and slopes
  // peaks h/2 above it).
  EXPECT_GT(overshoot(0.0), 0.25 * h) << "bending fill should overshoot the rim";
  // With the membrane: within 5 % of the hole's depth of the rim's level (the maximum principle).
  EXPECT_LT(overshoot(4.0), 0.05 * h) << "membrane fill should stay at the rim";
  EXPECT_THROW(solver::FieldSolver(grid.V, grid.F, -1.0), InvalidInputError);
}

// Between the ICP iterations of one smoothing level only the data change; the solve then runs
// conjugate gradients preconditioned by the level's factorisation and must land on the solution a
// fresh factorisation gives. A new smoothing length factorises again.
TEST(FieldSolver, ReusedFactorisationSolvesTheChangedSystem) {
  const Mesh grid = test::make_grid(40, 40, 2.0);
  const solver::FieldSolver fs(grid.V, grid.F, 0.3);
  const int nv = grid.num_vertices();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  auto make = [&](double height) {
    solver::Correspondences c;
    c.target = grid.V;
    c.weight = Eigen::VectorXd::Zero(nv);
    c.residual = Eigen::VectorXd::Zero(nv);
    const Eigen::Vector3d centre = grid.V.row(20 * 40 + 20).transpose();
    for (int v = 0; v < nv; ++v) {
      c.weight(v) = u(rng) < 0.2 ? 0.0 : u(rng);  // a fifth rejected, robust weights elsewhere
      c.target.row(v) += test::bump(grid.V.row(v).transpose(), centre, 25.0, Eigen::Vector3d(1.0, -0.5, height)).transpose();
    }
    return c;
  };
  const solver::Correspondences c1 = make(2.0), c2 = make(2.6);
  std::vector<solver::FieldData> d1(1), d2(1);
  d1[0].base = d2[0].base = &grid.V;
  d1[0].correspondences = &c1;
  d2[0].correspondences = &c2;
  const Eigen::VectorXd mu = Eigen::VectorXd::Constant(1, 1e-4);
  solver::FieldSolver::Workspace ws;
  ws.reuse_tolerance = 1e-10;
  ws.reuse_max_iterations = 60;
  fs.solve(d1, 4.0, mu, ws);
  const RowMatrix3d reused = fs.solve(d2, 4.0, mu, ws);
  EXPECT_EQ(ws.solves_factorised, 1);
  EXPECT_EQ(ws.solves_reused, 1);
  const RowMatrix3d fresh = fs.solve(d2, 4.0, mu);
  EXPECT_GT(fresh.cwiseAbs().maxCoeff(), 1.5);
  EXPECT_LT((reused - fresh).cwiseAbs().maxCoeff(), 1e-6);
  // The same system again starts at its solution: no back-substitution is made for it.
  const long long before = ws.back_substitutions;
  EXPECT_GE(before, 3);  // the factorisation's, and at least two of conjugate gradients
  const RowMatrix3d again = fs.solve(d2, 4.0, mu, ws);
  EXPECT_EQ(ws.back_substitutions, before);
  EXPECT_EQ(ws.solves_reused, 2);
  EXPECT_LT((again - fresh).cwiseAbs().maxCoeff(), 1e-6);
  // Another smoothing length: a new factorisation, and again the fresh solution.
  const RowMatrix3d other = fs.solve(d2, 2.0, mu, ws);
  EXPECT_EQ(ws.solves_factorised, 2);
  EXPECT_LT((other - fs.solve(d2, 2.0, mu)).cwiseAbs().maxCoeff(), 1e-9);
  // Too few iterations for the tolerance: it falls back to a factorisation, not to a rough answer.
  ws.reuse_max_iterations = 1;
  ws.reuse_tolerance = 1e-14;
  const RowMatrix3d back = fs.solve(d1, 2.0, mu, ws);
  EXPECT_EQ(ws.solves_factorised, 3);
  EXPECT_LT((back - fs.solve(d1, 2.0, mu)).cwiseAbs().maxCoeff(), 1e-9);
}

// Skin that slides along itself: a feature (a 'nose', 8 mm high) moves 5 mm sideways over a flat
// face, a motion point-to-plane data cannot see except through the feature. The stiff phase
// (point-to-point, a robust scale annealed with the smoothing, many accelerated iterations per
// level) must carry it; the old schedule (one iteration per level, point-to-plane) left most of it out. After the stiff phase, at a fixed
// smoothing length, the cost never rises from one outer iteration to the next.
TEST(FitRig, RecoversSkinSlidingAlongItselfAndItsCostNeverRises) {
  const Eigen::Vector3d centre(60, 60, 0);
  auto lift = [&](const Eigen::Vector3d& p) { return test::bump(p, centre, 15.0, Eigen::Vector3d(0, 0, 8.0)); };
  auto slide = [&](const Eigen::Vector3d& p) { return test::bump(p, centre, 40.0, Eigen::Vector3d(5.0, 0, 0)); };
  Mesh neutral = test::make_grid(61, 61, 2.0);  // 120 mm square
  test::displace(neutral, lift);
  Mesh truth = neutral;
  test::displace(truth, slide);
  // The scan: the slid surface sampled on its own, finer grid, with noise.
  Mesh scan = test::make_grid(76, 76, 1.6);
  test::displace(scan, [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3d q = p + lift(p);
    return Eigen::Vector3d(lift(p) + slide(q));
  });
  test::add_noise(scan, kNoise, 11);
  Session s;
  s.shapes = {{"AU09", "slide"}};
  std::vector<solver::CaptureData> caps(1);
  caps[0] = {"AU09", {{"AU09", 1.0}}, {}, RigidTransform::identity(), true};
  caps[0].scan.name = "AU09";
  caps[0].scan.mesh = scan;
  Scan neutral_scan;
  neutral_scan.name = "neutral";
  neutral_scan.mesh = neutral;
  auto error = [&](const Rig& rig) {  // RMS vertex error of the delta within 25 mm of the feature
    return test::delta_rms_within(neutral, rig.shapes[0].delta, centre.head<2>(), 25.0,
                                  [&](int v) { return Eigen::Vector3d((truth.V.row(v) - neutral.V.row(v)).transpose()); });
  };
  solver::RigFitOptions o;
  o.refine_neutral = false;
  const solver::RigFitResult r = solver::fit_rig(neutral, neutral_scan, s, caps, o);
  solver::RigFitOptions old = o;
  old.initial_smoothness_mm = 6.0;
  old.iterations_per_level = 1;
  old.stiff_point_to_point = 0.1;
  old.anderson_depth = 0;
  old.factor_reuse_tolerance = 0;
  old.stiff_robust_fraction = 0;
  const solver::RigFitResult r_old = solver::fit_rig(neutral, neutral_scan, s, caps, old);
  solver::RigFitOptions elastic = o;
  elastic.stiff_fluid_membrane = 0;
  const solver::RigFitResult r_elastic = solver::fit_rig(neutral, neutral_scan, s, caps, elastic);
  const double e = error(r.rig), e_old = error(r_old.rig), e_elastic = error(r_elastic.rig);
  std::printf("sliding feature: delta RMS error %.3f mm (elastic membrane %.3f mm, old schedule %.3f mm) of a %.1f mm motion\n", e,
              e_elastic, e_old, 5.0);
  // Measured 2026-12-15: 0.86 mm, against 1.71 with the elastic membrane throughout (session 4's
  // stiff phase, which took up half of the slide) and 3.28 with the old schedule: the fluid
  // membrane while stiff (RigFitOptions::stiff_fluid_membrane) no longer pulls the slide back.
  EXPECT_LT(e, 0.7 * e_elastic);
  EXPECT_LT(e_elastic, 0.6 * e_old);
  EXPECT_LT(e, 1.2);
  const solver::FieldReport& rep = r.muscles[0];
  ASSERT_GT(rep.iterations, rep.stiff_iterations + 2);
  for (int k = rep.stiff_iterations + 1; k < static_cast<int>(rep.cost_history.size()); ++k)
    EXPECT_LE(rep.cost_history[static_cast<size_t>(k)], rep.cost_history[static_cast<size_t>(k - 1)] * (1 + 1e-9)) << "iteration " << k;
  // The report's moves, one per iteration, agree with its stop reason.
  for (const auto& f : r.muscles) {
    ASSERT_EQ(f.change_history.size(), static_cast<size_t>(f.iterations)) << f.name;
    ASSERT_EQ(f.cost_history.size(), static_cast<size_t>(f.iterations)) << f.name;
    ASSERT_EQ(f.change95_history.size(), static_cast<size_t>(f.iterations)) << f.name;
    for (size_t k = 0; k < f.change_history.size(); ++k) EXPECT_LE(f.change95_history[k], f.change_history[k]) << f.name << " iteration " << k;
    if (f.stop == "converged") {
      EXPECT_LT(f.change_history.back(), o.convergence_mm) << f.name;
    } else {
      EXPECT_EQ(f.stop, "max_iterations") << f.name;
    }
  }
}

// Skin sliding along a flat sheet: no point datum shows it (the slid sheet is the sheet), so
// without more the field stays still. A facial landmark on the capture's scan (a marker named as
// a template marker, not mk_*) pins the vertex it names, and the stiff phase carries the slide to
// its surroundings; a physical marker on the same scan, wherever it lies, pulls nothing.
TEST(FitRig, AFacialLandmarkOnACaptureScanPullsSkinThatSlidesWherePointDataSeeNothing) {
  const Eigen::Vector3d centre(60, 60, 0);
  auto slide = [&](const Eigen::Vector3d& p) { return test::bump(p, centre, 30.0, Eigen::Vector3d(4.0, 0, 0)); };
  Mesh neutral = test::make_grid(61, 61, 2.0);  // 120 mm square
  Mesh scan = test::make_grid(76, 76, 1.6);
  test::add_noise(scan, kNoise, 12);
  int vc = 0;
  for (int v = 0; v < neutral.num_vertices(); ++v)
    if ((neutral.V.row(v).transpose() - centre).norm() < (neutral.V.row(vc).transpose() - centre).norm()) vc = v;
  Session s;
  s.shapes = {{"AU12_L", "slide"}};
  std::vector<solver::CaptureData> caps(1);
  caps[0] = {"AU12_L", {{"AU12_L", 1.0}}, {}, RigidTransform::identity(), true};
  caps[0].scan.name = "AU12_L";
  caps[0].scan.mesh = scan;
  const Eigen::Vector3d truth_c = centre + slide(centre);
  caps[0].scan.markers["mouth_corner_L"] = truth_c + Eigen::Vector3d(0.1, -0.1, 0.05);  // a detector's error
  caps[0].scan.markers["mk_forehead_C"] = centre + Eigen::Vector3d(0, 10, 0);            // ignored by the fit
  Scan neutral_scan;
  neutral_scan.name = "neutral";
  neutral_scan.mesh = neutral;
  solver::RigFitOptions o;
  o.refine_neutral = false;
  o.flow_weight = 0;
  o.template_markers = {{"mouth_corner_L", vc}, {"mk_forehead_C", vc + 5}};
  o.capture_landmark_weight = 10;
  solver::RigFitOptions off = o;
  off.capture_landmark_weight = 0;
  const solver::RigFitResult with = solver::fit_rig(neutral, neutral_scan, s, caps, o);
  const solver::RigFitResult without = solver::fit_rig(neutral, neutral_scan, s, caps, off);
  auto error = [&](const Rig& rig, double radius) {
    return test::delta_rms_within(neutral, rig.shapes[0].delta, centre.head<2>(), radius,
                                  [&](int v) { return slide(neutral.V.row(v).transpose()); });
  };
  const Eigen::Vector3d d_with = with.rig.shapes[0].delta.row(vc).transpose(), d_without = without.rig.shapes[0].delta.row(vc).transpose();
  std::printf("landmark vertex moved %.2f mm with the landmark (truth 4.00), %.2f without; RMS error within 10 mm %.2f / %.2f, within 25 mm %.2f / %.2f\n",
              d_with.norm(), d_without.norm(), error(with.rig, 10), error(without.rig, 10), error(with.rig, 25), error(without.rig, 25));
  EXPECT_LT(d_without.norm(), 0.5);                           // nothing else shows the slide
  EXPECT_LT((d_with - slide(centre)).norm(), 0.6);             // the landmark's own vertex, within its error and the pull's balance
  EXPECT_LT(error(with.rig, 10), 0.5 * error(without.rig, 10));  // its surroundings follow
  EXPECT_LT(std::abs(d_with.y()), 0.3);                        // the physical marker 10 mm off pulls nothing
}

namespace {
// A head that is symmetric about the plane y = 0 (phi -> -phi), on make_head's topology.
Eigen::Vector3d symmetric_point(double theta, double phi) {
  const double r = 1.0 + 0.06 * std::sin(3 * theta) * std::cos(2 * phi) + 0.04 * std::cos(3 * phi) * std::sin(2 * theta);
  return {80.0 * r * std::sin(theta) * std::cos(phi), 95.0 * r * std::sin(theta) * std::sin(phi), 110.0 * r * std::cos(theta)};
}
Mesh symmetric_head(int rings, int segments, unsigned seed, double jitter) {
  Mesh m = test::make_head(rings, segments, seed, jitter);
  for (Eigen::Index v = 0; v < m.V.rows(); ++v) {
    const double x = m.V(v, 0) / 80.0, y = m.V(v, 1) / 95.0, z = m.V(v, 2) / 110.0;
    m.V.row(v) = symmetric_point(std::atan2(std::hypot(x, y), z), std::atan2(y, x)).transpose();
  }
  compute_normals(m);
  return m;
}
}  // namespace

TEST(FitRig, ACombinationAlignedFarFromItsMarkersIsReposedWhateverItsStaticShare) {
  // The combination's alignment put it 2 mm off (a pitch and a shift, as on scans trimmed to the
  // face of an action that moves most of it) while vouching for it with a large static share,
  // which keeps a combination's pose as it is. The alignment's distance from the markers' own pose
  // is what says it is in doubt: over the flag's 1.5 mm the capture is re-posed against its
  // members' fitted sum, under it (or with the option off) its pose is kept.
  const World w = make_world();
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU02_L", "b"}};
  s.correctives = {{"AU01_L", "AU02_L"}};
  std::vector<solver::CaptureData> caps = full_weight_captures(
      w, {{{"AU01_L"}, delta_a, 2}, {{"AU02_L"}, delta_b, 3},
          {{"AU01_L", "AU02_L"}, [](const Eigen::Vector3d& p) -> Eigen::Vector3d { return delta_a(p) + delta_b(p) + corrective_ab(p); }, 4}});
  RigidTransform off;
  off.rotation = Eigen::AngleAxisd(0.8 * M_PI / 180.0, Eigen::Vector3d::UnitX()).toRotationMatrix();
  off.translation = Eigen::Vector3d(0.0, 1.8, -0.9);
  const double off_mm = transform_difference(off, RigidTransform::identity(), w.true_neutral.V).mean;
  ASSERT_GT(off_mm, 1.5);
  caps[2].pose = off;
  caps[2].static_fraction = 0.6;
  for (const auto& [shift, on] : {std::pair{2.0, true}, {0.5, true}, {2.0, false}}) {
    std::vector<solver::CaptureData> c = caps;
    c[2].marker_shift_mm = shift;
    solver::RigFitOptions o;
    o.repose_far_from_markers = on;
    std::string said;
    solver::fit_rig(w.true_neutral, w.neutral, s, c, o, [&](const std::string& m) {
      if (m.find("[pose] combination") != std::string::npos) said = m;
    });
    const double error = transform_difference(c[2].pose, RigidTransform::identity(), w.true_neutral.V).mean;
    std::printf("marker shift %.1f mm, option %s: pose error %.3f mm (aligned %.3f)\n", shift, on ? "on" : "off", error, off_mm);
    if (shift > 1.5 && on) {
      // What is left is the model's own misfit to the capture (measured 0.244 of 1.593 mm).
      EXPECT_LT(error, 0.25 * off_mm);
      EXPECT_NE(said.find("also AU01_L+AU02_L: aligned more than 1.50 mm from its markers' pose"), std::string::npos) << said;
    } else {
      EXPECT_NEAR(error, off_mm, 1e-9);
      EXPECT_NE(said.find("[pose] combination"), std::string::npos);
      EXPECT_EQ(said.find("also"), std::string::npos) << said;
    }
  }
  EXPECT_TRUE(solver::RigFitOptions{}.repose_far_from_markers);
}

TEST(FitRig, SymmetryPriorFillsOneSidesHoleFromTheOtherSide) {
  // A symmetric actor with a sided pair of mirrored actions. The left action's only scan has a
  // hole over its peak; the right one is fully seen. With the symmetry prior the left shape over
  // its hole follows the right one's mirror image; where the left scan sees the skin the data
  // still decide, and the fully seen right side stays where it was.
  const Eigen::Vector3d left = symmetric_point(1.2, 1.0), right = symmetric_point(1.2, -1.0);
  auto act_l = [&](const Eigen::Vector3d& p) { return test::bump(p, left, 24.0, 3.0 * left.normalized()); };
  auto act_r = [&](const Eigen::Vector3d& p) { return test::bump(p, right, 24.0, 3.0 * right.normalized()); };
  auto scan = [&](const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& f, unsigned seed, bool hole) {
    Mesh m = symmetric_head(64, 128, seed, 0.3);
    test::displace(m, f);
    if (hole) test::cut_hole(m, left + act_l(left), 13.0);
    test::add_noise(m, kNoise, seed + 100);
    return m;
  };
  const Mesh neutral = symmetric_head(30, 60, 0, 0.0);
  Scan neutral_scan;
  neutral_scan.name = "neutral";
  neutral_scan.mesh = scan([](const Eigen::Vector3d&) { return Eigen::Vector3d::Zero(); }, 1, false);
  int i = 0;
  for (auto [th, ph] : {std::pair{0.8, 0.6}, {1.3, 1.2}, {1.0, 2.0}, {1.5, 0.3}}) {
    neutral_scan.markers["p" + std::to_string(i) + "_L"] = symmetric_point(th, ph);
    neutral_scan.markers["p" + std::to_string(i++) + "_R"] = symmetric_point(th, -ph);
  }
  Session s;
  s.shapes = {{"AU12_L", "left"}, {"AU12_R", "right"}};
  std::vector<solver::CaptureData> caps(2);
  caps[0] = {"AU12_L", {{"AU12_L", 1.0}}, {}, RigidTransform::identity(), true};
  caps[0].scan.mesh = scan(act_l, 2, true);
  caps[1] = {"AU12_R", {{"AU12_R", 1.0}}, {}, RigidTransform::identity(), true};
  caps[1].scan.mesh = scan(act_r, 3, false);
  for (auto& c : caps) {
    c.scan.name = c.name;
    c.scan.markers = neutral_scan.markers;
  }
  // Vertex error of a fitted delta against the truth, over the hole and over the seen skin.
  auto errors = [&](const RowMatrix3d& D, const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& truth, bool in_hole,
                    const Eigen::Vector3d& centre) {
    double s2 = 0;
    int n = 0;
    for (int v = 0; v < neutral.num_vertices(); ++v) {
      const Eigen::Vector3d p = neutral.V.row(v).transpose();
      const double d = (p - centre).norm();
      if (in_hole ? d > 11.0 : (d < 15.0 || d > 30.0)) continue;
      s2 += (D.row(v).transpose() - truth(p)).squaredNorm();
      ++n;
    }
    return std::sqrt(s2 / std::max(n, 1));
  };
  double hole[2], seen[2], other[2];
  std::string said;
  for (int on = 0; on < 2; ++on) {
    solver::RigFitOptions o;
    o.refine_combination_poses = false;
    o.symmetry_weight = on ? 1.0 : 0.0;
    std::vector<solver::CaptureData> c = caps;
    const solver::RigFitResult r = solver::fit_rig(neutral, neutral_scan, s, c, o, [&](const std::string& m) {
      if (m.find("[symmetry]") != std::string::npos) said = m;
    });
    hole[on] = errors(r.rig.shapes[0].delta, act_l, true, left);
    seen[on] = errors(r.rig.shapes[0].delta, act_l, false, left);
    other[on] = errors(r.rig.shapes[1].delta, act_r, true, right);  // the right's fit where the left has its hole
  }
  std::printf("delta vertex RMS: left over its hole %.3f -> %.3f mm, left seen %.3f -> %.3f, right at the mirror of the hole %.3f -> %.3f\n",
              hole[0], hole[1], seen[0], seen[1], other[0], other[1]);
  EXPECT_NE(said.find("1 left/right pairs"), std::string::npos) << said;
  // Over the hole the left shape is as good as the right one's fit it mirrors (whose own vertex
  // error, motion along the skin that no scan shows, is the floor), far better than the fill
  // (measured 0.516 against 0.736 mm with field_membrane 0.2, whose fill continues the rim's
  // slope further; 0.525 against 0.904 with 0.3; against 1.746 before the hole's rim rings pulled).
  EXPECT_LT(hole[1], 0.75 * hole[0]);
  EXPECT_LT(hole[1], other[1] + 2.0 * kNoise);
  EXPECT_LT(seen[1], seen[0] + kNoise);
  EXPECT_LT(other[1], other[0] + kNoise);
}

TEST(FitRig, ABrowActionsFillStaysStillTowardsTheEyeWhereItsCaptureSeesNothing) {
  // A template with an eye opening; a brow action whose skin stays still at the opening and rises
  // across a band 9-19 mm from the eye's centre to a broad bump above it; its capture misses
  // the opening and the band. The fill of that hole has no data on the opening's side, so
  // without an anchor it carries the brow's motion down to the eye; RigFitOptions::lid_anchor_*
  // holds it there. An action outside the brows (an eye action, whose lid does move) is left
  // alone.
  const Eigen::Vector3d eye = test::head_surface_point(1.3, 0.0), brow = test::head_surface_point(1.02, 0.0);
  auto still_near_eye = [&](const Eigen::Vector3d& p) {
    const double t = std::clamp(((p - eye).norm() - 9.0) / 10.0, 0.0, 1.0);
    return t * t * (3 - 2 * t);
  };
  auto brow_raise = [&](const Eigen::Vector3d& p) -> Eigen::Vector3d { return still_near_eye(p) * test::bump(p, brow, 40.0, 3.0 * brow.normalized()); };
  // The template: a head with the eye's faces removed and its vertices renumbered.
  Mesh head = test::make_head(60, 120, 0, 0.0);
  test::cut_hole(head, eye, 8.0);
  std::vector<int> index(static_cast<size_t>(head.num_vertices()), -1);
  int used = 0;
  for (Eigen::Index f = 0; f < head.F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      if (index[static_cast<size_t>(head.F(f, k))] < 0) index[static_cast<size_t>(head.F(f, k))] = used++;
  Mesh neutral;
  neutral.V.resize(used, 3);
  for (int v = 0; v < head.num_vertices(); ++v)
    if (index[static_cast<size_t>(v)] >= 0) neutral.V.row(index[static_cast<size_t>(v)]) = head.V.row(v);
  neutral.F = head.F;
  for (Eigen::Index f = 0; f < neutral.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) neutral.F(f, k) = index[static_cast<size_t>(head.F(f, k))];
  compute_normals(neutral);
  auto nearest = [&](const Eigen::Vector3d& p) {
    int best = 0;
    for (int v = 1; v < neutral.num_vertices(); ++v)
      if ((neutral.V.row(v).transpose() - p).norm() < (neutral.V.row(best).transpose() - p).norm()) best = v;
    return best;
  };
  auto scan = [&](const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& f, unsigned seed, double hole_mm) {
    Mesh m = test::make_head(90, 180, seed, 0.3);
    test::displace(m, f);
    test::cut_hole(m, eye, hole_mm);
    test::add_noise(m, kNoise, seed + 100);
    return m;
  };
  Scan neutral_scan;
  neutral_scan.name = "neutral";
  neutral_scan.mesh = scan([](const Eigen::Vector3d&) { return Eigen::Vector3d::Zero(); }, 1, 8.0);
  int i = 0;
  for (auto [th, ph] : {std::pair{0.5, 0.6}, {0.9, 1.9}, {1.2, 3.5}, {1.5, 5.0}, {0.7, 4.2}})
    neutral_scan.markers["m" + std::to_string(i++)] = test::head_surface_point(th, ph);
  solver::RigFitOptions o;
  o.refine_neutral = false;
  o.template_markers = {{"eye_outer_R", nearest(eye + Eigen::Vector3d(0, 9, 0))}, {"eye_inner_R", nearest(eye - Eigen::Vector3d(0, 9, 0))}};
  // Vertex error of a fitted delta against the truth in the band the capture misses, and on the
  // brow it sees.
  auto error = [&](const RowMatrix3d& D, double from, double to) {
    double s2 = 0;
    int n = 0;
    for (int v = 0; v < neutral.num_vertices(); ++v) {
      const Eigen::Vector3d p = neutral.V.row(v).transpose();
      const double d = (p - eye).norm();
      if (d < from || d > to) continue;
      s2 += (D.row(v).transpose() - brow_raise(p)).squaredNorm();
      ++n;
    }
    return std::sqrt(s2 / std::max(n, 1));
  };
  double band[2][2], seen[2][2];
  for (int action = 0; action < 2; ++action) {
    Session s;
    const std::string name = action == 0 ? "AU02_R" : "AU43_R";
    s.shapes = {{name, "raised"}};
    for (int on = 0; on < 2; ++on) {
      std::vector<solver::CaptureData> caps(1);
      caps[0] = {name, {{name, 1.0}}, {}, RigidTransform::identity(), true};
      caps[0].scan.mesh = scan(brow_raise, 2, 19.0);
      caps[0].scan.name = name;
      caps[0].scan.markers = neutral_scan.markers;
      solver::RigFitOptions oo = o;
      oo.lid_anchor_reach_mm = on ? 10.0 : 0.0;
      const solver::RigFitResult r = solver::fit_rig(neutral, neutral_scan, s, caps, oo);
      band[action][on] = error(r.rig.shapes[0].delta, 8.0, 14.0);
      seen[action][on] = error(r.rig.shapes[0].delta, 22.0, 40.0);
    }
  }
  std::printf("brow action, delta vertex RMS within 14 mm of the eye (its capture's hole): %.3f mm without the anchor, %.3f with; "
              "on the seen brow %.3f / %.3f; an eye action %.3f / %.3f\n",
              band[0][0], band[0][1], seen[0][0], seen[0][1], band[1][0], band[1][1]);
  EXPECT_GT(band[0][0], 0.3);                 // the fixture: the fill carries the brow's motion down
  EXPECT_LT(band[0][1], 0.6 * band[0][0]);    // the anchor holds the lid
  EXPECT_LT(seen[0][1], seen[0][0] + kNoise);  // and leaves the seen brow to its data
  EXPECT_EQ(band[1][0], band[1][1]);          // an eye action is not anchored
  EXPECT_EQ(seen[1][0], seen[1][1]);
}

TEST(FitRig, SkinBeyondTheScansAtTheOuterBorderStaysStillWhereAStraySheetWouldPullIt) {
  // The scans stop short of the template's outer border (everything below z = -20 mm is trimmed,
  // the template reaches z = -40), and the capture's scan also holds a stray sheet 8 mm outside the
  // trimmed skin (a collar, a shoulder): within the stiff levels' 20 mm search of the template's
  // border, and nowhere near the action, which moves the crown side of the head.
  const World w = make_world();
  auto trim = [](Mesh m) {
    test::remove_faces_where(m, [](const Eigen::Vector3d& p) { return p.z() < -20.0; });
    return m;
  };
  Scan neutral = w.neutral;
  neutral.mesh = trim(neutral.mesh);
  Mesh capture = trim(scan_of(delta_a, 2, false));
  Mesh sheet = scan_of([](const Eigen::Vector3d&) { return Eigen::Vector3d::Zero(); }, 5, false);
  test::remove_faces_where(sheet, [](const Eigen::Vector3d& p) { return !(p.z() < -22.0 && p.x() > 20.0); });
  test::displace(sheet, [](const Eigen::Vector3d& p) { return Eigen::Vector3d(8.0 * Eigen::Vector3d(p.x(), p.y(), 0).normalized()); });
  {
    const Eigen::Index nv = capture.V.rows(), nf = capture.F.rows();
    capture.V.conservativeResize(nv + sheet.V.rows(), 3);
    capture.V.bottomRows(sheet.V.rows()) = sheet.V;
    capture.F.conservativeResize(nf + sheet.F.rows(), 3);
    capture.F.bottomRows(sheet.F.rows()) = sheet.F.array() + static_cast<int>(nv);
    compute_normals(capture);
  }
  Session s;
  s.shapes = {{"AU01_L", "a"}};
  std::vector<solver::CaptureData> caps(1);
  caps[0] = {"AU01_L", {{"AU01_L", 1.0}}, {}, RigidTransform::identity(), true};
  caps[0].scan.mesh = capture;
  caps[0].scan.name = "AU01_L";
  caps[0].scan.markers = w.neutral.markers;
  auto worst_below = [&](const solver::RigFitResult& r, double z) {
    double worst = 0;
    for (int v = 0; v < w.true_neutral.num_vertices(); ++v)
      if (w.true_neutral.V(v, 2) < z && w.true_neutral.V(v, 0) > 20.0) worst = std::max(worst, r.rig.shapes[0].delta.row(v).norm());
    return worst;
  };
  solver::RigFitOptions o;
  const solver::RigFitResult on = solver::fit_rig(w.true_neutral, neutral, s, caps, o);
  o.ignore_unobserved = false;
  const solver::RigFitResult off = solver::fit_rig(w.true_neutral, neutral, s, caps, o);
  // The action itself (2.5 mm at its centre) is recovered either way; below the scans it is zero.
  Mesh truth = w.true_neutral;
  test::displace(truth, [&](const Eigen::Vector3d& p) { return delta_a(p - identity_field(p)); });
  EXPECT_LT(surface_rms(evaluate(on.rig, caps[0].activations), truth), 0.5) << "the capture with the option";
  const double below_on = worst_below(on, -25.0), below_off = worst_below(off, -25.0);
  EXPECT_LT(below_on, 0.2);
  EXPECT_GT(below_off, 1.0);  // what the stray sheet does without it (measured: 0.000 mm with, 7.98 without)
}

TEST(Correspondences, ChordLiftPutsTheClosestPointOfACoarseSphereOnTheSphere) {
  // A model sphere (fine) and a scan sphere (coarse, flat triangles inside the sphere): with the
  // model's own curvature the lifted closest points lie on the true sphere.
  const double R = 40.0;
  const Mesh model = test::make_sphere(R, 4), scan = test::make_sphere(R, 2);
  const Eigen::VectorXd k = solver::mean_curvature(model.V, vertex_normals(model.V, model.F), model.F, std::vector<bool>(model.V.rows(), false));
  double kmean = k.mean();
  std::printf("sphere of radius %.0f mm: mean curvature %.4f (1/R %.4f)\n", R, kmean, 1.0 / R);
  EXPECT_NEAR(kmean, 1.0 / R, 0.05 / R);
  const RowMatrix3d grown = 1.1 * model.V;  // a field that moved the skin out by 10 %
  EXPECT_NEAR(solver::mean_curvature(grown, vertex_normals(grown, model.F), model.F, std::vector<bool>(model.V.rows(), false)).mean(), 1.0 / (1.1 * R), 0.05 / R);
  const MeshSurface surface(scan.V, scan.F);
  solver::CorrespondenceOptions co;
  co.max_distance_mm = 10.0;
  co.robust_scale_factor = 1e6;
  co.point_to_point = 1.0;  // the target is the (lifted) closest point itself
  const RowMatrix3d N = vertex_normals(model.V, model.F);
  auto off_sphere = [&](const solver::Correspondences& c) {
    double s2 = 0;
    int n = 0;
    for (int i = 0; i < model.num_vertices(); ++i)
      if (c.weight(i) > 0) {
        const double d = c.target.row(i).norm() - R;
        s2 += d * d;
        ++n;
      }
    return std::sqrt(s2 / n);
  };
  const double flat = off_sphere(solver::find_correspondences(model.V, N, surface, {}, co, 1));
  co.chord_lift = 1.0;
  const double lifted = off_sphere(solver::find_correspondences(model.V, N, surface, {}, co, 1, nullptr, nullptr, &k));
  std::printf("closest points off the sphere: %.4f mm on the flat triangles, %.4f lifted\n", flat, lifted);
  EXPECT_LT(lifted, 0.2 * flat);
  // A scan too coarse for the curvature (an icosahedron: each edge spans 63 degrees of the sphere,
  // past chord_lift_max_bend) is not lifted: the chord's sagitta no longer describes the skin.
  const Mesh ico = test::make_sphere(R, 0);
  const MeshSurface coarse(ico.V, ico.F);
  const solver::Correspondences lifted_coarse = solver::find_correspondences(model.V, N, coarse, {}, co, 1, nullptr, nullptr, &k);
  co.chord_lift = 0.0;
  const solver::Correspondences flat_coarse = solver::find_correspondences(model.V, N, coarse, {}, co, 1);
  EXPECT_LT((lifted_coarse.target - flat_coarse.target).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(Correspondences, ModelChordLiftPairsScanPointsWithTheSkinThroughACoarseModelsCorners) {
  // The other direction: a coarse model sphere (its vertices on the sphere, its flat triangles
  // inside it) against scan points sampled on the sphere itself. Without the lift every pair's
  // residual is the model triangle's sagitta below the point; with the model's curvature it is
  // taken to the skin through the triangle's corners, which is the sphere.
  const double R = 40.0;
  const Mesh model = test::make_sphere(R, 2), scan = test::make_sphere(R, 5);
  const std::vector<bool> no_border(static_cast<size_t>(model.num_vertices()), false);
  const Eigen::VectorXd k = solver::mean_curvature(model.V, vertex_normals(model.V, model.F), model.F, no_border);
  const MeshSurface surface(model.V, model.F);
  const RowMatrix3d SN = vertex_normals(scan.V, scan.F);
  const Eigen::VectorXd areas = Eigen::VectorXd::Ones(scan.num_vertices());
  solver::CorrespondenceOptions co;
  co.max_distance_mm = 10.0;
  co.robust_scale_factor = 1e6;
  co.point_to_point = 0.0;
  // How far each pair's target lies off the sphere (RMS, and the mean into *mean).
  auto residuals = [&](const solver::ScanToModel& m, double* mean) {
    double s = 0, s2 = 0;
    for (const solver::BaryConstraint& c : m.constraints) {
      // The signed gap between the flat point and the sphere the target asks for: a target on
      // the plane through the scan point leaves it at the sagitta, a lifted one below it.
      const double asked = c.target.norm() - R;
      s += asked;
      s2 += asked * asked;
    }
    const double n = static_cast<double>(m.constraints.size());
    *mean = s / n;
    return std::sqrt(s2 / n);
  };
  double mean_flat = 0, mean_lifted = 0;
  const solver::ScanToModel flat = solver::find_scan_to_model(surface, scan.V, SN, areas, {}, co, 1, nullptr, nullptr, &k);
  const double rms_flat = residuals(flat, &mean_flat);
  co.model_chord_lift = 1.0;
  const solver::ScanToModel lifted = solver::find_scan_to_model(surface, scan.V, SN, areas, {}, co, 1, nullptr, nullptr, &k);
  const double rms_lifted = residuals(lifted, &mean_lifted);
  ASSERT_EQ(flat.num_valid, scan.num_vertices());
  ASSERT_EQ(lifted.num_valid, scan.num_vertices());
  // The flat targets sit on the scan points (on the sphere): a field pulled to them pushes the
  // model's triangles out onto the sphere, its vertices past it. The lifted ones sit a sagitta
  // inside, where the model's flat triangles already are.
  double sag = 0;
  for (const solver::BaryConstraint& c : flat.constraints) {
    Eigen::Vector3d hit = Eigen::Vector3d::Zero();
    for (int j = 0; j < 3; ++j) hit += c.b[j] * model.V.row(c.v[j]).transpose();
    sag += R - hit.norm();
  }
  sag /= static_cast<double>(flat.constraints.size());
  std::printf("coarse sphere: mean sagitta %.4f mm; targets off the sphere %.4f (mean %+.4f) flat, %.4f (mean %+.4f) lifted\n", sag, rms_flat,
              mean_flat, rms_lifted, mean_lifted);
  ASSERT_GT(sag, 0.1);                          // the fixture: the model's chords lie well inside
  EXPECT_LT(std::abs(mean_flat), 0.05 * sag);   // flat: the targets are the points, on the sphere
  EXPECT_NEAR(mean_lifted, -sag, 0.15 * sag);   // lifted: a sagitta inside, where the chords are
  // A model too coarse for its curvature (an icosahedron) is not lifted.
  const Mesh ico = test::make_sphere(R, 0);
  const std::vector<bool> ico_border(static_cast<size_t>(ico.num_vertices()), false);
  const Eigen::VectorXd kico = solver::mean_curvature(ico.V, vertex_normals(ico.V, ico.F), ico.F, ico_border);
  const MeshSurface coarse(ico.V, ico.F);
  const solver::ScanToModel ico_lifted = solver::find_scan_to_model(coarse, scan.V, SN, areas, {}, co, 1, nullptr, nullptr, &kico);
  co.model_chord_lift = 0.0;
  const solver::ScanToModel ico_flat = solver::find_scan_to_model(coarse, scan.V, SN, areas, {}, co, 1, nullptr, nullptr, &kico);
  ASSERT_EQ(ico_lifted.constraints.size(), ico_flat.constraints.size());
  double most = 0;
  for (size_t i = 0; i < ico_flat.constraints.size(); ++i)
    most = std::max(most, (ico_lifted.constraints[i].target - ico_flat.constraints[i].target).norm());
  EXPECT_LT(most, 1e-12);
  // A curvature of another mesh (the fine sphere's for the icosahedron) is refused in both
  // directions rather than silently dropping the lift; an empty one means no lift.
  co.model_chord_lift = 1.0;
  EXPECT_THROW(solver::find_scan_to_model(coarse, scan.V, SN, areas, {}, co, 1, nullptr, nullptr, &k), SolverError);
  EXPECT_THROW(solver::find_correspondences(ico.V, vertex_normals(ico.V, ico.F), MeshSurface(scan.V, scan.F), {}, co, 1, nullptr, nullptr, &k),
               SolverError);
  const Eigen::VectorXd none;
  EXPECT_EQ(solver::find_scan_to_model(coarse, scan.V, SN, areas, {}, co, 1, nullptr, nullptr, &none).num_valid, ico_flat.num_valid);
}

TEST(Correspondences, CurvatureIntoTheBorderContinuesTheSkinsCurvatureWhereMeanCurvatureReadsZero) {
  // An open hemisphere: mean_curvature reads 0 on its rim and the ring inside it (a border
  // vertex's normal sees one side only); curvature_into_border gives them their neighbours' 1 / R
  // and leaves every other vertex as it was.
  const double R = 40.0;
  Mesh m = test::make_sphere(R, 3);
  test::remove_faces_where(m, [](const Eigen::Vector3d& p) { return p.z() < 0.0; });
  const std::vector<bool> border = boundary_vertices(m.num_vertices(), m.F);
  const Eigen::VectorXd k = solver::mean_curvature(m.V, vertex_normals(m.V, m.F), m.F, border);
  const Eigen::VectorXd kb = solver::curvature_into_border(k, m.F, border);
  std::vector<bool> used(static_cast<size_t>(m.num_vertices()), false);
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int c = 0; c < 3; ++c) used[static_cast<size_t>(m.F(f, c))] = true;
  int rim = 0, zero_before = 0;
  double worst_rim = 0, worst_inside = 0;
  for (int v = 0; v < m.num_vertices(); ++v) {
    if (!used[static_cast<size_t>(v)]) continue;
    if (border[static_cast<size_t>(v)]) {
      ++rim;
      if (k(v) == 0.0) ++zero_before;
      worst_rim = std::max(worst_rim, std::abs(kb(v) * R - 1.0));
    } else if (k(v) != 0.0) {
      worst_inside = std::max(worst_inside, std::abs(kb(v) - k(v)));
    }
  }
  std::printf("hemisphere rim: %d vertices, %d read 0; filled within %.3f of 1 / R\n", rim, zero_before, worst_rim);
  ASSERT_GT(rim, 20);
  EXPECT_EQ(zero_before, rim);
  EXPECT_LT(worst_rim, 0.1);
  EXPECT_EQ(worst_inside, 0.0);

  // The fill planned once (what the neutral fit refills every iteration with) gives the same
  // values for any curvature on the mesh; one ring reaches only the ring inside the rim, whose
  // neighbours are the known skin, and leaves the rim at 0; a curvature of another mesh is refused.
  const solver::BorderCurvatureFill plan(m.F, border, m.num_vertices());
  const Eigen::VectorXd k2 = 3.0 * k + Eigen::VectorXd::LinSpaced(k.size(), 0.0, 1e-3);
  const Eigen::VectorXd kb2 = solver::curvature_into_border(k2, m.F, border);
  EXPECT_EQ((plan.apply(k) - kb).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ((plan.apply(k2) - kb2).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_GT((kb2 - kb).cwiseAbs().maxCoeff(), 1e-3);  // the plan holds no values of its own
  const Eigen::VectorXd one_ring = solver::BorderCurvatureFill(m.F, border, m.num_vertices(), 1).apply(k);
  int rim_filled = 0, inner_ring_left = 0;
  const std::vector<bool> near_rim = dilate(border, m.F, 1);
  for (int v = 0; v < m.num_vertices(); ++v) {
    if (!used[static_cast<size_t>(v)]) continue;
    if (border[static_cast<size_t>(v)] && one_ring(v) != 0.0) ++rim_filled;
    if (!border[static_cast<size_t>(v)] && near_rim[static_cast<size_t>(v)] && one_ring(v) == 0.0) ++inner_ring_left;
  }
  EXPECT_EQ(rim_filled, 0);
  EXPECT_EQ(inner_ring_left, 0);
  EXPECT_THROW(plan.apply(Eigen::VectorXd::Zero(k.size() - 1)), SolverError);
}

TEST(Correspondences, AScanWoundTheOtherWayRoundPairsAsWellAndAMinorityFacingAwayIsRejected) {
  // A model sphere against a slightly larger scan sphere wound either way: the majority's
  // orientation decides which pairs face each other, so both windings pair every model vertex
  // and every scan point.
  const Mesh model = test::make_sphere(40.0, 3);
  Mesh scan = test::make_sphere(40.5, 3);
  Mesh reversed = scan;
  reversed.F.col(1).swap(reversed.F.col(2));
  solver::CorrespondenceOptions co;
  co.max_distance_mm = 5.0;
  const RowMatrix3d N = vertex_normals(model.V, model.F);
  const Eigen::VectorXd areas = Eigen::VectorXd::Ones(scan.num_vertices());
  for (const Mesh* s : {&scan, &reversed}) {
    const MeshSurface surface(s->V, s->F);
    const solver::Correspondences c = solver::find_correspondences(model.V, N, surface, {}, co, 1);
    EXPECT_EQ(c.num_valid, model.num_vertices());
    EXPECT_NEAR(c.weighted_rms, 0.5, 0.05);
    const RowMatrix3d SN = vertex_normals(s->V, s->F);
    const solver::ScanToModel m = solver::find_scan_to_model(model.V, model.F, s->V, SN, areas, {}, co, 1);
    EXPECT_EQ(m.num_valid, s->num_vertices());
  }
  // A minority facing the other way is rejected, the majority kept: the scan's normals turned
  // over on a cap of a fifth of its vertices (the far wall of a nostril, seen from inside).
  RowMatrix3d SN = vertex_normals(scan.V, scan.F);
  int turned = 0;
  for (int i = 0; i < scan.num_vertices(); ++i)
    if (scan.V(i, 2) > 0.6 * 40.5) {
      SN.row(i) *= -1.0;
      ++turned;
    }
  ASSERT_GT(turned, scan.num_vertices() / 8);
  ASSERT_LT(turned, scan.num_vertices() / 3);
  const solver::ScanToModel m = solver::find_scan_to_model(model.V, model.F, scan.V, SN, areas, {}, co, 1);
  EXPECT_EQ(m.num_valid, scan.num_vertices() - turned);
  SN *= -1.0;  // now the cap is the one that agrees with the model, the rest faces away
  const solver::ScanToModel flipped = solver::find_scan_to_model(model.V, model.F, scan.V, SN, areas, {}, co, 1);
  EXPECT_EQ(flipped.num_valid, scan.num_vertices() - turned);  // the majority's orientation wins
}

TEST(Correspondences, MeanCurvatureHoldsOnThePoleFansOfALatitudeLongitudeSphere) {
  // Rings of thin triangles meet in fans of 48 at the poles; jittered, the cotangent weights there
  // swing by orders of magnitude. The edges' normal curvatures stay within the skew of the
  // vertex normals.
  const double R = 30.0;
  const int rings = 24, segments = 48;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  Mesh m;
  m.V.resize(2 + (rings - 1) * segments, 3);
  m.V.row(0) = Eigen::RowVector3d(0, 0, R);
  m.V.row(m.V.rows() - 1) = Eigen::RowVector3d(0, 0, -R);
  for (int i = 1; i < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const double th = M_PI * (i + u(rng)) / rings, ph = 2 * M_PI * (j + u(rng)) / segments;
      m.V.row(1 + (i - 1) * segments + j) = R * Eigen::RowVector3d(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
    }
  std::vector<Eigen::Vector3i> faces;
  auto at = [&](int i, int j) { return 1 + (i - 1) * segments + (j % segments); };
  const int south = static_cast<int>(m.V.rows()) - 1;
  for (int j = 0; j < segments; ++j) {
    faces.emplace_back(0, at(1, j), at(1, j + 1));
    faces.emplace_back(south, at(rings - 1, j + 1), at(rings - 1, j));
    for (int i = 1; i + 1 < rings; ++i) {
      faces.emplace_back(at(i, j), at(i + 1, j), at(i + 1, j + 1));
      faces.emplace_back(at(i, j), at(i + 1, j + 1), at(i, j + 1));
    }
  }
  m.F.resize(static_cast<Eigen::Index>(faces.size()), 3);
  for (size_t f = 0; f < faces.size(); ++f) m.F.row(static_cast<Eigen::Index>(f)) = faces[f].transpose();
  const Eigen::VectorXd k = solver::mean_curvature(m.V, vertex_normals(m.V, m.F), m.F, std::vector<bool>(static_cast<size_t>(m.V.rows()), false));
  const double worst = (k.array() - 1.0 / R).abs().maxCoeff();
  std::printf("mean curvature on the jittered latitude-longitude sphere: worst %.4f off 1/R = %.4f (poles %.4f, %.4f)\n", worst, 1.0 / R,
              k(0), k(south));
  // The cotangent Laplacian's mean curvature on the same mesh, for comparison.
  const RowMatrix3d LV = cotangent_laplacian(m.V, m.F) * m.V;
  const RowMatrix3d NV = vertex_normals(m.V, m.F);
  const Eigen::VectorXd A = vertex_areas(m.V, m.F);
  double worst_cotan = 0;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) worst_cotan = std::max(worst_cotan, std::abs(std::abs(LV.row(i).dot(NV.row(i))) / (2.0 * A(i)) - 1.0 / R));
  std::vector<double> sorted(k.data(), k.data() + k.size());
  std::sort(sorted.begin(), sorted.end());
  const double median = sorted[sorted.size() / 2];
  std::printf("the cotangent Laplacian's worst: %.4f off; the edges' median %.4f\n", worst_cotan, median);
  EXPECT_LT(worst, 1.5 / R);  // measured 1.24 / R (next to a pole: short edges whose vertex normals lean)
  EXPECT_NEAR(median, 1.0 / R, 0.05 / R);  // measured 0.0329
  EXPECT_GT(worst_cotan, 5.0 / R);  // the fixture is the one that breaks the cotangents (measured 13 / R)
}

TEST(FitRig, SkinAMuscleMovesApartFromItsActionIsHeldStillWhenItIsFittedAgain) {
  // AU01_L's capture shows its action (2.5 mm at A) and, on the far side of the head, a second
  // motion of 2 mm along the skin's normal (the actor moved something else, or the scan there is
  // off): the scan's point data pull the first fit along. The stray check finds that patch apart
  // from the action, and the muscle is fitted again with it held still.
  const World w = make_world();
  const Eigen::Vector3d far_side = test::head_surface_point(1.2, 1.2 + M_PI);
  auto second = [&](const Eigen::Vector3d& p) { return test::bump(p, far_side, 25.0, 2.0 * far_side.normalized()); };
  Session s;
  s.shapes = {{"AU01_L", "a"}};
  auto capture = [&](const Expression& e) {
    return full_weight_captures(w, {{{"AU01_L"}, e, 2}});
  };
  std::vector<solver::CaptureData> caps = capture([&](const Eigen::Vector3d& p) { return Eigen::Vector3d(delta_a(p) + second(p)); });
  std::vector<solver::CaptureData> clean_caps = capture(delta_a);
  solver::RigFitOptions o;
  solver::RigFitOptions off = o;
  off.refit_stray_motion = false;
  const solver::RigFitResult with = solver::fit_rig(w.true_neutral, w.neutral, s, caps, o);
  const solver::RigFitResult without = solver::fit_rig(w.true_neutral, w.neutral, s, caps, off);
  const solver::RigFitResult clean = solver::fit_rig(w.true_neutral, w.neutral, s, clean_caps, o);
  auto motion_near = [&](const solver::RigFitResult& r, const Eigen::Vector3d& c, double radius) {
    double m = 0;
    for (int v = 0; v < w.true_neutral.num_vertices(); ++v)
      if ((w.true_neutral.V.row(v).transpose() - c).norm() < radius) m = std::max(m, r.rig.shapes[0].delta.row(v).norm());
    return m;
  };
  const double far_off = motion_near(without, far_side, 30.0), far_on = motion_near(with, far_side, 30.0);
  double action = 0, elsewhere = 0;  // the largest difference from the clean fit within the action's reach, and beyond it
  for (int v = 0; v < w.true_neutral.num_vertices(); ++v) {
    const double e = (with.rig.shapes[0].delta - clean.rig.shapes[0].delta).row(v).norm();
    if ((w.true_neutral.V.row(v).transpose() - kCentreA).norm() < 35.0) action = std::max(action, e);
    else elsewhere = std::max(elsewhere, e);
  }
  std::printf("the second motion: %.2f mm in the first fit, %.2f with the patch held still (%d vertices); from the fit without the second "
              "motion the action is %.3f mm at most, the rest %.3f\n",
              far_off, far_on, with.stray_motion_refits.empty() ? 0 : with.stray_motion_refits[0].held_vertices, action, elsewhere);
  EXPECT_GT(far_off, 1.0);  // the first fit follows the scan there
  ASSERT_EQ(with.stray_motion_refits.size(), 1u);
  EXPECT_EQ(with.stray_motion_refits[0].shape, "AU01_L");
  EXPECT_NEAR(with.stray_motion_refits[0].motion_mm, far_off, 1e-9);
  EXPECT_EQ(with.stray_motion_refits[0].dropped_flow_targets, 0);  // the flow has too few captures here
  // Without the second motion a refit holds at most a few vertices of the outer border that the
  // first fit moved where the truth is still (no scan data there: the template's border and the
  // scans' coincide), and it never takes the fit further from the truth.
  const solver::RigFitResult clean_off = solver::fit_rig(w.true_neutral, w.neutral, s, clean_caps, off);
  auto errors = [&](const solver::RigFitResult& r) {  // largest motion beyond the action's reach; largest error
    std::pair<double, double> e{0.0, 0.0};
    for (int v = 0; v < w.true_neutral.num_vertices(); ++v) {
      const Eigen::Vector3d p = w.true_neutral.V.row(v).transpose();
      if ((p - kCentreA).norm() > 40.0) e.first = std::max(e.first, r.rig.shapes[0].delta.row(v).norm());
      e.second = std::max(e.second, (r.rig.shapes[0].delta.row(v).transpose() - delta_a(p - identity_field(p))).norm());
    }
    return e;
  };
  const auto [far_clean, error_clean] = errors(clean);
  const auto [far_clean_off, error_clean_off] = errors(clean_off);
  std::printf("clean capture: %zu refits; beyond the action %.3f mm (%.3f without refits), largest error %.3f (%.3f)\n",
              clean.stray_motion_refits.size(), far_clean, far_clean_off, error_clean, error_clean_off);
  for (const auto& r : clean.stray_motion_refits) {
    EXPECT_LT(r.motion_mm, 0.6) << r.where;
    EXPECT_LT(r.held_vertices, 30) << r.where;
  }
  EXPECT_LE(far_clean, far_clean_off + 1e-3);
  EXPECT_LE(error_clean, error_clean_off + 1e-3);
  EXPECT_TRUE(solver::check_stray_motion(with.rig, {}, 0.0).empty());
  EXPECT_LT(far_on, 0.2);
  // Measured 0.062 and 0.235 mm: a second round held a 0.57 mm rim the first refit left around
  // the held skin; the rest is the second motion's tail beyond the held skin.
  EXPECT_LT(action, 0.1);
  EXPECT_LT(elsewhere, 0.6);
  EXPECT_TRUE(without.stray_motion_refits.empty());  // off: nothing is fitted again
}

TEST(FitRig, SkinUnderAnotherSheetIsNotPulledOntoTheScanOfThatSheet) {
  // The template holds a second sheet 2 mm under its outer skin and facing the same way (as the
  // skin inside an eye corner or under the nose lies behind the skin the scanner sees). No scan
  // sees it, and the action moves skin about 40 mm from it, within the reach of the field's
  // support; its closest scan points are the outer skin's, within every search distance and with
  // agreeing normals. The reciprocity test rejects those pairs: the model's own outer skin is much
  // closer to them than the hidden vertex is.
  const World w = make_world();
  Mesh neutral_mesh = w.true_neutral;
  const Eigen::Vector3d centre = test::head_surface_point(1.2, 1.85);
  const int nv0 = neutral_mesh.num_vertices();
  {
    const RowMatrix3d N = vertex_normals(neutral_mesh.V, neutral_mesh.F);
    std::vector<int> copy(static_cast<size_t>(nv0), -1);
    std::vector<Eigen::Vector3d> added;
    std::vector<Eigen::Vector3i> faces;
    for (Eigen::Index f = 0; f < neutral_mesh.F.rows(); ++f) {
      bool inside = true;
      for (int k = 0; k < 3; ++k) inside = inside && (neutral_mesh.V.row(neutral_mesh.F(f, k)).transpose() - centre).norm() < 14.0;
      if (!inside) continue;
      Eigen::Vector3i nf;
      for (int k = 0; k < 3; ++k) {
        const int v = neutral_mesh.F(f, k);
        if (copy[static_cast<size_t>(v)] < 0) {
          copy[static_cast<size_t>(v)] = nv0 + static_cast<int>(added.size());
          added.push_back(neutral_mesh.V.row(v).transpose() - 2.0 * N.row(v).transpose());
        }
        nf(k) = copy[static_cast<size_t>(v)];
      }
      faces.push_back(nf);
    }
    ASSERT_GT(added.size(), 8u);
    neutral_mesh.V.conservativeResize(nv0 + static_cast<Eigen::Index>(added.size()), 3);
    for (size_t i = 0; i < added.size(); ++i) neutral_mesh.V.row(nv0 + static_cast<Eigen::Index>(i)) = added[i].transpose();
    const Eigen::Index nf0 = neutral_mesh.F.rows();
    neutral_mesh.F.conservativeResize(nf0 + static_cast<Eigen::Index>(faces.size()), 3);
    for (size_t i = 0; i < faces.size(); ++i) neutral_mesh.F.row(nf0 + static_cast<Eigen::Index>(i)) = faces[i].transpose();
    compute_normals(neutral_mesh);
  }
  Session s;
  s.shapes = {{"AU01_L", "a"}};
  std::vector<solver::CaptureData> caps = full_weight_captures(w, {{{"AU01_L"}, delta_a, 2}});
  auto hidden_motion = [&](const solver::RigFitResult& r) {
    double worst = 0;
    for (int v = nv0; v < neutral_mesh.num_vertices(); ++v) worst = std::max(worst, r.rig.shapes[0].delta.row(v).norm());
    return worst;
  };
  solver::RigFitOptions o;
  // The neutral is given exactly. (Refined, the sheet would be pulled onto the outer scan: being
  // disconnected, nothing in the regulariser holds it where it is, unlike the template's skin.)
  o.refine_neutral = false;
  const solver::RigFitResult on = solver::fit_rig(neutral_mesh, w.neutral, s, caps, o);
  o.correspondences.reciprocal_ratio = 0.0;
  const solver::RigFitResult off = solver::fit_rig(neutral_mesh, w.neutral, s, caps, o);
  Mesh truth = w.true_neutral;
  test::displace(truth, [&](const Eigen::Vector3d& p) { return delta_a(p - identity_field(p)); });
  const RowMatrix3d outer_on = evaluate(on.rig, caps[0].activations).topRows(nv0);
  EXPECT_LT(surface_rms(outer_on, truth), 0.5) << "the action is recovered with the test on";
  const double with = hidden_motion(on), without = hidden_motion(off);
  std::printf("hidden sheet (%d vertices, %.0f mm from the action's centre): largest motion %.3f mm with the reciprocity test, %.3f without\n",
              neutral_mesh.num_vertices() - nv0, (centre - kCentreA).norm(), with, without);
  EXPECT_LT(with, 0.2);
  EXPECT_GT(without, 1.0);  // what the outer skin's scan does to it without the test
}

TEST(Correspondences, ReciprocityRejectsOnlyPairsWhoseScanPointBelongsToAnotherSheet) {
  // A curved sheet (a sphere cap of radius 40 mm) and a scan 3 mm outside it: every vertex's pair
  // is its own, however long, and must survive the test. A second sheet 2 mm under the first (same
  // orientation) against a scan of the first must lose exactly that sheet's pairs: the model's own
  // outer sheet lies far closer to their scan points than they do.
  Mesh outer = test::make_sphere(40.0, 4);
  test::remove_faces_where(outer, [](const Eigen::Vector3d& p) { return p.z() < 20.0; });
  auto scan_at = [](double radius) {
    Mesh scan = test::make_sphere(radius, 5);
    test::remove_faces_where(scan, [](const Eigen::Vector3d& p) { return p.z() < 10.0; });
    test::add_noise(scan, kNoise, 3);
    compute_normals(scan);
    return scan;
  };
  const Mesh far_scan = scan_at(43.0), scan = scan_at(40.0);
  solver::CorrespondenceOptions co;
  co.max_distance_mm = 20.0;
  co.reject_border = false;
  co.reciprocal_ratio = 0.5;
  auto accepted = [&](const Mesh& model, const Mesh& s, int from, int to) {
    const MeshSurface model_surface(model.V, model.F), scan_surface(s.V, s.F);
    const auto c = solver::find_correspondences(model.V, vertex_normals(model.V, model.F), scan_surface, {}, co, 1, nullptr, &model_surface);
    int n = 0;
    for (int v = from; v < to; ++v) n += c.weight(v) > 0 ? 1 : 0;
    return n;
  };
  const int nv = outer.num_vertices();
  EXPECT_EQ(accepted(outer, far_scan, 0, nv), nv) << "a single sheet keeps every pair, 3 mm long";
  Mesh two = outer;
  {
    const RowMatrix3d N = vertex_normals(outer.V, outer.F);
    two.V.conservativeResize(2 * nv, 3);
    two.V.bottomRows(nv) = outer.V - 2.0 * N;
    two.F.conservativeResize(2 * outer.F.rows(), 3);
    two.F.bottomRows(outer.F.rows()) = outer.F.array() + nv;
  }
  EXPECT_EQ(accepted(two, scan, 0, nv), nv) << "the outer sheet keeps its pairs";
  EXPECT_EQ(accepted(two, scan, nv, 2 * nv), 0) << "the hidden sheet's pairs are the outer sheet's scan";
  co.reciprocal_ratio = 0.0;
  EXPECT_EQ(accepted(two, scan, nv, 2 * nv), nv) << "without the test they are all taken";
}

TEST(Correspondences, AScanPointWhoseClosestSkinFacesAwayPullsTheSkinThatFacesIt) {
  // A lid's skin (facing +z) over the underside of its curl (1 mm below, facing -z), and a scan of
  // skin facing +z: most of it 0.2 mm above the lid, a patch 0.7 mm below it (the lid is to move
  // down there, as over an eye that closes). The patch's closest model points are on the underside,
  // which faces away: those points pulled nothing until the facing search paired them with the lid.
  Mesh model = test::make_grid(9, 9, 1.0);  // faces +z
  const int nv = model.num_vertices();
  const Eigen::Index nf = model.F.rows();
  model.V.conservativeResize(2 * nv, 3);
  model.V.bottomRows(nv) = model.V.topRows(nv);
  model.V.bottomRows(nv).col(2).array() -= 1.0;
  model.F.conservativeResize(2 * nf, 3);
  for (Eigen::Index f = 0; f < nf; ++f) model.F.row(nf + f) << model.F(f, 0) + nv, model.F(f, 2) + nv, model.F(f, 1) + nv;
  std::vector<Eigen::Vector3d> pts;
  for (int j = 0; j < 15; ++j)
    for (int i = 0; i < 15; ++i) {
      const double x = 0.5 + 0.5 * i, y = 0.5 + 0.5 * j;
      const bool patch = x > 2.6 && x < 5.4 && y > 2.6 && y < 5.4;
      pts.emplace_back(x, y, patch ? -0.7 : 0.2);
    }
  const int np = static_cast<int>(pts.size());
  RowMatrix3d P(np, 3), NP(np, 3);
  for (int i = 0; i < np; ++i) {
    P.row(i) = pts[static_cast<size_t>(i)].transpose();
    NP.row(i) << 0, 0, 1;
  }
  const Eigen::VectorXd areas = Eigen::VectorXd::Constant(np, 0.25);
  const MeshSurface surface(model.V, model.F);
  solver::CorrespondenceOptions co;
  co.max_distance_mm = 3.0;
  co.reject_border = false;  // the grid's rim is not what this is about
  auto pairs = [&](bool facing, const std::vector<bool>* region = nullptr) {
    co.facing_search = facing;
    const solver::ScanToModel s2m = solver::find_scan_to_model(surface, P, NP, areas, {}, co, 1, nullptr, region);
    int below = 0, on_lid = 0;
    for (const auto& c : s2m.constraints) {
      const Eigen::Vector3d q = c.b[0] * model.V.row(c.v[0]) + c.b[1] * model.V.row(c.v[1]) + c.b[2] * model.V.row(c.v[2]);
      const bool from_patch = std::abs(q.x() - 4.0) < 1.4 && std::abs(q.y() - 4.0) < 1.4 && c.target.z() < -0.5;
      if (!from_patch) continue;
      ++below;
      on_lid += c.v[0] < nv && c.v[1] < nv && c.v[2] < nv && std::abs(q.z()) < 1e-12;
      // Point to point: the scan point lies past the lid's edge, not on its tangent plane.
      double nearest = 1e9;
      for (const Eigen::Vector3d& p : pts) nearest = std::min(nearest, (c.target - p).norm());
      EXPECT_LT(nearest, 1e-12) << "the lid is pulled to the scan point itself";
    }
    return std::make_pair(below, on_lid);
  };
  const int patch = 25;  // 5 x 5 scan points in the patch
  const auto off = pairs(false), on = pairs(true);
  EXPECT_EQ(off.first, 0) << "without the search the patch pulls nothing";
  EXPECT_EQ(on.first, patch);
  EXPECT_EQ(on.second, patch) << "every patch point pulls the lid, none the underside";
  // Confined to a region: only where the closest face (the underside's) has a flagged vertex.
  std::vector<bool> region(static_cast<size_t>(2 * nv), false);
  EXPECT_EQ(pairs(true, &region).first, 0);
  for (int v = nv; v < 2 * nv; ++v) region[static_cast<size_t>(v)] = true;
  EXPECT_EQ(pairs(true, &region).first, patch);
}

TEST(Correspondences, NearOpeningsFlagsTheSkinAroundTheInnerBorderLoopsNotTheOuterOne) {
  // A 21 x 21 mm grid (1 mm spacing) with a 5 x 5 mm opening in its middle: the vertices within
  // 3 mm of the opening's rim are flagged, the outer border and the rest are not.
  Mesh m = test::make_grid(22, 22, 1.0);
  const Eigen::Vector3d centre(10.5, 10.5, 0.0);
  test::remove_faces_where(m, [&](const Eigen::Vector3d& p) { return std::abs(p.x() - centre.x()) < 2.5 && std::abs(p.y() - centre.y()) < 2.5; });
  const std::vector<bool> near = solver::near_openings(m.V, m.F, 3.0);
  ASSERT_EQ(near.size(), static_cast<size_t>(m.num_vertices()));
  std::vector<bool> used(static_cast<size_t>(m.num_vertices()), false);
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) used[static_cast<size_t>(m.F(f, k))] = true;
  int flagged = 0, wrong = 0;
  for (int v = 0; v < m.num_vertices(); ++v) {
    if (!used[static_cast<size_t>(v)]) continue;
    const Eigen::Vector3d p = m.V.row(v).transpose();
    // Distance to the opening's rim (the square of the kept faces around the removed ones).
    const double dx = std::max(0.0, std::abs(p.x() - centre.x()) - 2.5), dy = std::max(0.0, std::abs(p.y() - centre.y()) - 2.5);
    const double rim = std::abs(p.x() - centre.x()) <= 2.5 + 1e-9 && std::abs(p.y() - centre.y()) <= 2.5 + 1e-9 ? 0.0 : std::hypot(dx, dy);
    flagged += near[static_cast<size_t>(v)];
    // Within 2 mm of the rim: flagged; beyond 4 mm: not (in between, the rim's vertices are 1 mm apart).
    if (std::abs(rim - 3.0) > 1.0) wrong += near[static_cast<size_t>(v)] != (rim < 3.0);
  }
  EXPECT_EQ(wrong, 0);
  EXPECT_GT(flagged, 60);
  EXPECT_FALSE(near[0]) << "the outer border's corner";
  EXPECT_EQ(std::count(near.begin(), near.end(), true), flagged);
  const Mesh g5 = test::make_grid(5, 5, 1.0);
  const std::vector<bool> none = solver::near_openings(g5.V, g5.F, 3.0);
  EXPECT_EQ(std::count(none.begin(), none.end(), true), 0) << "a mesh whose only border is its outer one has no openings";
}

TEST(FitRig, TheNeutralRefinementAveragesNoisierScansOverALongerLength) {
  // Every scan (the neutral and three captures) with 0.3 mm noise per axis and the same 14 mm hole
  // (skin no scan sees, as under the nose), and the captures' alignment noise as align_scans
  // measures it (two scans' noise: sqrt(2) sigma). The refinement smooths over 5 noise widths
  // (1.5 mm) instead of the 0.8 mm floor. Its fill of the hole continues the correction it makes
  // around it, and a correction that follows the noise less continues better (the mechanism behind
  // the noise copies' gain at the lips and nostrils; RigFitOptions::neutral_smoothness_per_noise).
  // With the noise unknown it keeps the floor. Seeds 11-14 instead of 1-4: 0.179 against 0.213 mm.
  const double sigma = 0.3;
  World w = make_world(60, 120);
  w.neutral.mesh = scan_of([](const Eigen::Vector3d&) { return Eigen::Vector3d::Zero(); }, 1, true, sigma);
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU01_R", "b"}};
  // The fitted neutral off by up to 1 mm around the hole (as a fit's fill can be): the refinement
  // corrects it from the scans around the hole, and fills the hole by continuing that correction.
  const Eigen::Vector3d hole = test::head_surface_point(0.9, 3.0);
  Mesh given = w.true_neutral;
  test::displace(given, [&](const Eigen::Vector3d& p) { return test::bump(p, hole, 30.0, 1.0 * hole.normalized()); });
  solver::RigFitOptions o;
  o.max_iterations = 0;  // the refinement alone
  // The same hole in every capture: skin no scan sees.
  auto caps = full_weight_captures(w,
                                   {{{"AU01_L"}, delta_a, 2},
                                    {{"AU01_R"}, delta_b, 3},
                                    {{"AU01_L", "AU01_R"}, [](const Eigen::Vector3d& p) { return Eigen::Vector3d(delta_a(p) + delta_b(p)); }, 4}},
                                   true, sigma);
  auto unknown_caps = caps;
  for (auto& c : caps) c.noise_mm = std::sqrt(2.0) * sigma;
  const solver::RigFitResult adaptive = solver::fit_rig(given, w.neutral, s, caps, o);
  const solver::RigFitResult unknown = solver::fit_rig(given, w.neutral, s, unknown_caps, o);
  const MeshSurface truth(w.true_neutral.V, w.true_neutral.F);
  auto rms = [&](const Mesh& m, bool in_hole) {
    double s2 = 0;
    int n = 0;
    for (int v = 0; v < m.num_vertices(); ++v)
      if (((w.true_neutral.V.row(v).transpose() - hole).norm() < 14.0) == in_hole) {
        s2 += truth.closest(m.V.row(v).transpose()).squared_distance;
        ++n;
      }
    return std::sqrt(s2 / std::max(1, n));
  };
  const double e_fit = rms(given, true), e_adaptive = rms(adaptive.rig.neutral, true), e_fixed = rms(unknown.rig.neutral, true);
  std::printf("neutral over skin no scan sees, 0.3 mm scan noise: fitted %.4f mm, refined over %.2f mm %.4f, over %.2f mm %.4f; "
              "elsewhere %.4f, %.4f, %.4f\n", e_fit, adaptive.neutral_smoothness_mm, e_adaptive, unknown.neutral_smoothness_mm, e_fixed,
              rms(given, false), rms(adaptive.rig.neutral, false), rms(unknown.rig.neutral, false));
  EXPECT_NEAR(adaptive.alignment_noise_mm, sigma, 1e-9);
  EXPECT_NEAR(adaptive.neutral_smoothness_mm, 5.0 * sigma, 1e-9);
  EXPECT_DOUBLE_EQ(unknown.neutral_smoothness_mm, o.neutral_smoothness_mm);
  EXPECT_EQ(unknown.alignment_noise_mm, 0.0);
  EXPECT_LT(e_adaptive, 0.9 * e_fixed);
}

TEST(FitRig, ANeutralHoleFilledWrongIsCorrectedWhereTheCapturesAgree) {
  // The neutral scan has a hole (make_world's, 14 mm in radius) and the fitted neutral's fill there
  // is 1.5 mm off the actor over most of it (as a fill over a large hole can be), falling to zero
  // over its last 3 mm. Three captures see that skin and none of their actions moves it: their
  // consensus, not the model, centres the refinement's window there. Without it only the captures'
  // skin within the window of the wrong fill counts, at the hole's rim, and most of the error stays.
  const World w = make_world();
  const Eigen::Vector3d hole = test::head_surface_point(0.9, 3.0);
  Mesh wrong = w.true_neutral;
  test::displace(wrong, [&](const Eigen::Vector3d& p) {
    return Eigen::Vector3d(1.5 * std::clamp((14.0 - (p - hole).norm()) / 3.0, 0.0, 1.0) * hole.normalized());
  });
  Session s;
  s.shapes = {{"AU01_L", "a"}, {"AU01_R", "b"}};
  auto caps = full_weight_captures(w, {{{"AU01_L"}, delta_a, 2},
                                             {{"AU01_R"}, delta_b, 3},
                                             {{"AU01_L", "AU01_R"}, [](const Eigen::Vector3d& p) { return Eigen::Vector3d(delta_a(p) + delta_b(p)); }, 4}});
  const MeshSurface truth(w.true_neutral.V, w.true_neutral.F);
  auto hole_error = [&](const Mesh& m) {
    double s2 = 0;
    int n = 0;
    for (int v = 0; v < m.num_vertices(); ++v)
      if ((w.true_neutral.V.row(v).transpose() - hole).norm() < 8.0) {
        s2 += truth.closest(m.V.row(v).transpose()).squared_distance;
        ++n;
      }
    return std::sqrt(s2 / std::max(1, n));
  };
  solver::RigFitOptions o;
  const solver::RigFitResult with = solver::fit_rig(wrong, w.neutral, s, caps, o);
  o.neutral_hole_consensus = false;
  caps = full_weight_captures(w, {{{"AU01_L"}, delta_a, 2},
                                  {{"AU01_R"}, delta_b, 3},
                                  {{"AU01_L", "AU01_R"}, [](const Eigen::Vector3d& p) { return Eigen::Vector3d(delta_a(p) + delta_b(p)); }, 4}});
  const solver::RigFitResult without = solver::fit_rig(wrong, w.neutral, s, caps, o);
  const double before = hole_error(wrong), e_with = hole_error(with.rig.neutral), e_without = hole_error(without.rig.neutral);
  std::printf("neutral over the scan's hole: %.3f mm as given, %.3f refined with the captures' consensus, %.3f without\n", before, e_with,
              e_without);
  EXPECT_GT(before, 1.2);
  EXPECT_LT(e_with, 0.15);  // a few times the scans' noise (0.05 mm)
  EXPECT_GT(e_without, 0.5 * before);
}


TEST(ScanBorder, ARaggedBorderWeighsByItsNoiseAndACleanOneFully) {
  const Mesh clean = scan_of([](const Eigen::Vector3d&) { return Eigen::Vector3d::Zero(); }, 3, true);
  const solver::CorrespondenceOptions co;
  const solver::ScanBorder c = solver::check_scan_border(clean, co);
  EXPECT_EQ(c.rough_rings, 0) << "ratios " << c.roughness_ratio[0] << " " << c.roughness_ratio[1];
  EXPECT_EQ(c.weight.minCoeff(), 1.0);
  Mesh ragged = clean;
  test::roughen_border(ragged, 6 * kNoise, 4);  // 6 and 3 times the inside's noise
  const std::vector<int> ring = rings_from_border(ragged.num_vertices(), ragged.F, 3);
  MeshSurface surface(ragged.V, ragged.F);
  const solver::ScanBorder r = solver::check_scan_border(ragged, co);
  r.mark(surface);
  ASSERT_EQ(r.rough_rings, 2) << "ratios " << r.roughness_ratio[0] << " " << r.roughness_ratio[1] << " " << r.roughness_ratio[2];
  // Each rough ring weighs the inverse of its variance against the inside's (ring 0 noisier than
  // ring 1), the rest fully.
  for (int v = 0; v < ragged.num_vertices(); ++v) {
    const int k = ring[static_cast<size_t>(v)];
    const double expected = k < 2 ? 1.0 / (r.roughness_ratio[static_cast<size_t>(k)] * r.roughness_ratio[static_cast<size_t>(k)]) : 1.0;
    ASSERT_DOUBLE_EQ(r.weight(v), expected) << v;
  }
  EXPECT_GT(r.roughness_ratio[0], co.border_roughness_ratio);
  EXPECT_GT(r.roughness_ratio[1], co.border_roughness_ratio);
  EXPECT_LT(r.roughness_ratio[2], co.border_roughness_ratio);
  // Model-to-scan pairs just off the ragged rings carry that weight; off the inside, full weight.
  auto mean_weight_off = [&](int which) {
    RowMatrix3d X(0, 3), NX(0, 3);
    for (int v = 0; v < clean.num_vertices(); ++v)
      if (ring[static_cast<size_t>(v)] == which) {
        X.conservativeResize(X.rows() + 1, 3);
        NX.conservativeResize(NX.rows() + 1, 3);
        X.row(X.rows() - 1) = clean.V.row(v) + 0.01 * clean.N.row(v);
        NX.row(NX.rows() - 1) = clean.N.row(v);
      }
    const solver::Correspondences marked = solver::find_correspondences(X, NX, surface, {}, co, 1);
    const MeshSurface plain(ragged.V, ragged.F);
    const solver::Correspondences unmarked = solver::find_correspondences(X, NX, plain, {}, co, 1);
    return std::make_pair(marked.weight.sum() / std::max(1, marked.num_valid), unmarked.weight.sum() / std::max(1, unmarked.num_valid));
  };
  const auto [ring1, ring1_plain] = mean_weight_off(1);
  EXPECT_LT(ring1, 0.6 * ring1_plain);
  const auto [inside, inside_plain] = mean_weight_off(3);
  EXPECT_NEAR(inside, inside_plain, 1e-12);
}

TEST(FitNeutral, ARaggedScanBorderDoesNotPullTheTemplateOffTheSkinAndACleanOneIsUsed) {
  // The neutral scan's hole rim and outer trim carry 1 mm of extra noise per axis (20 times the
  // inside's; the next ring half that): weighed by it, the template stays nearer the true skin
  // there; trusted, it follows the ragged rim.
  World w = make_world();
  const Mesh clean = w.neutral.mesh;
  test::roughen_border(w.neutral.mesh, 1.0, 5);
  const std::vector<int> ring = rings_from_border(w.neutral.mesh.num_vertices(), w.neutral.mesh.F, 4);
  const MeshSurface truth(w.true_neutral.V, w.true_neutral.F);
  // The error of the template's vertices within 4 mm of the scan's border (hole rim and trim).
  RowMatrix3d rim(0, 3);
  for (int v = 0; v < clean.num_vertices(); ++v)
    if (ring[static_cast<size_t>(v)] == 0) {
      rim.conservativeResize(rim.rows() + 1, 3);
      rim.row(rim.rows() - 1) = clean.V.row(v);
    }
  const KdTree rim_tree(rim);
  auto rim_error = [&](const Mesh& fitted) {
    double s2 = 0;
    int n = 0;
    for (int v = 0; v < fitted.num_vertices(); ++v) {
      const Eigen::Vector3d p = fitted.V.row(v).transpose();
      double d2 = 0;
      rim_tree.nearest(p, &d2);
      if (d2 > 16.0) continue;
      s2 += truth.closest(p).squared_distance;
      ++n;
    }
    return std::sqrt(s2 / std::max(1, n));
  };
  solver::NeutralFitOptions trusting;
  trusting.correspondences.border_roughness_ratio = 0;
  const solver::NeutralFitResult weighed = solver::fit_neutral(w.template_mesh, w.template_markers, w.neutral);
  const solver::NeutralFitResult trusted = solver::fit_neutral(w.template_mesh, w.template_markers, w.neutral, trusting);
  EXPECT_EQ(weighed.scan_border_rings, 2);
  EXPECT_EQ(trusted.scan_border_rings, 0);
  const double e_weighed = rim_error(weighed.neutral), e_trusted = rim_error(trusted.neutral);
  // Measured: 0.394 against 0.627 mm. (With 0.5 mm of border noise: 0.317 against 0.340, and
  // leaving the two rings out altogether 0.388: the fill over a lost rim misses the actor's shape.)
  EXPECT_LT(e_weighed, 0.75 * e_trusted) << e_weighed << " vs " << e_trusted;
  // The clean scan's border weighs fully, and the rim is within a few noise widths (measured 0.105
  // mm, the template's vertices just past the trim included).
  w.neutral.mesh = clean;
  const solver::NeutralFitResult on_clean = solver::fit_neutral(w.template_mesh, w.template_markers, w.neutral);
  EXPECT_EQ(on_clean.scan_border_rings, 0);
  EXPECT_LT(rim_error(on_clean.neutral), 2.5 * kNoise);
  EXPECT_LT(rim_error(on_clean.neutral), 0.5 * e_weighed);
}
