#include "superpose/solver/validate.hpp"

#include "superpose/mesh/closest_point.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/mesh/rigid.hpp"
#include "superpose/mesh/topology.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cmath>
#include <limits>
#include <queue>
#include <utility>

namespace superpose::solver {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int kOutside = -1;
constexpr int kNumRegions = 6;  // FaceRegion values

const int* find_marker(const TemplateMarkers& m, const char* name) {
  const auto it = m.find(name);
  return it == m.end() ? nullptr : &it->second;
}

// Vertices not hidden behind another part of the mesh seen from the front (step 4 of the region rule).
std::vector<bool> front_visible(const RowMatrix3d& V, const RowMatrix3i& F, const FaceFrame& f) {
  const int nv = static_cast<int>(V.rows());
  std::vector<bool> visible(static_cast<size_t>(nv), true);
  if (nv == 0 || F.rows() == 0) return visible;
  const double edge = median_edge_length(V, F);
  if (!(edge > 0)) return visible;
  const double cell = 0.5 * edge, tol = edge;
  // a = along left, b = along up, depth = along forward (larger: nearer the viewer).
  std::vector<Eigen::Vector3d> P(static_cast<size_t>(nv));
  Eigen::Vector2d lo(std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()), hi = -lo;
  for (int i = 0; i < nv; ++i) {
    const Eigen::Vector3d p = V.row(i).transpose() - f.centre;
    P[static_cast<size_t>(i)] = Eigen::Vector3d(p.dot(f.left), p.dot(f.up), p.dot(f.forward));
    lo = lo.cwiseMin(P[static_cast<size_t>(i)].head<2>());
    hi = hi.cwiseMax(P[static_cast<size_t>(i)].head<2>());
  }
  const int W = std::min(4096, static_cast<int>(std::ceil((hi.x() - lo.x()) / cell)) + 1);
  const int H = std::min(4096, static_cast<int>(std::ceil((hi.y() - lo.y()) / cell)) + 1);
  const double cx = (hi.x() - lo.x()) / std::max(1, W - 1), cy = (hi.y() - lo.y()) / std::max(1, H - 1);
  std::vector<double> z(static_cast<size_t>(W) * static_cast<size_t>(H), -std::numeric_limits<double>::infinity());
  auto gx = [&](double a) { return (a - lo.x()) / (cx > 0 ? cx : 1.0); };
  auto gy = [&](double b) { return (b - lo.y()) / (cy > 0 ? cy : 1.0); };
  for (Eigen::Index t = 0; t < F.rows(); ++t) {
    const Eigen::Vector3d& A = P[static_cast<size_t>(F(t, 0))];
    const Eigen::Vector3d& B = P[static_cast<size_t>(F(t, 1))];
    const Eigen::Vector3d& C = P[static_cast<size_t>(F(t, 2))];
    const double ax = gx(A.x()), ay = gy(A.y()), bx = gx(B.x()), by = gy(B.y()), qx = gx(C.x()), qy = gy(C.y());
    const double area = (bx - ax) * (qy - ay) - (by - ay) * (qx - ax);
    if (std::abs(area) < 1e-12) continue;
    const int x0 = std::max(0, static_cast<int>(std::ceil(std::min({ax, bx, qx}))));
    const int x1 = std::min(W - 1, static_cast<int>(std::floor(std::max({ax, bx, qx}))));
    const int y0 = std::max(0, static_cast<int>(std::ceil(std::min({ay, by, qy}))));
    const int y1 = std::min(H - 1, static_cast<int>(std::floor(std::max({ay, by, qy}))));
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const double l0 = ((bx - x) * (qy - y) - (by - y) * (qx - x)) / area;
        const double l1 = ((qx - x) * (ay - y) - (qy - y) * (ax - x)) / area;
        const double l2 = 1.0 - l0 - l1;
        if (l0 < -1e-9 || l1 < -1e-9 || l2 < -1e-9) continue;
        const double d = l0 * A.z() + l1 * B.z() + l2 * C.z();
        double& zz = z[static_cast<size_t>(y) * static_cast<size_t>(W) + static_cast<size_t>(x)];
        zz = std::max(zz, d);
      }
  }
  for (int i = 0; i < nv; ++i) {
    const Eigen::Vector3d& p = P[static_cast<size_t>(i)];
    const int x = static_cast<int>(std::lround(gx(p.x()))), y = static_cast<int>(std::lround(gy(p.y())));
    bool hidden = true;
    for (int dy = -1; dy <= 1 && hidden; ++dy)
      for (int dx = -1; dx <= 1 && hidden; ++dx) {
        const int u = x + dx, v = y + dy;
        if (u < 0 || v < 0 || u >= W || v >= H) { hidden = false; break; }
        const double front = z[static_cast<size_t>(v) * static_cast<size_t>(W) + static_cast<size_t>(u)];
        if (!(front > p.z() + tol)) hidden = false;  // an empty cell, or this vertex is (near) the front
      }
    visible[static_cast<size_t>(i)] = !hidden;
  }
  return visible;
}

}  // namespace

