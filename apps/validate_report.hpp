// Turning a solver::ValidationResult into the report folder (renders + report.json/csv/html): shared by
// `superpose validate` and the end of `superpose fit`.
#pragma once
#include "superpose/io/report.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/rig.hpp"
#include "superpose/solver/validate.hpp"

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace superpose::app {

struct ReportSettings {
  std::string session_path;   // shown in the report
  std::string rig_path;
  double colour_max_mm = 0.0;  // top of the colour scale; <= 0: the largest capture p95, rounded up (>= 0.5 mm)
  int view_width = 220;        // each of the front and side views, pixels
  int view_height = 260;
  solver::Thresholds thresholds;
  std::vector<std::string> interference_suggestions;  // the corrective solve's, shown as given
  std::vector<std::string> notes;
  nlohmann::json options = nlohmann::json::object();  // the options that produced the validation
  int threads = 0;
};

// Renders every capture (rig coloured by rig->scan distance, front and side, beside the aligned
// scan), fills the report and writes report.json, report.csv and report.html into `folder` (which
// must exist). Returns the threshold violations (also written into the report).
std::vector<solver::ThresholdViolation> write_validation_report(const std::string& folder, const io::SessionData& data,
                                                                const Rig& rig, const solver::ValidationResult& result,
                                                                const ReportSettings& settings);

// One line for the console: how much of the face no capture's scan covers, by region (largest
// first, those over half a per cent), e.g. "no capture's scan covers 8.1 % of the face (mouth 12 %,
// nose 9 %): there every shape is the fit's fill". Empty when every part of the face is covered.
std::string unseen_summary(const solver::ValidationSummary& summary);

// The alignment written by `superpose align` (alignment.json) read back, in the order of `scans`.
// Throws InvalidInputError naming the file and the capture when one is missing or malformed.
std::vector<solver::AlignmentResult> read_alignment(const std::string& path, const std::vector<Scan>& scans);

}  // namespace superpose::app
