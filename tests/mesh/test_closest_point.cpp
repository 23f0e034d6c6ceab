#include "superpose/mesh/closest_point.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

using namespace superpose;

namespace {
// Brute force by dense sampling of the triangle's parameter domain plus its vertices.
double brute_triangle_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  double best = 1e300;
  const int n = 200;
  for (int i = 0; i <= n; ++i)
    for (int j = 0; i + j <= n; ++j) {
      const double u = static_cast<double>(i) / n, v = static_cast<double>(j) / n;
      best = std::min(best, (p - (a + u * (b - a) + v * (c - a))).norm());
    }
  return best;
}
}  // namespace

TEST(ClosestPoint, TriangleMatchesDenseSamplingInEveryRegion) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> u(-3, 3);
  for (int t = 0; t < 200; ++t) {
    const Eigen::Vector3d a(u(rng), u(rng), u(rng)), b(u(rng), u(rng), u(rng)), c(u(rng), u(rng), u(rng));
    const Eigen::Vector3d p(u(rng) * 2, u(rng) * 2, u(rng) * 2);
    Eigen::Vector3d bc;
    const Eigen::Vector3d q = closest_point_on_triangle(p, a, b, c, &bc);
    EXPECT_NEAR(bc.sum(), 1.0, 1e-12);
    EXPECT_GE(bc.minCoeff(), -1e-12);
    EXPECT_LT((bc(0) * a + bc(1) * b + bc(2) * c - q).norm(), 1e-9);
    const double exact = (p - q).norm();
    const double brute = brute_triangle_distance(p, a, b, c);
    EXPECT_LE(exact, brute + 1e-9);          // never worse than any sample
    EXPECT_GT(exact, brute - 0.05);          // and the samples are within their spacing
  }
}

TEST(ClosestPoint, DegenerateTriangleFallsBackToItsEdges) {
  const Eigen::Vector3d a(0, 0, 0), b(1, 0, 0), c(2, 0, 0);  // collinear
  const Eigen::Vector3d q = closest_point_on_triangle(Eigen::Vector3d(1.5, 1, 0), a, b, c);
  EXPECT_LT((q - Eigen::Vector3d(1.5, 0, 0)).norm(), 1e-12);
}

TEST(ClosestPoint, MeshQueryEqualsBruteForceOverAllFaces) {
  Mesh m = test::make_head(20, 36, 3, 0.3);
  test::add_noise(m, 0.5, 9);
  const MeshSurface surf(m.V, m.F);
  std::mt19937 rng(23);
  std::uniform_real_distribution<double> u(-130, 130);
  for (int t = 0; t < 200; ++t) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    double best = 1e300;
    int bf = -1;
    for (int f = 0; f < m.num_faces(); ++f) {
      const double d = (p - closest_point_on_triangle(p, m.V.row(m.F(f, 0)), m.V.row(m.F(f, 1)), m.V.row(m.F(f, 2)))).squaredNorm();
      if (d < best) { best = d; bf = f; }
    }
    const SurfaceHit h = surf.closest(p);
    ASSERT_TRUE(h.valid());
    EXPECT_NEAR(h.squared_distance, best, 1e-9 * (1 + best));
    if (std::abs(h.squared_distance - best) > 1e-9) {
      EXPECT_EQ(h.face, bf);
    }
    // A radius smaller than the distance finds nothing.
    EXPECT_FALSE(surf.closest(p, 0.5 * std::sqrt(best)).valid());
  }
}

TEST(ClosestPoint, AHintFaceNeverChangesTheAnswer) {
  // Hints that are right, near, far, out of range or beyond the search radius: the face, point and
  // distance are exactly those of the search without a hint (ties included: a flat grid has many).
  Mesh m = test::make_head(20, 36, 3, 0.3);
  test::add_noise(m, 0.5, 4);
  const MeshSurface surf(m.V, m.F);
  const Mesh g = test::make_grid(8, 8, 1.0);
  const MeshSurface flat(g.V, g.F);
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> u(-130, 130), ug(-1, 8);
  std::uniform_int_distribution<int> face(-3, static_cast<int>(m.num_faces()) + 3);
  int helped = 0;
  for (int t = 0; t < 400; ++t) {
    const bool on_grid = t % 4 == 3;
    const MeshSurface& s = on_grid ? flat : surf;
    const Eigen::Vector3d p = on_grid ? Eigen::Vector3d(std::round(ug(rng)), std::round(ug(rng)), 0.5) : Eigen::Vector3d(u(rng), u(rng), u(rng));
    const double radius = t % 3 == 0 ? 40.0 : -1.0;
    const SurfaceHit plain = s.closest(p, radius);
    const int right = plain.face;
    for (int hint : {right, right + 1, face(rng), -1, 1 << 30}) {
      const SurfaceHit h = s.closest(p, radius, hint);
      ASSERT_EQ(h.face, plain.face) << "query " << t << " hint " << hint;
      if (!plain.valid()) continue;
      EXPECT_EQ(h.squared_distance, plain.squared_distance);
      EXPECT_EQ((h.point - plain.point).norm(), 0.0);
      EXPECT_EQ((h.barycentric - plain.barycentric).norm(), 0.0);
      helped += hint == right;
    }
  }
  EXPECT_GT(helped, 100);  // the exact-hint case was exercised, not skipped by the radius
}

