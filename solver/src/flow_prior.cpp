#include "superpose/solver/flow_prior.hpp"

#include "superpose/mesh/geometry.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

namespace superpose::solver {
namespace {

constexpr float kEmpty = -std::numeric_limits<float>::infinity();

// Bilinear sample of a float image at (u, v) (pixel centres at integers); false outside.
bool sample(const cv::Mat& img, double u, double v, int channel, double& out) {
  if (!(u >= 0 && v >= 0 && u <= img.cols - 1 && v <= img.rows - 1)) return false;
  const int x = std::min(static_cast<int>(u), img.cols - 2 < 0 ? 0 : img.cols - 2);
  const int y = std::min(static_cast<int>(v), img.rows - 2 < 0 ? 0 : img.rows - 2);
  const double a = u - x, b = v - y;
  const int ch = img.channels();
  auto at = [&](int yy, int xx) { return static_cast<double>(img.ptr<float>(std::min(yy, img.rows - 1))[std::min(xx, img.cols - 1) * ch + channel]); };
  out = (1 - a) * (1 - b) * at(y, x) + a * (1 - b) * at(y, x + 1) + (1 - a) * b * at(y + 1, x) + a * b * at(y + 1, x + 1);
  return std::isfinite(out);
}

bool mask_at(const cv::Mat& m, double u, double v) {
  const int x = static_cast<int>(std::lround(u)), y = static_cast<int>(std::lround(v));
  return x >= 0 && y >= 0 && x < m.cols && y < m.rows && m.at<unsigned char>(y, x) != 0;
}

// Per pixel, the largest front coordinate of the surface (z-buffer), kEmpty where there is none.
cv::Mat rasterise(const RowMatrix3d& V, const RowMatrix3i& F, const Eigen::Vector3d& centre, const Eigen::Vector3d& right,
                         const Eigen::Vector3d& up, const Eigen::Vector3d& front, double u0, double v0, double pixel, int w, int h) {
  cv::Mat depth(h, w, CV_32F, cv::Scalar(kEmpty));
  const Eigen::Index nv = V.rows();
  Eigen::MatrixXd uvd(nv, 3);
  for (Eigen::Index i = 0; i < nv; ++i) {
    const Eigen::Vector3d p = V.row(i).transpose() - centre;
    uvd(i, 0) = (p.dot(right) - u0) / pixel;
    uvd(i, 1) = (v0 - p.dot(up)) / pixel;
    uvd(i, 2) = p.dot(front);
  }
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const Eigen::Vector3d a = uvd.row(F(f, 0)).transpose(), b = uvd.row(F(f, 1)).transpose(), c = uvd.row(F(f, 2)).transpose();
    const double x0 = std::floor(std::min({a.x(), b.x(), c.x()})), x1 = std::ceil(std::max({a.x(), b.x(), c.x()}));
    const double y0 = std::floor(std::min({a.y(), b.y(), c.y()})), y1 = std::ceil(std::max({a.y(), b.y(), c.y()}));
    if (!(x1 >= 0 && y1 >= 0 && x0 < w && y0 < h) || !std::isfinite(a.z() + b.z() + c.z())) continue;  // off the image, or not finite
    const double det = (b.x() - a.x()) * (c.y() - a.y()) - (c.x() - a.x()) * (b.y() - a.y());
    if (std::abs(det) < 1e-12) continue;
    // Clamped as doubles first: a far vertex must not overflow the conversion.
    const int ya = static_cast<int>(std::max(0.0, y0)), yb = static_cast<int>(std::min(h - 1.0, y1));
    const int xa = static_cast<int>(std::max(0.0, x0)), xb = static_cast<int>(std::min(w - 1.0, x1));
    for (int y = ya; y <= yb; ++y)
      for (int x = xa; x <= xb; ++x) {
        const double l1 = ((x - a.x()) * (c.y() - a.y()) - (c.x() - a.x()) * (y - a.y())) / det;
        const double l2 = ((b.x() - a.x()) * (y - a.y()) - (x - a.x()) * (b.y() - a.y())) / det;
        const double l0 = 1 - l1 - l2;
        if (l0 < -1e-9 || l1 < -1e-9 || l2 < -1e-9) continue;
        const float d = static_cast<float>(l0 * a.z() + l1 * b.z() + l2 * c.z());
        float& px = depth.at<float>(y, x);
        if (d > px) px = d;
      }
  }
  return depth;
}

// Smoothed depth (normalised convolution over the covered pixels), its validity, and the shape
// image: the smoothed depth's Laplacian scaled by its robust spread into 8 bits.
struct Images {
  cv::Mat depth, valid, shape;
};
Images shape_images(const cv::Mat& raw, double pixel, double scale_mm) {
  Images out;
  cv::Mat mask = raw > kEmpty;  // 255 where covered
  cv::Mat m, d;
  mask.convertTo(m, CV_32F, 1.0 / 255.0);
  d = raw.clone();
  d.setTo(0.0f, ~mask);
  const double sigma = std::max(0.5, scale_mm / pixel);
  const int k = 2 * static_cast<int>(std::ceil(3 * sigma)) + 1;
  cv::Mat num, den;
  cv::GaussianBlur(d, num, cv::Size(k, k), sigma, sigma, cv::BORDER_CONSTANT);
  cv::GaussianBlur(m, den, cv::Size(k, k), sigma, sigma, cv::BORDER_CONSTANT);
  out.depth = num / cv::max(den, 1e-6f);
  out.valid = (den > 0.5f) & mask;
  cv::Mat lap;
  cv::Laplacian(out.depth, lap, CV_32F, 1);
  lap /= static_cast<float>(pixel * pixel);
  std::vector<float> mags;
  for (int y = 0; y < lap.rows; ++y)
    for (int x = 0; x < lap.cols; ++x)
      if (out.valid.at<unsigned char>(y, x)) mags.push_back(std::abs(lap.at<float>(y, x)));
  double spread = 1.0;
  if (!mags.empty()) {
    auto q = mags.begin() + static_cast<std::ptrdiff_t>(0.95 * static_cast<double>(mags.size() - 1));
    std::nth_element(mags.begin(), q, mags.end());
    spread = std::max(static_cast<double>(*q), 1e-9);
  }
  cv::Mat s = 128.0 + lap * (100.0 / spread);
  s.setTo(128.0f, ~out.valid);
  s.convertTo(out.shape, CV_8U);  // saturating
  return out;
}

cv::Mat dense_flow(const cv::Mat& from, const cv::Mat& to) {
  cv::Ptr<cv::DISOpticalFlow> dis = cv::DISOpticalFlow::create(cv::DISOpticalFlow::PRESET_MEDIUM);
  cv::Mat flow;
  dis->calc(from, to, flow);
  return flow;
}
}  // namespace

