// Discrete differential operators on a triangle mesh.
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <Eigen/SparseCore>

namespace superpose {

using SparseMatrix = Eigen::SparseMatrix<double>;

// #V by #V cotangent Laplacian L (symmetric, negative semi-definite):
//   L_ij = (cot a_ij + cot b_ij) / 2 for an edge ij, L_ii = -sum_j L_ij.
// Cotangents are clamped to [-clamp, clamp] so a sliver triangle cannot dominate.
SparseMatrix cotangent_laplacian(const RowMatrix3d& V, const RowMatrix3i& F, double clamp = 1e3);

// #V by #V diagonal lumped (barycentric) mass matrix: a third of each incident triangle's area.
SparseMatrix mass_matrix(const RowMatrix3d& V, const RowMatrix3i& F);

// #V by #V graph Laplacian with unit edge weights (L_ii = -degree), for meshes with bad triangles.
SparseMatrix uniform_laplacian(int num_vertices, const RowMatrix3i& F);

}  // namespace superpose
