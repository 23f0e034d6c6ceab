// Validation of a rig against the captures: how far the rig, evaluated at each capture's activations
// under the rig's rule, lies from the aligned scan, in both directions, with and without correctives,
// per face region; optionally leave-one-out (holdout) through a refit callback.
//
// Distances (mm, the neutral scan's frame):
//   rig->scan  every rig vertex to the closest point of the aligned scan surface. No data (NaN) when
//              the closest point lies on a scan triangle touching a border or hole
//              (MeshSurface::touches_border) or stretched over an occlusion (its longest edge above
//              max_stretch x the scan's median edge: a range scan's "skirt" between depth layers, which
//              interpolates nothing the scanner saw), is farther than max_distance_mm, or the two surfaces'
//              normals there differ by more than max_normal_angle_deg (the scan bridged a fold the
//              rig has, e.g. between the lips).
//   scan->rig  every scan vertex (not itself on a scan border) to the closest point of the evaluated
//              rig surface, kept only when that point lies on a rig triangle whose three vertices are
//              in the face region and which does not touch a rig border (eye, mouth openings, the
//              cropped edge), within max_distance_mm and max_normal_angle_deg. Scan normals are
//              oriented per capture by the majority sign against the rig's (a scan wound the other
//              way is not penalised).
// Statistics are over the face region only (vertices with a region, see face_regions()), in the
// capture's pose without the vertices hidden from the front (ValidateOptions::visible_only).
#pragma once
#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/markers.hpp"
#include "superpose/mesh/mesh.hpp"
#include "superpose/mesh/rig.hpp"
#include "superpose/mesh/session.hpp"
#include "superpose/solver/align.hpp"

#include <Eigen/Core>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace superpose::solver {

// ------------------------------------------------------------------------------------ face regions
//
// The rule (computed once per topology, on the rig's neutral):
//  1. Seeds. Each landmark of the template markers seeds a region:
//       brows (brows/forehead): brow_{inner,mid,outer}_{L,R}, mk_forehead_{C,L,R}
//       eyes:   eye_{inner,outer}_{L,R}
//       nose:   nose_tip, nasion, subnasale, nostril_wing_{L,R}, mk_nose_bridge
//       mouth:  mouth_corner_{L,R}, upper_lip_mid, lower_lip_mid
//       chin:   chin
//       cheeks: jaw_{L,R}, and per side two points placed on the surface (nearest vertex) at the
//               midpoint of eye_outer and mouth_corner, and of eye_outer and nostril_wing
//     and the rigid head markers mk_temple_{L,R}, mk_scalp_C seed "outside the face".
//     chin also gets points at the midpoint of lower_lip_mid and chin, and a third of the way from
//     chin to each jaw marker.
//  2. Multi-source Dijkstra along the mesh edges (edge length = Euclidean length on the neutral):
//     each vertex takes the label of its geodesically nearest seed (a geodesic Voronoi partition).
//  3. A vertex farther than max_distance_factor x (outer eye-corner distance) from its seed, or
//     whose nearest seed is an "outside" marker, is outside the face (-1).
//  4. Hidden from the front (front_visible_only): the neutral is rasterised orthographically along
//     the face frame's forward axis (cells of half the median edge length); a vertex behind the
//     front-most surface by more than one median edge length in its cell and all 8 neighbouring cells
//     (the inside of the mouth and nostrils, behind the lips, under the eyelids) is outside the face:
//     no scanner sees it, and it would count as missing coverage.
// Markers that are absent are skipped; without eye corners the scale is the bounding-box diagonal / 2.
struct RegionOptions {
  double max_distance_factor = 0.45;  // geodesic reach of a seed, in outer eye-corner distances
  bool front_visible_only = true;     // step 4
};

// #V labels: static_cast<int>(FaceRegion) or -1 (outside the face). Throws InvalidInputError when a
// marker index is out of range or no face landmark is present.
std::vector<int> face_regions(const Mesh& neutral, const TemplateMarkers& markers, const RegionOptions& options = {});
// The same, or empty when the markers cannot place them (no face landmark, an index out of range).
std::vector<int> face_regions_if_placed(const Mesh& neutral, const TemplateMarkers& markers, const RegionOptions& options = {});

// The face's own frame from its landmarks, for cameras: `forward` points out of the face (towards a
// viewer in front), `up` from chin to forehead, `left` towards the actor's left. Falls back to the
// principal axes of the vertices when the landmarks are missing.
struct FaceFrame {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  Eigen::Vector3d forward = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d up = Eigen::Vector3d::UnitY();
  Eigen::Vector3d left = Eigen::Vector3d::UnitX();
};
FaceFrame face_frame(const Mesh& neutral, const TemplateMarkers& markers);

// ---------------------------------------------------------------------------------------- results

// Distance statistics in mm over the samples that have data. NaN figures when count == 0.
struct DistanceStats {
  int count = 0;
  double mean_mm = 0.0;
  double rms_mm = 0.0;
  double p95_mm = 0.0;   // linear interpolation between order statistics (numpy's default)
  double max_mm = 0.0;
};
// Statistics of the finite entries of d (NaN entries are "no data").
DistanceStats distance_stats(const std::vector<double>& d);

struct RegionValidation {
  FaceRegion region = FaceRegion::brows;
  DistanceStats rig_to_scan;       // with correctives
  DistanceStats rig_to_scan_pure;  // pure sum
  double coverage = 0.0;           // share of the region's area with rig->scan data within the threshold
};

