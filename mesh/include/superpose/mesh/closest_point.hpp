// Exact closest points on triangles and on triangle meshes (an AABB tree over the faces).
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <Eigen/Core>
#include <vector>

namespace superpose {

// Closest point to p on triangle (a, b, c). Returns the point; `bary` gets its barycentric
// coordinates (u, v, w) with point = u a + v b + w c, u + v + w = 1, all >= 0. Degenerate
// triangles are handled (the closest point on their edges).
Eigen::Vector3d closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                          const Eigen::Vector3d& c, Eigen::Vector3d* bary = nullptr);

// Where a query landed on a surface.
struct SurfaceHit {
  int face = -1;                         // -1: no face within the search radius (or empty mesh)
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  Eigen::Vector3d barycentric = Eigen::Vector3d::Zero();
  double squared_distance = 0.0;
  bool valid() const { return face >= 0; }
};

// Closest-point queries against a fixed triangle mesh. Builds a bounding-volume hierarchy once;
// queries are exact and thread-safe. Keeps its own copy of positions and faces.
class MeshSurface {
 public:
  MeshSurface() = default;
  MeshSurface(const RowMatrix3d& V, const RowMatrix3i& F);

  // New positions for the same faces (a deforming model): normals and the hierarchy's boxes are
  // refitted, the topology (borders, tree structure) is kept. Cheaper than rebuilding.
  void update_positions(const RowMatrix3d& V);

  // Closest point on the mesh to p; when max_distance > 0, faces farther than it are skipped and
  // an invalid hit is returned if none is within it. `hint_face` (optional, e.g. the face this
  // query landed on last time) is tested first and bounds the search: the answer is the same as
  // without it, only found sooner when the hint is close.
  SurfaceHit closest(const Eigen::Vector3d& p, double max_distance = -1.0, int hint_face = -1) const;

  // Closest points for every row of Q in parallel (threads: 0 = all hardware threads).
  std::vector<SurfaceHit> closest_all(const RowMatrix3d& Q, double max_distance = -1.0, int threads = 0) const;

  // Interpolated unit normal at a hit (area-weighted vertex normals, barycentric blend).
  Eigen::Vector3d normal_at(const SurfaceHit& hit) const;
  // The face normal of the hit's triangle.
  Eigen::Vector3d face_normal(int face) const { return face_normals_.row(face).transpose(); }

  // True when the hit's triangle has a vertex on a border or hole.
  bool touches_border(const SurfaceHit& hit) const;
  // True when the closest point lies on a border edge (or border vertex): the query point is
  // beyond the surface's border or over a hole, so the pair is not a real correspondence.
  bool on_border(const SurfaceHit& hit) const;

  const RowMatrix3d& vertices() const { return V_; }
  const RowMatrix3i& faces() const { return F_; }
  const RowMatrix3d& vertex_normals() const { return vertex_normals_; }
  const std::vector<bool>& border_vertices() const { return border_; }
  bool empty() const { return F_.rows() == 0; }

 private:
  struct Node {
    Eigen::Vector3d lo, hi;
    int left = -1, right = -1;  // children, or -1 for a leaf
    int begin = 0, end = 0;     // leaf range in order_
  };
  int build(int begin, int end, const std::vector<Eigen::Vector3d>& centroids);
  void refit(int node);

  RowMatrix3d V_;
  RowMatrix3i F_;
  RowMatrix3d face_normals_;
  RowMatrix3d vertex_normals_;
  std::vector<bool> border_;
  std::vector<unsigned char> border_edges_;  // per face: bit k set when edge (k, k+1) is a border edge
  std::vector<int> order_;
  std::vector<Node> nodes_;
};

}  // namespace superpose
