#include "superpose/solver/consistency.hpp"

#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/solver/validate.hpp"

#include <cstdio>
#include <set>

namespace superpose::solver {
namespace {

// Regions that share a border on a face: a muscle action's peak may sit just across one.
bool neighbouring(FaceRegion a, FaceRegion b) {
  using R = FaceRegion;
  static const std::set<std::pair<R, R>> pairs = {{R::brows, R::eyes},  {R::brows, R::nose},  {R::eyes, R::nose},
                                                  {R::eyes, R::cheeks}, {R::nose, R::cheeks}, {R::nose, R::mouth},
                                                  {R::cheeks, R::mouth}, {R::cheeks, R::chin}, {R::mouth, R::chin}};
  return a == b || pairs.count({a, b}) || pairs.count({b, a});
}

std::string mm(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f mm", x);
  return b;
}

}  // namespace

std::vector<ActivationFlag> check_activations(const Rig& rig, const TemplateMarkers& markers, const std::vector<CaptureData>& captures,
                                              const ConsistencyOptions& o) {
  std::vector<ActivationFlag> flags;
  const Mesh& neutral = rig.neutral;
  const int nv = neutral.num_vertices();
  const Eigen::VectorXd area = vertex_areas(neutral.V, neutral.F);
  // The actor's left: from the right outer eye corner to the left one.
  bool have_sides = markers.count("eye_outer_L") && markers.count("eye_outer_R");
  Eigen::Vector3d mid = Eigen::Vector3d::Zero(), left = Eigen::Vector3d::UnitX();
  double eye_distance = 0;
  if (have_sides) {
    const int l = markers.at("eye_outer_L"), r = markers.at("eye_outer_R");
    if (l < 0 || r < 0 || l >= nv || r >= nv) {
      have_sides = false;
    } else {
      const Eigen::Vector3d pl = neutral.V.row(l).transpose(), pr = neutral.V.row(r).transpose();
      mid = 0.5 * (pl + pr);
      eye_distance = (pl - pr).norm();
      have_sides = eye_distance > 0;
      if (have_sides) left = (pl - pr) / eye_distance;
    }
  }
  std::vector<int> region;
  try {
    region = face_regions(neutral, markers);
  } catch (const std::exception&) {
    region.clear();  // no landmarks to place regions: the region check is skipped
  }
  for (size_t k = 0; k < rig.shapes.size(); ++k) {
    const Shape& s = rig.shapes[k];
    // The single-action capture(s) this shape was fitted from.
    std::string capture;
    for (const auto& c : captures)
      if (c.use && c.activations.size() == 1 && c.activations.count(s.name)) capture = c.name;
    if (capture.empty()) continue;
    const auto parsed = parse_shape_name(s.name);
    if (!parsed) continue;
    int peak = -1;
    double peak_mm = 0, e_left = 0, e_right = 0;
    for (int v = 0; v < nv; ++v) {
      const double d = s.delta.row(v).norm();
      if (!region.empty() && region[static_cast<size_t>(v)] < 0) continue;  // outside the face
      if (d > peak_mm) {
        peak_mm = d;
        peak = v;
      }
      if (have_sides) {
        const double side = (neutral.V.row(v).transpose() - mid).dot(left);
        if (side > o.midline_band * eye_distance) e_left += area(v) * d * d;
        if (side < -o.midline_band * eye_distance) e_right += area(v) * d * d;
      }
    }
    if (peak_mm < o.min_peak_mm) {
      flags.push_back({capture, s.name, s.name + " barely moves (largest displacement " + mm(peak_mm) +
                                            "): is capture " + capture + " a neutral, or the scan of another capture?"});
      continue;
    }
    if (have_sides && parsed->side != Side::none && e_left + e_right > 0) {
      const bool named_left = parsed->side == Side::left;
      const double own = (named_left ? e_left : e_right) / (e_left + e_right);
      if (own < o.min_own_side_share) {
        char b[64];
        std::snprintf(b, sizeof b, "%.0f %%", 100 * own);
        flags.push_back({capture, s.name,
                         s.name + " moves the actor's " + (named_left ? "right" : "left") + " side more (only " + b +
                             " of its motion is on the " + (named_left ? "left" : "right") + "): is capture " + capture +
                             " the other side's action?"});
        continue;
      }
    }
    const auto expected = facs_region(s.name);
    if (expected && !region.empty() && peak >= 0 && peak_mm >= o.min_peak_for_region_mm) {
      const auto got = static_cast<FaceRegion>(region[static_cast<size_t>(peak)]);
      if (!neighbouring(got, *expected))
        flags.push_back({capture, s.name,
                         s.name + " moves most in the " + to_string(got) + " (" + mm(peak_mm) + "), where FACS places " +
                             s.name + " in the " + to_string(*expected) + ": is capture " + capture + " another expression?"});
    }
  }
  return flags;
}

}  // namespace superpose::solver
