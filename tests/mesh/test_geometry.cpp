#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/laplacian.hpp"
#include "superpose/mesh/rigid.hpp"
#include "superpose/mesh/topology.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>
#include <map>
#include <stdexcept>

using namespace superpose;

TEST(Geometry, SphereNormalsPointOutwardAndAreaMatches) {
  const Mesh s = test::make_sphere(10.0, 4);
  double worst = 0;
  for (int i = 0; i < s.num_vertices(); ++i) worst = std::max(worst, (s.N.row(i) - s.V.row(i) / 10.0).norm());
  EXPECT_LT(worst, 1e-2);  // area weighting is not exactly radial next to the valence-5 vertices
  EXPECT_NEAR(surface_area(s.V, s.F), 4 * M_PI * 100, 4 * M_PI * 100 * 3e-3);
  const BoundingBox b = bounding_box(s.V);
  EXPECT_NEAR(b.min.x(), -10.0, 1e-9);
  EXPECT_NEAR(b.max.z(), 10.0, 1e-9);
}

TEST(Geometry, AreaWeightedNormalOfTwoUnequalFaces) {
  Mesh m;
  m.V.resize(4, 3);
  m.V << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 3;  // a big face in xz (area 1.5), small in xy (0.5)
  m.F.resize(2, 3);
  m.F << 0, 1, 2, 0, 3, 1;
  const RowMatrix3d N = vertex_normals(m.V, m.F);
  // Vertex 0: n = (0,0,1)*2*0.5 + (0,1,0)*2*1.5 normalised -> (0, 3, 1)/sqrt(10)
  EXPECT_NEAR(N(0, 1), 3 / std::sqrt(10.0), 1e-12);
  EXPECT_NEAR(N(0, 2), 1 / std::sqrt(10.0), 1e-12);
}

TEST(Laplacian, CotangentReproducesLinearFunctionsOnAFlatGridInterior) {
  Mesh g = test::make_grid(12, 9, 1.5);
  // Perturb interior vertices in-plane: cotangent weights stay linear-precise on a flat mesh.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  const auto border = boundary_vertices(g.num_vertices(), g.F);
  for (int i = 0; i < g.num_vertices(); ++i)
    if (!border[static_cast<size_t>(i)]) g.V.row(i) += Eigen::RowVector3d(u(rng), u(rng), 0);
  const SparseMatrix L = cotangent_laplacian(g.V, g.F);
  const Eigen::VectorXd f = 2.0 * g.V.col(0) - 3.0 * g.V.col(1) + Eigen::VectorXd::Constant(g.num_vertices(), 1.0);
  const Eigen::VectorXd Lf = L * f;
  for (int i = 0; i < g.num_vertices(); ++i)
    if (!border[static_cast<size_t>(i)]) {
      EXPECT_NEAR(Lf(i), 0.0, 1e-10) << "vertex " << i;
    }
  // Symmetric, rows sum to zero, mass sums to the area.
  EXPECT_NEAR((SparseMatrix(L.transpose()) - L).norm(), 0.0, 1e-12);
  EXPECT_NEAR((L * Eigen::VectorXd::Ones(g.num_vertices())).norm(), 0.0, 1e-10);
  const SparseMatrix M = mass_matrix(g.V, g.F);
  EXPECT_NEAR(M.sum(), surface_area(g.V, g.F), 1e-9);
}

TEST(Topology, GridBorderAndHoleAreFound) {
  Mesh g = test::make_grid(10, 10, 1.0);
  auto border = boundary_vertices(g.num_vertices(), g.F);
  EXPECT_EQ(std::count(border.begin(), border.end(), true), 36);
  EXPECT_FALSE(border[55]);
  test::cut_hole(g, Eigen::Vector3d(4.5, 4.5, 0), 1.0);
  const TopologyReport r = check_topology(g);
  EXPECT_EQ(r.num_boundary_loops, 2);
  EXPECT_TRUE(r.manifold());
}