FlowPrior::FlowPrior(const Mesh& model, const Mesh& neutral_scan, const std::vector<Eigen::Vector3d>& landmarks,
                     const std::vector<char>& usable, const FlowPriorOptions& options)
    : o_(options) {
  const int nv = model.num_vertices();
  if (nv == 0 || neutral_scan.num_vertices() == 0) return;
  // The face's centre and the direction it faces: the model's area-weighted normals within
  // 80 mm of the landmarks' centroid (the template's winding is consistent, a scan's may not be).
  if (!landmarks.empty()) {
    for (const auto& l : landmarks) centre_ += l;
    centre_ /= static_cast<double>(landmarks.size());
  } else {
    centre_ = neutral_scan.V.colwise().mean().transpose();
  }
  const RowMatrix3d N = vertex_normals(model.V, model.F);
  const Eigen::VectorXd area = vertex_areas(model.V, model.F);
  Eigen::Vector3d f = Eigen::Vector3d::Zero();
  for (int i = 0; i < nv; ++i)
    if ((model.V.row(i).transpose() - centre_).norm() < 80.0) f += area(i) * N.row(i).transpose();
  if (!(f.norm() > 0)) return;
  front_ = f.normalized();
  Eigen::Index axis = 0;
  front_.cwiseAbs().minCoeff(&axis);
  right_ = Eigen::Vector3d::Unit(axis);
  right_ = (right_ - right_.dot(front_) * front_).normalized();
  up_ = front_.cross(right_);
  // Candidates: vertices that face the viewer (and are usable); the image covers them.
  std::vector<int> cand;
  double umin = std::numeric_limits<double>::infinity(), umax = -umin, vmin = umin, vmax = -umin;
  for (int i = 0; i < nv; ++i) {
    if (!usable.empty() && !usable[static_cast<size_t>(i)]) continue;
    if (N.row(i).dot(front_) < o_.min_facing) continue;
    const Eigen::Vector3d p = model.V.row(i).transpose() - centre_;
    cand.push_back(i);
    umin = std::min(umin, p.dot(right_));
    umax = std::max(umax, p.dot(right_));
    vmin = std::min(vmin, p.dot(up_));
    vmax = std::max(vmax, p.dot(up_));
  }
  if (cand.empty()) return;
  umin -= o_.margin_mm;
  umax += o_.margin_mm;
  vmin -= o_.margin_mm;
  vmax += o_.margin_mm;
  pixel_ = std::max({o_.pixel_mm, (umax - umin) / o_.max_image_px, (vmax - vmin) / o_.max_image_px});
  u0_ = umin;
  v0_ = vmax;
  width_ = static_cast<int>(std::ceil((umax - umin) / pixel_)) + 1;
  height_ = static_cast<int>(std::ceil((vmax - vmin) / pixel_)) + 1;
  const cv::Mat raw = rasterise(neutral_scan.V, neutral_scan.F, centre_, right_, up_, front_, u0_, v0_, pixel_, width_, height_);
  const Images im = shape_images(raw, pixel_, o_.feature_scale_mm);
  depth_.assign(im.depth.begin<float>(), im.depth.end<float>());
  image_.assign(im.shape.begin<unsigned char>(), im.shape.end<unsigned char>());
  // Keep the candidates the neutral scan shows at their pixel (the front-most surface there).
  for (int i : cand) {
    const Eigen::Vector3d p = model.V.row(i).transpose() - centre_;
    const double u = (p.dot(right_) - u0_) / pixel_, v = (v0_ - p.dot(up_)) / pixel_;
    if (!mask_at(im.valid, u, v)) continue;
    double d = 0;
    if (!sample(im.depth, u, v, 0, d) || std::abs(d - p.dot(front_)) > o_.max_depth_gap_mm) continue;
    vertices_.push_back(i);
    pixel_of_.emplace_back(u, v);
    rest_.push_back(model.V.row(i).transpose());
  }
}

