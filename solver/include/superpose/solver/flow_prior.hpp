// Skin motion along the surface from shape images: the face seen from the front as a depth map,
// its curvature as an image, and dense 2D optical flow between the neutral scan's image and a
// capture's.
//
// Point-to-plane data see motion across the skin, not along it: skin that slides (the mouth
// corner in a smile, 15 mm on ict-dev's AU12_L) is pulled along only through the features ICP
// happens to catch, and the fields stop far short of it. A face is close to a height field seen
// from the front, and its features (the lip line, the corners, the nostrils, the folds) are
// curvature patterns that move with the skin; image registration of curvature images finds
// that tangential motion over the whole face at once, large motions included (coarse to fine).
// The result is, per template vertex that faces the viewer and is the front-most surface at its
// pixel, a predicted position in the capture with a confidence from the forward-backward
// consistency of the flow. The fits use it as a soft point target (RigFitOptions::flow_weight).
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <algorithm>
#include <vector>

namespace superpose::solver {

struct FlowPriorOptions {
  double pixel_mm = 0.5;               // image resolution (coarsened if the face needs more than max_image_px)
  int max_image_px = 1600;             // largest image side
  double feature_scale_mm = 1.5;       // Gaussian smoothing of the depth before its Laplacian
  double min_facing = 0.5;             // cosine between a vertex normal and the view direction
  double max_depth_gap_mm = 1.5;       // a vertex farther behind its pixel's front surface is hidden
  double max_consistency_mm = 1.5;     // forward-backward flow disagreement beyond which nothing is predicted
  double consistency_scale_mm = 0.5;   // confidence 1 / (1 + (disagreement / scale)^2)
  double margin_mm = 5.0;              // image margin around the face's skin
};

// Predicted positions of template vertices in one capture (neutral frame, mm).
struct FlowTargets {
  std::vector<int> vertex;
  std::vector<Eigen::Vector3d> position;
  std::vector<double> confidence;  // in (0, 1]
  size_t size() const { return vertex.size(); }
  // Keeps the targets q with keep(q), in order.
  template <class Keep>
  void keep_if(Keep keep) {
    size_t n = 0;
    for (size_t q = 0; q < size(); ++q) {
      if (!keep(q)) continue;
      vertex[n] = vertex[q];
      position[n] = position[q];
      confidence[n] = confidence[q];
      ++n;
    }
    vertex.resize(n);
    position.resize(n);
    confidence.resize(n);
  }
};

// The view and the neutral's images, prepared once per fit; targets() per capture. Thread-safe
// for concurrent targets() calls.
class FlowPrior {
 public:
  FlowPrior() = default;
  // `model`: the fitted neutral (template topology); `neutral_scan`: the neutral scan in the same
  // frame; `usable`: per model vertex, whether it may get a target (empty: all); `landmarks`:
  // facial landmark positions (neutral frame) whose centroid marks the face (empty: the scan's
  // centroid). The view direction is the model's area-weighted mean normal within 80 mm of that
  // centre (the template's winding is consistent; a scan's need not be).
  FlowPrior(const Mesh& model, const Mesh& neutral_scan, const std::vector<Eigen::Vector3d>& landmarks,
            const std::vector<char>& usable, const FlowPriorOptions& options = {});
  bool empty() const { return width_ == 0; }
  // Predicted positions for a capture whose scan (posed into the neutral frame) is V, F.
  FlowTargets targets(const RowMatrix3d& V, const RowMatrix3i& F) const;
  // The direction the face looks (unit vector).
  const Eigen::Vector3d& view() const { return front_; }

 private:
  FlowPriorOptions o_;
  Eigen::Vector3d centre_ = Eigen::Vector3d::Zero(), front_ = Eigen::Vector3d::UnitZ(), right_ = Eigen::Vector3d::UnitX(),
                  up_ = Eigen::Vector3d::UnitY();
  double u0_ = 0, v0_ = 0, pixel_ = 0.5;
  int width_ = 0, height_ = 0;
  std::vector<float> depth_;      // the neutral scan's smoothed depth (front coordinate), per pixel
  std::vector<unsigned char> image_;  // its shape image (8 bit)
  std::vector<int> vertices_;         // model vertices that may get a target
  std::vector<Eigen::Vector2d> pixel_of_;  // their image positions
  std::vector<Eigen::Vector3d> rest_;      // their neutral positions
};

// Keeps, of each capture's targets, those whose predicted motion (from `rest`, the neutral) stands out of the flow's noise
// at that vertex: more than `factor` times the median predicted motion over all captures there
// (skin moves in a minority of captures, so that median is the flow's own error on static skin)
// and more than `min_mm`. Where fewer than four captures predict a vertex that median says
// nothing, and none of its predictions is kept.
void keep_significant_flow(std::vector<FlowTargets>& targets, const RowMatrix3d& rest, double factor, double min_mm);
// Whether a target asks a field for no more than `share` of the motion its base already has
// there: |target - base| <= share * max(|base - rest|, floor_mm). A corrective's fit starts from
// its members' sum (the base) and holds their interference, a part of their motion; a target
// farther from that sum than the sum moved the skin is a mismatch of the flow (on ict-dev's lip
// combinations some predictions are 10-20 mm off while the members' sum is within 2 mm), not
// interference.
inline bool flow_within_motion(const Eigen::Vector3d& target, const Eigen::Vector3d& base, const Eigen::Vector3d& rest, double share,
                               double floor_mm) {
  return (target - base).norm() <= share * std::max((base - rest).norm(), floor_mm);
}

}  // namespace superpose::solver
