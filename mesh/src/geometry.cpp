#include "superpose/mesh/geometry.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

namespace superpose {

RowMatrix3d face_normals(const RowMatrix3d& V, const RowMatrix3i& F) {
  RowMatrix3d N(F.rows(), 3);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const Eigen::Vector3d a = V.row(F(f, 0)), b = V.row(F(f, 1)), c = V.row(F(f, 2));
    Eigen::Vector3d n = (b - a).cross(c - a);
    const double len = n.norm();
    N.row(f) = len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::Zero();
  }
  return N;
}

Eigen::VectorXd face_areas(const RowMatrix3d& V, const RowMatrix3i& F) {
  Eigen::VectorXd A(F.rows());
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const Eigen::Vector3d a = V.row(F(f, 0)), b = V.row(F(f, 1)), c = V.row(F(f, 2));
    A(f) = 0.5 * (b - a).cross(c - a).norm();
  }
  return A;
}

RowMatrix3d vertex_normals(const RowMatrix3d& V, const RowMatrix3i& F) {
  RowMatrix3d N = RowMatrix3d::Zero(V.rows(), 3);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const Eigen::Vector3d a = V.row(F(f, 0)), b = V.row(F(f, 1)), c = V.row(F(f, 2));
    const Eigen::RowVector3d n = (b - a).cross(c - a).transpose();  // length = 2 * area
    for (int k = 0; k < 3; ++k) N.row(F(f, k)) += n;
  }
  for (Eigen::Index v = 0; v < N.rows(); ++v) {
    const double len = N.row(v).norm();
    if (len > 0) N.row(v) /= len;
  }
  return N;
}

void compute_normals(Mesh& mesh) { mesh.N = vertex_normals(mesh.V, mesh.F); }

BoundingBox bounding_box(const RowMatrix3d& V) {
  BoundingBox box;
  if (V.rows() == 0) return box;
  box.min = V.colwise().minCoeff().transpose();
  box.max = V.colwise().maxCoeff().transpose();
  return box;
}

double surface_area(const RowMatrix3d& V, const RowMatrix3i& F) { return face_areas(V, F).sum(); }

double median_edge_length(const RowMatrix3d& V, const RowMatrix3i& F) {
  if (F.rows() == 0) return 0.0;
  std::vector<double> len;
  len.reserve(static_cast<size_t>(F.rows()));
  for (Eigen::Index f = 0; f < F.rows(); ++f) len.push_back((V.row(F(f, 0)) - V.row(F(f, 1))).norm());
  auto mid = len.begin() + static_cast<std::ptrdiff_t>(len.size() / 2);
  std::nth_element(len.begin(), mid, len.end());
  return *mid;
}

double mean_edge_length(const RowMatrix3d& V, const RowMatrix3i& F) {
  if (F.rows() == 0) return 0.0;
  double sum = 0;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) sum += (V.row(F(f, k)) - V.row(F(f, (k + 1) % 3))).norm();
  return sum / (3.0 * static_cast<double>(F.rows()));
}

Eigen::VectorXd neighbour_plane_height(const RowMatrix3d& V, const RowMatrix3i& F) {
  const int nv = static_cast<int>(V.rows());
  const VertexAdjacency adj = vertex_adjacency(nv, F);
  Eigen::VectorXd h = Eigen::VectorXd::Zero(nv);
  for (int i = 0; i < nv; ++i) {
    const int b = adj.offsets[static_cast<size_t>(i)], e = adj.offsets[static_cast<size_t>(i) + 1];
    if (e - b < 3) continue;
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (int k = b; k < e; ++k) c += V.row(adj.neighbours[static_cast<size_t>(k)]).transpose();
    c /= static_cast<double>(e - b);
    Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
    for (int k = b; k < e; ++k) {
      const Eigen::Vector3d d = V.row(adj.neighbours[static_cast<size_t>(k)]).transpose() - c;
      C += d * d.transpose();
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
    es.computeDirect(C);
    const Eigen::Vector3d n = es.eigenvectors().col(0);  // the smallest spread: the plane's normal
    h(i) = std::abs(n.dot(V.row(i).transpose() - c));
  }
  return h;
}

Eigen::VectorXd vertex_areas(const RowMatrix3d& V, const RowMatrix3i& F) {
  Eigen::VectorXd A = Eigen::VectorXd::Zero(V.rows());
  const Eigen::VectorXd fa = face_areas(V, F);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) A(F(f, k)) += fa(f) / 3.0;
  return A;
}

VertexFaceAdjacency vertex_face_adjacency(int num_vertices, const RowMatrix3i& F) {
  VertexFaceAdjacency adj;
  adj.offsets.assign(static_cast<size_t>(num_vertices) + 1, 0);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) ++adj.offsets[static_cast<size_t>(F(f, k)) + 1];
  for (size_t i = 1; i < adj.offsets.size(); ++i) adj.offsets[i] += adj.offsets[i - 1];
  adj.faces.resize(static_cast<size_t>(adj.offsets.back()));
  std::vector<int> fill(adj.offsets.begin(), adj.offsets.end() - 1);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) adj.faces[static_cast<size_t>(fill[static_cast<size_t>(F(f, k))]++)] = static_cast<int>(f);
  return adj;
}

VertexAdjacency vertex_adjacency(int num_vertices, const RowMatrix3i& F) {
  std::vector<std::vector<int>> nb(static_cast<size_t>(num_vertices));
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int a = F(f, k), b = F(f, (k + 1) % 3);
      nb[static_cast<size_t>(a)].push_back(b);
      nb[static_cast<size_t>(b)].push_back(a);
    }
  VertexAdjacency adj;
  adj.offsets.reserve(static_cast<size_t>(num_vertices) + 1);
  adj.offsets.push_back(0);
  for (auto& n : nb) {
    std::sort(n.begin(), n.end());
    n.erase(std::unique(n.begin(), n.end()), n.end());
    adj.neighbours.insert(adj.neighbours.end(), n.begin(), n.end());
    adj.offsets.push_back(static_cast<int>(adj.neighbours.size()));
  }
  return adj;
}

}  // namespace superpose
