// Filling the report from a validation: renders, figures, thresholds (see validate_report.hpp).
#include "validate_report.hpp"

#include "superpose/io/json_util.hpp"
#include "superpose/io/render.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/parallel.hpp"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdio>

#ifndef SUPERPOSE_VERSION
#define SUPERPOSE_VERSION "0.0.0"
#endif

using nlohmann::json;

namespace superpose::app {

namespace {

std::string fixed_percent(double share) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f %%", 100 * share);
  return b;
}

io::ReportStats to_report(const solver::DistanceStats& s) {
  io::ReportStats r;
  r.count = s.count;
  r.mean_mm = s.mean_mm;
  r.rms_mm = s.rms_mm;
  r.p95_mm = s.p95_mm;
  r.max_mm = s.max_mm;
  return r;
}

// 0.5, 1, 2, 5, 10, ... at or above x.
double nice_ceil(double x) {
  if (!(x > 0.5)) return 0.5;
  const double p = std::pow(10.0, std::floor(std::log10(x)));
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * p >= x - 1e-12) return m * p;
  return 10.0 * p;
}

json versions_json() {
  return {{"superpose", SUPERPOSE_VERSION},
          {"eigen", std::to_string(EIGEN_WORLD_VERSION) + "." + std::to_string(EIGEN_MAJOR_VERSION) + "." +
                        std::to_string(EIGEN_MINOR_VERSION)},
          {"opencv", io::opencv_version()},
          {"nlohmann_json", std::to_string(NLOHMANN_JSON_VERSION_MAJOR) + "." + std::to_string(NLOHMANN_JSON_VERSION_MINOR) +
                                "." + std::to_string(NLOHMANN_JSON_VERSION_PATCH)},
          {"compiler", __VERSION__}};
}

solver::IcpStop parse_stop(const std::string& s, const std::string& where) {
  for (auto v : {solver::IcpStop::converged, solver::IcpStop::max_iterations, solver::IcpStop::too_few_correspondences,
                 solver::IcpStop::markers_only})
    if (solver::to_string(v) == s) return v;
  throw InvalidInputError(where + ".stop: unknown value '" + s + "'");
}

}  // namespace

std::vector<solver::AlignmentResult> read_alignment(const std::string& path, const std::vector<Scan>& scans) {
  const json j = io::read_json(path);
  if (!j.is_object() || !j.contains("scans") || !j["scans"].is_object())
    throw InvalidInputError(path + ": expected an object with \"scans\" (written by superpose align)");
  std::vector<solver::AlignmentResult> out;
  for (const Scan& sc : scans) {
    const std::string where = path + ": scans." + sc.name;
    if (!j["scans"].contains(sc.name)) throw InvalidInputError(where + ": missing (the alignment is of another session?)");
    const json& a = j["scans"][sc.name];
    solver::AlignmentResult r;
    r.name = sc.name;
    try {
      // The fit's refined pose when the file comes from `superpose fit`, else the alignment's.
      Eigen::Matrix4d M;
      const json& m = a.contains("fit_pose") ? a.at("fit_pose") : a.at("scan_to_neutral");
      if (!m.is_array() || m.size() != 4) throw InvalidInputError(where + ".scan_to_neutral: expected 4 rows");
      for (int row = 0; row < 4; ++row) {
        const json& rr = m[static_cast<size_t>(row)];
        if (!rr.is_array() || rr.size() != 4) throw InvalidInputError(where + ".scan_to_neutral: expected 4 columns");
        for (int col = 0; col < 4; ++col) M(row, col) = rr[static_cast<size_t>(col)].get<double>();
      }
      if (!M.allFinite()) throw InvalidInputError(where + ".scan_to_neutral: not finite");
      r.scan_to_neutral = RigidTransform::from_matrix(M);
      r.rms_mm = a.value("rms_mm", 0.0);
      r.inlier_fraction = a.value("inlier_fraction", 0.0);
      r.iterations = a.value("iterations", 0);
      r.marker_shift_mm = a.value("marker_shift_mm", 0.0);
      r.uncertainty_mm = a.value("uncertainty_mm", 0.0);
      if (a.contains("stop")) r.stop = parse_stop(a["stop"].get<std::string>(), where);
      if (a.contains("flags")) r.flags = a["flags"].get<std::vector<std::string>>();
    } catch (const json::exception& e) {
      throw InvalidInputError(where + ": " + e.what());
    }
    out.push_back(std::move(r));
  }
  return out;
}

