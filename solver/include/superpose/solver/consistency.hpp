// Does each capture show what its activations say? A scan filed under the wrong name (another
// expression, the other side, a neutral) fits without complaint: its muscle simply becomes the
// wrong shape. These checks compare the fitted motion of every muscle action that has a capture of
// its own with its FACS name: the side it moves, the region where it moves most, whether it moves.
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

}  // namespace superpose::solver