TEST(Topology, BorderEdgeBitsMarkTheSidesNoOtherFaceShares) {
  // A grid with a hole, a fan of 40 thin faces around one vertex (past the pairwise matching's
  // bucket size, so it is sorted instead), and an edge three faces share (not a border).
  Mesh g = test::make_grid(8, 8, 1.0);
  test::cut_hole(g, Eigen::Vector3d(3.5, 3.5, 0), 1.0);
  const int base = g.num_vertices();
  std::vector<Eigen::RowVector3d> extra;
  std::vector<Eigen::RowVector3i> faces;
  for (Eigen::Index f = 0; f < g.F.rows(); ++f) faces.push_back(g.F.row(f));
  extra.push_back(Eigen::RowVector3d(20, 0, 0));  // the fan's centre
  for (int k = 0; k <= 40; ++k) extra.push_back(Eigen::RowVector3d(20 + std::cos(0.1 * k), std::sin(0.1 * k), 0));
  for (int k = 0; k < 40; ++k) faces.push_back(Eigen::RowVector3i(base, base + 1 + k, base + 2 + k));
  const int t = base + static_cast<int>(extra.size());
  extra.push_back(Eigen::RowVector3d(30, 0, 0));
  extra.push_back(Eigen::RowVector3d(31, 0, 0));
  for (int k = 0; k < 3; ++k) extra.push_back(Eigen::RowVector3d(30.5, 1, k));
  for (int k = 0; k < 3; ++k) faces.push_back(Eigen::RowVector3i(t, t + 1, t + 2 + k));
  RowMatrix3d V(base + static_cast<int>(extra.size()), 3);
  V.topRows(base) = g.V;
  for (size_t i = 0; i < extra.size(); ++i) V.row(base + static_cast<int>(i)) = extra[i];
  RowMatrix3i F(static_cast<int>(faces.size()), 3);
  for (size_t f = 0; f < faces.size(); ++f) F.row(static_cast<int>(f)) = faces[f];
  std::map<std::pair<int, int>, int> count;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) ++count[std::minmax(F(f, k), F(f, (k + 1) % 3))];
  const std::vector<unsigned char> bits = border_edge_bits(F);
  ASSERT_EQ(bits.size(), static_cast<size_t>(F.rows()));
  int borders = 0;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) {
      const bool expected = count[std::minmax(F(f, k), F(f, (k + 1) % 3))] == 1;
      EXPECT_EQ((bits[static_cast<size_t>(f)] >> k) & 1u, expected ? 1u : 0u) << "face " << f << " side " << k;
      borders += expected ? 1 : 0;
    }
  // The grid's outer border (28 sides) and hole, the fan's rim (40) and two spokes, and the six
  // free sides of the three faces on the shared edge.
  EXPECT_GT(borders, 28 + 40 + 2 + 6);
  RowMatrix3i bad = F;
  bad(0, 0) = -1;
  EXPECT_THROW(border_edge_bits(bad), std::invalid_argument);
}

TEST(Topology, LongestBorderLoopIsTheOuterBorderAndFloodFillStopsAtTheAllowedSet) {
  Mesh g = test::make_grid(10, 10, 1.0);
  test::cut_hole(g, Eigen::Vector3d(4.5, 4.5, 0), 1.0);  // an inner loop of 10 vertices
  const int nv = g.num_vertices();
  const auto outer = longest_border_loop(nv, g.F);
  const auto border = boundary_vertices(nv, g.F);
  EXPECT_EQ(std::count(outer.begin(), outer.end(), true), 36);
  EXPECT_EQ(std::count(border.begin(), border.end(), true), 46);
  for (int v = 0; v < nv; ++v) EXPECT_TRUE(!outer[static_cast<size_t>(v)] || border[static_cast<size_t>(v)]) << v;
  EXPECT_FALSE(outer[44]);  // a corner of the hole (grid vertex x 4, y 4)
  // From the left column, through the left three columns only.
  std::vector<bool> seeds(static_cast<size_t>(nv), false), allowed(static_cast<size_t>(nv), false);
  for (int v = 0; v < nv; ++v) {
    const double x = g.V(v, 0);
    seeds[static_cast<size_t>(v)] = x < 0.5 && g.V(v, 1) < 0.5;  // one seed, the corner
    allowed[static_cast<size_t>(v)] = x < 2.5;
  }
  const auto filled = flood_fill(seeds, allowed, g.F);
  EXPECT_EQ(std::count(filled.begin(), filled.end(), true), 30);
  EXPECT_EQ(filled, allowed);
  seeds.assign(static_cast<size_t>(nv), false);
  seeds[99] = true;  // outside the allowed set: nothing
  const auto none = flood_fill(seeds, allowed, g.F);
  EXPECT_EQ(std::count(none.begin(), none.end(), true), 0);
}