std::vector<solver::ThresholdViolation> write_validation_report(const std::string& folder, const io::SessionData& data,
                                                                const Rig& rig, const solver::ValidationResult& res,
                                                                const ReportSettings& st) {
  const auto violations = solver::check_thresholds(res, st.thresholds);
  io::Report rep;
  rep.session = st.session_path;
  rep.rig = st.rig_path;
  rep.rule = to_string(rig.rule);
  rep.interference_suggestions = st.interference_suggestions;
  rep.notes = st.notes;
  rep.options = st.options;
  rep.versions = versions_json();
  double top = st.colour_max_mm;
  if (!(top > 0)) {
    double worst = 0.0;
    for (const auto& c : res.captures)
      if (c.rig_to_scan.count > 0) worst = std::max(worst, c.rig_to_scan.p95_mm);
    top = nice_ceil(worst);
  }
  rep.colour_max_mm = top;
  rep.miss_mm = res.miss_mm;
  io::ColourScale scale;
  scale.min = 0.0;
  scale.max = top;
  scale.map = io::ColourMap::viridis;
  rep.colour_map = "viridis";
  {
    const io::Image bar = io::colour_bar(scale, st.view_height);
    rep.colour_bar = io::ReportImage{"rig->scan distance (mm)", io::encode_png(bar), bar.width, bar.height};
  }
  // Cameras framing the face region of the neutral.
  std::vector<int> face;
  for (size_t i = 0; i < res.vertex_region.size(); ++i)
    if (res.vertex_region[i] >= 0) face.push_back(static_cast<int>(i));
  RowMatrix3d P = rig.neutral.V;
  if (!face.empty()) {
    P.resize(static_cast<Eigen::Index>(face.size()), 3);
    for (size_t k = 0; k < face.size(); ++k) P.row(static_cast<Eigen::Index>(k)) = rig.neutral.V.row(face[k]);
  }
  const double aspect = static_cast<double>(st.view_width) / st.view_height;
  const io::Camera front = io::frame_points(P, res.frame.forward, res.frame.up, io::Camera::Projection::orthographic, aspect);
  const io::Camera side = io::frame_points(P, res.frame.left, res.frame.up, io::Camera::Projection::orthographic, aspect);
  io::RenderOptions ro;
  ro.width = st.view_width;
  ro.height = st.view_height;

  // The rest pose with the skin no capture covers in red, the rest of the face light, the head grey.
  if (res.unseen.size() == static_cast<size_t>(rig.neutral.num_vertices()) &&
      std::find(res.unseen.begin(), res.unseen.end(), true) != res.unseen.end()) {
    RowMatrix3d C(rig.neutral.V.rows(), 3);
    for (Eigen::Index v = 0; v < C.rows(); ++v) {
      const size_t i = static_cast<size_t>(v);
      if (res.unseen[i]) C.row(v) << 0.86, 0.18, 0.15;
      else if (res.vertex_region[i] >= 0) C.row(v) << 0.80, 0.80, 0.78;
      else C.row(v) << 0.55, 0.55, 0.55;
    }
    const RowMatrix3d N = vertex_normals(rig.neutral.V, rig.neutral.F);
    const io::Image u = io::hconcat({io::render_mesh(rig.neutral.V, rig.neutral.F, N, C, front, ro),
                                     io::render_mesh(rig.neutral.V, rig.neutral.F, N, C, side, ro)});
    rep.unseen = io::ReportImage{"red: skin no capture covers (" + fixed_percent(res.summary.unseen_share) + " of the face): front, side",
                                 io::encode_png(u), u.width, u.height};
  }

  const ActivationPlan plan = rig.plan();
  rep.captures.resize(res.captures.size());
  parallel_for(static_cast<int>(res.captures.size()), st.threads, [&](int ci) {
    check_interrupt();
    const size_t i = static_cast<size_t>(ci);
    const auto& c = res.captures[i];
    io::ReportCapture& rc = rep.captures[i];
    rc.name = c.name;
    rc.activations = c.activations;
    rc.correctives_active = c.correctives_active;
    rc.rig_to_scan = to_report(c.rig_to_scan);
    rc.scan_to_rig = to_report(c.scan_to_rig);
    rc.rig_to_scan_pure = to_report(c.rig_to_scan_pure);
    rc.scan_to_rig_pure = to_report(c.scan_to_rig_pure);
    rc.coverage = c.coverage;
    rc.coverage_pure = c.coverage_pure;
    rc.scan_missed = c.scan_missed;
    rc.scan_missed_pure = c.scan_missed_pure;
    for (const auto& g : c.regions)
      rc.regions.push_back({to_string(g.region), to_report(g.rig_to_scan), to_report(g.rig_to_scan_pure), g.coverage});
    if (c.holdout) rc.holdout = to_report(*c.holdout);
    const auto& al = res.alignment[i];
    rc.alignment = {al.rms_mm, al.inlier_fraction, al.marker_shift_mm, al.uncertainty_mm, al.iterations,
                    solver::to_string(al.stop), al.flags};
    for (const auto& v : violations)
      if (v.capture == c.name) rc.threshold_violations.push_back(v.reason);
    // Renders.
    const RowMatrix3d X = evaluate(rig, plan, rig.weights(c.activations));
    const RowMatrix3d N = vertex_normals(X, rig.neutral.F);
    const RowMatrix3d C = io::colour_values(c.rig_to_scan_distance, scale);
    const io::Image rig_img = io::hconcat({io::render_mesh(X, rig.neutral.F, N, C, front, ro),
                                           io::render_mesh(X, rig.neutral.F, N, C, side, ro)});
    const Scan* scan = nullptr;
    for (const auto& s : data.scans)
      if (s.name == c.name) scan = &s;
    rc.images.push_back({"rig coloured by rig->scan distance: front, side", io::encode_png(rig_img), rig_img.width,
                         rig_img.height});
    if (scan) {
      const RowMatrix3d S = al.scan_to_neutral.apply(scan->mesh.V);
      const RowMatrix3d SN = vertex_normals(S, scan->mesh.F);
      const io::Image scan_img = io::hconcat({io::render_mesh(S, scan->mesh.F, SN, RowMatrix3d(), front, ro),
                                              io::render_mesh(S, scan->mesh.F, SN, RowMatrix3d(), side, ro)});
      rc.images.push_back({"aligned scan: front, side", io::encode_png(scan_img), scan_img.width, scan_img.height});
    }
  });
  const auto& s = res.summary;
  json unseen_by_region = json::object();
  for (const auto& [r, share] : s.unseen_share_by_region) unseen_by_region[to_string(r)] = share;
  rep.summary = {{"captures", res.captures.size()},
                 {"mean_rig_to_scan_rms_mm", s.mean_rms_mm},
                 {"mean_rig_to_scan_rms_pure_mm", s.mean_rms_pure_mm},
                 {"worst_rig_to_scan_rms_mm", s.worst_rms_mm},
                 {"worst_capture", s.worst_capture},
                 {"mean_coverage", s.mean_coverage},
                 {"unseen_share", s.unseen_share},
                 {"unseen_share_by_region", unseen_by_region},
                 {"mean_holdout_rms_mm", s.mean_holdout_rms_mm ? json(*s.mean_holdout_rms_mm) : json(nullptr)},
                 {"threshold_violations", violations.size()},
                 {"seconds", res.seconds}};
  io::write_report(folder, rep);
  return violations;
}

std::string unseen_summary(const solver::ValidationSummary& summary) {
  if (!(summary.unseen_share > 0)) return {};
  auto regions = summary.unseen_share_by_region;
  std::stable_sort(regions.begin(), regions.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
  std::string out = "no capture's scan covers " + fixed_percent(summary.unseen_share) + " of the face";
  std::string by;
  char b[32];
  for (const auto& [r, share] : regions) {
    if (share < 0.005) continue;
    std::snprintf(b, sizeof b, "%.0f", 100 * share);
    by += (by.empty() ? "" : ", ") + to_string(r) + " " + b + " %";
  }
  if (!by.empty()) out += " (" + by + ")";
  return out + ": there every shape is the fit's fill";
}

}  // namespace superpose::app
