#include "superpose/solver/consistency.hpp"

#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/kdtree.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/solver/validate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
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

// The actor's left-right frame from the outer eye corners: their midpoint, the unit vector from
// the right corner to the left one, and their distance (valid: both markers on the mesh, apart).
struct EyeFrame {
  bool valid = false;
  Eigen::Vector3d mid = Eigen::Vector3d::Zero(), left = Eigen::Vector3d::UnitX();
  double distance = 0.0;
};
EyeFrame eye_frame(const Mesh& neutral, const TemplateMarkers& markers) {
  EyeFrame e;
  if (!markers.count("eye_outer_L") || !markers.count("eye_outer_R")) return e;
  const int l = markers.at("eye_outer_L"), r = markers.at("eye_outer_R"), nv = neutral.num_vertices();
  if (l < 0 || r < 0 || l >= nv || r >= nv) return e;
  const Eigen::Vector3d pl = neutral.V.row(l).transpose(), pr = neutral.V.row(r).transpose();
  e.distance = (pl - pr).norm();
  if (!(e.distance > 0)) return e;
  e.valid = true;
  e.mid = 0.5 * (pl + pr);
  e.left = (pl - pr) / e.distance;
  return e;
}

}  // namespace

std::vector<ActivationFlag> check_activations(const Rig& rig, const TemplateMarkers& markers, const std::vector<CaptureData>& captures,
                                              const ConsistencyOptions& o) {
  std::vector<ActivationFlag> flags;
  const Mesh& neutral = rig.neutral;
  const int nv = neutral.num_vertices();
  const Eigen::VectorXd area = vertex_areas(neutral.V, neutral.F);
  // The actor's left: from the right outer eye corner to the left one.
  const EyeFrame eyes = eye_frame(neutral, markers);
  const bool have_sides = eyes.valid;
  const Eigen::Vector3d mid = eyes.mid, left = eyes.left;
  const double eye_distance = eyes.distance;
  const std::vector<int> region = face_regions_if_placed(neutral, markers);  // empty: the region check is skipped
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

std::vector<StrayMotionFlag> check_stray_motion(const Rig& rig, const TemplateMarkers& markers, double scan_noise_sigma_mm,
                                                const StrayMotionOptions& o) {
  std::vector<StrayMotionFlag> flags;
  const Mesh& neutral = rig.neutral;
  const int nv = neutral.num_vertices();
  if (nv == 0) return flags;
  const EyeFrame eyes = eye_frame(neutral, markers);
  const double far = eyes.valid ? o.far_eye_distances * eyes.distance : o.far_mm;
  const double mirror_tolerance = eyes.valid ? o.mirror_eye_distances * eyes.distance : -1.0;
  const Eigen::Vector3d mid = eyes.mid, left = eyes.left;
  const std::vector<int> region = face_regions_if_placed(neutral, markers);
  auto region_name = [&](int v) {
    if (region.empty()) return std::string("face");
    const int r = region[static_cast<size_t>(v)];
    return r < 0 ? std::string("outside the face") : to_string(static_cast<FaceRegion>(r));
  };
  const VertexAdjacency adj = vertex_adjacency(nv, neutral.F);
  for (const Shape& s : rig.shapes) {
    const Eigen::VectorXd d = s.delta.rowwise().norm();
    if (d.size() != nv) continue;
    const double peak_mm = d.maxCoeff();
    const double high = std::max({o.min_motion_mm, o.motion_share * peak_mm, o.noise_sigmas * std::max(0.0, scan_noise_sigma_mm)});
    const double t = std::min(high, std::max(o.connect_min_mm, o.connect_share * peak_mm));
    if (!(peak_mm > high)) continue;
    // Connected patches of moving skin.
    std::vector<int> label(static_cast<size_t>(nv), -1);
    std::vector<std::vector<int>> patches;
    for (int v0 = 0; v0 < nv; ++v0) {
      if (label[static_cast<size_t>(v0)] >= 0 || !(d(v0) > t)) continue;
      const int id = static_cast<int>(patches.size());
      patches.emplace_back();
      std::vector<int> stack = {v0};
      label[static_cast<size_t>(v0)] = id;
      while (!stack.empty()) {
        const int v = stack.back();
        stack.pop_back();
        patches.back().push_back(v);
        for (int k = adj.offsets[static_cast<size_t>(v)]; k < adj.offsets[static_cast<size_t>(v) + 1]; ++k) {
          const int u = adj.neighbours[static_cast<size_t>(k)];
          if (label[static_cast<size_t>(u)] < 0 && d(u) > t) {
            label[static_cast<size_t>(u)] = id;
            stack.push_back(u);
          }
        }
      }
    }
    // The action's own patch is the one holding the most motion (a single vertex spiking past the
    // action's peak elsewhere must not take its place).
    int main_patch = 0;
    double most = -1.0;
    for (size_t pi = 0; pi < patches.size(); ++pi) {
      double sum = 0;
      for (int v : patches[pi]) sum += d(v);
      if (sum > most) {
        most = sum;
        main_patch = static_cast<int>(pi);
      }
    }
    const std::vector<int>& main = patches[static_cast<size_t>(main_patch)];
    int main_peak = main.front();
    for (int v : main)
      if (d(v) > d(main_peak)) main_peak = v;
    RowMatrix3d main_points(static_cast<Eigen::Index>(main.size()), 3);
    for (size_t i = 0; i < main.size(); ++i) main_points.row(static_cast<Eigen::Index>(i)) = neutral.V.row(main[i]);
    const KdTree tree(main_points);
    const auto parsed = parse_shape_name(s.name);
    const bool unsided = !parsed || parsed->side == Side::none;
    StrayMotionFlag best;
    std::vector<int> stray;
    for (size_t pi = 0; pi < patches.size(); ++pi) {
      if (static_cast<int>(pi) == main_patch) continue;
      double nearest2 = std::numeric_limits<double>::infinity(), mirror2 = std::numeric_limits<double>::infinity();
      int top = patches[pi].front(), above = 0;
      for (int v : patches[pi]) {
        if (d(v) > high) ++above;
        const Eigen::Vector3d p = neutral.V.row(v).transpose();
        double e2 = 0;
        tree.nearest(p, &e2);
        nearest2 = std::min(nearest2, e2);
        if (unsided && mirror_tolerance > 0) {
          tree.nearest(p - 2.0 * (p - mid).dot(left) * left, &e2);
          mirror2 = std::min(mirror2, e2);
        }
        if (d(v) > d(top)) top = v;
      }
      if (!(d(top) > high) || std::sqrt(nearest2) <= far) continue;
      if (std::sqrt(mirror2) <= mirror_tolerance) continue;  // the other half of a bilateral action
      stray.insert(stray.end(), patches[pi].begin(), patches[pi].end());
      if (d(top) <= best.motion_mm) continue;
      best.shape = s.name;
      best.motion_mm = d(top);
      best.distance_mm = std::sqrt(nearest2);
      best.vertices = above;
      best.where = region_name(top);
      best.main_region = region_name(main_peak);
      best.patch = patches[pi];
    }
    if (best.shape.empty()) continue;
    std::sort(stray.begin(), stray.end());
    best.all_patches = std::move(stray);
    auto place = [](const std::string& r) { return r == "outside the face" ? r : "in the " + r; };
    char b[400];
    std::snprintf(b, sizeof b,
                  "%s also moves skin by %.2f mm %s (%d %s, %.0f mm from its main motion %s, which peaks at %.2f mm): "
                  "a stray pull of the fit (skin paired with the wrong surface, a scan artefact there) or a second motion in its capture",
                  s.name.c_str(), best.motion_mm, place(best.where).c_str(), best.vertices, best.vertices == 1 ? "vertex" : "vertices",
                  best.distance_mm,
                  place(best.main_region).c_str(), d(main_peak));
    best.reason = b;
    flags.push_back(best);
  }
  std::stable_sort(flags.begin(), flags.end(), [](const StrayMotionFlag& a, const StrayMotionFlag& b) { return a.motion_mm > b.motion_mm; });
  return flags;
}

namespace {

// The regions no action of `activations` moves (outside the face always among them), as a mask
// over the region labels 0..5 and -1 (index 6); only the outside when an action is outside the FACS
// table.
void static_regions(const Activations& activations, std::vector<bool>& is_static) {
  is_static.assign(7, true);
  for (const auto& [name, w] : activations) {
    if (!(w > 0)) continue;
    const auto r = facs_region(name);
    if (!r) {
      for (int k = 0; k < 6; ++k) is_static[static_cast<size_t>(k)] = false;
      return;
    }
    for (int k = 0; k < 6; ++k)
      if (neighbouring(static_cast<FaceRegion>(k), *r)) is_static[static_cast<size_t>(k)] = false;
  }
}

std::string region_list(const std::vector<bool>& is_static) {
  std::string s = "outside the face";
  for (int k = 0; k < 6; ++k)
    if (is_static[static_cast<size_t>(k)]) s += ", " + to_string(static_cast<FaceRegion>(k));
  return s;
}

}  // namespace

std::vector<IdentityFlag> check_identity(const Mesh& neutral_in, const TemplateMarkers& markers,
                                         const std::vector<CaptureData>& captures, double noise_sigma_mm,
                                         const IdentityOptions& o, int threads, std::vector<IdentityMeasure>* measures) {
  std::vector<IdentityMeasure> out(captures.size());
  for (size_t c = 0; c < captures.size(); ++c) out[c].capture = captures[c].name;
  std::vector<IdentityFlag> flags;
  const std::vector<int> region = face_regions_if_placed(neutral_in, markers);  // empty: nothing is judged
  const int nv = neutral_in.num_vertices();
  if (region.size() != static_cast<size_t>(nv) || neutral_in.num_faces() == 0) {
    if (measures) *measures = out;
    return flags;
  }
  const RowMatrix3d N = vertex_normals(neutral_in.V, neutral_in.F);
  const Eigen::VectorXd area = vertex_areas(neutral_in.V, neutral_in.F);
  const double total_area = area.sum();
  const double sigma = std::max(noise_sigma_mm, o.min_noise_mm);
  const double cos_max = std::cos(o.max_normal_angle_deg * M_PI / 180.0);
  parallel_for(static_cast<int>(captures.size()), threads, [&](int ci) {
    check_interrupt();
    const CaptureData& cd = captures[static_cast<size_t>(ci)];
    IdentityMeasure& m = out[static_cast<size_t>(ci)];
    if (!cd.use || cd.scan.mesh.num_faces() == 0) return;
    std::vector<bool> is_static;
    static_regions(cd.activations, is_static);
    m.static_regions = region_list(is_static);
    std::vector<int> verts;
    double static_area = 0;
    for (int v = 0; v < nv; ++v) {
      const int r = region[static_cast<size_t>(v)];
      if (is_static[static_cast<size_t>(r < 0 ? 6 : r)]) {
        verts.push_back(v);
        static_area += area(v);
      }
    }
    m.static_area_share = total_area > 0 ? static_area / total_area : 0.0;
    if (verts.empty() || !(static_area > 0)) return;
    // The aligned scan: its nearest vertex to each static vertex of the neutral, and the distance to its
    // tangent plane there (a k-d tree costs a tenth of a closest-point hierarchy to build). A nearest vertex
    // farther along the surface than the scan's edge length means the neutral vertex lies beyond the
    // scan's border or over a hole: no data there.
    const RowMatrix3d P = cd.pose.apply(cd.scan.mesh.V);
    const RowMatrix3d PN = vertex_normals(P, cd.scan.mesh.F);
    const double spacing = mean_edge_length(P, cd.scan.mesh.F);
    const KdTree tree(P);
    std::vector<std::pair<double, double>> d;  // (distance, area); infinity: the normals disagree
    d.reserve(verts.size());
    double data_area = 0;
    const double max_d2 = o.max_distance_mm * o.max_distance_mm;
    for (int v : verts) {
      const Eigen::Vector3d x = neutral_in.V.row(v).transpose();
      double d2 = 0;
      const int j = tree.nearest(x, &d2);
      if (j < 0 || d2 > max_d2) continue;  // no scan there
      const Eigen::Vector3d n = PN.row(j).transpose();
      if (n.squaredNorm() < 0.5) continue;  // a vertex of no face
      const Eigen::Vector3d e = x - P.row(j).transpose();
      const double normal_part = n.dot(e);
      if ((e - normal_part * n).norm() > spacing) continue;  // beyond a border or over a hole
      const double agree = std::abs(n.dot(N.row(v).transpose()));  // either winding
      d.emplace_back(agree > cos_max ? std::abs(normal_part) : std::numeric_limits<double>::infinity(), area(v));
      data_area += area(v);
    }
    m.data_share = data_area / static_area;
    if (m.data_share < o.min_data_share || d.empty()) return;
    std::sort(d.begin(), d.end());
    double acc = 0;
    m.quantile_mm = d.back().first;
    for (const auto& [dist, a] : d) {
      acc += a;
      if (acc >= o.quantile * data_area) {
        m.quantile_mm = dist;
        break;
      }
    }
    m.sigmas = m.quantile_mm / sigma;
    m.judged = true;
  });
  for (const IdentityMeasure& m : out) {
    if (!m.judged || !(m.sigmas > o.max_quantile_sigmas)) continue;
    char pct[16], share[16], times[32], noise[32];
    std::snprintf(pct, sizeof pct, "%.0f %%", 100 * (1 - o.quantile));
    std::snprintf(share, sizeof share, "%.0f %%", 100 * m.static_area_share);
    std::snprintf(noise, sizeof noise, "%.3f mm", sigma);
    std::string seen;
    if (std::isfinite(m.quantile_mm)) {
      std::snprintf(times, sizeof times, "%.0f", m.sigmas);
      seen = "lies " + mm(m.quantile_mm) + " or more from the neutral, " + times + " times the scan noise (" + noise + ")";
    } else {
      seen = "faces another way than the neutral's surface there";
    }
    flags.push_back({m.capture, m, sigma,
                     "its scan does not match the neutral where none of its actions moves skin (" + m.static_regions + ", " +
                         share + " of the face): " + pct + " of that skin " + seen +
                         ", where a capture of the same person stays within a few noise sigmas: is capture " + m.capture +
                         " a scan of another person?"});
  }
  if (measures) *measures = std::move(out);
  return flags;
}

}  // namespace superpose::solver