// ------------------------------------------------------------------------------------ face regions

std::vector<int> face_regions_if_placed(const Mesh& neutral, const TemplateMarkers& markers, const RegionOptions& options) {
  try {
    return face_regions(neutral, markers, options);
  } catch (const std::exception&) {
    return {};
  }
}

std::vector<int> face_regions(const Mesh& neutral, const TemplateMarkers& markers, const RegionOptions& options) {
  const int nv = neutral.num_vertices();
  for (const auto& [name, idx] : markers)
    if (idx < 0 || idx >= nv)
      throw InvalidInputError("template markers: '" + name + "' is vertex " + std::to_string(idx) + ", the rig has " +
                              std::to_string(nv) + " vertices");
  struct Seed {
    int vertex;
    int label;
  };
  std::vector<Seed> seeds;
  auto add = [&](const char* name, int label) {
    if (const int* v = find_marker(markers, name)) seeds.push_back({*v, label});
  };
  const int brows = static_cast<int>(FaceRegion::brows), eyes = static_cast<int>(FaceRegion::eyes),
            nose = static_cast<int>(FaceRegion::nose), cheeks = static_cast<int>(FaceRegion::cheeks),
            mouth = static_cast<int>(FaceRegion::mouth), chin = static_cast<int>(FaceRegion::chin);
  for (const char* n : {"brow_inner_L", "brow_mid_L", "brow_outer_L", "brow_inner_R", "brow_mid_R", "brow_outer_R",
                        "mk_forehead_C", "mk_forehead_L", "mk_forehead_R"})
    add(n, brows);
  for (const char* n : {"eye_inner_L", "eye_outer_L", "eye_inner_R", "eye_outer_R"}) add(n, eyes);
  for (const char* n : {"nose_tip", "nasion", "subnasale", "nostril_wing_L", "nostril_wing_R", "mk_nose_bridge"})
    add(n, nose);
  for (const char* n : {"mouth_corner_L", "mouth_corner_R", "upper_lip_mid", "lower_lip_mid"}) add(n, mouth);
  add("chin", chin);
  add("jaw_L", cheeks);
  add("jaw_R", cheeks);
  const bool any_face_seed = !seeds.empty();
  for (const char* n : {"mk_temple_L", "mk_temple_R", "mk_scalp_C"}) add(n, kOutside);
  if (!any_face_seed)
    throw InvalidInputError("template markers: no facial landmark (eye, brow, nose, mouth, chin) to define face regions");

  // Cheek seeds placed between landmarks, snapped to the nearest vertex.
  auto nearest_vertex = [&](const Eigen::Vector3d& p) {
    int best = 0;
    double bd = std::numeric_limits<double>::infinity();
    for (int i = 0; i < nv; ++i) {
      const double d = (neutral.V.row(i).transpose() - p).squaredNorm();
      if (d < bd) { bd = d; best = i; }
    }
    return best;
  };
  {
    const int* ll = find_marker(markers, "lower_lip_mid");
    const int* ch = find_marker(markers, "chin");
    if (ll && ch) seeds.push_back({nearest_vertex(0.5 * (neutral.vertex(*ll) + neutral.vertex(*ch))), chin});
    for (const char* jaw : {"jaw_L", "jaw_R"}) {
      const int* j = find_marker(markers, jaw);
      if (ch && j) seeds.push_back({nearest_vertex(neutral.vertex(*ch) + (neutral.vertex(*j) - neutral.vertex(*ch)) / 3.0), chin});
    }
  }
  for (const char* side : {"L", "R"}) {
    const std::string s(side);
    const int* eo = find_marker(markers, ("eye_outer_" + s).c_str());
    const int* mc = find_marker(markers, ("mouth_corner_" + s).c_str());
    const int* nw = find_marker(markers, ("nostril_wing_" + s).c_str());
    if (eo && mc) seeds.push_back({nearest_vertex(0.5 * (neutral.vertex(*eo) + neutral.vertex(*mc))), cheeks});
    if (eo && nw) seeds.push_back({nearest_vertex(0.5 * (neutral.vertex(*eo) + neutral.vertex(*nw))), cheeks});
  }

  double scale = 0.0;
  const int* el = find_marker(markers, "eye_outer_L");
  const int* er = find_marker(markers, "eye_outer_R");
  if (el && er) scale = (neutral.vertex(*el) - neutral.vertex(*er)).norm();
  if (!(scale > 0)) scale = 0.5 * bounding_box(neutral.V).diagonal();
  const double reach = options.max_distance_factor * scale;

  // Multi-source Dijkstra; ties broken by seed order (deterministic).
  const VertexAdjacency adj = vertex_adjacency(nv, neutral.F);
  std::vector<double> dist(static_cast<size_t>(nv), std::numeric_limits<double>::infinity());
  std::vector<int> label(static_cast<size_t>(nv), kOutside);
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  for (const Seed& s : seeds) {
    if (dist[static_cast<size_t>(s.vertex)] == 0.0) continue;  // first seed on a vertex wins
    dist[static_cast<size_t>(s.vertex)] = 0.0;
    label[static_cast<size_t>(s.vertex)] = s.label;
    queue.emplace(0.0, s.vertex);
  }
  while (!queue.empty()) {
    const auto [d, v] = queue.top();
    queue.pop();
    if (d > dist[static_cast<size_t>(v)]) continue;
    for (int k = adj.offsets[static_cast<size_t>(v)]; k < adj.offsets[static_cast<size_t>(v) + 1]; ++k) {
      const int u = adj.neighbours[static_cast<size_t>(k)];
      const double du = d + (neutral.V.row(u) - neutral.V.row(v)).norm();
      if (du < dist[static_cast<size_t>(u)]) {
        dist[static_cast<size_t>(u)] = du;
        label[static_cast<size_t>(u)] = label[static_cast<size_t>(v)];
        queue.emplace(du, u);
      }
    }
  }
  for (int i = 0; i < nv; ++i)
    if (dist[static_cast<size_t>(i)] > reach) label[static_cast<size_t>(i)] = kOutside;
  if (options.front_visible_only) {
    const std::vector<bool> visible = front_visible(neutral.V, neutral.F, face_frame(neutral, markers));
    for (int i = 0; i < nv; ++i)
      if (!visible[static_cast<size_t>(i)]) label[static_cast<size_t>(i)] = kOutside;
  }
  return label;
}

