#include "superpose/mesh/laplacian.hpp"

#include "superpose/mesh/geometry.hpp"

#include <algorithm>
#include <vector>

namespace superpose {

SparseMatrix cotangent_laplacian(const RowMatrix3d& V, const RowMatrix3i& F, double clamp) {
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<size_t>(F.rows()) * 12);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int i = F(f, k), j = F(f, (k + 1) % 3), o = F(f, (k + 2) % 3);
      const Eigen::Vector3d a = V.row(i) - V.row(o), b = V.row(j) - V.row(o);
      const double cross = a.cross(b).norm();
      double cot = cross > 1e-300 ? a.dot(b) / cross : 0.0;
      cot = std::clamp(cot, -clamp, clamp);
      const double w = 0.5 * cot;
      t.emplace_back(i, j, w);
      t.emplace_back(j, i, w);
      t.emplace_back(i, i, -w);
      t.emplace_back(j, j, -w);
    }
  }
  SparseMatrix L(V.rows(), V.rows());
  L.setFromTriplets(t.begin(), t.end());
  return L;
}

SparseMatrix mass_matrix(const RowMatrix3d& V, const RowMatrix3i& F) {
  const Eigen::VectorXd a = vertex_areas(V, F);
  SparseMatrix M(V.rows(), V.rows());
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<size_t>(a.size()));
  for (Eigen::Index i = 0; i < a.size(); ++i) t.emplace_back(i, i, a(i));
  M.setFromTriplets(t.begin(), t.end());
  return M;
}

SparseMatrix uniform_laplacian(int num_vertices, const RowMatrix3i& F) {
  const VertexAdjacency adj = vertex_adjacency(num_vertices, F);
  std::vector<Eigen::Triplet<double>> t;
  for (int v = 0; v < num_vertices; ++v) {
    const int b = adj.offsets[static_cast<size_t>(v)], e = adj.offsets[static_cast<size_t>(v) + 1];
    for (int k = b; k < e; ++k) t.emplace_back(v, adj.neighbours[static_cast<size_t>(k)], 1.0);
    t.emplace_back(v, v, -static_cast<double>(e - b));
  }
  SparseMatrix L(num_vertices, num_vertices);
  L.setFromTriplets(t.begin(), t.end());
  return L;
}

}  // namespace superpose
