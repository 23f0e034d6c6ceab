// The subcommands of the superpose executable.
#pragma once
#include "cli.hpp"

#include "superpose/io/session_io.hpp"
#include "superpose/solver/validate.hpp"

#include <string>
#include <vector>

namespace superpose::app {

// Progress and messages go to stderr; results to stdout. --quiet silences progress.
struct Console {
  bool quiet = false;
  void progress(const std::string& line) const;  // unless quiet
  void warn(const std::string& line) const;      // always
};

int cmd_info(int argc, char** argv, const Console& con);
int cmd_align(int argc, char** argv, const Console& con);
int cmd_fit(int argc, char** argv, const Console& con);
// apps/cmd_validate.cpp (report helpers in validate_report.hpp)
int cmd_validate(int argc, char** argv, const Console& con);
// apps/cmd_export.cpp
int cmd_export(int argc, char** argv, const Console& con);
// apps/cmd_init.cpp: a session from a folder of scans named by FACS shape
int cmd_init(int argc, char** argv, const Console& con);
// For `fit FOLDER`: a folder with a session.json gives it; a folder of scans gets a session built by
// init (written to .<OUT>.init/ beside the output, notes say what was assumed); anything else is returned as is.
std::string session_from_folder_if_needed(const std::string& arg, const Args& args, std::vector<std::string>& notes);
// `--corrective-sweeps N` (1 or more; default the fit's, default_corrective_sweeps()) and
// `--joint-refinement` (muscles re-solved with the correctives in the sweeps after the first; it
// needs two sweeps or more), as fit and batch take them. A bad value is a UsageError naming the option.
struct CorrectiveSweeps {
  int sweeps = 0;
  bool joint = false;
};
CorrectiveSweeps corrective_sweeps_from(const Args& a);
int default_corrective_sweeps();  // solver::RigFitOptions::corrective_sweeps
// `--scan-spacing auto|full|S`: the resolution scans are read at (io::LoadOptions::scan_spacing):
// auto (the default, 0) keeps every sample within the scan vertex budget and reduces a session
// beyond it, full (-1) keeps every scan as it is, S > 0 is that spacing in session units. A
// bad value is a UsageError naming the option. `text` gets the canonical spelling (auto, full or
// the number) for records and child processes.
double scan_spacing_from(const Args& a, std::string* text = nullptr);
// What the reduction did, for a "[read] ..." progress line and info's "scans" line ("N of M scans
// reduced to a spacing of ..."; empty when every scan kept its own resolution).
std::string describe_scan_reduction(const io::SessionData& d);
// `--max-rms MM`, `--max-p95 MM` (rig->scan with correctives) and `--max-missed PERCENT` (the share
// of a scan farther than the miss distance from the rig), as fit and validate take them: 0 or
// absent is no limit; a negative value, or a share above 100 %, is a UsageError naming the option.
solver::Thresholds thresholds_from(const Args& a);
// apps/cmd_batch.cpp: many actors, one child process each, summary.csv/html, unchanged ones skipped
int cmd_batch(int argc, char** argv, const Console& con);
// apps/cmd_view.cpp: the rig viewer (apps/viewer), served on 127.0.0.1 or written with --out
int cmd_view(int argc, char** argv, const Console& con);

}  // namespace superpose::app