FaceFrame face_frame(const Mesh& neutral, const TemplateMarkers& markers) {
  FaceFrame f;
  if (neutral.num_vertices() == 0) return f;
  auto pos = [&](const char* n) -> std::optional<Eigen::Vector3d> {
    const int* v = find_marker(markers, n);
    if (!v || *v < 0 || *v >= neutral.num_vertices()) return std::nullopt;
    return neutral.vertex(*v);
  };
  const auto el = pos("eye_outer_L"), er = pos("eye_outer_R"), nt = pos("nose_tip"), ch = pos("chin"),
             na = pos("nasion");
  f.centre = bounding_box(neutral.V).center();
  if (el && er && nt && ch) {
    const Eigen::Vector3d left = (*el - *er).normalized();
    const Eigen::Vector3d top = na ? *na : 0.5 * (*el + *er);
    Eigen::Vector3d up = top - *ch;
    up = (up - up.dot(left) * left).normalized();
    Eigen::Vector3d forward = left.cross(up);  // right-handed: left x up points out of the face or into it
    const Eigen::Vector3d eyes_mid = 0.5 * (*el + *er);
    if (forward.dot(*nt - eyes_mid) < 0) forward = -forward;
    f.left = left;
    f.up = up;
    f.forward = forward.normalized();
    f.centre = (*nt + *ch + *el + *er) / 4.0;
    return f;
  }
  // Principal axes: largest spread = up, smallest = forward, oriented along the mean normal.
  const Eigen::RowVector3d mean = neutral.V.colwise().mean();
  const Eigen::Matrix3d C = (neutral.V.rowwise() - mean).transpose() * (neutral.V.rowwise() - mean);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C);
  Eigen::Vector3d forward = es.eigenvectors().col(0);
  const RowMatrix3d N = vertex_normals(neutral.V, neutral.F);
  if (forward.dot(N.colwise().sum().transpose()) < 0) forward = -forward;
  f.up = es.eigenvectors().col(2);
  f.forward = forward;
  f.left = f.up.cross(f.forward).normalized();
  f.centre = mean.transpose();
  return f;
}