struct CaptureValidation {
  std::string name;
  Activations activations;
  bool correctives_active = false;  // some corrective has a non-zero activation in this capture
  DistanceStats rig_to_scan, scan_to_rig;            // with correctives
  DistanceStats rig_to_scan_pure, scan_to_rig_pure;  // correctives switched off
  double coverage = 0.0;       // share of the face area whose rig->scan distance is within coverage_mm
  double coverage_pure = 0.0;
  // Share of the scan's samples with scan->rig data that lie farther than ValidateOptions::miss_mm
  // from the rig (NaN without such data). The RMS figures hide a feature the rig does not follow
  // (a mouth corner slid along the skin): a few per cent of the scan millimetres away show it.
  double scan_missed = 0.0;
  double scan_missed_pure = 0.0;
  std::vector<RegionValidation> regions;  // the regions present on the template, in FaceRegion order
  // Per rig vertex (#V) rig->scan distance, NaN where there is no data (and outside the face).
  std::vector<double> rig_to_scan_distance;
  std::vector<double> rig_to_scan_distance_pure;
  // Leave-one-out: the rig refitted without this capture, evaluated at its activations (rig->scan).
  std::optional<DistanceStats> holdout;
};

// Figures over all captures.
struct ValidationSummary {
  double mean_rms_mm = 0.0;        // mean over captures of rig->scan RMS (corrected)
  double mean_rms_pure_mm = 0.0;
  double worst_rms_mm = 0.0;
  std::string worst_capture;
  double mean_coverage = 0.0;
  // Share of the face's area (the rig's rest pose) that no capture's scan covers (no capture has
  // its rig->scan distance within coverage_mm there): skin the scanner never saw in any expression,
  // such as under the nose or in the lids' folds. There every shape is the fit's fill, not the actor's.
  double unseen_share = 0.0;
  std::vector<std::pair<FaceRegion, double>> unseen_share_by_region;  // the same per region present, of its area
  std::optional<double> mean_holdout_rms_mm;
};

// Called for leave-one-out: returns the rig refitted without capture `index` (into the scans given
// to validate()). Must be deterministic; it is called serially, and may itself run in parallel.
using RefitFunction = std::function<Rig(int index, const std::string& capture_name)>;

struct ValidateOptions {
  double max_distance_mm = 10.0;  // correspondences farther than this are "no data"
  double max_normal_angle_deg = 45.0;  // ... and those whose normals differ more (<= 0: no check)
  double max_stretch = 0.0;       // scan triangles longer than this x median edge are no data (<= 0: off)
  double coverage_mm = 2.0;       // a vertex covers its area when its rig->scan distance is within this
  double miss_mm = 1.0;           // a scan sample farther than this from the rig is missed (scan_missed)
  bool scan_to_rig = true;        // measure the scan->rig direction too
  // Leave out the rig vertices hidden from the front in the capture's own pose (the face region's
  // step 4 applied to the evaluated rig: lips pressed together, a closed eyelid's fold): no data,
  // and not part of the coverage's face area.
  bool visible_only = true;
  RegionOptions regions;
  AlignOptions align;             // used when no alignment is passed in
  // Leave-one-out for every combination capture (two or more active muscles); needs `refit`.
  bool holdout = false;
  RefitFunction refit;
  int threads = 0;                // 0: all cores (one capture per task: results do not depend on it)
  // (done, total, capture) after each capture, from the worker threads (serialise inside if needed).
  std::function<void(int, int, const std::string&)> progress;
};

struct ValidationResult {
  std::vector<CaptureValidation> captures;  // in the order of the scans given
  std::vector<int> vertex_region;           // #V, see face_regions()
  std::vector<bool> unseen;                 // #V: face vertices no capture covers (ValidationSummary::unseen_share)
  std::vector<AlignmentResult> alignment;   // the alignment used (passed in, or computed)
  FaceFrame frame;
  ValidationSummary summary;
  double miss_mm = 0.0;                     // ValidateOptions::miss_mm as used (scan_missed)
  double seconds = 0.0;
};

// Validates `rig` against `scans` (expression captures with their activations). `neutral` is the
// neutral scan (the rig's frame) and `template_markers` the template's landmarks (vertex indices of the
// rig's topology). `alignment`, when not empty, must hold one result per scan in the same order (by
// name); otherwise the scans are aligned here with options.align. Deterministic.
// Throws InvalidInputError: a capture activating a muscle the rig lacks, an alignment that does not
// match the scans, a marker index outside the rig; SolverError for holdout without a refit callback.
ValidationResult validate(const Rig& rig, const std::vector<Scan>& scans, const Scan& neutral,
                          const TemplateMarkers& template_markers, const ValidateOptions& options = {},
                          const std::vector<AlignmentResult>& alignment = {});

// Pass/fail limits for batch use; a limit <= 0 is off.
struct Thresholds {
  double max_rms_mm = 0.0;  // rig->scan RMS with correctives
  double max_p95_mm = 0.0;  // rig->scan p95 with correctives
  double max_missed = 0.0;  // CaptureValidation::scan_missed with correctives (a share, 0..1)
};
struct ThresholdViolation {
  std::string capture;
  std::string reason;  // "rig->scan RMS 1.234 mm > 0.500 mm"
};
// The captures over the limits (a capture with no data at all is a violation when a limit is set;
// so is one without scan->rig data when max_missed is).
std::vector<ThresholdViolation> check_thresholds(const ValidationResult& result, const Thresholds& thresholds);

}  // namespace superpose::solver
