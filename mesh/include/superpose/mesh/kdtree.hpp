// A k-d tree over 3D points (FLANN behind the interface).
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <memory>
#include <vector>

namespace superpose {

// Exact nearest-neighbour search over a fixed point set. Distances are returned squared, as FLANN
// computes them, and named so. Thread-safe for concurrent queries after construction.
class KdTree {
 public:
  // Copies the points; `points` may be freed afterwards. An empty set is allowed (queries return -1).
  explicit KdTree(const RowMatrix3d& points, int leaf_size = 10);
  ~KdTree();
  KdTree(KdTree&&) noexcept;
  KdTree& operator=(KdTree&&) noexcept;
  KdTree(const KdTree&) = delete;
  KdTree& operator=(const KdTree&) = delete;

  int size() const;

  // Index of the nearest point to q and its squared distance; -1 when the tree is empty.
  int nearest(const Eigen::Vector3d& q, double* squared_distance = nullptr) const;

  // The k nearest points, closest first (fewer when the set is smaller).
  void knn(const Eigen::Vector3d& q, int k, std::vector<int>& indices, std::vector<double>& squared_distances) const;

  // Nearest neighbour of every row of `queries` (#Q by 3): indices and squared distances, in parallel.
  void nearest_all(const RowMatrix3d& queries, std::vector<int>& indices, std::vector<double>& squared_distances,
                   int threads = 0) const;

  // Every point within `radius` of q (unordered).
  void radius_search(const Eigen::Vector3d& q, double radius, std::vector<int>& indices) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace superpose