// ---------------------------------------------------------------------------------------- statistics

DistanceStats distance_stats(const std::vector<double>& d) {
  std::vector<double> v;
  v.reserve(d.size());
  for (double x : d)
    if (std::isfinite(x)) v.push_back(x);
  DistanceStats s;
  s.count = static_cast<int>(v.size());
  if (v.empty()) {
    s.mean_mm = s.rms_mm = s.p95_mm = s.max_mm = kNaN;
    return s;
  }
  std::sort(v.begin(), v.end());
  double sum = 0.0, sq = 0.0;
  for (double x : v) {
    sum += x;
    sq += x * x;
  }
  const double n = static_cast<double>(v.size());
  s.mean_mm = sum / n;
  s.rms_mm = std::sqrt(sq / n);
  s.max_mm = v.back();
  const double pos = 0.95 * (n - 1);
  const size_t i = static_cast<size_t>(pos);
  s.p95_mm = i + 1 < v.size() ? v[i] + (pos - static_cast<double>(i)) * (v[i + 1] - v[i]) : v.back();
  return s;
}

// ---------------------------------------------------------------------------------------- validation

namespace {

struct Directional {
  std::vector<double> rig_to_scan;  // #V
  std::vector<double> scan_to_rig;  // #scan vertices
};

// rig->scan for every rig vertex, scan->rig for the scan vertices over the face.
// The aligned scan, cropped to the faces that can matter (within max_distance of the box around the
// rig's face in this capture), with per face "no data of its own" and per vertex "on a border", both
// taken from the whole scan so that the crop adds no border: a triangle touching a border or hole of
// the scan, or stretched over an occlusion (longest edge above stretch x the median edge length).
struct PreparedScan {
  MeshSurface surface;
  std::vector<bool> unreliable_face;  // per cropped face
  std::vector<bool> border_vertex;    // per cropped vertex
};

PreparedScan prepare_scan(const RowMatrix3d& S, const RowMatrix3i& F, const BoundingBox& box, double max_distance,
                          double stretch) {
  const std::vector<bool> border = boundary_vertices(static_cast<int>(S.rows()), F);
  const double limit = stretch > 0 ? stretch * median_edge_length(S, F) : std::numeric_limits<double>::infinity();
  const Eigen::Vector3d lo = box.min.array() - max_distance, hi = box.max.array() + max_distance;
  std::vector<int> remap(static_cast<size_t>(S.rows()), -1);
  std::vector<int> kept;
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    Eigen::Vector3d flo = S.row(F(f, 0)).transpose(), fhi = flo;
    for (int k = 1; k < 3; ++k) {
      flo = flo.cwiseMin(S.row(F(f, k)).transpose());
      fhi = fhi.cwiseMax(S.row(F(f, k)).transpose());
    }
    if ((fhi.array() < lo.array()).any() || (flo.array() > hi.array()).any()) continue;
    kept.push_back(static_cast<int>(f));
  }
  PreparedScan p;
  int nv = 0;
  for (int f : kept)
    for (int k = 0; k < 3; ++k) {
      int& m = remap[static_cast<size_t>(F(f, k))];
      if (m < 0) m = nv++;
    }
  RowMatrix3d V(nv, 3);
  p.border_vertex.assign(static_cast<size_t>(nv), false);
  for (Eigen::Index i = 0; i < S.rows(); ++i) {
    const int m = remap[static_cast<size_t>(i)];
    if (m < 0) continue;
    V.row(m) = S.row(i);
    p.border_vertex[static_cast<size_t>(m)] = border[static_cast<size_t>(i)];
  }
  RowMatrix3i G(static_cast<Eigen::Index>(kept.size()), 3);
  p.unreliable_face.assign(kept.size(), false);
  for (size_t j = 0; j < kept.size(); ++j) {
    const int f = kept[j];
    double longest = 0.0;
    bool on_border = false;
    for (int k = 0; k < 3; ++k) {
      G(static_cast<Eigen::Index>(j), k) = remap[static_cast<size_t>(F(f, k))];
      on_border = on_border || border[static_cast<size_t>(F(f, k))];
      longest = std::max(longest, (S.row(F(f, k)) - S.row(F(f, (k + 1) % 3))).norm());
    }
    p.unreliable_face[j] = on_border || longest > limit;
  }
  p.surface = MeshSurface(V, G);
  return p;
}

