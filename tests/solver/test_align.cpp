#include "superpose/mesh/errors.hpp"
#include "superpose/solver/align.hpp"
#include "support/fixtures.hpp"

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
