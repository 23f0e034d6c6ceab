// Exact closest points on triangles and on triangle meshes (an AABB tree over the faces).
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <Eigen/Core>
#include <cstdint>
#include <limits>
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

class MeshSurface;

// Per-query memory for repeated closest-point searches whose queries (or surface) move a little
// between calls, as in an ICP loop. For each query it keeps every face within a margin (`slack`)
// of the distance to the closest face, where the query was then. As long as the query plus the
// surface have moved less than the margin allows, the closest face is provably among those, so a
// handful of triangle tests replace the tree search; otherwise the tree is searched and the entry
// rebuilt. The surface's motion is bounded locally: the entry also keeps the smallest subtree of
// the search hierarchy that holds every face within a wider margin (kOuterSlacks more slacks); an
// unlisted face in it is bounded by that subtree's own motion, any other by the surface's
// largest move. So a few fast vertices elsewhere (a field's noisy border) do not void every
// entry: on ict-dev the scan-to-model searches took a fifth less time (docs/benchmarks.md).
// The answer is always exactly MeshSurface::closest's (same face, point and distance; ties to
// the lower face index), only the time differs. One cache per (surface, query set).
class ClosestPointCache {
 public:
  explicit ClosestPointCache(double slack = 0.25) : slack_(slack) {}
  double slack() const { return slack_; }
  // Statistics since construction: queries answered from the cache and by a tree search.
  long long hits() const;
  long long misses() const;

 private:
  friend class MeshSurface;
  static constexpr int kCapacity = 12;  // candidate faces kept per query (more: not cached)
  static constexpr double kOuterSlacks = 2.0;  // the wider margin, in slacks (1 mm at the model's 0.5)
  struct Entry {
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    double radius = -1.0;   // every face within it of `centre` (at `motion`) is in `faces`; < 0: none
    double motion = 0.0;    // the surface's motion odometer when the entry was built
    double outer = 0.0;        // every face within it of `centre` then was in subtree `node`
    int node = 0;
    double node_motion = 0.0;  // that subtree's motion odometer then
    int count = 0;
    int hint = -1;          // the last closest face
    unsigned hits = 0, misses = 0;
    int faces[kCapacity];
  };
  void prepare(const MeshSurface& surface, size_t queries);
  double slack_;
  std::uint64_t surface_id_ = 0;
  std::vector<Entry> entries_;
};

// A surface identity for ClosestPointCache: unique per constructed surface; a copy is a new
// surface (its positions may diverge), a move keeps the identity.
class SurfaceId {
 public:
  SurfaceId();
  SurfaceId(const SurfaceId&) : SurfaceId() {}
  SurfaceId(SurfaceId&&) noexcept = default;
  SurfaceId& operator=(const SurfaceId&) { *this = SurfaceId(); return *this; }
  SurfaceId& operator=(SurfaceId&&) noexcept = default;
  std::uint64_t value() const { return value_; }

 private:
  std::uint64_t value_ = 0;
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
  // Upper bound on how far any point of the surface has moved since construction (the sum over
  // update_positions calls of the largest vertex move); ClosestPointCache relies on it.
  double motion() const { return motion_; }
  // Identifies this surface's topology (new for every constructed surface, kept by update_positions).
  std::uint64_t id() const { return id_.value(); }

  // Closest point on the mesh to p; when max_distance > 0, faces farther than it are skipped and
  // an invalid hit is returned if none is within it. `hint_face` (optional, e.g. the face this
  // query landed on last time) is tested first and bounds the search: the answer is the same as
  // without it, only found sooner when the hint is close.
  SurfaceHit closest(const Eigen::Vector3d& p, double max_distance = -1.0, int hint_face = -1) const;
  // The same answer, for query number `query` of a repeated search (see ClosestPointCache). Call
  // prepare_cache first (sizes the cache for this surface, clears it if it was another's); calls
  // for different queries may then run in parallel.
  void prepare_cache(ClosestPointCache& cache, size_t queries) const { cache.prepare(*this, queries); }
  SurfaceHit closest(const Eigen::Vector3d& p, double max_distance, ClosestPointCache& cache, size_t query) const;

  // Closest point among the faces whose normal n_f has n_f . n >= min_cos (n a unit vector), within
  // max_distance (> 0): the closest skin that faces the way the query's surface does, past a nearer
  // sheet that faces away (the inside of a lid or a lip seen from the skin in front of it).
  SurfaceHit closest_facing(const Eigen::Vector3d& p, const Eigen::Vector3d& n, double min_cos, double max_distance) const;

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

  // How far each vertex's position is to be trusted, in [0, 1] (a scan's ragged border rings get
  // less); empty (the default): all 1. weight_at blends them at a hit by its barycentric weights.
  // Throws std::invalid_argument unless there is one weight a vertex (or none).
  void set_vertex_weights(Eigen::VectorXd weights);
  const Eigen::VectorXd& vertex_weights() const { return weights_; }
  double weight_at(const SurfaceHit& hit) const;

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
  // Faces collected by a search for a ClosestPointCache entry.
  struct NearFaces {
    static constexpr int kCollect = 64;
    int face[kCollect];
    double dist[kCollect];
    int count = 0;
    bool overflow = false;
    double reach = 0.0;  // squared: every face within it was collected (unless overflow)
    void add(int f, double d, double reach_now);
  };
  struct Facing {  // closest_facing's filter: faces with normal . normal >= min_cos
    Eigen::Vector3d normal;
    double min_cos;
  };
  SurfaceHit search(const Eigen::Vector3d& p, double max2, int hint, double slack, NearFaces* near,
                    const Facing* facing = nullptr) const;
  double try_face(const Eigen::Vector3d& p, int f, SurfaceHit& best, double& best_d,
                  double beyond = std::numeric_limits<double>::infinity()) const;
  int build(int begin, int end, const std::vector<Eigen::Vector3d>& centroids);
  double refit(int node, const Eigen::VectorXd* moves);
  double fit_leaf(Node& n, const Eigen::VectorXd* moves) const;
  // The deepest node whose subtree holds every face within r of c (the root when none does).
  int enclosing_node(const Eigen::Vector3d& c, double r) const;

  RowMatrix3d V_;
  RowMatrix3i F_;
  RowMatrix3d face_normals_;
  RowMatrix3d vertex_normals_;
  std::vector<bool> border_;
  Eigen::VectorXd weights_;
  std::vector<unsigned char> border_edges_;  // per face: bit k set when edge (k, k+1) is a border edge
  std::vector<int> order_;
  std::vector<Node> nodes_;
  double motion_ = 0.0;
  // Per node: the sum over update_positions calls of the largest move of a vertex of its faces,
  // an upper bound on how far any point of its faces has moved since construction.
  std::vector<double> node_motion_;
  SurfaceId id_;
};

}  // namespace superpose
