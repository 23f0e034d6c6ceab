// The template fitted to the neutral scan: landmark similarity, then non-rigid ICP with a
// bi-Laplacian regulariser on the displacement and a stiff-to-soft schedule.
#pragma once
#include "superpose/mesh/markers.hpp"
#include "superpose/mesh/mesh.hpp"
#include "superpose/mesh/rigid.hpp"
#include "superpose/mesh/session.hpp"
#include "superpose/solver/surface_fit.hpp"

#include <string>
#include <vector>

namespace superpose::solver {

// The neutral fit's correspondences: both directions' chords at their full sagitta, as in the
// fields (field_correspondence_defaults; CorrespondenceOptions::chord_lift, model_chord_lift;
// docs/fitting.md section 2).
inline CorrespondenceOptions neutral_correspondence_defaults() {
  CorrespondenceOptions c;
  c.chord_lift = 1.0;
  c.model_chord_lift = 1.0;
  return c;
}

struct NeutralFitOptions {
  // Stiff to soft: the smoothing length (mm) of the displacement field at each stage.
  std::vector<double> smoothness_schedule_mm = {16.0, 8.0, 4.0, 2.0, 1.2, 0.8, 0.6};
  // Landmark weight at each stage (relative to the data over the whole face); faded to zero.
  std::vector<double> landmark_schedule = {1.0, 0.5, 0.25, 0.1, 0.0, 0.0, 0.0};
  // Correspondence rejection distance at each stage (mm).
  std::vector<double> max_distance_schedule_mm = {20.0, 10.0, 6.0, 4.0, 3.0, 3.0, 3.0};
  // ICP iterations per stage (fewer when a stage converges). Measured (score.py neutral after the
  // refinement; ict-dev / its copy with 0.30 mm noise): 3 -> 0.179 / 0.212 mm, 6 -> 0.174 / 0.200,
  // 10 -> 0.167 / 0.201, 20 -> 0.174 on ict-dev. Within a stage the factorisation is reused.
  int iterations_per_stage = 10;
  double factor_reuse_tolerance = 1e-4;  // see FieldSolver::Workspace (0: factorise every solve)
  // First-order (membrane) share of the regulariser (see FieldSolver): the template's holes (skin no
  // scan sees: under the nose, inside the lips) are filled by a field bounded by the rim's
  // displacement. Measured on ict-dev (score.py neutral after refinement): 0 -> 0.231 mm,
  // 0.15 -> 0.182, 0.3 -> 0.179, 0.5 -> 0.178, 0.8 -> 0.184.
  double membrane = 0.3;
  double magnitude = 1e-6;            // keeps the system definite where nothing else does
  double convergence_mm = 1e-3;       // a stage ends early when no vertex moves more than this
  bool scan_to_model = true;          // also pull the template by every scan point (both directions)
  bool similarity_scale = true;       // the template is a generic head: estimate its size
  CorrespondenceOptions correspondences = neutral_correspondence_defaults();
  int threads = 0;
};

struct FitIteration {
  int stage = 0;
  int iteration = 0;
  double rms_mm = 0.0;            // weighted point-to-plane RMS over valid vertices
  int valid = 0;                  // vertices with a correspondence
  double data = 0.0;              // data energy after the solve
  double regulariser = 0.0;
  double max_change_mm = 0.0;
};

struct NeutralFitResult {
  Mesh neutral;                   // template topology, neutral-scan frame
  RigidTransform similarity;      // template -> neutral scan from the landmarks
  double landmark_rms_mm = 0.0;   // landmarks after the similarity
  std::vector<FitIteration> history;
  int iterations = 0;
  std::string stop;
  double rms_mm = 0.0;
  double coverage = 0.0;          // share of template vertices with scan data at the end
  int scan_border_rings = 0;      // rings at the scan's border too rough to pull the template (check_scan_border)
};

NeutralFitResult fit_neutral(const Mesh& template_mesh, const TemplateMarkers& template_markers, const Scan& neutral,
                             const NeutralFitOptions& options = {});

}  // namespace superpose::solver
