// superpose validate SESSION RIG_DIR [-o REPORT_DIR] [--max-rms MM] [--max-p95 MM] [--holdout] ...
#include "commands.hpp"
#include "validate_report.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/render.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/parallel.hpp"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <mutex>
#include <set>

#ifndef SUPERPOSE_VERSION
#define SUPERPOSE_VERSION "0.0.0"
#endif

using nlohmann::json;

namespace superpose::app {

namespace {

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

std::string mm(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3f", x);
  return std::isfinite(x) ? b : "-";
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

// rig.json may carry the corrective solve's interference suggestions (strings, or objects with "text").
std::vector<std::string> suggestions_from(const json& rig_json) {
  std::vector<std::string> out;
  for (const char* key : {"interference_suggestions", "suggestions"}) {
    if (!rig_json.is_object() || !rig_json.contains(key) || !rig_json[key].is_array()) continue;
    for (const auto& s : rig_json[key]) {
      if (s.is_string()) out.push_back(s.get<std::string>());
      else if (s.is_object() && s.contains("text") && s["text"].is_string()) out.push_back(s["text"].get<std::string>());
    }
    break;
  }
  return out;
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
      Eigen::Matrix4d M;
      const json& m = a.at("scan_to_neutral");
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
  rep.summary = {{"captures", res.captures.size()},
                 {"mean_rig_to_scan_rms_mm", s.mean_rms_mm},
                 {"mean_rig_to_scan_rms_pure_mm", s.mean_rms_pure_mm},
                 {"worst_rig_to_scan_rms_mm", s.worst_rms_mm},
                 {"worst_capture", s.worst_capture},
                 {"mean_coverage", s.mean_coverage},
                 {"mean_holdout_rms_mm", s.mean_holdout_rms_mm ? json(*s.mean_holdout_rms_mm) : json(nullptr)},
                 {"threshold_violations", violations.size()},
                 {"seconds", res.seconds}};
  io::write_report(folder, rep);
  return violations;
}

// ---------------------------------------------------------------------------------------- validate
int cmd_validate(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv,
                            {"out", "threads", "jobs", "max-rms", "max-p95", "alignment", "colour-max", "max-distance",
                             "coverage-mm"},
                            {"holdout"});
  if (a.positional.size() != 2) throw UsageError("validate takes SESSION and RIG_DIR");
  const int threads = a.has("threads") ? a.get_int("threads", 0) : a.get_int("jobs", 0);
  if (threads < 0) throw UsageError("--threads: expected a non-negative number");
  solver::Thresholds th;
  th.max_rms_mm = a.get_double("max-rms", 0.0);
  th.max_p95_mm = a.get_double("max-p95", 0.0);
  if (th.max_rms_mm < 0 || th.max_p95_mm < 0) throw UsageError("--max-rms/--max-p95: expected a positive number of mm");
  solver::ValidateOptions vo;
  vo.threads = threads;
  vo.max_distance_mm = a.get_double("max-distance", vo.max_distance_mm);
  vo.coverage_mm = a.get_double("coverage-mm", vo.coverage_mm);
  if (!(vo.max_distance_mm > 0) || !(vo.coverage_mm > 0)) throw UsageError("--max-distance/--coverage-mm: expected > 0");
  if (a.flag("holdout"))
    throw SolverError("validate --holdout: leave-one-out needs the corrective solve to refit the rig without each "
                      "capture, and this build's validate command cannot call it yet; run without --holdout");

  const std::string session_path = a.positional[0], rig_path = a.positional[1];
  std::vector<std::string> warnings;
  const Session session = io::read_session(session_path, &warnings);
  for (const auto& w : warnings) con.warn(w);
  io::LoadOptions lo;
  lo.threads = threads;
  const io::SessionData data = io::load_session(session, lo);
  json rig_json;
  const Rig rig = io::read_rig(rig_path, &rig_json);
  if (rig.neutral.num_vertices() != data.template_mesh.num_vertices())
    throw InvalidInputError(rig_path + "/neutral.obj: " + std::to_string(rig.neutral.num_vertices()) +
                            " vertices, the session's template has " + std::to_string(data.template_mesh.num_vertices()) +
                            " (a rig of another template?)");
  std::vector<solver::AlignmentResult> alignment;
  if (a.has("alignment")) alignment = read_alignment(a.get("alignment"), data.scans);
  else con.progress("aligning " + std::to_string(data.scans.size()) + " captures (pass --alignment to reuse one)");
  std::mutex mu;
  vo.progress = [&](int i, int n, const std::string& name) {
    std::lock_guard<std::mutex> lock(mu);
    con.progress("[validate " + std::to_string(i) + "/" + std::to_string(n) + "] " + name);
  };
  const solver::ValidationResult res = solver::validate(rig, data.scans, data.neutral, data.template_markers, vo, alignment);

  const std::string out_path = a.has("out") ? a.get("out") : rig_path + "/report";
  io::StagedDirectory out(out_path);
  ReportSettings st;
  st.session_path = session_path;
  st.rig_path = rig_path;
  st.colour_max_mm = a.get_double("colour-max", 0.0);
  st.thresholds = th;
  st.threads = threads;
  st.interference_suggestions = suggestions_from(rig_json);
  st.options = {{"max_distance_mm", vo.max_distance_mm},
                {"coverage_mm", vo.coverage_mm},
                {"scan_to_rig", vo.scan_to_rig},
                {"region_max_distance_factor", vo.regions.max_distance_factor},
                {"alignment", a.has("alignment") ? a.get("alignment") : std::string("computed (markers + ICP)")},
                {"max_rms_mm", th.max_rms_mm},
                {"max_p95_mm", th.max_p95_mm},
                {"holdout", false}};
  con.progress("rendering and writing the report");
  const auto violations = write_validation_report(out.path(), data, rig, res, st);
  out.commit();

  // Results on stdout, worst first.
  std::vector<size_t> order(res.captures.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t x, size_t y) {
    const double rx = res.captures[x].rig_to_scan.rms_mm, ry = res.captures[y].rig_to_scan.rms_mm;
    return (std::isfinite(rx) ? rx : 1e300) > (std::isfinite(ry) ? ry : 1e300);
  });
  char line[512];
  std::snprintf(line, sizeof line, "%-44s %8s %8s %8s %8s %8s %7s\n", "capture (worst first)", "rms", "p95", "max",
                "pure_rms", "s2r_rms", "cover");
  std::cout << line;
  for (size_t i : order) {
    const auto& c = res.captures[i];
    std::snprintf(line, sizeof line, "%-44s %8s %8s %8s %8s %8s %6.1f%%\n", c.name.c_str(), mm(c.rig_to_scan.rms_mm).c_str(),
                  mm(c.rig_to_scan.p95_mm).c_str(), mm(c.rig_to_scan.max_mm).c_str(), mm(c.rig_to_scan_pure.rms_mm).c_str(),
                  mm(c.scan_to_rig.rms_mm).c_str(), 100 * c.coverage);
    std::cout << line;
  }
  std::cout << "mean rig->scan RMS " << mm(res.summary.mean_rms_mm) << " mm (pure sum " << mm(res.summary.mean_rms_pure_mm)
            << " mm), worst " << mm(res.summary.worst_rms_mm) << " mm (" << res.summary.worst_capture << ")\n";
  con.progress("wrote " + out.final_path() + "/report.html, report.json, report.csv");
  if (!violations.empty()) {
    std::string names;
    std::set<std::string> seen;
    for (const auto& v : violations) {
      std::cerr << "over the limits: " << v.capture << ": " << v.reason << "\n";
      if (seen.insert(v.capture).second) names += (names.empty() ? "" : ", ") + v.capture;
    }
    std::cerr << "superpose: validation thresholds exceeded by " << names << "\n";
    return kThreshold;
  }
  return kOk;
}

}  // namespace superpose::app
