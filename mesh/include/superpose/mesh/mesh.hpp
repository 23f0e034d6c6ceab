// The triangle mesh shared by every stage: template, scans, fitted shapes.
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

namespace superpose {

using RowMatrix3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using RowMatrix3i = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;
using RowMatrix2d = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

// A triangle mesh. Row-major so that a vertex is 3 contiguous doubles (cheap Eigen::Map views,
// FLANN and Ceres parameter blocks point straight into it).
//   V   #V by 3 positions (mm unless the session says otherwise)
//   F   #F by 3 vertex indices, counter-clockwise seen from outside
//   N   #V by 3 unit vertex normals, or empty
//   UV  #T by 2 texture coordinates and FUV #F by 3 indices into UV, both empty when the source has none
struct Mesh {
  RowMatrix3d V;
  RowMatrix3i F;
  RowMatrix3d N;
  RowMatrix2d UV;
  RowMatrix3i FUV;

  int num_vertices() const { return static_cast<int>(V.rows()); }
  int num_faces() const { return static_cast<int>(F.rows()); }
  bool has_normals() const { return N.rows() == V.rows() && N.rows() > 0; }
  bool has_uvs() const { return UV.rows() > 0 && FUV.rows() == F.rows(); }

  Eigen::Vector3d vertex(int i) const { return V.row(i).transpose(); }
};

// An axis-aligned box.
struct BoundingBox {
  Eigen::Vector3d min = Eigen::Vector3d::Zero();
  Eigen::Vector3d max = Eigen::Vector3d::Zero();
  Eigen::Vector3d extent() const { return max - min; }
  double diagonal() const { return extent().norm(); }
  Eigen::Vector3d center() const { return 0.5 * (min + max); }
};

}  // namespace superpose