TEST(ClosestPoint, ACacheGivesExactlyTheTreeSearchAnswerAsQueriesAndSurfaceMove) {
  // An ICP loop's pattern: queries near a surface move a little (sometimes a lot) between calls,
  // and the surface itself deforms (update_positions). Every cached answer must be the tree
  // search's, bit for bit; the cache must also actually answer most queries.
  // Lengths in units of the head's edge length h (about 10 mm), so that the motions change which
  // face is closest.
  Mesh m = test::make_head(20, 36, 3, 0.3);
  test::add_noise(m, 0.5, 4);
  const double h = 10.0;
  MeshSurface surf(m.V, m.F);
  std::mt19937 rng(57);
  std::uniform_int_distribution<int> vert(0, static_cast<int>(m.num_vertices()) - 1);
  std::uniform_real_distribution<double> off(-2.0 * h, 2.0 * h), unit(-1.0, 1.0), coin(0.0, 1.0);
  const int nq = 600;
  RowMatrix3d Q(nq, 3);
  for (int i = 0; i < nq; ++i) Q.row(i) = m.V.row(vert(rng)) + off(rng) * m.N.row(vert(rng)).normalized();
  RowMatrix3d V = m.V;
  ClosestPointCache cache(0.25 * h);
  for (int it = 0; it < 40; ++it) {
    const double radius = it % 3 == 2 ? 0.8 * h : -1.0;  // some queries then find nothing
    surf.prepare_cache(cache, static_cast<size_t>(nq));
    for (int i = 0; i < nq; ++i) {
      const Eigen::Vector3d p = Q.row(i).transpose();
      const SurfaceHit plain = surf.closest(p, radius);
      const SurfaceHit c = surf.closest(p, radius, cache, static_cast<size_t>(i));
      ASSERT_EQ(c.face, plain.face) << "iteration " << it << " query " << i;
      if (!plain.valid()) continue;
      ASSERT_EQ(c.squared_distance, plain.squared_distance);
      ASSERT_EQ((c.point - plain.point).norm(), 0.0);
      ASSERT_EQ((c.barycentric - plain.barycentric).norm(), 0.0);
    }
    // Queries drift by up to about the cache's margin (a few jump by millimetres, some stay put),
    // so the validity test is exercised right at its bound.
    const double steps[] = {0.0, 0.01, 0.05, 0.1, 0.3};
    for (int i = 0; i < nq; ++i) {
      const double step = h * (coin(rng) < 0.03 ? 3.0 : steps[i % 5]);
      Q.row(i) += step * Eigen::RowVector3d(unit(rng), unit(rng), unit(rng)).normalized();
    }
    // Every other iteration the surface deforms, by a smooth field plus as much per-vertex jitter
    // (faces move towards and away from the queries independently).
    if (it % 2 == 1) {
      const double amp = h * (it % 4 == 1 ? 0.3 : 0.05);
      for (int v = 0; v < V.rows(); ++v)
        V.row(v) += amp * (std::sin(0.07 * V(v, 0) + 0.05 * V(v, 1) + it) * V.row(v).normalized() +
                           Eigen::RowVector3d(unit(rng), unit(rng), unit(rng)));
      surf.update_positions(V);
    }
  }
  EXPECT_GT(2 * cache.hits(), cache.misses()) << "hits " << cache.hits() << " misses " << cache.misses();
  EXPECT_GT(cache.misses(), nq);  // the first call and the jumps went to the tree

  // Ties: a flat grid, integer queries that stay put or move by whole cells.
  const Mesh g = test::make_grid(8, 8, 1.0);
  MeshSurface flat(g.V, g.F);
  ClosestPointCache grid_cache(0.5);
  std::uniform_int_distribution<int> cell(-1, 8);
  std::vector<Eigen::Vector3d> P(50);
  for (auto& p : P) p = Eigen::Vector3d(cell(rng), cell(rng), 0.5);
  for (int it = 0; it < 6; ++it) {
    flat.prepare_cache(grid_cache, P.size());
    for (size_t i = 0; i < P.size(); ++i) {
      const SurfaceHit plain = flat.closest(P[i]);
      const SurfaceHit c = flat.closest(P[i], -1.0, grid_cache, i);
      ASSERT_EQ(c.face, plain.face);
      ASSERT_EQ(c.squared_distance, plain.squared_distance);
      if (it % 2 == 1) P[i].x() += 1.0;
    }
  }

  // A copy is another surface: a cache filled on a moved copy starts afresh on the original
  // (sharing the entries would trust the copy's positions).
  MeshSurface copy = surf;
  RowMatrix3d W = V;
  W.col(2).array() += 1.5 * h;
  copy.update_positions(W);
  copy.prepare_cache(cache, static_cast<size_t>(nq));
  for (int i = 0; i < nq; ++i) copy.closest(Q.row(i).transpose(), -1.0, cache, static_cast<size_t>(i));
  surf.prepare_cache(cache, static_cast<size_t>(nq));
  for (int i = 0; i < nq; ++i) {
    const Eigen::Vector3d p = Q.row(i).transpose();
    ASSERT_EQ(surf.closest(p, -1.0, cache, static_cast<size_t>(i)).face, surf.closest(p).face);
  }
}

