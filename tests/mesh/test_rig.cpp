#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/rig.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

using namespace superpose;

namespace {
Rig small_rig(Rule rule) {
  Rig r;
  r.neutral = test::make_grid(3, 3, 1.0);
  const int nv = r.neutral.num_vertices();
  for (const char* n : {"AU01_L", "AU01_R", "AU02_L"}) {
    Shape s;
    s.name = n;
    s.label = n;
    s.delta = RowMatrix3d::Constant(nv, 3, 0.0);
    r.shapes.push_back(s);
  }
  r.shapes[0].delta.col(2).setConstant(1.0);
  r.shapes[1].delta.col(2).setConstant(2.0);
  r.shapes[2].delta.col(0).setConstant(0.5);
  auto add = [&](std::vector<std::string> m, double dz) {
    Corrective c;
    c.members = m;
    for (const auto& x : m) c.member_indices.push_back(r.shape_index(x));
    c.delta = RowMatrix3d::Constant(nv, 3, 0.0);
    c.delta.col(1).setConstant(dz);
    r.correctives.push_back(c);
  };
  add({"AU01_L", "AU01_R"}, 1.0);
  add({"AU01_L", "AU01_R", "AU02_L"}, 10.0);
  r.rule = rule;
  return r;
}
}  // namespace

TEST(Rig, SingleActionIsTheOnePositiveWeight) {
  EXPECT_EQ(single_action({{"AU01_L", 1.0}}), "AU01_L");
  EXPECT_EQ(single_action({{"AU01_L", 0.0}, {"AU12_R", 0.6}}), "AU12_R");  // a zero weight does not count
  EXPECT_EQ(single_action({{"AU01_L", 1.0}, {"AU12_R", 0.6}}), "");
  EXPECT_EQ(single_action({{"AU01_L", -1.0}}), "");
  EXPECT_EQ(single_action({}), "");
}

TEST(Rig, ProductRuleEvaluation) {
  const Rig r = small_rig(Rule::product);
  const RowMatrix3d X = evaluate(r, {{"AU01_L", 0.5}, {"AU01_R", 0.8}, {"AU02_L", 0.25}});
  EXPECT_NEAR(X(4, 2) - r.neutral.V(4, 2), 0.5 * 1 + 0.8 * 2, 1e-12);
  EXPECT_NEAR(X(4, 0) - r.neutral.V(4, 0), 0.25 * 0.5, 1e-12);
  EXPECT_NEAR(X(4, 1) - r.neutral.V(4, 1), 0.5 * 0.8 * 1.0 + 0.5 * 0.8 * 0.25 * 10.0, 1e-12);
  const RowMatrix3d P = evaluate(r, {{"AU01_L", 0.5}, {"AU01_R", 0.8}}, EvaluateOptions{false});
  EXPECT_NEAR(P(4, 1) - r.neutral.V(4, 1), 0.0, 1e-12);
}

TEST(Rig, HierarchicalRuleUsesTheCoveringPair) {
  const Rig r = small_rig(Rule::hierarchical);
  const ActivationPlan plan = r.plan();
  // The triple is covered by the pair corrective and the remaining member.
  ASSERT_EQ(plan.drivers[1].inputs.size(), 2u);
  EXPECT_TRUE(plan.drivers[1].inputs[0].is_corrective || plan.drivers[1].inputs[1].is_corrective);
  Eigen::VectorXd w(3);
  w << 0.5, 0.8, 0.25;
  const Eigen::VectorXd a = plan.activations(w);
  EXPECT_NEAR(a(0), 0.4, 1e-12);
  EXPECT_NEAR(a(1), 0.4 * 0.25, 1e-12);
  // At full weights every rule agrees.
  for (Rule rule : {Rule::product, Rule::hierarchical, Rule::min}) {
    const Rig q = small_rig(rule);
    EXPECT_NEAR(q.plan().activations(Eigen::Vector3d(1, 1, 1)).sum(), 2.0, 1e-12);
  }
}

TEST(Rig, HierarchicalPairOfOverlappingCorrectives) {
  // {a,b,c} covered by {a,b} and {b,c}: a_abc = (wa wb)(wb wc).
  const ActivationPlan p = make_activation_plan(Rule::hierarchical, 3, {{0, 1}, {1, 2}, {0, 1, 2}});
  const Eigen::VectorXd a = p.activations(Eigen::Vector3d(0.5, 0.6, 0.7));
  EXPECT_NEAR(a(2), 0.5 * 0.6 * 0.6 * 0.7, 1e-12);
}

TEST(Rig, MinRuleTakesTheLowestWeight) {
  const Rig r = small_rig(Rule::min);
  Eigen::VectorXd w(3);
  w << 0.5, 0.8, 0.25;
  const Eigen::VectorXd a = r.plan().activations(w);
  EXPECT_NEAR(a(0), 0.5, 1e-12);
  EXPECT_NEAR(a(1), 0.25, 1e-12);
}

TEST(Rig, BadCorrectivesAreRejected) {
  EXPECT_THROW(make_activation_plan(Rule::product, 3, {{0}}), InvalidInputError);
  EXPECT_THROW(make_activation_plan(Rule::product, 3, {{0, 0}}), InvalidInputError);
  EXPECT_THROW(make_activation_plan(Rule::product, 3, {{0, 5}}), InvalidInputError);
  EXPECT_THROW(make_activation_plan(Rule::product, 3, {{0, 1}, {1, 0}}), InvalidInputError);
  EXPECT_THROW(parse_rule("sum"), InvalidInputError);
  const Rig r = small_rig(Rule::product);
  EXPECT_THROW(evaluate(r, {{"AU99", 1.0}}), InvalidInputError);
}