BoundingBox face_box(const RowMatrix3d& X, const std::vector<int>& region) {
  BoundingBox b;
  b.min = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  b.max = -b.min;
  for (Eigen::Index i = 0; i < X.rows(); ++i)
    if (region[static_cast<size_t>(i)] >= 0) {
      b.min = b.min.cwiseMin(X.row(i).transpose());
      b.max = b.max.cwiseMax(X.row(i).transpose());
    }
  return b;
}

BoundingBox merge(const BoundingBox& a, const BoundingBox& b) {
  BoundingBox m;
  m.min = a.min.cwiseMin(b.min);
  m.max = a.max.cwiseMax(b.max);
  return m;
}

Directional measure(const RowMatrix3d& X, const RowMatrix3i& F, const std::vector<int>& region, const PreparedScan& ps,
                    const ValidateOptions& o) {
  const MeshSurface& scan = ps.surface;
  Directional r;
  const int nv = static_cast<int>(X.rows());
  r.rig_to_scan.assign(static_cast<size_t>(nv), kNaN);
  const RowMatrix3d NX = vertex_normals(X, F);
  const bool check_normals = o.max_normal_angle_deg > 0;
  const double min_cos = std::cos(o.max_normal_angle_deg * M_PI / 180.0);
  std::vector<double> cosines(static_cast<size_t>(nv), 0.0);
  double sign_sum = 0.0;
  for (int i = 0; i < nv; ++i) {
    if (region[static_cast<size_t>(i)] < 0) continue;
    const SurfaceHit h = scan.closest(X.row(i).transpose(), o.max_distance_mm);
    if (!h.valid() || ps.unreliable_face[static_cast<size_t>(h.face)]) continue;
    r.rig_to_scan[static_cast<size_t>(i)] = std::sqrt(h.squared_distance);
    if (check_normals) {
      cosines[static_cast<size_t>(i)] = NX.row(i).dot(scan.normal_at(h).transpose());
      sign_sum += cosines[static_cast<size_t>(i)] >= 0 ? 1.0 : -1.0;
    }
  }
  // The scan's winding is its own: orient its normals by the majority.
  const double orient = sign_sum < 0 ? -1.0 : 1.0;
  if (check_normals)
    for (int i = 0; i < nv; ++i)
      if (std::isfinite(r.rig_to_scan[static_cast<size_t>(i)]) && orient * cosines[static_cast<size_t>(i)] < min_cos)
        r.rig_to_scan[static_cast<size_t>(i)] = kNaN;
  if (!o.scan_to_rig) return r;
  // Scan vertices whose closest rig point is on a face-region triangle away from the borders of the
  // face region (the rig's own borders and the edge of the region): a surface of those triangles only.
  std::vector<int> face_tris;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    if (region[static_cast<size_t>(F(f, 0))] >= 0 && region[static_cast<size_t>(F(f, 1))] >= 0 &&
        region[static_cast<size_t>(F(f, 2))] >= 0)
      face_tris.push_back(static_cast<int>(f));
  RowMatrix3i FF(static_cast<Eigen::Index>(face_tris.size()), 3);
  for (size_t j = 0; j < face_tris.size(); ++j) FF.row(static_cast<Eigen::Index>(j)) = F.row(face_tris[j]);
  const RowMatrix3d& S = scan.vertices();
  r.scan_to_rig.assign(static_cast<size_t>(S.rows()), kNaN);
  if (FF.rows() == 0) return r;
  const MeshSurface rig_surface(X, FF);
  for (Eigen::Index i = 0; i < S.rows(); ++i) {
    if (ps.border_vertex[static_cast<size_t>(i)]) continue;
    const SurfaceHit h = rig_surface.closest(S.row(i).transpose(), o.max_distance_mm);
    if (!h.valid() || rig_surface.touches_border(h)) continue;
    if (check_normals &&
        orient * rig_surface.normal_at(h).dot(scan.vertex_normals().row(i).transpose()) < min_cos)
      continue;
    r.scan_to_rig[static_cast<size_t>(i)] = std::sqrt(h.squared_distance);
  }
  return r;
}

