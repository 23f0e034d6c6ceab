// The muscle and corrective solves: one delta per muscle action so that neutral + sum w_k delta_k
// matches the single-action captures, then one delta per declared corrective (pairs, then larger
// combinations) under the session's activation rule, and the interference analysis.
#pragma once
#include "superpose/mesh/markers.hpp"
#include "superpose/mesh/rig.hpp"
#include "superpose/mesh/session.hpp"
#include "superpose/solver/align.hpp"
#include "superpose/solver/flow_prior.hpp"
#include "superpose/solver/surface_fit.hpp"

#include <functional>
#include <string>
#include <vector>

namespace superpose::solver {

// One capture as the fit sees it: the scan in its own frame and its current pose.
struct CaptureData {
  std::string name;
  Activations activations;
  Scan scan;
  RigidTransform pose;  // scan -> neutral frame (from the alignment; the fit may refine it)
  bool use = true;      // false: left out of the fit (e.g. --drop-bad)
  double static_fraction = 1.0;  // share of the scan the alignment found static (its inlier fraction)
  // How far the alignment's pose lies from the markers' own (AlignmentResult::marker_shift_mm).
  double marker_shift_mm = 0.0;
  // The alignment's estimate of the noise between this scan and the neutral scan (AlignmentResult::
  // noise_mm: both scans' noise, so about sqrt(2) times one scan's); 0: not known.
  double noise_mm = 0.0;
};

// The fit's view of loaded scans: each with the pose of its alignment (same order). The first
// copies the scans; the second takes them (`scans` is left empty), so a session's scans are held
// once (a dense session's scan meshes are a fifth of the fit's peak memory).
std::vector<CaptureData> make_captures(const std::vector<Scan>& scans, const std::vector<AlignmentResult>& alignment);
std::vector<CaptureData> make_captures(std::vector<Scan>&& scans, const std::vector<AlignmentResult>& alignment);

// The fields' pairing: the shared defaults with the reciprocity test on (CorrespondenceOptions).
// Without it, skin no scan sees pairs with the scan of skin in front of it whenever the search
// reaches that far (the stiff levels search 20 mm) and the field carries it there: on ict-dev AU17
// (a chin raiser) moved 143 vertices at the left eye's outer corner by up to 2.4 mm, AU01_R 139
// vertices at the temple, AU12_R a patch by 1.9 mm; with it none moves more than 0.5 mm farther
// than 25 mm from its action, and score.py's captures mean 0.388 -> 0.384, novel 0.381 -> 0.374 mm
// (ratio 0.3 / 0.7: 0.385 / 0.380 and 0.385 / 0.379; gap 0.5 / 2 mm: 0.385 / 0.381 and 0.388 /
// 0.384, and at 2 mm the temple motion stays). The neutral refinement uses it only with its
// consensus over the neutral scan's holes (neutral_hole_consensus): alone it measured worse there
// (0.177 -> 0.180 mm).
inline CorrespondenceOptions field_correspondence_defaults() {
  CorrespondenceOptions c;
  c.reciprocal_ratio = 0.5;
  c.reciprocal_gap_mm = 1.0;
  c.facing_search = true;
  c.chord_lift = 1.0;
  c.model_chord_lift = 1.0;
  return c;
}

struct RigFitOptions {
  CorrespondenceOptions correspondences = field_correspondence_defaults();
  // Neutral refinement from every capture: where a capture did not move, its scan is another view
  // of the neutral (holes of the neutral scan filled, noise averaged). A capture's data counts at
  // a vertex only while its neighbourhood-mean residual stays inside an annealed window (skin that
  // moved in that capture drops out). The neutral scan itself always counts.
  bool refine_neutral = true;
  std::vector<double> neutral_window_schedule_mm = {0.3, 0.2, 0.2, 0.2};
  // The refinement's smoothing length: neutral_smoothness_mm, or neutral_smoothness_per_noise times
  // the scans' noise where that is longer. The noise is the median over the captures of the
  // alignment's noise_mm / sqrt(2), the noise of one scan. Noisier scans need a longer average,
  // and the refined neutral is the floor of every capture's error. Measured (score.py, refined
  // neutral; the noise copies' scans have 0.26 mm Gaussian noise added, 0.27 mm per scan as the
  // alignment measures it):
  //   ict-dev (0.15 mm)          0.6 -> 0.201, 0.7 -> 0.196, 0.8 -> 0.180, 0.9 -> 0.179, 1.0 -> 0.184, 1.2 -> 0.186, 2.0 -> 0.203
  //   0.26 mm noise copy         0.8 -> 0.211, 1.2 -> 0.185, 1.4 -> 0.182, 1.6 -> 0.184, 2.0 -> 0.189
  //   held-out-like copy         0.8 -> 0.226, 1.4 -> 0.210
  // Below 0.8 mm the ict-dev neutral gets worse quickly, so that stays the floor; 5 noise widths
  // are 0.73 mm on ict-dev (the floor holds) and 1.36 mm on the noise copies. Widening the
  // windows with the noise instead measured worse (noise copy 0.239 at 0.8 mm, 0.193 at 1.2).
  // 0: the fixed length.
  double neutral_smoothness_mm = 0.8;
  double neutral_smoothness_per_noise = 5.0;
  double neutral_membrane = 0.0;         // first-order share of its regulariser (FieldSolver; measured
                                         // on ict-dev: 0.3 here made the neutral worse, 0.233 vs 0.231 mm)
  int neutral_neighbourhood_rings = 2;
  // Over the neutral scan's holes the fitted neutral is the fit's fill, which can be off by more
  // than the window: then no capture counts there, and every field whose capture sees the skin
  // absorbs the fill's error as motion (ict-demo, 2.4 mm scan spacing: AU20_R moved the left eye's
  // skin by 1.9 mm). There the window is centred on the captures' consensus instead of the model:
  // the largest group of captures whose neighbourhood means lie within one window width, when it
  // holds at least `neutral_consensus_min_share` of the captures used and at least
  // `neutral_consensus_seen_share` of those that see the vertex (else the window stays on the
  // model). Captures that moved there scatter; those that did not agree. The reciprocity test
  // (CorrespondenceOptions) is then on for the refinement's pairs: without it the inner lips pair
  // with the outer lip's scan in every capture alike, and a consensus pulls them onto it.
  // Measured (docs/fitting.md section 3): ict-demo refined neutral 0.322 -> 0.256 mm; ict-dev
  // 0.177 -> 0.180 (score.py); 0.3 mm noise 0.214 -> 0.211; held-out-like copy 0.230 -> 0.226.
  bool neutral_hole_consensus = true;
  double neutral_consensus_min_share = 0.25;
  double neutral_consensus_seen_share = 0.5;
  bool scan_to_model = true;             // also pull the model by the scan's points (both directions)
  // Every n-th scan vertex pulls the model (with n times its area); 0 (the default): n from the
  // scan's density, as many as keep at least scan_points_per_vertex points for each model vertex
  // (scan vertices over model vertices, rounded down; ict-dev's 35k-vertex scans against the 8k
  // template: every point). The fields average the noise of every sample they get until there
  // are about that many. score.py [neutral] singles median / worst; captures mean / median /
  // worst; novel; corrective deltas, every 2nd point -> every point (session 22):
  //   ict-dev        0.242 / 0.539; 0.301 / 0.247 / 0.814; 0.244; 0.446 -> 0.236 / 0.525; 0.294 / 0.243 / 0.805; 0.241; 0.448
  //   0.26 mm noise  0.267 / 0.585; 0.345 / 0.278 / 0.795; 0.300; 0.502 -> 0.256 / 0.537; 0.330 / 0.272 / 0.747; 0.290; 0.496
  //   held-out-like  0.294 / 0.569; 0.365 / 0.312 / 0.824; 0.323; 0.524 -> 0.276 / 0.552; 0.353 / 0.303 / 0.801; 0.313; 0.516
  //   ragged borders 0.322 / 0.556; 0.406 / 0.342 / 0.893; 0.357; 0.513 -> 0.312 / 0.562; 0.389 / 0.319 / 0.874; 0.341; 0.509
  // for about 2 % more rig stage on ict-dev and 47 MB more peak memory. On scans sampling the truth
  // at 92k vertices (11 a template vertex, docs/benchmarks.md "Scan density") every 2nd point and
  // every point score the same ([0.121] 0.208 / 0.478; 0.276 / 0.212 / 0.896 against [0.122] 0.205
  // / 0.483; 0.276 / 0.210 / 0.890) and every point takes 127 s instead of 85. Every 3rd or 4th
  // point on ict-dev (session 13) measured worse than every 2nd.
  int scan_to_model_stride = 0;
  double scan_points_per_vertex = 4.0;
  int max_iterations = 10;               // ICP outer iterations per field
  int min_iterations = 4;
  double initial_max_distance_mm = 20.0; // correspondence distance anneals to the final value
  double final_max_distance_mm = 3.0;
  // The stiff phase. Skin that slides (the upper lip and nose rising in AU09, 7-8 mm along
  // the skin) is invisible to point-to-plane data on smooth skin; only its features (nostrils, the
  // lip line) pull it along, and only while the field is stiff enough to move as a whole. That
  // takes many ICP iterations per level, made affordable by Anderson acceleration and by reusing
  // each level's factorisation. Measured on ict-dev (score.py, all captures mean / worst; novel):
  //   one iteration per level from 6 mm, point-to-point 0.1 (the old defaults): 0.546 / 1.523; 0.616
  //   from 20 mm, point-to-point 1, up to 5 per level:                          0.491 / 1.372; 0.522
  //   ... with Anderson (5), up to 8 / 12 / 25 per level:   0.440 / 1.007; 0.455  0.418 / 1.001; 0.424
  //                                                          0.398 / 1.011; 0.391
  double initial_smoothness_mm = 20.0;   // smoothing length anneals to the final value
  double smoothness_anneal = 0.7;        // factor per level of the stiff phase
  int iterations_per_level = 20;         // most ICP iterations at each smoothing level of the stiff phase
  // A stiff level ends early once 95 % of the field's vertices moved less than this in an
  // iteration (settled fields move on at once). The fits are limited by how far each level
  // converges, not by their data: the sliding skin creeps on for many iterations after most of
  // the field has stopped. score.py [neutral] singles median / worst; captures mean / median /
  // worst; novel; corrective deltas, 0.01 (session 4 to 22) -> 0.005 (session 23, bench_fit):
  //   ict-dev        0.236 / 0.525; 0.294 / 0.243 / 0.805; 0.241; 0.448 -> 0.228 / 0.521; 0.290 / 0.234 / 0.781; 0.236; 0.435
  //   0.26 mm noise  0.256 / 0.537; 0.330 / 0.272 / 0.747; 0.290; 0.496 -> 0.251 / 0.541; 0.329 / 0.265 / 0.756; 0.287; 0.498
  //   held-out-like  0.276 / 0.552; 0.353 / 0.303 / 0.801; 0.313; 0.516 -> 0.271 / 0.551; 0.350 / 0.291 / 0.801; 0.305; 0.511
  //   ragged borders 0.312 / 0.562; 0.389 / 0.319 / 0.874; 0.341; 0.509 -> 0.308 / 0.565; 0.384 / 0.319 / 0.864; 0.334; 0.515
  // (the neutrals do not change) for 45 % more field iterations (ict-dev 1897 -> 2751) and about
  // a fifth more rig stage. ict-dev, 0.0075: 0.231 / 0.526; 0.291 / 0.235 / 0.790; 0.237; 0.440;
  // 0.02: 0.246 / 0.523; 0.302 / 0.256 / 0.826; 0.251; 0.461; 0.04: 0.261 / 0.546; 0.310 / 0.277
  // / 0.828; 0.263; 0.478 (rig stage 22 s against 39). With 0.005, up to 40 iterations a level:
  // 0.224 / 0.521; 0.289 / 0.234 / 0.775; 0.236; 0.432 for another 7 % (not taken); Anderson depth
  // 10 instead of 5 changes nothing (0.236 / 0.528; 0.294 / 0.242 / 0.802 at 0.01).
  double level_convergence_mm = 0.005;
  double factor_reuse_tolerance = 1e-4;  // see FieldSolver::Workspace (0: factorise every solve)
  int anderson_depth = 5;                // Anderson acceleration of the stiff phase (0: off)
  double anderson_max_coefficient = 10.0;  // larger mixing coefficients: a plain step instead
  double stiff_point_to_point = 1.0;     // point-to-point blend while the field is still stiff
  double stiff_robust_scale_mm = 0.0;    // least robust scale while stiff (large motions are not outliers)
  // ... and at least this share of the smoothing length: while the field is stiff, residuals of
  // millimetres are motion still to be taken up, not outliers (a sliding feature's flanks); the
  // scale anneals with the smoothing. Measured on ict-dev (all captures mean / worst; novel):
  // 0 -> 0.409 / 1.012; 0.405, 0.1 -> 0.391 / 1.090; 0.380, 0.2 -> 0.389 / 1.248; 0.356.
  double stiff_robust_fraction = 0.1;
  // The stiff phase's membrane regularises each ICP step, not the field, over the skin the field's
  // scans see (0: elastic, the field's own membrane throughout; 1: fluid there). An elastic
  // membrane pulls a field back towards zero with a force that grows with the motion, and point
  // data pull skin along itself only weakly (through features), so a large slide stops where the
  // two balance: on ict-dev the muscles' motion within 20 mm of AU12_L's mouth corner was 17-33 %
  // of the truth's (the direction right, cosine 0.7-0.8). A fluid membrane keeps each step smooth
  // and charges nothing for the motion already made. Skin no scan sees keeps the elastic membrane
  // and so stays with its neighbours' rest shape: fluid there too, AU18's hidden inner lips
  // drifted apart (score.py AU18 0.536 -> 0.636 mm). The bending term stays elastic (fluid bending
  // too: singles median 0.289, worst 0.672; bending alone fluid: 0.322, novel 0.407). Measured on
  // ict-dev with the correctives' stiff phase (score.py singles median / worst, all captures mean
  // / median / worst, novel, corrective deltas): 0 -> 0.323 / 0.536, 0.385 / 0.326 / 1.047, 0.378,
  // 0.601 (no corrective stiff phase); 0.6 (everywhere) -> 0.321 / 0.549, 0.377 / 0.325 / 1.187;
  // 0.8 -> 0.311 / 0.540, 0.375 / 0.321 / 1.187, 0.348, 0.565; 1.0 -> 0.305 / 0.552, 0.374 / 0.319
  // / 1.243, 0.339, 0.565. With 0.3 mm noise 1.0 lets AU18 drift (0.564 -> 0.678; 0.8: 0.627).
  double stiff_fluid_membrane = 0.8;
  // First-order (membrane) share of the muscle and corrective regulariser (see FieldSolver): holes
  // of a capture are filled within their rim's motion instead of continuing its slope. Measured on
  // ict-dev (score.py, all captures): 0 -> 0.570 mean, 0.3 -> 0.547, 1.0 -> 0.565 mm (session 2).
  // 0.2 since session 37 (docs/benchmarks.md, Fit, session 37). The membrane charges every change
  // of a field's motion across the skin, so it also holds back motion along the skin that point
  // data hardly see: where AU12_L's true motion slides more than 5 mm along the seen skin ours
  // reaches 0.71 of it at 0.3, 0.73 at 0.2, 0.81 at 0 (in its direction: median cosine 1.00), and
  // the fill of the skin no scan sees continues that rim (AU12_L truth -> rig there 0.634 ->
  // 0.552 mm). score.py [neutral] singles median / worst;
  // captures mean / median / worst; novel; corrective deltas, 0.3 -> 0.2:
  //   ict-dev        0.228 / 0.521; 0.272 / 0.233 / 0.563; 0.233; 0.352 -> 0.217 / 0.518; 0.269 / 0.228 / 0.549; 0.230; 0.347
  //   held-out-like  0.271 / 0.551; 0.341 / 0.291 / 0.715; 0.306; 0.405 -> 0.269 / 0.556; 0.340 / 0.282 / 0.719; 0.304; 0.401
  //   harder copy    0.307 / 0.561; 0.389 / 0.329 / 0.963; 0.350; 0.438 -> 0.309 / 0.562; 0.392 / 0.333 / 0.958; 0.351; 0.432
  //   0.26 mm noise  0.245 / 0.534; 0.312 / 0.249 / 0.672; 0.269; 0.397 -> 0.242 / 0.533; 0.312 / 0.247 / 0.675; 0.267; 0.392
  //   ragged borders 0.308 / 0.565; 0.365 / 0.319 / 0.728; 0.331; 0.413 -> 0.301 / 0.550; 0.367 / 0.321 / 0.722; 0.332; 0.410
  //   rs1            0.219 / 0.481; 0.280 / 0.242 / 0.729; 0.260; 0.392 -> 0.208 / 0.477; 0.271 / 0.231 / 0.700; 0.248; 0.382
  //   bulge          0.197 / 0.467; 0.317 / 0.215 / 1.298; 0.255; 0.334 -> 0.186 / 0.464; 0.305 / 0.209 / 1.235; 0.244; 0.328
  //   twist          0.214 / 0.474; 0.334 / 0.234 / 1.461; 0.263; 0.614 -> 0.192 / 0.467; 0.324 / 0.213 / 1.418; 0.252; 0.619
  // No figure of any copy is worse by more than 0.005, the floor rounding alone moves them by
  // (docs/fitting.md, Known gaps). On ict-dev 0.15 and 0.25 measured 0.216 / 0.534; 0.268 / 0.226
  // / 0.546; 0.229; 0.344 and 0.225 / 0.520; 0.270 / 0.232 / 0.561; 0.231; 0.349, 0.1 0.217 /
  // 0.532; 0.270 / 0.227 / 0.551; 0.232; 0.342 and 0 0.223 / 0.542; 0.302 / 0.236 / 0.739 (AU18's
  // hidden inner lips part without it). The neutral does not use it.
  double field_membrane = 0.2;
  // The muscles' membrane term relative to the locally rotated neutral (as-rigid-as-possible:
  // FieldSolver::rotated_membrane_rhs): a muscle's field pays for stretching the skin, not for
  // turning it, so skin the scans do not see turns with the skin around it. Off by default: better
  // on ict-dev, not on its copy with 0.3 mm noise (the held-out session has twice ict-dev's noise).
  // Measured (score.py: all captures mean / worst, novel mean, singles median / worst):
  //   ict-dev        off 0.384 / 1.063, 0.378, 0.313 / 0.542   on 0.371 / 1.177, 0.344, 0.307 / 0.596
  //   0.3 mm noise   off 0.435 / 1.183, 0.405, 0.338 / 0.570   on 0.446 / 1.230, 0.408, 0.340 / 0.681
  // (rotations held below 3 mm of smoothing: 0.436 / 1.252, 0.393, 0.329 / 0.709 with the noise;
  // from the field diffused over 3 mm: 0.443 / 1.242, 0.404, 0.337 / 0.686).
  // The bending term relative to the rotated neutral too measured worse (AU09 fitted alone 0.534
  // -> 0.615 mm, against 0.429 with the membrane alone); so did the correctives' membrane relative
  // to their rotated members (no change: 0.371 / 1.172) and the neutral fit's (0.228 -> 0.230).
  // Again with session 28's fit (score.py [neutral] singles median / worst; captures mean / median
  // / worst; novel; corrective deltas), ict-dev off [0.159] 0.228 / 0.521; 0.290 / 0.234 / 0.781;
  // 0.236; 0.435, on 0.223 / 0.560; 0.305 / 0.245 / 0.800; 0.250; 0.434 (AU18 0.521 -> 0.560).
  bool rotation_aware_membrane = false;
  // Skin motion along the surface from shape images (FlowPrior, flow_prior.hpp): the neutral
  // scan's and each capture's curvature seen from the front, registered by dense optical flow,
  // predict where the template's visible vertices went. Point-to-plane data cannot see skin
  // sliding along itself; the flow sees the features (lip line, corners, nostrils, folds) move.
  // Its error on static skin is about 1 mm (noisy curvature, patch matching), so only predictions
  // that stand out of it are kept (keep_significant_flow: more than flow_significance times the
  // median predicted motion of all captures at that vertex, and more than flow_min_motion_mm),
  // and they pull the muscles' and correctives' fields as soft point targets with flow_weight per
  // unit area (against data weights of up to 1) times their forward-backward confidence, in every
  // iteration (flow_final_share of it after the stiff phase). Measured (docs/fitting.md section 5;
  // score.py singles median / worst, captures mean / median / worst, novel, corrective deltas):
  //   ict-dev       off 0.311 / 0.540, 0.375 / 0.321 / 1.187, 0.348, 0.565
  //                 on  0.259 / 0.586, 0.367 / 0.285 / 1.338, 0.268, 0.577 (muscle deltas 1.24 -> 0.86 mm)
  //   0.3 mm noise  off 0.326 / 0.627, 0.420 / 0.341 / 1.174, 0.385, 0.580
  //                 on  0.298 / 0.687, 0.409 / 0.322 / 1.178, 0.334, 0.588
  //   held-out-like off 0.337 / 0.634, 0.436 / 0.361 / 1.185, 0.405, 0.591
  //                 on  0.329 / 0.671, 0.420 / 0.350 / 1.173, 0.357, 0.587
  // Without the significance test (every target, 0.1): ict-dev captures mean 0.428, the brows and
  // AU17 pulled by the flow's noise. 0: off.
  double flow_weight = 0.1;
  double flow_final_share = 1.0;
  double flow_significance = 5.0;
  double flow_min_motion_mm = 2.0;
  // Flow targets only on the face's skin (face_regions, placed by template_markers or, without
  // them, by the neutral scan's markers; no face landmark: everywhere). Outside the face (the
  // neck, the scalp, the sides of the head) the shape image is smooth and the flow follows
  // whatever else moves in the image: on the held-out-like copy of ict-dev a lone neck vertex
  // 90 mm below the chin was predicted to move 12.6 mm in AU04_L and 7.7 mm in AU15_R, and the
  // muscles followed it by 8.0 and 3.7 mm until the stray refit held the skin there. Its scores
  // are the same to the third decimal either way (docs/fitting.md section 5).
  bool flow_face_only = true;
  // Facial landmarks on expression scans. A marker of a capture's scan whose name is one of
  // template_markers, and not a physical marker's (mk_*), gives that template vertex a point
  // target at the marker, posed into the neutral frame. Its weight is this many times the vertex's
  // area. The target acts while the field is stiff, in every muscle and corrective fit of that
  // capture: it moves the skin around it as a whole. In the final phase it would only dent the
  // skin at its one vertex. Such landmarks come from a detector run on the capture's
  // photographs, not from the scanner. ict-dev's expression scans carry none, so nothing changes
  // there. Off by default: it measured better only with landmarks more accurate than a detector's.
  // Copies of ict-dev with the truth's 22 landmarks on every expression scan, weight 10 (score.py
  // [neutral] singles median / worst; captures mean / median / worst; novel; corrective deltas;
  // off: [0.155] 0.225 / 0.520; 0.267 / 0.232 / 0.527; 0.231; 0.345):
  //   0.5 mm noise a coordinate             0.225 / 0.493; 0.259 / 0.233 / 0.534; 0.225; 0.347
  //   ... in the final phase too            0.226 / 0.494; 0.260 / 0.234 / 0.548; 0.225; 0.367
  //   1.5 mm noise                          0.266 / 0.514; 0.298 / 0.268 / 0.614; 0.262; 0.519
  //   the mouth corners alone, 0.5 mm       0.222 / 0.516; 0.266 / 0.227 / 0.610; 0.231; 0.344
  // The mouth corners alone bring their vertex nearer the truth (ict-dev AU20_R's corner 2.3 ->
  // 1.35 mm off; 0.7 acting in the final phase too), yet the five-way lip combination gets worse
  // (0.527 -> 0.610): its error is in the inner commissure around that vertex
  // (docs/benchmarks.md, Fit, session 41). 0: off.
  double capture_landmark_weight = 0.0;
  // The correctives' fits use their captures' flow too, but only the targets within
  // corrective_flow_share of the motion their base (the members' sum and the smaller correctives)
  // has at the vertex, at least corrective_flow_floor_mm (flow_within_motion; a share of 0 or
  // less: every target): interference is a part of the members' motion, and a target farther from
  // their sum than that is the flow's mismatch. Off from session 13 to 19, when every target pulled
  // (on ict-dev the five-way AU20_L+AU20_R+AU15_L+AU15_R+AU17's predictions are 19 mm off at the
  // median while the members' sum is 1.5 mm off; that capture went 0.611 -> 0.694 mm with them).
  // With the bound (session 20, docs/fitting.md section 5) every copy's captures gain (ict-dev
  // mean / worst 0.305 / 0.901 -> 0.301 / 0.814) and the corrective deltas lose 0.007-0.033 mm:
  // they now also hold what the muscles miss along the skin.
  bool flow_correctives = true;
  double corrective_flow_share = 0.5;
  double corrective_flow_floor_mm = 1.0;
  // A muscle whose fit moves skin apart from its action (check_stray_motion, on the muscles as
  // fitted) is fitted again with every stray patch and two rings around each held still: its captures' data
  // there (scan points, flow targets) are left out and the outside_magnitude prior holds the field
  // at zero. A muscle is one action; what its capture shows apart from that action is not part of
  // it: a second motion of the actor, or a pull of the fit.
  // - ict-dev (session 17, when only the flow's targets were dropped): the flow matched the edge
  //   a scan hole leaves in the capture's shape image (all 59 kept targets of AU04_L, a brow
  //   lowerer, lay at the right mouth corner, in a hole of its scan, 8.2 mm off the truth; AU17's
  //   at the inner eye corner said 4-6 mm upwards), and such targets pulled a patch by 1.2-1.55 mm
  //   where the truth does not move.
  // - ict-demo (session 18): the scans' point data moved patches at the sides of the head and
  //   around the eyes and mouth by 0.6-1.2 mm where the truth does not move (scans of a third of
  //   ict-dev's density sample the ears' folds differently in each capture).
  // The refit starts from zero with the whole schedule, so it is the fit of the capture with that
  // skin held still, whatever the stray pull did to the first fit's stiff levels. Starting it
  // from the first fit with the held skin zeroed, final smoothing only, was measured (session
  // 29) and not kept: 120 of ict-dev's 3025 field iterations saved (AU17 0.313 -> 0.307 mm), 467
  // of ict-demo's 3397 (its refitted shapes' vertex errors moved -0.010 to +0.012 mm), but the
  // refit then keeps what the stray motion did elsewhere: in the FitRig test of a second motion
  // the action ends 0.147 mm from the clean capture's fit instead of 0.062.
  bool refit_stray_motion = true;
  // Rounds of that check and refit: a refit can leave a patch the first check did not count as
  // apart (its main patch shrinks).
  int stray_refit_rounds = 3;
  // The template's markers (vertex ids), where that check places the face, as the validation's
  // check does; empty: the fitted neutral's vertices nearest the neutral scan's markers. Its noise
  // is the validation's too: the robust spread of the single-action scans' points about the fit.
  TemplateMarkers template_markers;
  FlowPriorOptions flow;
  double muscle_smoothness_mm = 1.0;
  double muscle_magnitude = 1e-4;        // small-magnitude prior (per unit area)
  // A brow action's fill towards the eyes. Where none of a brow action's (FACS region brows)
  // captures sees the skin within lid_anchor_reach_mm of an eye opening (the template's inner
  // border loops within 20 mm of an eye_* marker), its magnitude prior rises to
  // lid_anchor_magnitude * (1 - d / reach)^2 at distance d from the opening: the upper lid moves
  // far less than the brow above it, and without an anchor on the opening's side the fill of a
  // capture's hole there carries the brow's motion down to the eye. On the 0.26 mm noise copy of
  // ict-dev AU02_R's capture misses 122 vertices within 15 mm of the right eye's outer corner; the
  // truth moves them 0.53 mm on average, the fill moved them 1.46 (2.21 with another neutral). Measured (session 30,
  // score.py [neutral] singles median / worst; captures mean / median / worst; novel; corrective
  // deltas; off -> on):
  //   ict-dev        0.228 / 0.521; 0.287 / 0.233 / 0.747; 0.234; 0.434 -> 0.228 / 0.521; 0.282 / 0.233 / 0.747; 0.234; 0.435
  //   0.26 mm noise  0.251 / 0.541; 0.324 / 0.262 / 0.714; 0.285; 0.501 -> 0.251 / 0.541; 0.321 / 0.262 / 0.714; 0.284; 0.497
  //   held-out-like  0.271 / 0.551; 0.345 / 0.291 / 0.771; 0.304; 0.511 -> 0.271 / 0.551; 0.344 / 0.291 / 0.771; 0.305; 0.510
  //   ragged borders 0.308 / 0.565; 0.381 / 0.319 / 0.851; 0.332; 0.519 -> 0.308 / 0.565; 0.376 / 0.319 / 0.851; 0.331; 0.518
  //   rs1            0.219 / 0.481; 0.281 / 0.242 / 0.819; 0.260; 0.473 -> 0.219 / 0.481; 0.280 / 0.242 / 0.819; 0.259; 0.472
  // (ict-dev AU02_R 0.209 -> 0.165, AU01_L+AU01_R+AU02_R 0.220 -> 0.175). 15 mm or a magnitude of 5
  // give the same to 0.001. For every action it made AU43_L/R, whose lids move, 0.09 mm worse on
  // the noise copy; for every action outside the eye region it still moved the mouth actions'
  // stiff levels (AU18 +0.04): brows only. 0: off.
  double lid_anchor_reach_mm = 10.0;
  double lid_anchor_magnitude = 1.0;
  // Left/right symmetry prior for sided pairs (X_L with X_R, both with captures of their own):
  // after their independent fits each is refitted with a pull towards its partner's mirror image
  // (reflected across the face's mid-sagittal plane, found from the neutral scan's *_L / *_R
  // marker pairs and refined on the fitted neutral). The weight is per unit area against data
  // weights of up to 1; where the shape's own captures see the skin only symmetry_seen_share of
  // it acts, so the data decide there and the mirror mostly fills what one side's scans miss.
  // Only the partner's skin that its own scans saw is mirrored (its hole fills carry nothing across).
  // 0: off (the default: ict-dev's holes are nearly symmetric, so there is little to transfer).
  // Measured on ict-dev (score.py all captures mean / worst, singles median, novel mean): off
  // 0.383 / 1.070, 0.313, 0.376; 1: 0.382 / 1.094, 0.309, 0.378; 3: 0.384 / 1.092, 0.308, 0.381,
  // for 5-7 s more. On a synthetic pair with a hole over one side's peak (FitRig test) the hole's
  // delta error falls from 0.90 to 0.52 mm, the partner's own floor there (1.75 before session 15,
  // when the scans' border rings did not pull: the hole's rim is where its fill starts).
  double symmetry_weight = 0.0;
  double symmetry_seen_share = 0.1;
  double symmetry_max_mirror_mm = 3.0;   // vertices whose mirror image is farther from the face get none
  // Measured and not kept (session 29): the right-hand side of each sided pair fitted after its
  // partner, from the partner's mirror image and only at the final smoothing. It saves 23 % of the
  // field iterations (ict-dev 3025 -> 2317; the muscles' stage about a fifth), and the right-hand
  // sides then inherit their partner's error: per shape -0.015 to +0.005 mm on ict-dev, AU12_R
  // 0.261 -> 0.310 on the 0.26 mm noise copy. Over seven copies (two with the right-hand actions
  // scaled to 0.6 and 1.4 of the truth) the captures' mean moved -0.012 to +0.005 mm, the worst
  // -0.028 to +0.027; worse on the noisier copies (docs/benchmarks.md, Session 29).
  // The correctives' smoothing length. 2 mm since session 13 (was 1): with correctives living in
  // the pairwise overlap, a smoother field fills the skin their captures do not see better.
  // score.py, captures mean / median / worst, novel, corrective deltas, 1 -> 2 mm (3 mm):
  //   ict-dev        0.345 / 0.283 / 1.011, 0.262, 0.463 -> 0.341 / 0.281 / 1.007, 0.262, 0.443
  //                  (0.340 / 0.281 / 0.988, 0.263, 0.438)
  //   0.26 mm noise  0.402 / 0.322 / 1.086, 0.331, 0.519 -> 0.397 / 0.322 / 1.056, 0.328, 0.478
  //                  (0.398 / 0.322 / 1.061, 0.328, 0.466)
  //   held-out-like  0.419 / 0.335 / 1.155, 0.355, 0.535 -> 0.414 / 0.335 / 1.129, 0.353, 0.499
  //                  (0.415 / 0.338 / 1.133, 0.354, 0.486)
  // ict-dev 5 mm: 0.347 / 0.280 / 1.051, 0.264, 0.459. 3 mm flattens the sparse synthetic scans'
  // 18 mm correctives (FitRig.RecoversPairAndTripleCorrectivesUnderEachRule: a peak 0.90 of 1.63;
  // 1.12 at 2 mm, 1.23 at 1 mm): the length acts against the data's density, so it stays at 2.
  double corrective_smoothness_mm = 2.0;
  // Correctives get the muscles' stiff phase (from initial_smoothness_mm, searching
  // initial_max_distance_mm) instead of starting at their own smoothing: with muscles that slide
  // further, the interference to take out of a combination slides too (AU10_L+AU10_R+AU09 with
  // the fluid muscles: 0.548 mm without, 0.472 with). ict-dev, fluid 0.8 everywhere: corrective
  // deltas 0.598 -> 0.560, all captures mean 0.377 -> 0.373, worst 1.272 -> 1.239; rig stage +3-10 s.
  bool corrective_stiff_phase = true;
  double corrective_magnitude_inside = 1e-4;   // prior where overlap_members of its members move
  double corrective_magnitude_outside = 50.0;  // prior where they do not (keeps it at zero there)
  double overlap_scale_mm = 0.5;         // a member "moves" at a vertex above this displacement
  // How many of a corrective's members must move (above overlap_scale_mm) for its magnitude prior
  // to be corrective_magnitude_inside; 0: all of them. 2 since session 13: interference lives where
  // any two members overlap (on ict-dev the all-members region holds 3-30 % of the true four- and
  // five-way correctives' energy, the pairwise one 81-100 %). score.py, all captures mean / median /
  // worst, novel, corrective deltas, all with flow_correctives off:
  //   ict-dev        all 0.368 / 0.285 / 1.353, 0.263, 0.560   two 0.345 / 0.283 / 1.011, 0.262, 0.463
  //   0.26 mm noise  all 0.409 / 0.322 / 1.178, 0.334, 0.588   two 0.402 / 0.322 / 1.086, 0.331, 0.519
  //   held-out-like  all 0.420 / 0.350 / 1.173, 0.357, 0.587   two 0.419 / 0.335 / 1.155, 0.355, 0.535
  // (the copies' "all" column with flow_correctives on.)
  int overlap_members = 2;
  // Local support: a muscle's field is solved, after its first (smoothest) iteration, only where it
  // moves by more than support_threshold_mm plus a margin of twice the smoothing length; a
  // corrective only where its members overlap. Elsewhere the field is exactly zero.
  bool local_support = true;
  // Template skin beyond a field's scans at the outer border (farther than final_max_distance_mm
  // from the neutral scan and from each of the field's captures, and connected to the template's
  // outer border through such skin: the back of the head and the neck past the scans' trimmed
  // borders) gets no data in the muscle and corrective fits and is held at zero by a magnitude
  // prior of outside_magnitude. Without it the stiff levels' 20 mm search paired such skin with
  // another part of the scan: on ict-dev AU01_L moved a patch at the back of the head by 8.9 mm,
  // AU23 by 2.5, AU20_R by 1.3 (0.33, 0.39, 0.48 mm with it); score.py, which looks at the face
  // only, measured captures mean 0.386 -> 0.388, worst 1.080 -> 1.062, novel 0.376 -> 0.381.
  bool ignore_unobserved = true;
  double outside_magnitude = 50.0;  // per unit area, as corrective_magnitude_outside
  double support_threshold_mm = 0.05;
  double convergence_mm = 2e-3;          // stop when no vertex moves more than this
  // 1: staged only; more: block-coordinate refinement over all captures. Measured (score.py, all
  // captures, mean / worst): ict-dev 0.547 / 1.514 mm with 2, 0.546 / 1.523 with 1; ict-dev with
  // 0.3 mm noise 0.574 / 1.392 with 2, 0.578 / 1.413 with 1 (session 3, when the second sweep ran
  // the whole schedule again: a third more field-fit time, so one sweep was the default until
  // session 27). Since session 28 the second sweep refits each corrective from every capture that
  // activates it (the first takes only the captures where it is the largest active corrective)
  // after the combinations' second re-pose, starting from the first sweep's correctives, so it
  // skips the stiff phase (corrective_resweep_stiff). score.py captures mean / median / worst;
  // novel; corrective deltas, one sweep -> two (session 28, the singles and neutral unchanged):
  //   ict-dev        0.290 / 0.234 / 0.781; 0.236; 0.435 -> 0.287 / 0.233 / 0.747; 0.234; 0.434
  //   0.26 mm noise  0.329 / 0.265 / 0.756; 0.287; 0.498 -> 0.324 / 0.262 / 0.714; 0.285; 0.501
  //   held-out-like  0.350 / 0.291 / 0.801; 0.305; 0.511 -> 0.345 / 0.291 / 0.771; 0.304; 0.511
  //   ragged borders 0.384 / 0.319 / 0.864; 0.334; 0.515 -> 0.381 / 0.319 / 0.851; 0.332; 0.519
  // (13 of ict-dev's 16 combinations better, AU15_L+AU15_R+AU17 0.435 -> 0.447 the most worse)
  // for about 3 s more rig stage on ict-dev (a tenth). With the stiff phase in the second sweep
  // too: ict-dev 0.286 / 0.233 / 0.738; 0.234; 0.425, 0.26 mm noise 0.323 / 0.262 / 0.705;
  // 0.285; 0.500, held-out-like 0.345 / 0.291 / 0.776; 0.304; 0.504, for about 12 s more. A third
  // sweep: ict-dev 0.286 / 0.233 / 0.741; 0.233; 0.435, 0.26 mm noise 0.324 / 0.262 / 0.707;
  // 0.285; 0.504, not worth its time. Three since session 32: with the attenuation prior
  // (below) following the fit (at weight 0.3), a third sweep gains again on every copy measured
  // (two -> three):
  //   ict-dev        0.281 / 0.233 / 0.694; 0.235; 0.383 -> 0.281 / 0.233 / 0.682; 0.234; 0.373
  //   held-out-like  0.346 / 0.291 / 0.770; 0.307; 0.440 -> 0.346 / 0.291 / 0.772; 0.306; 0.425
  //   0.26 mm noise  0.321 / 0.249 / 0.749; 0.271; 0.436 -> 0.322 / 0.249 / 0.752; 0.271; 0.421
  //   ragged borders 0.374 / 0.319 / 0.820; 0.332; 0.449 -> 0.374 / 0.319 / 0.813; 0.332; 0.431
  //   rs1            0.280 / 0.242 / 0.738; 0.260; 0.418 -> 0.280 / 0.242 / 0.729; 0.260; 0.408
  // for 3.2 s of a 54 s rig stage on ict-dev (its re-pose included; a fourth sweep, measured with
  // the held prior, gained a third as much again: ict-dev deltas 0.380 -> 0.376).
  int corrective_sweeps = 3;
  // The correctives' motion along the skin from the motion the scans show across it. Point data
  // see a corrective's normal part everywhere a scan sees the skin and its tangential part only
  // at features, so elsewhere the tangential part is whatever the regulariser leaves. In the sweeps
  // after the first each corrective is pulled, with this weight per unit area (data weigh up to 1)
  // times the overlap and times the share r^2 of its normal part that the fit explains, towards
  // its normal part as fitted plus -beta times its base's tangential motion (the members' deltas
  // and the smaller correctives it contains, at unit weights), beta fitted to the normal parts over
  // the members' overlap: where the scans show the combination moving less far across the skin
  // than the sum, it is taken to move less far along it too. A corrective whose normal part is
  // not such an attenuation (r^2 near 0) keeps its data and regulariser alone. 0: off.
  // Measured (session 31; score.py captures mean / median / worst; novel; corrective deltas):
  //   ict-dev        off 0.282 / 0.233 / 0.747; 0.234; 0.435   0.1: 0.282 / 0.233 / 0.727; 0.235; 0.409
  //                  0.3 0.283 / 0.233 / 0.721; 0.236; 0.391   1.0: 0.285 / 0.233 / 0.730; 0.237; 0.380
  //   held-out-like  off 0.344 / 0.291 / 0.771; 0.305; 0.510   0.1: 0.345 / 0.291 / 0.770; 0.306; 0.473
  //                  0.3 0.347 / 0.291 / 0.765; 0.307; 0.449   1.0: 0.349 / 0.291 / 0.782; 0.307; 0.431
  //   rs1            off 0.280 / 0.242 / 0.819; 0.259; 0.472   0.3: 0.281 / 0.242 / 0.771; 0.260; 0.427
  //   bulge copy     off 0.415 / 0.216 / 2.268; 0.258; 0.620   0.3: 0.414 / 0.216 / 2.266; 0.258; 0.601
  //   twist copy     off 0.348 / 0.234 / 1.663; 0.263; 0.656   0.3: 0.341 / 0.234 / 1.567; 0.263; 0.625
  //   0.26 mm noise  off 0.321 / 0.249 / 0.780; 0.271; 0.492   0.3: 0.323 / 0.249 / 0.765; 0.272; 0.443
  //   ragged borders off 0.376 / 0.319 / 0.851; 0.331; 0.518   0.3: 0.376 / 0.319 / 0.834; 0.333; 0.457
  // (bulge and twist: resample_truth.py --interference, correctives along the normal or turned 90
  // degrees along the skin; docs/benchmarks.md, Fit, Session 31; bulge's large correctives get r^2
  // 0.00-0.26; the 0.26 mm noise copy is perturb_dataset.py --noise 0.26 --seed 5.) At 0.3 the
  // corrective deltas and the worst capture gain on every copy (at 1.0 the held-out-like copy's
  // worst loses); the captures' mean loses up to 0.003 mm and the novel mean up to 0.002.
  // Since session 32 (the prior following the fit, three sweeps; below) the weight is 0.5
  // (0.3 / 0.5 / 1.0):
  //   ict-dev        0.281 / 0.233 / 0.682; 0.234; 0.373   0.281 / 0.233 / 0.659; 0.235; 0.367   0.281 / 0.233 / 0.637; 0.236; 0.364
  //   held-out-like  0.346 / 0.291 / 0.772; 0.306; 0.425   0.347 / 0.291 / 0.771; 0.307; 0.416   0.346 / 0.291 / 0.769; 0.308; 0.408
  //   0.26 mm noise  0.322 / 0.249 / 0.752; 0.271; 0.421   0.322 / 0.249 / 0.736; 0.271; 0.411   0.322 / 0.249 / 0.735; 0.271; 0.402
  //   ragged borders 0.374 / 0.319 / 0.813; 0.332; 0.431   0.374 / 0.319 / 0.799; 0.333; 0.419   0.374 / 0.319 / 0.799; 0.334; 0.410
  //   rs1            0.280 / 0.242 / 0.729; 0.260; 0.408   0.280 / 0.242 / 0.720; 0.260; 0.400
  //   bulge copy     0.412 / 0.216 / 2.240; 0.258; 0.596                                         0.409 / 0.216 / 2.234; 0.257; 0.590
  //   twist copy     0.333 / 0.234 / 1.444; 0.263; 0.621   0.329 / 0.234 / 1.376; 0.263; 0.621   0.328 / 0.234 / 1.343; 0.263; 0.628
  // (0.2: ict-dev 0.281 / 0.233 / 0.690; 0.234; 0.381, held-out-like 0.345 / 0.291 / 0.773; 0.306;
  // 0.436.) The copies with ict-dev's interference gain on up to 1.0; all of them share one
  // interference model. The other models say stop short of it: twist's deltas lose at 1.0
  // (+0.007), and on FlowPrior.ACorrectiveTakesInterferenceAlongTheSkinFromItsCapturesFlow's
  // sheet, whose combination slides further along the skin where its members overlap, the
  // corrective's error is 0.63 mm without the prior, 0.72 at 0.3, 0.76 at 0.5, 0.83 at 1.0.
  double corrective_attenuation_weight = 0.5;
  // The prior's target follows the corrective as it is fitted: at every iteration its normal part
  // and beta are re-estimated from the field as it stands, against a base taken when the
  // corrective's order is reached (so with the smaller correctives of the same sweep); the weights
  // stay the ones estimated then, so the system's matrix does not change. Held instead at the
  // previous sweep's delta (session 31), the second sweep pulled each corrective towards the first
  // sweep's normal part, fitted from fewer captures and without the prior, and it took a third
  // sweep to catch up. Measured (session 32; score.py captures mean / median / worst; novel;
  // corrective deltas; two sweeps, weight 0.3; no more field iterations):
  //   ict-dev        held 0.283 / 0.233 / 0.721; 0.236; 0.391   following 0.281 / 0.233 / 0.694; 0.235; 0.383
  //   held-out-like  held 0.347 / 0.291 / 0.765; 0.307; 0.449   following 0.346 / 0.291 / 0.770; 0.307; 0.440
  // (held with three sweeps: 0.282 / 0.233 / 0.695; 0.235; 0.380 and 0.346 / 0.291 / 0.769; 0.307;
  // 0.433; with per-order bases but held targets the rigs were session 31's within 0.001.)
  bool corrective_attenuation_follows_fit = true;
  // Two more parts of the prior's model (session 36), on by default. Bunching
  // (corrective_bulge_term): besides moving less far than the sum (-beta base), overlapping
  // actions push the skin out of the surface, by gamma times the base's motion where the members
  // overlap (overlap x |base|, along the normal); beta and gamma are fitted together to the normal
  // parts, gamma clamped to [-1, 1] as beta is. Holes (corrective_model_in_holes): beta and gamma
  // are fitted over the skin the corrective's captures have data on in the iteration, and where
  // they have none the target's normal part is the model's (-beta base_n + gamma overlap |base|)
  // instead of the field's own (the regulariser's continuation of the hole's rim, which is what
  // went wrong on the bulge copy: its five-way lip corrective bulged 1.4 mm out in its capture's
  // holes and ours went 0.2 mm in). Measured (score.py captures mean / median / worst; novel;
  // corrective deltas; off -> both on; either alone gains less: ict-dev worst 0.640 with the
  // bunching alone, 0.654 with the holes alone, the bulge copy 1.737 and 2.233):
  //   ict-dev        0.281 / 0.233 / 0.659; 0.235; 0.367 -> 0.272 / 0.233 / 0.563; 0.233; 0.352
  //   held-out-like  0.347 / 0.291 / 0.771; 0.307; 0.416 -> 0.341 / 0.291 / 0.715; 0.306; 0.405
  //   harder copy    0.394 / 0.329 / 1.013; 0.350; 0.453 -> 0.389 / 0.329 / 0.963; 0.350; 0.438
  //   0.26 mm noise  0.322 / 0.249 / 0.736; 0.271; 0.411 -> 0.312 / 0.249 / 0.672; 0.269; 0.397
  //   ragged borders 0.374 / 0.319 / 0.799; 0.333; 0.419 -> 0.365 / 0.319 / 0.728; 0.331; 0.413
  //   rs1            0.280 / 0.242 / 0.720; 0.260; 0.400 -> 0.280 / 0.242 / 0.729; 0.260; 0.392
  //   bulge copy     0.411 / 0.216 / 2.238; 0.257; 0.594 -> 0.317 / 0.215 / 1.298; 0.255; 0.334
  //   twist copy     0.329 / 0.234 / 1.376; 0.263; 0.621 -> 0.334 / 0.234 / 1.461; 0.263; 0.614
  // The twist copy loses: its correctives' motion along the skin is turned 90 degrees from any
  // model's, and a model that explains more of the normal part pulls harder along the skin
  // (the bunching alone: 0.324 / 0.234 / 1.303). The weight stays 0.5 (1.0 with both: ict-dev
  // 0.273 / 0.233 / 0.572; 0.234; 0.353, twist 0.337 / 0.234 / 1.507).
  bool corrective_bulge_term = true;
  bool corrective_model_in_holes = true;
  // Skin that no capture's scan sees (no model-to-scan pair and no scan point on a triangle it
  // touches in any capture's final fit: inside the lips, under the nose and brows) has no evidence
  // for a corrective; after the last sweep each corrective there is the regulariser's continuation
  // of the rest of it (FieldSolver::continue_field at corrective_smoothness_mm, within the skin
  // the corrective's field lives on), instead of what the attenuation prior's model made of the
  // members' own fills there. About 0.7 s on ict-dev (one pass of closest points per capture,
  // then a small solve per corrective). Found offline first (ict-dev: the truth on that skin alone
  // would take the worst capture 0.570 -> 0.304, docs/fitting.md "Where the error is"). Measured
  // (session 40, score.py captures mean / median / worst; novel; corrective deltas; the neutral
  // and the singles do not change), off -> on:
  //   ict-dev         0.270 / 0.232 / 0.570; 0.231; 0.346 -> 0.267 / 0.232 / 0.527; 0.231; 0.345
  //   held-out-like   0.332 / 0.286 / 0.673; 0.292; 0.394 -> 0.329 / 0.286 / 0.665; 0.292; 0.394
  //   0.26 mm noise   0.308 / 0.246 / 0.670; 0.262; 0.388 -> 0.306 / 0.246 / 0.664; 0.262; 0.388
  //   ragged borders  0.366 / 0.317 / 0.757; 0.327; 0.418 -> 0.364 / 0.317 / 0.755; 0.327; 0.417
  //   harder (s33)    0.391 / 0.326 / 0.950; 0.349; 0.430 -> 0.390 / 0.326 / 0.930; 0.349; 0.430
  //   rs1             0.274 / 0.225 / 0.762; 0.254; 0.390 -> 0.272 / 0.225 / 0.734; 0.253; 0.390
  //   bulge           0.309 / 0.211 / 1.225; 0.250; 0.329 -> 0.309 / 0.211 / 1.224; 0.249; 0.331
  //   twist           0.328 / 0.210 / 1.528; 0.252; 0.617 -> 0.325 / 0.210 / 1.506; 0.252; 0.617
  bool corrective_continue_unseen = true;
  bool corrective_resweep_stiff = false;  // the sweeps after the first run the stiff phase again
  // Joint refinement: in the sweeps after the first, the muscles are also re-solved from every
  // capture that contains them (correctives fixed), alternating with the correctives. Off: on
  // ict-dev (session 28, two sweeps with the stiff phase: 0.286 / 0.233 / 0.738; 0.234; 0.425
  // without, 0.285 / 0.234 / 0.736; 0.233; 0.428 with, singles median 0.228 -> 0.221, for a
  // fifth more rig stage again; with the default second sweep, ict-dev singles 0.221 / 0.523,
  // captures 0.285 / 0.234 / 0.735; 0.233; 0.434, but on the 0.26 mm noise copy singles 0.247 /
  // 0.548 and captures 0.325 / 0.266 / 0.770 against 0.251 / 0.541 and 0.324 / 0.262 / 0.714
  // without). Session 8, when one sweep was the default, on ict-dev (score.py all captures
  // mean / worst, novel, corrective deltas; rig stage): one sweep
  // measures 0.384 / 1.063, 0.378, 0.602 (18 s); two sweeps 0.380 / 1.047, 0.380, 0.609 (21 s);
  // two sweeps joint 0.387 / 1.037, 0.387, 0.601 (32 s); three joint 0.389 / 1.021, 0.384, 0.600
  // (50 s): the combinations' misfit (motion along the skin) leaks into the muscles.
  bool joint_refinement = false;
  bool refine_combination_poses = true;  // re-pose combination captures against the model ...
  // ... but only those whose alignment found less than this share of the scan static: where the
  // static region is large, the alignment's pose is better than one fitted against the muscles'
  // sum (measured on ict-dev: the re-pose made 14 of 16 well-aligned combinations worse).
  double repose_max_static_fraction = 0.25;
  // ... and, whatever their static share, those whose alignment lies farther from their markers'
  // pose than the alignment's flag allows (pose.icp.flag_max_marker_shift_mm, 1.5 mm): the
  // alignment says its pose is in doubt, and the static share that vouched for it may be static
  // skin in the wrong place. Measured (session 29) on the resampled copies, whose five-way
  // AU17+AU23+AU10_L+AU10_R+AU09 capture (trimmed to the face, most of it moving) aligns 1.8-2.3
  // mm off with a static share of 0.27-0.37 (score.py captures mean / median / worst; novel;
  // corrective deltas; that capture's pose error after the fit):
  //   rs1 (0.15 mm noise) 0.292 / 0.242 / 0.884; 0.260; 0.513; 2.23 -> 0.281 / 0.242 / 0.819; 0.260; 0.473; 0.90
  //   rs2 (0.30 mm)       0.327 / 0.238 / 0.929; 0.286; 0.484; 1.79 -> 0.321 / 0.238 / 0.902; 0.286; 0.476; 1.43
  //   rs0 (noise-free)    0.379 / 0.305 / 1.096; 0.379; 0.475; 2.32 -> 0.378 / 0.305 / 1.080; 0.379; 0.476; 1.04
  // ict-dev, its copies and ict-demo have no such capture (at most 0.93 mm from the markers: the
  // brow combinations, whose forehead markers ride the skin), so their rigs do not change. Taking
  // the markers' pose instead (0.24 mm off on all three) scored the captures' mean a little better
  // (0.279, 0.313, 0.374) and the corrective deltas worse (0.491, 0.512, 0.496): the muscles
  // carry their own captures' pose errors (AU09's, 0.6-0.9 mm on these copies), and the re-pose
  // against them keeps the combination consistent with them. A re-pose started from the markers'
  // pose ends where the one from the alignment's does.
  bool repose_far_from_markers = true;
  bool refine_single_poses = false;      // re-pose single-action captures against their fit
  AlignOptions pose;                     // ICP used for the pose refinement
  // Undeclared combinations: the misfit over the members' overlap above this many residual sigmas
  // is interference ... Declared correctives: a delta within this many standard errors of zero
  // (the scans' noise averaged over the samples that determine it) is reported as not needed.
  double suggestion_threshold_sigmas = 3.0;
  double suggestion_excess_ratio = 1.5;      // ... and above this multiple of the capture's misfit where
                                             // only some of the members move (else it is the fit's error)
  int threads = 0;
};

// The scan-to-model stride of a scan of `scan_vertices` against a model of `model_vertices`
// (RigFitOptions::scan_to_model_stride, scan_points_per_vertex).
int scan_to_model_stride(const RigFitOptions& options, int scan_vertices, int model_vertices);

// RigFitOptions::corrective_attenuation_weight's prior for corrective `corrective` of `rig`, from
// its current delta: beta and r^2 of the fit delta_n ~ -beta base_n of its normal part (along
// `normals`, the neutral's, #V) against its base's (the members' deltas and the smaller correctives
// it contains, at unit weights) over the members' overlap (overlap_scale_mm, overlap_members);
// beta clamped to [-1, 1]. With corrective_bulge_term the fit is delta_n ~ -beta base_n + gamma
// overlap |base| (gamma clamped to [-1, 1]; the share alone where the two shapes correlate by more
// than 0.9). Where the overlap exceeds 0.05 the target is the delta's normal part plus -beta times
// the base's tangential part, with weight corrective_attenuation_weight * r^2 * overlap; zero
// elsewhere (and everywhere when the base or the delta has no normal part there). With
// corrective_model_in_holes and an `observed` mask the fit runs over the observed overlap only, and
// at the vertices not observed the target's normal part is the model's, -beta base_n + gamma
// overlap |base|, instead of the delta's.
struct AttenuationEstimate {
  double beta = 0.0;
  double gamma = 0.0;  // RigFitOptions::corrective_bulge_term's coefficient (0 without it)
  double r2 = 0.0;
  RowMatrix3d target;      // #V x 3
  Eigen::VectorXd weight;  // #V, per unit area
};
AttenuationEstimate corrective_attenuation(const Rig& rig, int corrective, const RowMatrix3d& normals, const RigFitOptions& options);
// The same in two steps, for a fit whose delta changes while its base does not: the base (its
// motion, that motion's normal part, the members' overlap), then the estimate for any delta.
struct AttenuationBase {
  RowMatrix3d base;             // #V x 3: the members' deltas plus the smaller correctives it contains
  Eigen::VectorXd base_normal;  // #V: base along the normals
  Eigen::VectorXd overlap;      // #V: the members' overlap (overlap_scale_mm, overlap_members)
};
AttenuationBase attenuation_base(const Rig& rig, int corrective, const RowMatrix3d& normals, const RigFitOptions& options);
// `observed` (#V, or empty: every vertex): the skin the corrective's captures have data on; with
// RigFitOptions::corrective_model_in_holes the model is fitted there and predicts the rest.
AttenuationEstimate attenuation_estimate(const AttenuationBase& base, const RowMatrix3d& delta, const RowMatrix3d& normals,
                                         const RigFitOptions& options, const std::vector<bool>& observed = {});

// How one field's fit ended.
struct FieldReport {
  std::string name;
  std::vector<std::string> captures;  // the captures it was fitted from
  int iterations = 0;
  std::string stop;                   // "converged" or "max_iterations"
  double data_rms_mm = 0.0;           // weighted point-to-plane RMS at the end (over its captures)
  double regulariser = 0.0;
  std::vector<double> cost_history;   // data + regulariser after each outer iteration
  std::vector<double> change_history{};  // the largest vertex move of each outer iteration (mm)
  std::vector<double> change95_history{};  // ... and the 95th percentile over the field's moving vertices
  int stiff_iterations = 0;           // how many of them were of the stiff phase (annealed smoothing)
  // Where the time went (seconds on the thread that fitted it): closest points model -> scan,
  // scan -> model (incl. updating the model's tree), the whole linear solve, and of that solve
  // the assembly of the normal equations and the factorisation with back-substitution.
  double seconds_closest = 0.0;
  double seconds_scan_to_model = 0.0;
  double seconds_solve = 0.0;
  double seconds_assemble = 0.0;
  double seconds_factorise = 0.0;
  int factorisations = 0;             // solves that factorised; the others reused a factorisation
  long long back_substitutions = 0;   // solves with a factor, of the factorisations and of the reuses' conjugate gradients
  // A corrective's attenuation prior as last estimated (the sweeps after the first, with
  // RigFitOptions::corrective_attenuation_follows_fit): the share of its base's motion it takes
  // back, how far it bunches out (corrective_bulge_term), and the share r^2 of its normal part the
  // two explain. prior_r2 < 0: the field had no such prior.
  double prior_beta = 0.0;
  double prior_gamma = 0.0;
  double prior_r2 = -1.0;
};

struct CaptureResidual {
  std::string name;
  int num_active = 0;
  double pure_sum_rms_mm = 0.0;   // point-to-plane RMS of the model without correctives
  double corrected_rms_mm = 0.0;  // with correctives
  double coverage = 0.0;          // share of model vertices with scan data
  double pose_change_mm = 0.0;    // how far the fit's pose refinement moved the scan (mean over the face)
  int scan_border_rings = 0;      // rings at the scan's border too rough to pull the model (check_scan_border)
};

struct InterferenceSuggestion {
  std::vector<std::string> members;
  std::string capture;
  double rms_mm = 0.0;            // residual over the members' overlap region (declared: the delta's RMS there)
  double threshold_mm = 0.0;      // what it was judged against
  bool declared = false;          // a declared corrective (then: below the noise, could be dropped)
  std::string text;
};

// A muscle fitted again with the skin it moved apart from its action held still
// (RigFitOptions::refit_stray_motion).
struct StrayMotionRefit {
  std::string shape;
  double motion_mm = 0.0;   // the largest stray patch's largest displacement before the first refit
  std::string where;        // its face region (check_stray_motion)
  int held_vertices = 0;    // every stray patch and two rings around each, over all rounds
  int dropped_flow_targets = 0;  // its captures' flow targets there
  int rounds = 0;           // how many times it was fitted again (RigFitOptions::stray_refit_rounds)
};

struct RigFitResult {
  Rig rig;
  std::vector<StrayMotionRefit> stray_motion_refits;
  std::vector<double> neutral_history_mm;  // weighted RMS per neutral-refinement iteration
  double neutral_smoothness_mm = 0.0;      // the refinement's smoothing length as used (0: no refinement)
  double alignment_noise_mm = 0.0;         // the per-scan noise it was chosen for (0: not known)
  int unseen_vertices = 0;                 // template vertices no capture sees (corrective_continue_unseen; 0: not run)
  std::vector<FieldReport> muscles;
  std::vector<FieldReport> correctives;
  // The reports of fits a later one replaced (a muscle refitted, a corrective's earlier sweeps):
  // with muscles and correctives, all the field work the fit did (by name, a field's in fit order).
  std::vector<FieldReport> superseded;
  std::vector<CaptureResidual> captures;
  std::vector<InterferenceSuggestion> suggestions;
  // Robust spread of the final fit's residuals at the model's vertices (median over captures): the
  // noise of the interference analysis's misfits, and the scale of check_identity. It depends on the
  // template's density (a coarse model follows the noise at its own vertices less than a dense one).
  double noise_sigma_mm = 0.0;
  // The scans' own noise: robust spread of every scan point's distance to the fitted model surface
  // (median over captures; density-independent). The declared correctives' standard errors use it.
  double scan_noise_sigma_mm = 0.0;
};

using FitProgress = std::function<void(const std::string&)>;

// Fits the rig. `captures` poses are updated in place when pose refinement is on.
// `neutral_markers` are the neutral scan's markers (neutral frame), used by the pose refinement.
// `neutral` is the template fitted to the neutral scan (fit_neutral); `neutral_scan` the scan
// itself with its markers (neutral frame), used by the neutral and pose refinements.
RigFitResult fit_rig(const Mesh& neutral, const Scan& neutral_scan, const Session& session, std::vector<CaptureData>& captures,
                     const RigFitOptions& options = {}, const FitProgress& progress = {});

// Fits the correctives alone: the neutral and the muscle shapes of `shapes` stand as given (a rig
// fitted earlier, or with shapes sculpted by hand in the session's template topology; every shape
// of the session by name), and the correctives are solved against them as fit_rig solves them
// after its muscles, with the combinations' pose refinement, the residuals and the interference
// analysis. The neutral refinement, the muscle fits, their stray-motion refits, the symmetry
// prior and the joint refinement do not run; RigFitResult::muscles report "kept". Throws
// InvalidInputError when a session shape is missing from `shapes` or has another vertex count.
RigFitResult fit_correctives(const Rig& shapes, const Scan& neutral_scan, const Session& session, std::vector<CaptureData>& captures,
                             const RigFitOptions& options = {}, const FitProgress& progress = {});

}  // namespace superpose::solver
