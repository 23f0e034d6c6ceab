// The session manifest (session.json, see docs/session-format.md) and loading what it names.
#pragma once
#include "superpose/mesh/decimate.hpp"
#include "superpose/mesh/session.hpp"

#include <functional>
#include <string>
#include <vector>

namespace superpose::io {

// Parses and validates session.json. Every problem found is listed in one InvalidInputError whose
// lines name the file and the field ("session.json: scans[3].activations.AU99: unknown shape").
// Checks: required fields and types, units and rule values, duplicate shape/scan names, unknown
// shape names in activations or correctives, activations outside [0, 1], a corrective with fewer
// than two or repeated members or the same member set twice, files that do not exist.
// Non-fatal findings (a shape name not in the FACS table) go to `warnings`. A folder stands for
// the session.json inside it (none there: an InvalidInputError saying so).
Session read_session(const std::string& path, std::vector<std::string>* warnings = nullptr);
Session parse_session(const std::string& text, const std::string& file, const std::string& folder,
                      std::vector<std::string>* warnings = nullptr, bool check_files = true);

// Writes a session back in the documented format (paths relative to the session's folder).
void write_session(const std::string& path, const Session& session);

// Everything the session names, in memory and cross-checked.
struct SessionData {
  Session session;
  Mesh template_mesh;
  TemplateMarkers template_markers;
  Scan neutral;
  std::vector<Scan> scans;  // session order
  // The resolution the scans were read at (LoadOptions::scan_spacing), in session units: the
  // median of the reduced scans' spacings (DecimateReport::spacing), 0 when every scan kept its own.
  // Per scan (neutral first, then session order), what reducing it did; vertices_before ==
  // vertices_after for a scan left as it was.
  double scan_spacing = 0.0;
  std::vector<DecimateReport> scan_reductions;
  int num_scans_reduced() const {
    int n = 0;
    for (const DecimateReport& r : scan_reductions) n += r.vertices_after != r.vertices_before ? 1 : 0;
    return n;
  }
};

struct LoadOptions {
  int threads = 0;                                         // 0: all cores
  std::function<void(const std::string&)> progress;        // called once per file read
  std::function<void(const std::string&)> warn;            // what a reader repaired (dropped degenerate faces), naming the file
  // The resolution scans are read at. > 0: each scan whose median edge is shorter is reduced to
  // that spacing in session units (decimate_to_spacing) as it is read; 0 (auto): every sample,
  // unless a scan holds more than kShareSlack times its share of scan_vertex_budget (the budget
  // over the scans, neutral included), which it is then reduced to (reduce_scan); < 0: every scan at
  // full resolution. Dense scans carry information the fit uses (docs/benchmarks.md, "Scan
  // density"): only memory is a reason to drop samples.
  double scan_spacing = 0.0;
  double scan_vertex_budget = kScanVertexBudget;
};

// Reads the template, its markers, the neutral and every scan with their markers, in parallel.
// Cross-checks that need the data: a template marker index out of range, a scan whose markers
// match fewer than three template markers or fewer than three of the neutral's; errors name the file.
SessionData load_session(const Session& session, const LoadOptions& options = {});

}  // namespace superpose::io
