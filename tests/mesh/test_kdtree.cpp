#include "superpose/mesh/kdtree.hpp"

#include <gtest/gtest.h>
#include <random>

using namespace superpose;

TEST(KdTree, NearestEqualsBruteForceFarFromTheOrigin) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-100, 100);
  RowMatrix3d P(3000, 3);
  for (int i = 0; i < P.rows(); ++i) P.row(i) << 400 + u(rng), u(rng), 1500 + u(rng);  // like a scan 1.5 m away
  const KdTree tree(P);
  std::vector<int> knn_idx;
  std::vector<double> knn_d2;
  for (int q = 0; q < 300; ++q) {
    const Eigen::Vector3d x(400 + u(rng), u(rng), 1500 + u(rng));
    double bd = 1e300;
    for (int i = 0; i < P.rows(); ++i) {
      const double d = (P.row(i).transpose() - x).squaredNorm();
      if (d < bd) bd = d;
    }
    double squared_distance = 0;
    const int got = tree.nearest(x, &squared_distance);
    // Equal index, or an equally near point (ties within float precision).
    EXPECT_NEAR((P.row(got).transpose() - x).squaredNorm(), bd, 1e-6 * (1 + bd));
    EXPECT_NEAR(squared_distance, bd, 1e-3 * (1 + bd));
    if (q % 30 == 0) {
      tree.knn(x, 5, knn_idx, knn_d2);
      ASSERT_EQ(knn_idx.size(), 5u);
      EXPECT_NEAR((P.row(knn_idx[0]).transpose() - x).squaredNorm(), bd, 1e-6 * (1 + bd));
      for (size_t k = 1; k < knn_d2.size(); ++k) EXPECT_LE(knn_d2[k - 1], knn_d2[k]);
    }
  }
  std::vector<int> all;
  std::vector<double> d2;
  tree.nearest_all(P.topRows(50), all, d2, 2);
  for (int i = 0; i < 50; ++i) EXPECT_NEAR(d2[static_cast<size_t>(i)], 0.0, 1e-6);
}

TEST(KdTree, RadiusSearchFindsExactlyThePointsInside) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0, 10);
  RowMatrix3d P(500, 3);
  for (int i = 0; i < P.rows(); ++i) P.row(i) << u(rng), u(rng), u(rng);
  const KdTree tree(P);
  const Eigen::Vector3d c(5, 5, 5);
  std::vector<int> got;
  tree.radius_search(c, 2.0, got);
  std::sort(got.begin(), got.end());
  std::vector<int> want;
  for (int i = 0; i < P.rows(); ++i)
    if ((P.row(i).transpose() - c).norm() < 2.0) want.push_back(i);
  EXPECT_EQ(got, want);
}

TEST(KdTree, EmptyTreeAnswersMinusOne) {
  const KdTree tree{RowMatrix3d(0, 3)};
  EXPECT_EQ(tree.nearest(Eigen::Vector3d::Zero()), -1);
  EXPECT_EQ(tree.size(), 0);
}