TEST(ClosestPoint, ACacheStaysValidWhereTheSurfaceIsStillWhileAFarPartMovesAndSeesSkinThatMovesIn) {
  // A 1 mm grid 40 mm wide; the queries hover over its left end. Each update jitters the right
  // end by up to 0.6 mm a vertex (more than the cache's margin), which voided every entry while the
  // cache bounded the motion by the surface's largest move. Now the still part keeps its entries;
  // and where skin near the queries rises towards them, the answers must still be the search's.
  const Mesh g = test::make_grid(41, 11, 1.0);
  RowMatrix3d V = g.V;
  MeshSurface surf(V, g.F);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const int nq = 200;
  RowMatrix3d Q(nq, 3);
  for (int i = 0; i < nq; ++i) Q.row(i) = Eigen::RowVector3d(5.0 + 4.0 * u(rng), 5.0 + 4.0 * u(rng), 0.3 + 0.2 * u(rng));
  ClosestPointCache cache(0.5);
  long long hits_still = 0;
  for (int it = 0; it < 12; ++it) {
    surf.prepare_cache(cache, static_cast<size_t>(nq));
    if (it == 6) hits_still = cache.hits();  // iterations 1 to 5, while the left end is still
    for (int i = 0; i < nq; ++i) {
      const Eigen::Vector3d p = Q.row(i).transpose();
      const SurfaceHit plain = surf.closest(p);
      const SurfaceHit c = surf.closest(p, -1.0, cache, static_cast<size_t>(i));
      ASSERT_EQ(c.face, plain.face) << "iteration " << it << " query " << i;
      ASSERT_EQ(c.squared_distance, plain.squared_distance);
    }
    for (int v = 0; v < V.rows(); ++v)
      if (V(v, 0) > 30.0) V.row(v) += 0.35 * Eigen::RowVector3d(u(rng), u(rng), u(rng));
    // Iterations 6 to 8: a bump rises under some of the queries, by 0.2 mm an update.
    if (it >= 6 && it <= 8)
      for (int v = 0; v < V.rows(); ++v)
        if ((V.row(v).head<2>() - Eigen::RowVector2d(6.0, 5.0)).norm() < 1.5) V(v, 2) += 0.2;
    surf.update_positions(V);
  }
  std::printf("while the left end is still: %lld hits of %d queries; in all %lld hits, %lld misses\n", hits_still, 5 * nq,
              cache.hits(), cache.misses());
  // The surface's largest move alone (up to 0.6 mm an update) voided them all; now the far
  // faces' bound (the surface's move against the outer margin, 2 slacks = 1 mm) lets most last two updates.
  EXPECT_GT(hits_still, 5 * nq * 3 / 5);
  EXPECT_GT(cache.misses(), nq + 10);       // the rising bump sent queries near it back to the tree
}

TEST(ClosestPoint, BorderFacesAreReported) {
  const Mesh g = test::make_grid(6, 6, 1.0);
  const MeshSurface surf(g.V, g.F);
  EXPECT_TRUE(surf.touches_border(surf.closest(Eigen::Vector3d(0.2, 0.2, 1))));
  EXPECT_FALSE(surf.touches_border(surf.closest(Eigen::Vector3d(2.5, 2.4, 1))));
  EXPECT_NEAR(surf.normal_at(surf.closest(Eigen::Vector3d(2.5, 2.4, 1))).z(), 1.0, 1e-12);
}

