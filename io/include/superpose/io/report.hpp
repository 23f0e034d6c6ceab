// The validation report of a rig: report.json (everything, schema in docs/report-format.md),
// report.csv (one row per capture) and report.html (self-contained: the renders are embedded as
// data: URIs; worst captures first).
//
// The report holds plain figures and PNG bytes, so io stays independent of the solver: apps/ fills
// it from solver::ValidationResult and the renders.
#pragma once
#include "superpose/mesh/rig.hpp"

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace superpose::io {

inline constexpr const char* kReportSchema = "superpose.report/1";

// Text for the report formats, shared with the batch summary: `s` escaped for HTML text and
// attribute values; `s` as one CSV field (quoted when it holds a comma, quote or line break; line
// breaks become spaces so every record stays on one line).
std::string html_escape(const std::string& s);
std::string csv_field(const std::string& s);

// Distance figures in mm; count 0 means no data (the figures are then NaN, written as null).
struct ReportStats {
  int count = 0;
  double mean_mm = 0.0;
  double rms_mm = 0.0;
  double p95_mm = 0.0;
  double max_mm = 0.0;
};

struct ReportRegion {
  std::string region;  // "brows", "eyes", ...
  ReportStats rig_to_scan, rig_to_scan_pure;
  double coverage = 0.0;
};

struct ReportAlignment {
  double rms_mm = 0.0;
  double inlier_fraction = 0.0;
  double marker_shift_mm = 0.0;
  double uncertainty_mm = 0.0;
  int iterations = 0;
  std::string stop;
  std::vector<std::string> flags;
};

// A PNG with a caption, embedded in the HTML.
struct ReportImage {
  std::string caption;
  std::vector<std::uint8_t> png;
  int width = 0;
  int height = 0;
};

struct ReportCapture {
  std::string name;
  Activations activations;
  bool correctives_active = false;
  ReportStats rig_to_scan, scan_to_rig, rig_to_scan_pure, scan_to_rig_pure;
  double coverage = 0.0, coverage_pure = 0.0;
  // Share of the scan's samples farther than the report's miss distance from the rig (NaN: no data).
  double scan_missed = 0.0, scan_missed_pure = 0.0;
  std::vector<ReportRegion> regions;
  ReportAlignment alignment;
  std::optional<ReportStats> holdout;
  std::vector<std::string> threshold_violations;  // empty when within the limits
  std::vector<ReportImage> images;                // front/side renders (rig by distance, scan)
};

struct Report {
  std::string title = "superpose validation";
  std::string session;      // session.json path
  std::string rig;          // rig folder
  std::string rule;         // the rig's activation rule
  double colour_max_mm = 1.0;   // the colour scale of the renders: 0 .. colour_max_mm
  double miss_mm = 1.0;         // ReportCapture::scan_missed counts scan samples farther than this
  std::string colour_map = "viridis";
  std::optional<ReportImage> colour_bar;
  std::optional<ReportImage> unseen;    // the rest pose with the skin no capture covers marked
  std::vector<ReportCapture> captures;  // session order; the HTML sorts worst first
  std::vector<std::string> interference_suggestions;  // from the corrective solve, shown as given
  std::vector<std::string> notes;                     // anything else worth saying (e.g. holdout unavailable)
  nlohmann::json options = nlohmann::json::object();  // the options that produced the report
  nlohmann::json versions = nlohmann::json::object(); // superpose and library versions
  nlohmann::json summary = nlohmann::json::object();  // overall figures
};

// The figures of the report, images left out (they are in the HTML and as PNG files).
nlohmann::json report_to_json(const Report& report);
// One header line, then one row per capture in session order.
std::string report_to_csv(const Report& report);
// A single self-contained HTML page (no external resources).
std::string report_to_html(const Report& report);

// Order of the HTML rows: by rig->scan RMS descending (no data first), ties by name.
std::vector<int> worst_first(const Report& report);

// base64 (RFC 4648, with padding).
std::string base64_encode(const std::vector<std::uint8_t>& bytes);

// Writes report.json, report.csv and report.html into `folder` (which must exist), each atomically.
void write_report(const std::string& folder, const Report& report);

}  // namespace superpose::io