TEST(Topology, NonManifoldDuplicateAndDegenerateFacesAreCounted) {
  Mesh m = test::make_grid(3, 3, 1.0);
  // A third face on edge (0,1): a fin.
  m.V.conservativeResize(m.V.rows() + 1, 3);
  m.V.row(m.V.rows() - 1) << 0.5, 0, 1;
  m.F.conservativeResize(m.F.rows() + 3, 3);
  m.F.row(m.F.rows() - 3) << 0, 1, static_cast<int>(m.V.rows() - 1);
  m.F.row(m.F.rows() - 2) = m.F.row(0);  // duplicate
  m.F.row(m.F.rows() - 1) << 2, 2, 3;    // degenerate
  const TopologyReport r = check_topology(m);
  EXPECT_GE(r.num_non_manifold_edges, 1);
  EXPECT_FALSE(r.manifold());
  EXPECT_EQ(r.num_duplicate_faces, 1);
  EXPECT_EQ(r.num_degenerate_faces, 1);
}

TEST(Rigid, ComposeInverseAndMatrixRoundTrip) {
  std::mt19937 rng(3);
  const RigidTransform A = test::random_rigid(rng, 30, 50), B = test::random_rigid(rng, 30, 50);
  const Eigen::Vector3d p(1.5, -2.0, 3.25);
  EXPECT_LT(((A * B).apply(p) - A.apply(B.apply(p))).norm(), 1e-12);
  EXPECT_LT((A.inverse().apply(A.apply(p)) - p).norm(), 1e-12);
  RigidTransform S = A;
  S.scale = 2.5;
  const RigidTransform R = RigidTransform::from_matrix(S.matrix());
  EXPECT_NEAR(R.scale, 2.5, 1e-12);
  EXPECT_LT((R.apply(p) - S.apply(p)).norm(), 1e-10);
}

TEST(Geometry, MeanAndMedianEdgeLengthOfAKnownTriangle) {
  RowMatrix3d V(3, 3);
  V << 0, 0, 0, 3, 0, 0, 0, 4, 0;  // edges 3, 5, 4
  RowMatrix3i F(1, 3);
  F << 0, 1, 2;
  EXPECT_NEAR(mean_edge_length(V, F), 4.0, 1e-12);
  EXPECT_NEAR(median_edge_length(V, F), 3.0, 1e-12);  // the first edge of each face
  EXPECT_EQ(mean_edge_length(V, RowMatrix3i(0, 3)), 0.0);
}

TEST(Topology, RingsFromBorderCountInwardAndStopAtTheCap) {
  const int nx = 11, ny = 9;
  const Mesh g = test::make_grid(nx, ny, 1.0);
  const std::vector<int> ring = rings_from_border(g.num_vertices(), g.F, 3);
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const int expected = std::min({i, j, nx - 1 - i, ny - 1 - j, 3});
      EXPECT_EQ(ring[static_cast<size_t>(j * nx + i)], expected) << i << "," << j;
    }
  // A closed surface has no border: every vertex is at the cap.
  const Mesh s = test::make_sphere(10.0, 2);
  for (int r : rings_from_border(s.num_vertices(), s.F, 2)) EXPECT_EQ(r, 2);
}

TEST(Geometry, NeighbourPlaneHeightIsZeroOnAPlaneAndTheLiftOfARaisedVertex) {
  Mesh g = test::make_grid(9, 9, 1.0);
  Eigen::VectorXd h = neighbour_plane_height(g.V, g.F);
  EXPECT_LT(h.cwiseAbs().maxCoeff(), 1e-12);  // border vertices too: their neighbours lie in the plane
  const int centre = 4 * 9 + 4;
  g.V(centre, 2) = 0.3;
  h = neighbour_plane_height(g.V, g.F);
  EXPECT_NEAR(h(centre), 0.3, 1e-12);  // its own lift cannot tilt the plane of its (flat) neighbours
  // A neighbour's plane is lifted and tilted by the raised vertex: it sits below it by less than
  // the lift, more than nothing.
  EXPECT_GT(h(centre + 1), 0.01);
  EXPECT_LT(h(centre + 1), 0.15);
  // A vertex two rings away sees a flat neighbourhood.
  EXPECT_LT(h(centre + 3), 1e-12);
}