FlowTargets FlowPrior::targets(const RowMatrix3d& V, const RowMatrix3i& F) const {
  FlowTargets out;
  if (empty() || vertices_.empty()) return out;
  const cv::Mat raw = rasterise(V, F, centre_, right_, up_, front_, u0_, v0_, pixel_, width_, height_);
  const Images im = shape_images(raw, pixel_, o_.feature_scale_mm);
  const cv::Mat neutral_shape(height_, width_, CV_8U, const_cast<unsigned char*>(image_.data()));
  const cv::Mat neutral_depth(height_, width_, CV_32F, const_cast<float*>(depth_.data()));
  const cv::Mat forward = dense_flow(neutral_shape, im.shape), backward = dense_flow(im.shape, neutral_shape);
  for (size_t j = 0; j < vertices_.size(); ++j) {
    const double u = pixel_of_[j].x(), v = pixel_of_[j].y();
    double fu = 0, fv = 0, bu = 0, bv = 0, d0 = 0, d1 = 0;
    if (!sample(forward, u, v, 0, fu) || !sample(forward, u, v, 1, fv)) continue;
    const double u2 = u + fu, v2 = v + fv;
    if (!mask_at(im.valid, u2, v2)) continue;
    if (!sample(backward, u2, v2, 0, bu) || !sample(backward, u2, v2, 1, bv)) continue;
    const double disagreement = std::hypot(fu + bu, fv + bv) * pixel_;
    if (disagreement > o_.max_consistency_mm) continue;
    if (!sample(neutral_depth, u, v, 0, d0) || !sample(im.depth, u2, v2, 0, d1)) continue;
    const Eigen::Vector3d motion = right_ * (fu * pixel_) - up_ * (fv * pixel_) + front_ * (d1 - d0);
    out.vertex.push_back(vertices_[j]);
    out.position.push_back(rest_[j] + motion);
    const double r = disagreement / std::max(o_.consistency_scale_mm, 1e-9);
    out.confidence.push_back(1.0 / (1.0 + r * r));
  }
  return out;
}

void keep_significant_flow(std::vector<FlowTargets>& targets, const RowMatrix3d& rest, double factor, double min_mm) {
  const Eigen::Index nv = rest.rows();
  std::vector<std::vector<double>> moved(static_cast<size_t>(nv));
  for (const FlowTargets& t : targets)
    for (size_t q = 0; q < t.size(); ++q) moved[static_cast<size_t>(t.vertex[q])].push_back((t.position[q] - rest.row(t.vertex[q]).transpose()).norm());
  // The noise is only known where enough captures predict the vertex for a majority of them to
  // be static there; elsewhere nothing is kept.
  constexpr size_t kMinCaptures = 4;
  std::vector<double> noise(static_cast<size_t>(nv), -1.0);
  for (Eigen::Index v = 0; v < nv; ++v) {
    auto& m = moved[static_cast<size_t>(v)];
    if (m.size() < kMinCaptures) continue;
    auto mid = m.begin() + static_cast<std::ptrdiff_t>(m.size() / 2);
    std::nth_element(m.begin(), mid, m.end());
    noise[static_cast<size_t>(v)] = *mid;
  }
  for (FlowTargets& t : targets)
    t.keep_if([&](size_t q) {
      const int v = t.vertex[q];
      const double m = (t.position[q] - rest.row(v).transpose()).norm();
      const double noise_floor = noise[static_cast<size_t>(v)];
      return noise_floor >= 0 && m > min_mm && m > factor * noise_floor;
    });
}
}  // namespace superpose::solver
