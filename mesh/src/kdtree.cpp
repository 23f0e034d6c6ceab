#include "superpose/mesh/kdtree.hpp"

#include "superpose/mesh/errors.hpp"

#include <flann/flann.hpp>

namespace superpose {

struct KdTree::Impl {
  std::vector<float> data;  // FLANN's matrix points into this
  std::unique_ptr<flann::Index<flann::L2_Simple<float>>> index;
  int n = 0;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // points are stored relative to their centroid
  void to_float(const Eigen::Vector3d& q, float* out) const {
    for (int k = 0; k < 3; ++k) out[k] = static_cast<float>(q(k) - offset(k));
  }
};

KdTree::KdTree(const RowMatrix3d& points, int leaf_size) : impl_(std::make_unique<Impl>()) {
  impl_->n = static_cast<int>(points.rows());
  if (impl_->n == 0) return;
  impl_->offset = points.colwise().mean().transpose();
  impl_->data.resize(static_cast<size_t>(impl_->n) * 3);
  for (int i = 0; i < impl_->n; ++i) impl_->to_float(points.row(i).transpose(), &impl_->data[static_cast<size_t>(i) * 3]);
  flann::Matrix<float> m(impl_->data.data(), static_cast<size_t>(impl_->n), 3);
  impl_->index = std::make_unique<flann::Index<flann::L2_Simple<float>>>(m, flann::KDTreeSingleIndexParams(leaf_size));
  impl_->index->buildIndex();
}

KdTree::~KdTree() = default;
KdTree::KdTree(KdTree&&) noexcept = default;
KdTree& KdTree::operator=(KdTree&&) noexcept = default;

int KdTree::size() const { return impl_->n; }

int KdTree::nearest(const Eigen::Vector3d& q, double* squared_distance) const {
  if (impl_->n == 0) {
    if (squared_distance) *squared_distance = 0;
    return -1;
  }
  float qf[3];
  impl_->to_float(q, qf);
  int idx = -1;
  float d = 0;
  flann::Matrix<float> qm(qf, 1, 3);
  flann::Matrix<int> im(&idx, 1, 1);
  flann::Matrix<float> dm(&d, 1, 1);
  flann::SearchParams p(flann::FLANN_CHECKS_UNLIMITED);
  p.cores = 1;
  impl_->index->knnSearch(qm, im, dm, 1, p);
  if (squared_distance) *squared_distance = d;
  return idx;
}

void KdTree::knn(const Eigen::Vector3d& q, int k, std::vector<int>& indices, std::vector<double>& squared_distances) const {
  indices.clear();
  squared_distances.clear();
  if (impl_->n == 0 || k <= 0) return;
  k = std::min(k, impl_->n);
  float qf[3];
  impl_->to_float(q, qf);
  std::vector<int> idx(static_cast<size_t>(k));
  std::vector<float> d(static_cast<size_t>(k));
  flann::Matrix<float> qm(qf, 1, 3);
  flann::Matrix<int> im(idx.data(), 1, static_cast<size_t>(k));
  flann::Matrix<float> dm(d.data(), 1, static_cast<size_t>(k));
  flann::SearchParams p(flann::FLANN_CHECKS_UNLIMITED);
  p.cores = 1;
  p.sorted = true;
  impl_->index->knnSearch(qm, im, dm, static_cast<size_t>(k), p);
  indices = idx;
  squared_distances.assign(d.begin(), d.end());
}

void KdTree::nearest_all(const RowMatrix3d& queries, std::vector<int>& indices, std::vector<double>& squared_distances,
                         int threads) const {
  const auto nq = static_cast<size_t>(queries.rows());
  indices.assign(nq, -1);
  squared_distances.assign(nq, 0.0);
  if (impl_->n == 0 || nq == 0) return;
  std::vector<float> qf(nq * 3);
  for (size_t i = 0; i < nq; ++i) impl_->to_float(queries.row(static_cast<Eigen::Index>(i)).transpose(), &qf[i * 3]);
  std::vector<float> d(nq);
  flann::Matrix<float> qm(qf.data(), nq, 3);
  flann::Matrix<int> im(indices.data(), nq, 1);
  flann::Matrix<float> dm(d.data(), nq, 1);
  flann::SearchParams p(flann::FLANN_CHECKS_UNLIMITED);
  p.cores = threads;  // 0: FLANN picks (OpenMP)
  impl_->index->knnSearch(qm, im, dm, 1, p);
  for (size_t i = 0; i < nq; ++i) squared_distances[i] = d[i];
}

void KdTree::radius_search(const Eigen::Vector3d& q, double radius, std::vector<int>& indices) const {
  indices.clear();
  if (impl_->n == 0) return;
  float qf[3];
  impl_->to_float(q, qf);
  flann::Matrix<float> qm(qf, 1, 3);
  std::vector<std::vector<int>> idx;
  std::vector<std::vector<float>> d;
  flann::SearchParams p(flann::FLANN_CHECKS_UNLIMITED);
  p.cores = 1;
  impl_->index->radiusSearch(qm, idx, d, static_cast<float>(radius * radius), p);
  if (!idx.empty()) indices = idx[0];
}

}  // namespace superpose