TEST(MeshSurface, VertexWeightsBlendAtAHitAndMustMatchTheVertices) {
  Mesh g = test::make_grid(3, 3, 1.0);
  MeshSurface s(g.V, g.F);
  const SurfaceHit h = s.closest(Eigen::Vector3d(0.5, 0.25, 0.3));
  ASSERT_TRUE(h.valid());
  EXPECT_DOUBLE_EQ(s.weight_at(h), 1.0);  // no weights: full trust
  Eigen::VectorXd w = Eigen::VectorXd::LinSpaced(9, 0.1, 0.9);
  s.set_vertex_weights(w);
  double expected = 0;
  for (int k = 0; k < 3; ++k) expected += h.barycentric(k) * w(g.F(h.face, k));
  EXPECT_NEAR(s.weight_at(h), expected, 1e-12);
  EXPECT_GT(s.weight_at(h), 0.1);
  EXPECT_LT(s.weight_at(h), 0.9);
  EXPECT_THROW(s.set_vertex_weights(Eigen::VectorXd::Ones(8)), std::invalid_argument);
}

TEST(ClosestPoint, FacingSearchIsTheClosestAmongTheFacesThatFaceTheGivenWay) {
  // Against brute force over the faces that pass the normal filter, on a bumpy noisy head whose
  // faces turn every way, and radii that sometimes leave none.
  Mesh m = test::make_head(20, 36, 3, 0.3);
  test::add_noise(m, 0.5, 5);
  const MeshSurface surf(m.V, m.F);
  std::mt19937 rng(41);
  std::uniform_real_distribution<double> u(-130, 130), un(-1, 1);
  int found = 0, differs = 0;
  for (int t = 0; t < 200; ++t) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    const Eigen::Vector3d n = Eigen::Vector3d(un(rng), un(rng), un(rng)).normalized();
    const double min_cos = t % 2 ? 0.5 : 0.0, radius = t % 3 ? 60.0 : 15.0;
    double best = radius * radius;
    int bf = -1;
    for (int f = 0; f < m.num_faces(); ++f) {
      if (surf.face_normal(f).dot(n) < min_cos) continue;
      const double d = (p - closest_point_on_triangle(p, m.V.row(m.F(f, 0)), m.V.row(m.F(f, 1)), m.V.row(m.F(f, 2)))).squaredNorm();
      if (d < best) { best = d; bf = f; }
    }
    const SurfaceHit h = surf.closest_facing(p, n, min_cos, radius);
    ASSERT_EQ(h.valid(), bf >= 0) << "query " << t;
    if (!h.valid()) continue;
    ++found;
    EXPECT_NEAR(h.squared_distance, best, 1e-9 * (1 + best));
    EXPECT_GE(surf.face_normal(h.face).dot(n), min_cos);
    differs += surf.closest(p, radius).face != h.face;
  }
  EXPECT_GT(found, 50);
  EXPECT_GT(differs, 20);  // the filter changed the answer often: the test is not the plain search's
}

TEST(ClosestPoint, FacingSearchFindsTheSkinPastANearerSheetThatFacesAway) {
  // A lid's skin (facing +z) over the underside of its curl (1 mm below, facing -z): a point
  // 0.3 mm above the underside, on skin facing +z, belongs to the upper sheet 0.7 mm away.
  Mesh top = test::make_grid(8, 8, 1.0);
  const MeshSurface probe(top.V, top.F);
  const double up = probe.face_normal(0).z() > 0 ? 1.0 : -1.0;  // the grid's own winding
  Mesh both = top;
  const int nv = top.num_vertices();
  both.V.conservativeResize(2 * nv, 3);
  both.V.bottomRows(nv) = top.V;
  both.V.bottomRows(nv).col(2).array() -= up * 1.0;
  both.F.conservativeResize(2 * top.F.rows(), 3);
  for (Eigen::Index f = 0; f < top.F.rows(); ++f)
    both.F.row(top.F.rows() + f) << top.F(f, 0) + nv, top.F(f, 2) + nv, top.F(f, 1) + nv;  // wound the other way
  const MeshSurface surf(both.V, both.F);
  const Eigen::Vector3d p(3.3, 4.6, -up * 0.7), skin(0, 0, up);
  const SurfaceHit plain = surf.closest(p);
  ASSERT_TRUE(plain.valid());
  EXPECT_NEAR(std::sqrt(plain.squared_distance), 0.3, 1e-12);
  EXPECT_LT(surf.face_normal(plain.face).dot(skin), -0.99) << "the plain search finds the underside";
  const SurfaceHit h = surf.closest_facing(p, skin, 0.5, 5.0);
  ASSERT_TRUE(h.valid());
  EXPECT_NEAR(std::sqrt(h.squared_distance), 0.7, 1e-12);
  EXPECT_LT((h.point - Eigen::Vector3d(3.3, 4.6, 0.0)).norm(), 1e-12);
  EXPECT_FALSE(surf.closest_facing(p, skin, 0.5, 0.6).valid()) << "nor beyond the radius";
}
