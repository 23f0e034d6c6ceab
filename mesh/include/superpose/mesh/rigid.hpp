// Rigid (optionally uniformly scaled) transforms: p' = s R p + t.
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace superpose {

struct RigidTransform {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  double scale = 1.0;

  static RigidTransform identity() { return {}; }
  // From a row-major 4x4 [sR t; 0 1]; the scale is recovered from the determinant.
  static RigidTransform from_matrix(const Eigen::Matrix4d& m);
  Eigen::Matrix4d matrix() const;

  Eigen::Vector3d apply(const Eigen::Vector3d& p) const { return scale * (rotation * p) + translation; }
  // Transforms every row of P.
  RowMatrix3d apply(const RowMatrix3d& P) const;
  // Rotates (no scale, no translation) every row of N: for normals.
  RowMatrix3d apply_to_normals(const RowMatrix3d& N) const;

  RigidTransform inverse() const;
  // (this * other)(p) = this(other(p)).
  RigidTransform operator*(const RigidTransform& other) const;
};

// Applies T to the mesh in place (positions and normals).
void transform_mesh(Mesh& mesh, const RigidTransform& T);

// Mean and max displacement |A(p) - B(p)| over the rows of P: how far two transforms disagree on
// a surface, in the units of P.
struct TransformDifference {
  double mean = 0.0;
  double max = 0.0;
};
TransformDifference transform_difference(const RigidTransform& A, const RigidTransform& B, const RowMatrix3d& P);

}  // namespace superpose
