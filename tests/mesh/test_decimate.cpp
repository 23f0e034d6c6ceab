#include "superpose/mesh/closest_point.hpp"
#include "superpose/mesh/decimate.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/topology.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <tuple>

using namespace superpose;

namespace {
using Key = std::tuple<double, double, double>;
Key key(const RowMatrix3d& V, int v) { return {V(v, 0), V(v, 1), V(v, 2)}; }
}  // namespace

// A dense, noisy, holed scan reduced to three times its spacing: the samples kept are the scan's
// own (bit for bit), its rims stay rims, no face turns over, and its surface stays within the noise.
TEST(Decimate, ReducesADenseNoisyScanToTheSpacingAndKeepsItsSamplesRimsAndOrientation) {
  const double radius = 40.0;
  Mesh scan = test::make_sphere(radius, 5);  // 10242 vertices, 1.4 mm edges
  const double sigma = 0.1;
  test::add_noise(scan, sigma, 3);
  test::cut_hole(scan, Eigen::Vector3d(0, 0, radius), 12.0);
  test::cut_hole(scan, Eigen::Vector3d(radius, 0, 0), 6.0);
  const double edge = median_edge_length(scan.V, scan.F);
  const double spacing = 3.0 * edge;
  DecimateReport r;
  const Mesh out = decimate_to_spacing(scan, spacing, &r);
  EXPECT_EQ(r.vertices_before, scan.num_vertices());
  EXPECT_EQ(r.vertices_after, out.num_vertices());
  EXPECT_EQ(r.faces_after, out.num_faces());
  EXPECT_EQ(r.vertices_locked, 0);
  // Edges of about the spacing: about 9 times fewer vertices (a little more along the rims, which
  // only thin out along themselves) and a median edge within the bounds (4/5 and 4/3 of it).
  EXPECT_LT(r.vertices_after, r.vertices_before / 6);
  EXPECT_GT(r.vertices_after, r.vertices_before / 14);
  EXPECT_NEAR(r.median_edge_after, median_edge_length(out.V, out.F), 1e-12);
  EXPECT_GE(r.median_edge_after, 0.8 * spacing);
  EXPECT_LE(r.median_edge_after, 4.0 / 3.0 * spacing);

  std::map<Key, int> original;
  for (int v = 0; v < scan.num_vertices(); ++v) original[key(scan.V, v)] = v;
  const std::vector<bool> border_in = boundary_vertices(scan.num_vertices(), scan.F);
  const std::vector<bool> border_out = boundary_vertices(out.num_vertices(), out.F);
  int moved = 0, border_from_inside = 0;
  for (int v = 0; v < out.num_vertices(); ++v) {
    const auto it = original.find(key(out.V, v));
    if (it == original.end()) {
      ++moved;
      continue;
    }
    if (border_out[static_cast<size_t>(v)] && !border_in[static_cast<size_t>(it->second)]) ++border_from_inside;
  }
  EXPECT_EQ(moved, 0);
  EXPECT_EQ(border_from_inside, 0);
  const TopologyReport before = check_topology(scan), after = check_topology(out);
  EXPECT_EQ(before.num_boundary_loops, 2);
  EXPECT_EQ(after.num_boundary_loops, 2);  // both holes
  EXPECT_TRUE(after.manifold());
  EXPECT_EQ(after.num_degenerate_faces, 0);

  // Orientation: each face's normal against the input's normal at its first vertex.
  const RowMatrix3d Nf = face_normals(out.V, out.F);
  int flipped = 0, tilted = 0;
  for (int f = 0; f < out.num_faces(); ++f) {
    const double c = Nf.row(f).dot(scan.N.row(original.at(key(out.V, out.F(f, 0)))));
    flipped += c <= 0 ? 1 : 0;
    tilted += c < std::cos(45.0 * M_PI / 180.0) ? 1 : 0;
  }
  EXPECT_EQ(flipped, 0);
  EXPECT_LT(tilted, out.num_faces() / 100);

  // The scan's samples lie on the reduced surface within the noise: the kept vertices interpolate
  // noisy samples, so a dropped one is about sigma * sqrt(1 + 1/3) off, plus the chords' sagitta
  // (edge^2 / 8R: 0.05 mm at the spacing, 0.09 at the longest edge allowed).
  const MeshSurface surface(out.V, out.F);
  double sum2 = 0, worst = 0;
  int counted = 0;
  for (int v = 0; v < scan.num_vertices(); ++v) {
    if (border_in[static_cast<size_t>(v)]) continue;
    const double d = std::sqrt(surface.closest(scan.vertex(v)).squared_distance);
    sum2 += d * d;
    worst = std::max(worst, d);
    ++counted;
  }
  const double rms = std::sqrt(sum2 / counted);
  EXPECT_LT(rms, 1.5 * sigma);
  EXPECT_GT(rms, 0.5 * sigma);  // the noise is still the scanner's, not smoothed away
  EXPECT_LT(worst, 6.0 * sigma + 0.1);

  // Deterministic.
  const Mesh again = decimate_to_spacing(scan, spacing);
  EXPECT_TRUE(again.V == out.V);
  EXPECT_TRUE(again.F == out.F);
}