double coverage(const std::vector<double>& d, const Eigen::VectorXd& area, const std::vector<int>& region, int which,
                double threshold) {
  double total = 0.0, covered = 0.0;
  for (size_t i = 0; i < d.size(); ++i) {
    const int r = region[i];
    if (r < 0 || (which >= 0 && r != which)) continue;
    const double a = area(static_cast<Eigen::Index>(i));
    total += a;
    if (std::isfinite(d[i]) && d[i] <= threshold) covered += a;
  }
  return total > 0 ? covered / total : 0.0;
}

// Share of the finite entries of d above threshold (CaptureValidation::scan_missed); NaN without any.
double share_over(const std::vector<double>& d, double threshold) {
  size_t n = 0, over = 0;
  for (double x : d)
    if (std::isfinite(x)) {
      ++n;
      over += x > threshold ? 1 : 0;
    }
  return n > 0 ? static_cast<double>(over) / static_cast<double>(n) : kNaN;
}

std::vector<double> select(const std::vector<double>& d, const std::vector<int>& region, int which) {
  std::vector<double> out;
  for (size_t i = 0; i < d.size(); ++i)
    if (region[i] == which) out.push_back(d[i]);
  return out;
}

}  // namespace

ValidationResult validate(const Rig& rig, const std::vector<Scan>& scans, const Scan& neutral,
                          const TemplateMarkers& template_markers, const ValidateOptions& options,
                          const std::vector<AlignmentResult>& alignment) {
  const auto t0 = std::chrono::steady_clock::now();
  if (!(options.max_distance_mm > 0))
    throw InvalidInputError("validate: max_distance_mm must be > 0, got " + std::to_string(options.max_distance_mm));
  if (!(options.max_normal_angle_deg <= 180.0))
    throw InvalidInputError("validate: max_normal_angle_deg must be <= 180, got " + std::to_string(options.max_normal_angle_deg));
  if (!(options.coverage_mm > 0))
    throw InvalidInputError("validate: coverage_mm must be > 0, got " + std::to_string(options.coverage_mm));
  if (!(options.miss_mm > 0))
    throw InvalidInputError("validate: miss_mm must be > 0, got " + std::to_string(options.miss_mm));
  if (options.holdout && !options.refit)
    throw SolverError("validate: holdout asked for but no refit function was given (the corrective solve is needed)");
  ValidationResult res;
  res.miss_mm = options.miss_mm;
  const ActivationPlan plan = rig.plan();
  // Check the activations before any heavy work.
  std::vector<Eigen::VectorXd> weights(scans.size());
  for (size_t i = 0; i < scans.size(); ++i) {
    try {
      weights[i] = rig.weights(scans[i].activations);
    } catch (const InvalidInputError& e) {
      throw InvalidInputError("validate: capture '" + scans[i].name + "': " + e.what() + " (the rig has no such shape)");
    }
  }
  if (!alignment.empty()) {
    if (alignment.size() != scans.size())
      throw InvalidInputError("validate: the alignment has " + std::to_string(alignment.size()) + " results for " +
                              std::to_string(scans.size()) + " captures");
    for (size_t i = 0; i < scans.size(); ++i)
      if (alignment[i].name != scans[i].name)
        throw InvalidInputError("validate: alignment[" + std::to_string(i) + "] is for '" + alignment[i].name +
                                "', expected capture '" + scans[i].name + "'");
    res.alignment = alignment;
  } else {
    AlignOptions ao = options.align;
    ao.threads = options.threads;
    res.alignment = align_scans(scans, neutral, ao);
  }
  res.vertex_region = face_regions(rig.neutral, template_markers, options.regions);
  res.frame = face_frame(rig.neutral, template_markers);
  std::vector<bool> present(kNumRegions, false);
  for (int r : res.vertex_region)
    if (r >= 0) present[static_cast<size_t>(r)] = true;

  const int n = static_cast<int>(scans.size());
  res.captures.resize(scans.size());
  std::atomic<int> done{0};
  parallel_for(n, options.threads, [&](int ci) {
    check_interrupt();
    const size_t c = static_cast<size_t>(ci);
    const Scan& scan = scans[c];
    CaptureValidation& out = res.captures[c];
    out.name = scan.name;
    out.activations = scan.activations;
    const Eigen::VectorXd a = plan.activations(weights[c]);
    out.correctives_active = a.size() > 0 && a.cwiseAbs().maxCoeff() > 0.0;
    // The face region of this pose: vertices hidden from the front in it (pressed lips) are left out.
    auto pose_region = [&](const RowMatrix3d& X) {
      std::vector<int> r = res.vertex_region;
      if (!options.visible_only) return r;
      const std::vector<bool> visible = front_visible(X, rig.neutral.F, res.frame);
      for (size_t i = 0; i < r.size(); ++i)
        if (!visible[i]) r[i] = kOutside;
      return r;
    };
    const RowMatrix3d X = evaluate(rig, plan, weights[c]);
    const std::vector<int> region = pose_region(X);
    RowMatrix3d X0 = X;
    std::vector<int> region0 = region;
    if (out.correctives_active) {
      EvaluateOptions eo;
      eo.correctives = false;
      X0 = evaluate(rig, plan, weights[c], eo);
      region0 = pose_region(X0);
    }
    const PreparedScan ps = prepare_scan(res.alignment[c].scan_to_neutral.apply(scan.mesh.V), scan.mesh.F,
                                         merge(face_box(X, region), face_box(X0, region0)), options.max_distance_mm,
                                         options.max_stretch);
    const Directional dc = measure(X, rig.neutral.F, region, ps, options);
    Directional dp = out.correctives_active ? measure(X0, rig.neutral.F, region0, ps, options) : dc;
    out.rig_to_scan = distance_stats(dc.rig_to_scan);
    out.scan_to_rig = distance_stats(dc.scan_to_rig);
    out.rig_to_scan_pure = distance_stats(dp.rig_to_scan);
    out.scan_to_rig_pure = distance_stats(dp.scan_to_rig);
    const Eigen::VectorXd area = vertex_areas(X, rig.neutral.F);
    const Eigen::VectorXd area0 = out.correctives_active ? vertex_areas(X0, rig.neutral.F) : area;
    out.coverage = coverage(dc.rig_to_scan, area, region, -1, options.coverage_mm);
    out.coverage_pure = coverage(dp.rig_to_scan, area0, region0, -1, options.coverage_mm);
    out.scan_missed = share_over(dc.scan_to_rig, options.miss_mm);
    out.scan_missed_pure = share_over(dp.scan_to_rig, options.miss_mm);
    for (int r = 0; r < kNumRegions; ++r) {
      if (!present[static_cast<size_t>(r)]) continue;
      RegionValidation rv;
      rv.region = static_cast<FaceRegion>(r);
      rv.rig_to_scan = distance_stats(select(dc.rig_to_scan, region, r));
      rv.rig_to_scan_pure = distance_stats(select(dp.rig_to_scan, region0, r));
      rv.coverage = coverage(dc.rig_to_scan, area, region, r, options.coverage_mm);
      out.regions.push_back(rv);
    }
    out.rig_to_scan_distance = dc.rig_to_scan;
    out.rig_to_scan_distance_pure = std::move(dp.rig_to_scan);
    const int k = ++done;
    if (options.progress) options.progress(k, n, scan.name);
  });

  if (options.holdout) {
    ValidateOptions one = options;
    one.scan_to_rig = false;
    for (size_t c = 0; c < scans.size(); ++c) {
      if (scans[c].activations.size() < 2) continue;
      check_interrupt();
      const Rig refit = options.refit(static_cast<int>(c), scans[c].name);
      if (refit.neutral.num_vertices() != rig.neutral.num_vertices())
        throw SolverError("validate: the holdout refit without '" + scans[c].name + "' returned a rig of " +
                          std::to_string(refit.neutral.num_vertices()) + " vertices, expected " +
                          std::to_string(rig.neutral.num_vertices()));
      const RowMatrix3d X = evaluate(refit, scans[c].activations);
      std::vector<int> region = res.vertex_region;
      if (options.visible_only) {
        const std::vector<bool> visible = front_visible(X, refit.neutral.F, res.frame);
        for (size_t i = 0; i < region.size(); ++i)
          if (!visible[i]) region[i] = kOutside;
      }
      const PreparedScan ps = prepare_scan(res.alignment[c].scan_to_neutral.apply(scans[c].mesh.V), scans[c].mesh.F,
                                           face_box(X, region), options.max_distance_mm, options.max_stretch);
      res.captures[c].holdout = distance_stats(measure(X, refit.neutral.F, region, ps, one).rig_to_scan);
    }
  }

  ValidationSummary& s = res.summary;
  double hold = 0.0;
  int nh = 0, nr = 0;
  s.worst_rms_mm = -1.0;
  for (const auto& c : res.captures) {
    if (c.rig_to_scan.count > 0) {
      s.mean_rms_mm += c.rig_to_scan.rms_mm;
      s.mean_rms_pure_mm += c.rig_to_scan_pure.rms_mm;
      ++nr;
      if (c.rig_to_scan.rms_mm > s.worst_rms_mm) {
        s.worst_rms_mm = c.rig_to_scan.rms_mm;
        s.worst_capture = c.name;
      }
    }
    s.mean_coverage += c.coverage;
    if (c.holdout && c.holdout->count > 0) {
      hold += c.holdout->rms_mm;
      ++nh;
    }
  }
  if (nr > 0) {
    s.mean_rms_mm /= nr;
    s.mean_rms_pure_mm /= nr;
  } else {
    s.mean_rms_mm = s.mean_rms_pure_mm = s.worst_rms_mm = kNaN;
  }
  if (!res.captures.empty()) s.mean_coverage /= static_cast<double>(res.captures.size());
  // The face skin no capture covers, by the rest pose's area.
  {
    const int nv = rig.neutral.num_vertices();
    const Eigen::VectorXd rest_area = vertex_areas(rig.neutral.V, rig.neutral.F);
    res.unseen.assign(static_cast<size_t>(nv), false);
    double face = 0.0, unseen = 0.0;
    std::vector<double> region_area(kNumRegions, 0.0), region_unseen(kNumRegions, 0.0);
    for (int v = 0; v < nv; ++v) {
      const int r = res.vertex_region[static_cast<size_t>(v)];
      if (r < 0) continue;
      bool covered = false;
      for (const auto& c : res.captures) {
        const double d = c.rig_to_scan_distance.empty() ? kNaN : c.rig_to_scan_distance[static_cast<size_t>(v)];
        if (d <= options.coverage_mm) {  // false for NaN (no data)
          covered = true;
          break;
        }
      }
      face += rest_area(v);
      region_area[static_cast<size_t>(r)] += rest_area(v);
      if (!covered) {
        res.unseen[static_cast<size_t>(v)] = true;
        unseen += rest_area(v);
        region_unseen[static_cast<size_t>(r)] += rest_area(v);
      }
    }
    s.unseen_share = face > 0 ? unseen / face : 0.0;
    for (int r = 0; r < kNumRegions; ++r)
      if (present[static_cast<size_t>(r)] && region_area[static_cast<size_t>(r)] > 0)
        s.unseen_share_by_region.push_back({static_cast<FaceRegion>(r), region_unseen[static_cast<size_t>(r)] / region_area[static_cast<size_t>(r)]});
  }
  if (nh > 0) s.mean_holdout_rms_mm = hold / nh;
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

std::vector<ThresholdViolation> check_thresholds(const ValidationResult& result, const Thresholds& t) {
  std::vector<ThresholdViolation> out;
  auto mm = [](double x) {
    char b[32];
    std::snprintf(b, sizeof b, "%.3f mm", x);
    return std::string(b);
  };
  for (const auto& c : result.captures) {
    const bool any = t.max_rms_mm > 0 || t.max_p95_mm > 0 || t.max_missed > 0;
    if (any && c.rig_to_scan.count == 0) {
      out.push_back({c.name, "no rig->scan data at all (the scan does not cover the face)"});
      continue;
    }
    if (t.max_rms_mm > 0 && c.rig_to_scan.rms_mm > t.max_rms_mm)
      out.push_back({c.name, "rig->scan RMS " + mm(c.rig_to_scan.rms_mm) + " > " + mm(t.max_rms_mm)});
    if (t.max_p95_mm > 0 && c.rig_to_scan.p95_mm > t.max_p95_mm)
      out.push_back({c.name, "rig->scan p95 " + mm(c.rig_to_scan.p95_mm) + " > " + mm(t.max_p95_mm)});
    if (t.max_missed > 0 && !(c.scan_missed <= t.max_missed)) {  // NaN (no scan->rig data) is over too
      char b[160];
      if (std::isfinite(c.scan_missed))
        std::snprintf(b, sizeof b, "scan missed by %.3g mm %.2f %% > %.2f %%", result.miss_mm, 100 * c.scan_missed, 100 * t.max_missed);
      else
        std::snprintf(b, sizeof b, "no scan->rig data to measure the scan missed by %.3g mm", result.miss_mm);
      out.push_back({c.name, b});
    }
  }
  return out;
}

}  // namespace superpose::solver
