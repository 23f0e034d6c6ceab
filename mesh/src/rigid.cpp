#include "superpose/mesh/rigid.hpp"

#include <cmath>

namespace superpose {

RigidTransform RigidTransform::from_matrix(const Eigen::Matrix4d& m) {
  RigidTransform T;
  const Eigen::Matrix3d sr = m.topLeftCorner<3, 3>();
  const double det = sr.determinant();
  T.scale = det > 0 ? std::cbrt(det) : 1.0;
  T.rotation = sr / T.scale;
  T.translation = m.topRightCorner<3, 1>();
  return T;
}

Eigen::Matrix4d RigidTransform::matrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = scale * rotation;
  m.topRightCorner<3, 1>() = translation;
  return m;
}

RowMatrix3d RigidTransform::apply(const RowMatrix3d& P) const {
  RowMatrix3d out(P.rows(), 3);
  const Eigen::Matrix3d sr = scale * rotation;
  for (Eigen::Index i = 0; i < P.rows(); ++i) out.row(i) = (sr * P.row(i).transpose() + translation).transpose();
  return out;
}

RowMatrix3d RigidTransform::apply_to_normals(const RowMatrix3d& N) const {
  RowMatrix3d out(N.rows(), 3);
  for (Eigen::Index i = 0; i < N.rows(); ++i) out.row(i) = (rotation * N.row(i).transpose()).transpose();
  return out;
}

RigidTransform RigidTransform::inverse() const {
  RigidTransform inv;
  inv.rotation = rotation.transpose();
  inv.scale = 1.0 / scale;
  inv.translation = -(inv.scale * (inv.rotation * translation));
  return inv;
}

RigidTransform RigidTransform::operator*(const RigidTransform& o) const {
  RigidTransform r;
  r.rotation = rotation * o.rotation;
  r.scale = scale * o.scale;
  r.translation = scale * (rotation * o.translation) + translation;
  return r;
}

void transform_mesh(Mesh& mesh, const RigidTransform& T) {
  mesh.V = T.apply(mesh.V);
  if (mesh.N.rows() > 0) mesh.N = T.apply_to_normals(mesh.N);
}

TransformDifference transform_difference(const RigidTransform& A, const RigidTransform& B, const RowMatrix3d& P) {
  TransformDifference d;
  if (P.rows() == 0) return d;
  double sum = 0;
  for (Eigen::Index i = 0; i < P.rows(); ++i) {
    const Eigen::Vector3d p = P.row(i).transpose();
    const double e = (A.apply(p) - B.apply(p)).norm();
    sum += e;
    d.max = std::max(d.max, e);
  }
  d.mean = sum / static_cast<double>(P.rows());
  return d;
}

}  // namespace superpose
