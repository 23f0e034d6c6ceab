// superpose validate SESSION RIG_DIR [-o REPORT_DIR] [--max-rms MM] [--max-p95 MM] [--max-missed PERCENT] [--holdout] ...
#include "commands.hpp"
#include "validate_report.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/solver/consistency.hpp"
#include "superpose/solver/fit_rig.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <set>

using nlohmann::json;

namespace superpose::app {

namespace {

std::string mm(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3f", x);
  return std::isfinite(x) ? b : "-";
}

// rig.json may carry the corrective solve's interference suggestions (strings, or objects with "text").
std::vector<std::string> suggestions_from(const json& rig_json) {
  std::vector<std::string> out;
  for (const char* key : {"interference", "interference_suggestions", "suggestions"}) {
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

// ---------------------------------------------------------------------------------------- validate
int cmd_validate(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv,
                            {"out", "threads", "jobs", "max-rms", "max-p95", "max-missed", "alignment", "colour-max", "max-distance",
                             "coverage-mm", "miss-mm", "scan-spacing"},
                            {"holdout", "realign"});
  if (a.positional.size() != 2) throw UsageError("validate takes SESSION and RIG_DIR");
  const int threads = a.has("threads") ? a.get_int("threads", 0) : a.get_int("jobs", 0);
  if (threads < 0) throw UsageError("--threads: expected a non-negative number");
  const solver::Thresholds th = thresholds_from(a);
  solver::ValidateOptions vo;
  vo.threads = threads;
  vo.max_distance_mm = a.get_double("max-distance", vo.max_distance_mm);
  vo.coverage_mm = a.get_double("coverage-mm", vo.coverage_mm);
  vo.miss_mm = a.get_double("miss-mm", vo.miss_mm);
  if (!(vo.max_distance_mm > 0) || !(vo.coverage_mm > 0) || !(vo.miss_mm > 0))
    throw UsageError("--max-distance/--coverage-mm/--miss-mm: expected > 0");

  const std::string session_path = a.positional[0], rig_path = a.positional[1];
  std::vector<std::string> warnings;
  const Session session = io::read_session(session_path, &warnings);
  for (const auto& w : warnings) con.warn(w);
  io::LoadOptions lo;
  lo.threads = threads;
  lo.scan_spacing = scan_spacing_from(a);
  const io::SessionData data = io::load_session(session, lo);
  if (const std::string line = describe_scan_reduction(data); !line.empty()) con.progress("[read] " + line);
  json rig_json;
  const Rig rig = io::read_rig(rig_path, &rig_json);
  if (rig.neutral.num_vertices() != data.template_mesh.num_vertices())
    throw InvalidInputError(rig_path + "/neutral.obj: " + std::to_string(rig.neutral.num_vertices()) +
                            " vertices, the session's template has " + std::to_string(data.template_mesh.num_vertices()) +
                            " (a rig of another template?)");
  // The alignment: --alignment FILE, else the fit's own (RIG_DIR/alignment.json, its refined poses),
  // else computed here (also with --realign).
  std::vector<solver::AlignmentResult> alignment;
  std::string alignment_source = "computed (markers + ICP)";
  if (a.has("alignment")) alignment_source = a.get("alignment");
  else if (!a.flag("realign") && std::filesystem::exists(rig_path + "/alignment.json")) alignment_source = rig_path + "/alignment.json";
  if (alignment_source != "computed (markers + ICP)") {
    alignment = read_alignment(alignment_source, data.scans);
    con.progress("reusing the alignment of " + alignment_source);
  } else {
    con.progress("aligning " + std::to_string(data.scans.size()) + " captures (pass --alignment to reuse one)");
  }
  // Leave-one-out: refit the muscles and correctives without the capture, on the rig's own neutral.
  if (a.flag("holdout")) {
    if (alignment.empty()) {
      solver::AlignOptions ao;
      ao.threads = threads;
      alignment = solver::align_scans(data.scans, data.neutral, ao);
    }
    vo.holdout = true;
    // validate() calls the refit after this block: it may only refer to what outlives the call
    // (the poses once lived in a local of this block, read after its scope ended).
    vo.refit = [&data, &rig, &con, &alignment, threads](int index, const std::string& name) {
      con.progress("[holdout] refitting without " + name);
      std::vector<solver::CaptureData> caps = solver::make_captures(data.scans, alignment);
      caps[static_cast<size_t>(index)].use = false;
      solver::RigFitOptions ro;
      ro.threads = threads;
      ro.template_markers = data.template_markers;
      Session refit_session = data.session;
      refit_session.rule = rig.rule;
      ro.refine_neutral = false;  // the rig's neutral is kept; only what the capture informs is refitted
      // A muscle with a single-action capture of its own is fitted from those alone, so a left-out
      // combination informs only the correctives and the muscles seen in no single: when every
      // one of its muscles has its own capture, the rig's muscles are kept (as given, also when
      // sculpted by hand) and only the correctives are refitted.
      const auto out = std::find_if(data.session.scans.begin(), data.session.scans.end(), [&](const ScanRef& r) { return r.name == name; });
      bool own = out != data.session.scans.end();
      for (const auto& [muscle, w] : own ? out->activations : Activations{})
        if (w > 0)
          own = own && std::any_of(data.session.scans.begin(), data.session.scans.end(),
                                   [&](const ScanRef& r) { return r.name != name && single_action(r.activations) == muscle; });
      for (const auto& sh : data.session.shapes) own = own && rig.shape_index(sh.name) >= 0;
      if (own) return solver::fit_correctives(rig, data.neutral, refit_session, caps, ro).rig;
      return solver::fit_rig(rig.neutral, data.neutral, refit_session, caps, ro).rig;
    };
  }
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
  // Shapes that move skin apart from their own action: judged on the rig as it is (also one
  // edited by hand since the fit).
  double scan_noise = 0.0;  // the fit's estimate (rig.json residuals), when the rig has one
  if (rig_json.contains("residuals") && rig_json["residuals"].is_object() && rig_json["residuals"].contains("scan_noise_sigma_mm") &&
      rig_json["residuals"]["scan_noise_sigma_mm"].is_number())
    scan_noise = rig_json["residuals"]["scan_noise_sigma_mm"].get<double>();
  for (const auto& f : solver::check_stray_motion(rig, data.template_markers, scan_noise)) {
    con.warn("shape " + f.shape + ": " + f.reason);
    st.notes.push_back("shape " + f.shape + ": " + f.reason);
  }
  if (const std::string u = unseen_summary(res.summary); !u.empty()) st.notes.push_back(u);
  st.options = {{"max_distance_mm", vo.max_distance_mm},
                {"coverage_mm", vo.coverage_mm},
                {"miss_mm", vo.miss_mm},
                {"max_normal_angle_deg", vo.max_normal_angle_deg},
                {"max_stretch", vo.max_stretch},
                {"visible_only", vo.visible_only},
                {"scan_to_rig", vo.scan_to_rig},
                {"region_max_distance_factor", vo.regions.max_distance_factor},
                {"alignment", alignment_source},
                {"max_rms_mm", th.max_rms_mm},
                {"max_p95_mm", th.max_p95_mm},
                {"max_missed", th.max_missed},
                {"holdout", a.flag("holdout")}};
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
  std::snprintf(line, sizeof line, "%-44s %8s %8s %8s %8s %8s %7s %7s\n", "capture (worst first)", "rms", "p95", "max",
                "pure_rms", "s2r_rms", "cover", "missed");
  std::cout << line;
  for (size_t i : order) {
    const auto& c = res.captures[i];
    char missed[16] = "-";
    if (std::isfinite(c.scan_missed)) std::snprintf(missed, sizeof missed, "%.1f%%", 100 * c.scan_missed);
    std::snprintf(line, sizeof line, "%-44s %8s %8s %8s %8s %8s %6.1f%% %7s\n", c.name.c_str(), mm(c.rig_to_scan.rms_mm).c_str(),
                  mm(c.rig_to_scan.p95_mm).c_str(), mm(c.rig_to_scan.max_mm).c_str(), mm(c.rig_to_scan_pure.rms_mm).c_str(),
                  mm(c.scan_to_rig.rms_mm).c_str(), 100 * c.coverage, missed);
    std::cout << line;
  }
  std::cout << "mean rig->scan RMS " << mm(res.summary.mean_rms_mm) << " mm (pure sum " << mm(res.summary.mean_rms_pure_mm)
            << " mm), worst " << mm(res.summary.worst_rms_mm) << " mm (" << res.summary.worst_capture << ")\n";
  if (const std::string u = unseen_summary(res.summary); !u.empty()) std::cout << u << "\n";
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
