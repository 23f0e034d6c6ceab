// Does each capture show what its activations say, and is it the actor's? A scan filed under the
// wrong name (another expression, the other side, a neutral) fits without complaint: its muscle
// simply becomes the wrong shape. check_activations compares the fitted motion of every muscle
// action that has a capture of its own with its FACS name: the side it moves, the region where it
// moves most, whether it moves. check_identity compares every capture with the neutral where none
// of its actions moves skin: a scan of another person does not match it there.
#pragma once
#include "superpose/mesh/markers.hpp"
#include "superpose/mesh/rig.hpp"
#include "superpose/solver/fit_rig.hpp"

#include <string>
#include <vector>

namespace superpose::solver {

struct ConsistencyOptions {
  // A sided action (AU12_L) must put at least this share of its motion (area-weighted squared
  // displacement) on its own side of the face; skin within `midline_band` outer-eye-corner
  // distances of the midline counts for neither side.
  double min_own_side_share = 0.35;
  double midline_band = 0.1;
  // Its largest displacement must lie in its FACS region or a neighbouring one, when it is at
  // least this large (mm); smaller motions are not judged by region.
  double min_peak_for_region_mm = 1.0;
  // An action whose largest displacement stays under this (mm) barely moved: a neutral filed
  // under an expression's name?
  double min_peak_mm = 0.3;
};

struct ActivationFlag {
  std::string capture;  // the single-action capture the shape was fitted from
  std::string shape;
  std::string reason;   // one sentence, naming what was seen and what the name says
};

// `markers` are the template's (eye corners for the sides and the regions, see face_regions());
// shapes without a capture of their own, or with a name outside the FACS table, are not judged.
std::vector<ActivationFlag> check_activations(const Rig& rig, const TemplateMarkers& markers,
                                              const std::vector<CaptureData>& captures, const ConsistencyOptions& options = {});

// Does each shape move skin only around its own action? A single muscle action moves one
// connected patch of skin (two mirror-image patches for an unsided bilateral action such as AU43
// or AU12). Skin moved well apart from that patch is a stray pull of the fit (a vertex paired
// with the wrong surface, a scan artefact there) or a second motion in the capture, and is what
// a rigging TD sends back.
struct StrayMotionOptions {
  // Patches are connected skin moving more than max(connect_min_mm, connect_share x the shape's
  // largest displacement); a patch counts only when it moves somewhere more than max(min_motion_mm,
  // motion_share x that displacement). The lower threshold for connection keeps a broad smooth
  // tail of the action's own motion (dipping under the higher one here and there) in one patch.
  // Measured on ict-dev (docs/robustness.md): these flag exactly the four shapes that the
  // ground-truth check found moving skin apart from their action before the fields' reciprocity
  // test, only AU15_L's neck patch after it, and nothing since the neutral refinement's consensus
  // over the neutral scan's holes; connecting at the higher threshold instead also flagged six
  // single vertices of broad tails.
  // The higher threshold is also at least `noise_sigmas` times the scans' noise (the fit's
  // scan_noise_sigma_mm): a noisier session leaves speckles of a few sigmas in every shape (with
  // 0.3 mm noise, single vertices at 0.5-1 mm; at 4 sigmas none is flagged on that copy of ict-dev).
  double min_motion_mm = 0.5;
  double motion_share = 0.15;
  double noise_sigmas = 4.0;
  double connect_min_mm = 0.25;
  double connect_share = 0.05;
  // A moving patch counts as apart from the main one (the patch holding the most motion: the
  // largest sum of its vertices' displacements)
  // when none of its vertices comes within this many outer-eye-corner distances of it (without
  // eye corner markers: far_mm).
  double far_eye_distances = 0.25;
  double far_mm = 25.0;
  // An unsided shape's patch whose mirror image (across the mid-sagittal plane through the eye
  // corners) lies within this many eye distances of the main patch is its other half, not stray.
  double mirror_eye_distances = 0.1;
};

struct StrayMotionFlag {
  std::string shape;
  double motion_mm = 0.0;     // the largest displacement in the stray patch
  double distance_mm = 0.0;   // from the main patch
  int vertices = 0;           // in the stray patch, moving more than the higher threshold
  std::string where;          // its face region ("outside the face" beyond them)
  std::string main_region;    // the main patch's region at its largest displacement
  std::string reason;         // one sentence
  std::vector<int> patch;     // the stray patch's vertices (moving more than the connection threshold)
  std::vector<int> all_patches;  // every stray patch's vertices, sorted (the flag names the largest)
};

// Every shape of the rig (correctives are not judged: they live where their members meet, which
// may be two places). Flags come largest stray motion first; at most one per shape (its largest).
// `scan_noise_sigma_mm`: the scans' noise (RigFitResult::scan_noise_sigma_mm; 0 when unknown).
std::vector<StrayMotionFlag> check_stray_motion(const Rig& rig, const TemplateMarkers& markers, double scan_noise_sigma_mm,
                                                const StrayMotionOptions& options = {});

struct IdentityOptions {
  // The capture's static skin: the neutral's vertices outside the face regions (skin held by bone:
  // the cranium, temples, sides of the head; see face_regions()) and in the face regions that are
  // neither the FACS region of one of its actions nor a neighbour of one. A capture with an action
  // outside the FACS table is judged on the outside of the face only.
  // Each such vertex is matched to the nearest vertex of the aligned scan within max_distance_mm
  // (none there, or one farther along the surface than the scan's mean edge length, i.e. beyond its
  // border or over a hole: no data), and its distance is the one to the scan's tangent plane there;
  // normals more than max_normal_angle_deg apart count as not matching.
  double max_distance_mm = 10.0;
  double max_normal_angle_deg = 60.0;
  // The statistic: the area-weighted `quantile` of those distances (the closest quarter of the static
  // skin lies within it), in noise sigmas; over max_quantile_sigmas the capture is flagged. Noise
  // alone puts it at about 0.3 sigma; motion that spills out of an action's regions and pose error
  // move only part of that skin. Measured (docs/robustness.md): the genuine captures of ict-demo and
  // ict-dev reach at most 2.3 sigmas, also with 0.3 mm noise added to their scans; a scan of another
  // face, 8 % wider and 6 % shallower, gives 15 to 23.
  double quantile = 0.25;
  double max_quantile_sigmas = 6.0;
  double min_noise_mm = 0.02;   // floor of the noise sigma (noise-free data)
  // Captures whose data cover less than this share of their static skin's area are not judged.
  double min_data_share = 0.2;
};

// What check_identity measured on one capture.
struct IdentityMeasure {
  std::string capture;
  bool judged = false;           // false: no static skin, too little data, or not used
  std::string static_regions;    // "outside the face, cheeks, mouth, chin"
  double static_area_share = 0;  // of the neutral's area
  double data_share = 0;         // of the static skin's area with a match
  double quantile_mm = 0;        // the closest quarter of the static skin lies within this of the neutral
  double sigmas = 0;             // quantile_mm / the noise sigma used
};

struct IdentityFlag {
  std::string capture;
  IdentityMeasure measure;
  double noise_sigma_mm = 0;     // the noise sigma used (after the floor)
  std::string reason;            // one sentence: what was seen; ends asking whether it is another person
};

// `neutral` is the rig's neutral (template topology, neutral frame) with the template's markers;
// `captures` posed as the alignment posed them (ICP on the skin that did not move: `fit` passes those,
// not the fit's re-pose of a combination against the model); `noise_sigma_mm` the fit's noise estimate
// (RigFitResult::noise_sigma_mm). Captures with use == false are not judged. Deterministic for any
// thread count. `measures`, when given, gets one entry per capture (same order).
std::vector<IdentityFlag> check_identity(const Mesh& neutral, const TemplateMarkers& markers,
                                         const std::vector<CaptureData>& captures, double noise_sigma_mm,
                                         const IdentityOptions& options = {}, int threads = 0,
                                         std::vector<IdentityMeasure>* measures = nullptr);

}  // namespace superpose::solver