TEST(Decimate, LeavesAMeshAloneWithoutASpacingOrWithoutShorterEdges) {
  const Mesh grid = test::make_grid(20, 20, 2.0);
  for (double spacing : {0.0, -1.0}) {
    DecimateReport r;
    const Mesh out = decimate_to_spacing(grid, spacing, &r);
    EXPECT_TRUE(out.V == grid.V);
    EXPECT_TRUE(out.F == grid.F);
    EXPECT_EQ(r.vertices_after, r.vertices_before);
  }
  // Every edge is at least 2 mm long: nothing is shorter than a 1.9 mm spacing.
  const Mesh out = decimate_to_spacing(grid, 1.9);
  EXPECT_EQ(out.num_vertices(), grid.num_vertices());
  EXPECT_EQ(out.num_faces(), grid.num_faces());
  // ... and a spacing past the cells' size reduces it.
  EXPECT_LT(decimate_to_spacing(grid, 4.5).num_vertices(), grid.num_vertices() / 2);
}

// Normals the scan came with stay with their vertices; where the scan is not a manifold (a third
// face on an edge) its vertices and faces are kept as they are, and counted.
TEST(Decimate, KeepsTheScansNormalsAndLeavesNonManifoldEdgesAlone) {
  Mesh grid = test::make_grid(30, 30, 1.0);
  test::add_noise(grid, 0.05, 9);  // recomputes N: each vertex its own normal
  const int nv = grid.num_vertices();
  grid.V.conservativeResize(nv + 1, 3);
  grid.V.row(nv) << 0.5, 0.5, 3.0;
  grid.N.conservativeResize(nv + 1, 3);
  grid.N.row(nv) << 0, 0, 1;
  grid.F.conservativeResize(grid.num_faces() + 1, 3);
  // A third face on an inside edge of the grid: the edge of vertices 31 and 32 (row 1, the
  // second and third of it), between cells above and below.
  grid.F.row(grid.num_faces() - 1) << 31, 32, nv;
  DecimateReport r;
  const Mesh out = decimate_to_spacing(grid, 2.5, &r);
  EXPECT_EQ(r.vertices_locked, 2);
  EXPECT_LT(out.num_vertices(), nv / 2);
  int fin = 0;  // the third face, still there
  for (int f = 0; f < out.num_faces(); ++f)
    for (int k = 0; k < 3; ++k) fin += out.V.row(out.F(f, k)) == grid.V.row(nv) ? 1 : 0;
  EXPECT_EQ(fin, 1);
  ASSERT_EQ(out.N.rows(), out.V.rows());
  std::map<Key, int> original;
  for (int v = 0; v < grid.num_vertices(); ++v) original[key(grid.V, v)] = v;
  int wrong = 0;
  for (int v = 0; v < out.num_vertices(); ++v) {
    const auto it = original.find(key(out.V, v));
    wrong += it == original.end() || out.N.row(v) != grid.N.row(it->second) ? 1 : 0;
  }
  EXPECT_EQ(wrong, 0);
}
