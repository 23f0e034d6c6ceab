// Rigid alignment of each expression scan into the neutral scan's frame: markers first
// (weighted Kabsch/Umeyama), then robust point-to-plane ICP that converges onto the part of the
// head that did not move in that capture.
#pragma once
#include "superpose/mesh/kdtree.hpp"
#include "superpose/mesh/markers.hpp"
#include "superpose/mesh/mesh.hpp"
#include "superpose/mesh/rigid.hpp"
#include "superpose/mesh/session.hpp"

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace superpose::solver {

// Least-squares similarity (or rigid) transform taking src onto dst: min sum w_i |T(src_i) - dst_i|^2
// (Umeyama 1991). Throws InvalidInputError when fewer than three points are given or they are
// (nearly) collinear; `what` names the data in the message.
RigidTransform umeyama(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                       const std::vector<double>& weights, bool with_scale, const std::string& what = "points");

struct MarkerAlignOptions {
  bool with_scale = false;         // estimate a uniform scale (a scan in other units)
  int robust_iterations = 5;       // reweighting rounds: markers on moving skin are down-weighted
  double robust_scale_floor_mm = 0.3;  // residuals below this are never down-weighted
};

// Transform taking the scan's markers onto the neutral's (shared names). Throws InvalidInputError
// naming the scan for fewer than three shared markers or collinear ones.
RigidTransform align_markers(const MarkerSet& scan, const MarkerSet& neutral, const std::string& scan_name,
                             const MarkerAlignOptions& options = {}, std::vector<double>* marker_weights = nullptr);

struct IcpOptions {
  // Coarse-to-fine: number of scan points sampled at each level, and iterations allowed there.
  std::vector<int> level_samples = {1500, 6000};
  std::vector<int> level_iterations = {40, 20};
  // Convergence: stop a level when the update moves the face by less than this (mm).
  double convergence_mm = 1e-4;
  // Correspondence rejection.
  double max_distance_mm = 6.0;         // pairs farther apart are rejected outright
  double max_normal_angle_deg = 45.0;   // between the scan normal and the neutral's normal
  int border_rings = 2;                 // reject pairs touching a border/hole vertex (dilated)
  // Robust scheme: a pair's weight is Tukey's biweight of its own residual (outliers) times that of
  // its neighbourhood's mean residual (coherent motion: skin that moved in this capture). The
  // neighbourhood window anneals from initial_window_mm to final_window_mm.
  int neighbourhood_size = 16;
  double point_scale_factor = 4.0;      // pointwise cut-off in robust sigmas
  double initial_window_mm = 2.0;
  double final_window_mm = 0.12;
  double anneal = 0.75;                 // window shrink factor per iteration
  // ... but never below this many standard errors of the neighbourhood mean (the robust sigma of
  // the residuals over sqrt of the residuals it averages): the default is Tukey's constant for 95 %
  // efficiency under Gaussian noise. Without it the 0.12 mm window weighs the scans' own noise:
  // with 0.3 mm noise it took nearly all weight off static skin (ict-dev with 0.3 mm noise, pose
  // error vs gt/rigid median / p90: 0.176 / 0.432 mm without it, 0.080 / 0.166 with it; ict-dev
  // itself 0.043 / 0.122 -> 0.038 / 0.111).
  double window_noise_factor = 4.685;
  // Markers: used alongside the surface, weighted by their consistency with it (moving skin
  // markers drop out); they matter where the static surface constrains the pose weakly.
  bool use_markers = true;
  double marker_sigma_floor_mm = 0.1;
  // Flags.
  double flag_min_inlier_fraction = 0.15;
  double flag_max_rms_mm = 0.5;           // ... or this many times the scans' own noise, whichever is larger
  double flag_rms_noise_ratio = 2.0;       // (a noisy session is not a misaligned capture; about 1 when fine)
  double flag_noise_ratio = 1.5;           // align_scans: a capture whose noise_mm is this many times the
                                           // session's median (0: off)
  // ICP moved the face this far from the marker alignment (mean over the face). Markers on skin
  // that moves (a raised brow) put it at up to 0.93 mm on ict-dev, its copies and ict-demo, where
  // the surface's pose is right; scans trimmed to the face of an action that moves most of it
  // (AU09 with AU10 and AU17, resample_truth.py copies) at 1.8-2.2 mm, where the surface's pose is
  // 1.8-2.3 mm off and the markers' 0.24 (session 29; 3 mm until then, which caught none of them).
  double flag_max_marker_shift_mm = 1.5;
  double flag_uncertainty_mm = 0.05;       // 1-sigma pose uncertainty over the face
};

struct AlignOptions {
  MarkerAlignOptions markers;
  IcpOptions icp;
  bool refine_with_icp = true;
  int threads = 0;
};

// Why ICP stopped.
enum class IcpStop { converged, max_iterations, too_few_correspondences, markers_only };
std::string to_string(IcpStop s);

struct AlignmentResult {
  std::string name;
  RigidTransform scan_to_neutral;        // p_neutral = M p_scan
  RigidTransform marker_transform;       // from the markers alone
  double rms_mm = 0.0;                   // weighted point-to-plane RMS over inliers
  double noise_mm = 0.0;                 // robust spread of the residuals about their neighbourhood means (the scans' noise)
  double inlier_fraction = 0.0;          // share of sampled scan points kept with weight > 0.5
  int iterations = 0;
  IcpStop stop = IcpStop::markers_only;
  double marker_shift_mm = 0.0;          // mean displacement between the two transforms over the face
  double uncertainty_mm = 0.0;           // RMS 1-sigma displacement of the face from the pose covariance
  Eigen::Matrix<double, 6, 1> information_eigenvalues = Eigen::Matrix<double, 6, 1>::Zero();  // ascending
  std::vector<std::string> markers_used;
  std::vector<double> marker_weights;    // final robust weight per used marker
  std::vector<double> marker_residuals_mm;
  bool normals_flipped = false;          // the scan's faces were wound the other way
  std::vector<std::string> flags;        // reasons the alignment looks wrong; empty when fine
  // Per sampled scan point (in scan frame) the final robust weight: 1 = static, 0 = moved/outlier.
  RowMatrix3d sample_points;
  Eigen::VectorXd sample_weights;
};

// The neutral scan prepared once for many alignments.
class AlignmentTarget {
 public:
  AlignmentTarget(const Mesh& neutral_scan, const MarkerSet& neutral_markers, int border_rings);
  const Mesh& mesh() const { return mesh_; }
  const MarkerSet& markers() const { return markers_; }
  const KdTree& tree() const { return *tree_; }
  const std::vector<bool>& excluded() const { return excluded_; }  // border/hole vertices
  double spacing() const { return spacing_; }
  const RowMatrix3d& face_points() const { return face_points_; }  // subsample for figures

 private:
  Mesh mesh_;
  MarkerSet markers_;
  std::unique_ptr<KdTree> tree_;
  std::vector<bool> excluded_;
  double spacing_ = 1.0;
  RowMatrix3d face_points_;
};

// Aligns one scan. Deterministic.
AlignmentResult align_scan(const Scan& scan, const AlignmentTarget& target, const AlignOptions& options = {});

// ICP only, from a given pose, against any target in the neutral frame (e.g. the fitted model of
// a capture): the pose refinement of the fit. marker_transform in the result is `initial`.
AlignmentResult refine_alignment(const Scan& scan, const AlignmentTarget& target, const RigidTransform& initial,
                                 const AlignOptions& options = {});

// Aligns every scan in parallel (one scan per task, so the result does not depend on the thread
// count). progress(i, n, name) is called after each scan.
std::vector<AlignmentResult> align_scans(const std::vector<Scan>& scans, const Scan& neutral, const AlignOptions& options = {},
                                         const std::function<void(int, int, const std::string&)>& progress = {});

}  // namespace superpose::solver
