#include "commands.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/mesh/topology.hpp"
#include "superpose/io/export_blender.hpp"
#include "superpose/io/export_gltf.hpp"
#include "superpose/io/export_maya.hpp"
#include "superpose/io/rig_io.hpp"
#include "validate_report.hpp"
#include "superpose/solver/align.hpp"
#include "superpose/solver/fit_neutral.hpp"
#include "superpose/solver/consistency.hpp"
#include "superpose/solver/fit_rig.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <set>
#include <sstream>

namespace fs = std::filesystem;
using nlohmann::json;

#ifndef SUPERPOSE_VERSION
#define SUPERPOSE_VERSION "0.0.0"
#endif
#define SUPERPOSE_VERSION_STRING SUPERPOSE_VERSION

namespace superpose::app {

void Console::progress(const std::string& line) const {
  if (!quiet) std::cerr << line << std::endl;
}
void Console::warn(const std::string& line) const { std::cerr << "warning: " << line << std::endl; }

namespace {

std::string fmt(const char* f, double x) {
  char b[64];
  std::snprintf(b, sizeof b, f, x);
  return b;
}

io::SessionData load(const std::string& session_path, const Console& con, int threads, double scan_spacing) {
  std::vector<std::string> warnings;
  const Session s = io::read_session(session_path, &warnings);
  for (const auto& w : warnings) con.warn(w);
  io::LoadOptions lo;
  lo.threads = threads;
  lo.scan_spacing = scan_spacing;
  int n = 0;
  const int total = static_cast<int>(s.scans.size()) + 2;
  lo.progress = [&](const std::string& f) { con.progress("[read " + std::to_string(++n) + "/" + std::to_string(total) + "] " + f); };
  lo.warn = [&](const std::string& w) { con.warn(w); };
  io::SessionData d = io::load_session(s, lo);
  if (const std::string line = describe_scan_reduction(d); !line.empty()) con.progress("[read] " + line);
  return d;
}

// A capture whose marker distances are more than 10^0.5 (about 3.2) times the neutral's or less than 1/3.2 of
// them is in other units (cm or m in a mm session): fitting it would give a quietly wrong shape. Every such
// capture is listed in one InvalidInputError naming its markers file.
void refuse_scans_in_other_units(const io::SessionData& d) {
  std::vector<std::string> lines;
  for (size_t i = 0; i < d.scans.size(); ++i) {
    const double ratio = marker_scale_ratio(d.scans[i].markers, d.neutral.markers);
    if (std::abs(std::log10(ratio)) <= 0.5) continue;
    const ScanRef& ref = i < d.session.scans.size() ? d.session.scans[i] : ScanRef{};
    lines.push_back((ref.markers_path.empty() ? std::string() : ref.markers_path + ": ") + "capture " + d.scans[i].name +
                    ": its marker distances are " + fmt("%.3g", ratio) +
                    " times the neutral's: a scan in other units than the session (" + to_string(d.session.units) +
                    ")? Convert the scan and its markers to " + to_string(d.session.units) + ".");
  }
  if (lines.empty()) return;
  std::string msg = std::to_string(lines.size()) + (lines.size() == 1 ? " capture" : " captures") + " in other units:";
  for (const auto& l : lines) msg += "\n  " + l;
  throw InvalidInputError(msg);
}

// A capture whose surface ICP could not bring onto the neutral's (fewer than a dozen correspondences: a scan
// that does not overlap the neutral, or markers that belong to another scan) would give its shapes no data and
// a rig that looks complete; it is refused, naming the mesh file.
void refuse_scans_off_the_neutral(const io::SessionData& d, const std::vector<solver::AlignmentResult>& alignment) {
  std::vector<std::string> lines;
  for (size_t i = 0; i < alignment.size(); ++i) {
    if (alignment[i].stop != solver::IcpStop::too_few_correspondences) continue;
    const std::string mesh = i < d.session.scans.size() ? d.session.scans[i].mesh_path : std::string();
    lines.push_back((mesh.empty() ? std::string() : mesh + ": ") + "capture " + alignment[i].name +
                    ": the scan does not overlap the neutral once aligned by its markers (ICP found too few "
                    "correspondences); do the scan and its markers belong together?");
  }
  if (lines.empty()) return;
  std::string msg = std::to_string(lines.size()) + (lines.size() == 1 ? " capture" : " captures") + " off the neutral:";
  for (const auto& l : lines) msg += "\n  " + l;
  throw InvalidInputError(msg);
}

// `superpose fit --shapes-from DIR`: the rig in DIR whose neutral and muscle shapes the fit keeps
// (fitted earlier from this session, or sculpted in a DCC tool and written back in the template's
// topology). It must carry every muscle action of the session, on the session's template, in the
// session's units; its own correctives and rule play no part (the session's are fitted).
Rig kept_shapes(const std::string& dir, const io::SessionData& d) {
  Rig rig = io::read_rig(dir);
  const Mesh& t = d.template_mesh;
  if (rig.neutral.num_vertices() != t.num_vertices())
    throw InvalidInputError(dir + "/neutral.obj: " + std::to_string(rig.neutral.num_vertices()) + " vertices, the session's template " +
                            d.session.template_mesh_path + " has " + std::to_string(t.num_vertices()) + " (--shapes-from needs a rig of this template)");
  if (rig.neutral.F.rows() != t.F.rows() || rig.neutral.F != t.F)
    throw InvalidInputError(dir + "/neutral.obj: its faces are not the template's (" + d.session.template_mesh_path +
                            "): --shapes-from needs a rig in the template's topology");
  if (fs::exists(fs::path(dir) / "rig.json") && rig.units != to_string(d.session.units))
    throw InvalidInputError(dir + "/rig.json: units '" + rig.units + "', the session's are '" + to_string(d.session.units) + "'");
  std::string missing;
  for (const auto& s : d.session.shapes)
    if (rig.shape_index(s.name) < 0) missing += (missing.empty() ? "" : ", ") + dir + "/shapes/" + s.name + ".obj";
  if (!missing.empty())
    throw InvalidInputError("--shapes-from " + dir + ": missing " + missing + " (every muscle action of the session must be given)");
  return rig;
}

json alignment_json(const solver::AlignmentResult& r) {
  json m = json::array();
  const Eigen::Matrix4d M = r.scan_to_neutral.matrix();
  for (int i = 0; i < 4; ++i) m.push_back({M(i, 0), M(i, 1), M(i, 2), M(i, 3)});
  json mk = json::array();
  const Eigen::Matrix4d K = r.marker_transform.matrix();
  for (int i = 0; i < 4; ++i) mk.push_back({K(i, 0), K(i, 1), K(i, 2), K(i, 3)});
  json markers = json::object();
  for (size_t i = 0; i < r.markers_used.size(); ++i)
    markers[r.markers_used[i]] = {{"residual_mm", i < r.marker_residuals_mm.size() ? r.marker_residuals_mm[i] : 0.0},
                                  {"weight", i < r.marker_weights.size() ? r.marker_weights[i] : 0.0}};
  std::vector<double> ev(r.information_eigenvalues.data(), r.information_eigenvalues.data() + 6);
  return {{"scan_to_neutral", m},
          {"marker_transform", mk},
          {"rms_mm", r.rms_mm},
          {"noise_mm", r.noise_mm},
          {"inlier_fraction", r.inlier_fraction},
          {"iterations", r.iterations},
          {"stop", solver::to_string(r.stop)},
          {"marker_shift_mm", r.marker_shift_mm},
          {"uncertainty_mm", r.uncertainty_mm},
          {"information_eigenvalues", ev},
          {"normals_flipped", r.normals_flipped},
          {"markers", markers},
          {"flags", r.flags}};
}

}  // namespace

// ---------------------------------------------------------------------------------------- info
// The session's summary: as text, or with --json as one JSON object on stdout (docs/cli.md) for
// pipelines that check a capture folder before a batch fit.
int cmd_info(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv, {"threads", "scan-spacing"}, {"json"});
  if (a.positional.size() != 1) throw UsageError("info takes one SESSION (session.json)");
  const auto t0 = std::chrono::steady_clock::now();
  Console quiet = con;
  quiet.quiet = true;
  const io::SessionData d = load(a.positional[0], quiet, a.get_int("threads", 0), scan_spacing_from(a));
  const Session& s = d.session;
  std::ostringstream o;
  json j;
  std::vector<std::string> problems;
  o << "session   " << s.name << "  (" << s.file << ")\n";
  o << "units     " << to_string(s.units) << "    rule " << to_string(s.rule) << "\n";
  j["session"] = {{"name", s.name}, {"file", s.file}, {"units", to_string(s.units)}, {"rule", to_string(s.rule)}};
  const TopologyReport tt = check_topology(d.template_mesh);
  o << "template  " << d.template_mesh.num_vertices() << " vertices, " << d.template_mesh.num_faces() << " faces, "
    << d.template_markers.size() << " markers" << (d.template_mesh.has_uvs() ? ", UVs" : "") << "; " << tt.summary() << "\n";
  j["template"] = {{"vertices", d.template_mesh.num_vertices()},
                   {"faces", d.template_mesh.num_faces()},
                   {"markers", d.template_markers.size()},
                   {"uvs", d.template_mesh.has_uvs()},
                   {"topology",
                    {{"manifold", tt.manifold()},
                     {"border_loops", tt.num_boundary_loops},
                     {"border_edges", tt.num_boundary_edges},
                     {"non_manifold_edges", tt.num_non_manifold_edges},
                     {"non_manifold_vertices", tt.num_non_manifold_vertices},
                     {"degenerate_faces", tt.num_degenerate_faces},
                     {"duplicate_faces", tt.num_duplicate_faces},
                     {"isolated_vertices", tt.num_isolated_vertices}}}};
  if (!tt.manifold()) problems.push_back("the template is not a manifold surface (" + tt.summary() + ")");
  const auto nt = shared_marker_names(d.neutral.markers, d.template_markers);
  const double spacing = median_edge_length(d.neutral.mesh.V, d.neutral.mesh.F);
  o << "neutral   " << d.neutral.mesh.num_vertices() << " vertices, " << d.neutral.mesh.num_faces() << " faces, "
    << d.neutral.markers.size() << " markers (" << nt.size() << " on the template), spacing "
    << fmt("%.2f", spacing) << " " << to_string(s.units) << "\n";
  j["neutral"] = {{"vertices", d.neutral.mesh.num_vertices()},
                  {"faces", d.neutral.mesh.num_faces()},
                  {"markers", d.neutral.markers.size()},
                  {"markers_on_template", nt.size()},
                  {"spacing", spacing}};
  const std::string reduced = describe_scan_reduction(d);
  if (!reduced.empty()) o << "scans     " << reduced << "\n";
  j["scan_reduction"] = reduced.empty() ? json(nullptr) : json{{"scans_reduced", d.num_scans_reduced()}, {"spacing", d.scan_spacing}, {"summary", reduced}};
  o << "\ncaptures (" << d.scans.size() << ")\n";
  char line[512];
  std::snprintf(line, sizeof line, "  %-40s %8s %8s %7s  %s\n", "name", "vertices", "faces", "markers", "activations");
  o << line;
  std::set<std::string> solo, in_combo;
  j["captures"] = json::array();
  for (size_t i = 0; i < d.scans.size(); ++i) {
    const Scan& sc = d.scans[i];
    std::string act;
    json activations = json::object();
    for (const auto& [k, w] : sc.activations) {
      act += (act.empty() ? "" : " ") + k + "=" + fmt("%g", w);
      activations[k] = w;
    }
    const auto shared = shared_marker_names(sc.markers, d.neutral.markers);
    std::snprintf(line, sizeof line, "  %-40s %8d %8d %7zu  %s\n", sc.name.c_str(), sc.mesh.num_vertices(), sc.mesh.num_faces(),
                  shared.size(), act.c_str());
    o << line;
    if (sc.activations.size() == 1) solo.insert(sc.activations.begin()->first);
    else for (const auto& [k, w] : sc.activations) in_combo.insert(k);
    const double ratio = marker_scale_ratio(sc.markers, d.neutral.markers);
    j["captures"].push_back({{"name", sc.name},
                             {"vertices", sc.mesh.num_vertices()},
                             {"faces", sc.mesh.num_faces()},
                             {"markers_shared_with_neutral", shared.size()},
                             {"marker_scale_to_neutral", shared.size() >= 2 ? json(ratio) : json(nullptr)},  // 2 to compare
                             {"activations", activations}});
    if (std::abs(std::log10(ratio)) > 0.5)
      problems.push_back("capture " + sc.name + ": its markers are " + fmt("%.3g", ratio) +
                         " times the neutral's size (a scan in other units? convert it and its markers to the session's " +
                         to_string(s.units) + ")");
    else if (std::abs(ratio - 1) > 0.05)
      problems.push_back("capture " + sc.name + ": its marker distances differ from the neutral's by " +
                         fmt("%.1f", 100 * std::abs(ratio - 1)) + " % (markers misplaced or swapped?)");
    if (sc.mesh.num_vertices() < d.neutral.mesh.num_vertices() / 4)
      problems.push_back("capture " + sc.name + ": far fewer vertices than the neutral (" + std::to_string(sc.mesh.num_vertices()) + ")");
  }
  o << "\nmuscle actions (" << s.shapes.size() << ")\n";
  j["shapes"] = json::array();
  for (const auto& sh : s.shapes) {
    const auto region = facs_region(sh.name);
    const bool own = solo.count(sh.name) > 0, combined = in_combo.count(sh.name) > 0;
    std::string status = own ? "own capture" : combined ? "combinations only" : "NO CAPTURE";
    std::snprintf(line, sizeof line, "  %-10s %-34s %-7s %s\n", sh.name.c_str(), sh.label.c_str(),
                  region ? to_string(*region).c_str() : "other", status.c_str());
    o << line;
    j["shapes"].push_back({{"name", sh.name},
                           {"label", sh.label},
                           {"region", region ? to_string(*region) : std::string("other")},
                           {"captures", own ? "own" : combined ? "combinations_only" : "none"}});
    if (!own && !combined) problems.push_back("muscle action " + sh.name + " appears in no capture: it cannot be fitted");
  }
  o << "\ncorrectives (" << s.correctives.size() << ")\n";
  j["correctives"] = json::array();
  for (const auto& c : s.correctives) {
    int support = 0;
    for (const auto& sc : d.scans) {
      bool all = true;
      for (const auto& m : c) all = all && sc.activations.count(m);
      support += all ? 1 : 0;
    }
    std::snprintf(line, sizeof line, "  %-44s %d capture%s\n", corrective_name(c).c_str(), support, support == 1 ? "" : "s");
    o << line;
    j["correctives"].push_back({{"name", corrective_name(c)}, {"members", c}, {"captures", support}});
    if (support == 0) problems.push_back("corrective " + corrective_name(c) + " has no capture that activates all its members");
  }
  o << "\n" << (problems.empty() ? "nothing looks wrong\n" : "looks wrong:\n");
  for (const auto& p : problems) o << "  - " << p << "\n";
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  o << "(read in " << fmt("%.2f", secs) << " s)\n";
  j["looks_wrong"] = problems;
  j["read_seconds"] = secs;
  if (a.flag("json")) std::cout << j.dump(2) << "\n";
  else std::cout << o.str();
  return kOk;
}

// ---------------------------------------------------------------------------------------- align
int cmd_align(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv, {"out", "threads", "scan-spacing"}, {"markers-only"});
  if (a.positional.size() != 1) throw UsageError("align takes one SESSION");
  if (!a.has("out")) throw UsageError("align needs -o OUT");
  const int threads = a.get_int("threads", 0);
  const io::SessionData d = load(a.positional[0], con, threads, scan_spacing_from(a));
  io::StagedDirectory out(a.get("out"));
  solver::AlignOptions opt;
  opt.threads = threads;
  opt.refine_with_icp = !a.flag("markers-only");
  const auto results = solver::align_scans(d.scans, d.neutral, opt, [&](int i, int n, const std::string& name) {
    con.progress("[align " + std::to_string(i) + "/" + std::to_string(n) + "] " + name);
  });
  io::make_directories(out.path() + "/aligned");
  json j;
  j["convention"] = "p_neutral = M[:3,:3] p_scan + M[:3,3] (row-major 4x4)";
  j["scans"] = json::object();
  for (size_t i = 0; i < results.size(); ++i) {
    const auto& r = results[i];
    for (const auto& f : r.flags) con.warn("alignment of " + r.name + ": " + f);
    Mesh m = d.scans[i].mesh;
    transform_mesh(m, r.scan_to_neutral);
    io::write_ply(out.path() + "/aligned/" + r.name + ".ply", m);
    j["scans"][r.name] = alignment_json(r);
  }
  io::write_json(out.path() + "/alignment.json", j);
  check_interrupt();  // a Ctrl-C while the outputs were written: the earlier output stays
  out.commit();
  con.progress("wrote " + out.final_path() + "/alignment.json and aligned/ (" + std::to_string(results.size()) + " scans)");
  return kOk;
}

double scan_spacing_from(const Args& a, std::string* text) {
  const std::string v = a.get("scan-spacing", "auto");
  double spacing = 0.0;
  if (v == "full") spacing = -1.0;
  else if (v != "auto") {
    spacing = a.get_double("scan-spacing", 0.0);
    if (!(spacing > 0) || !std::isfinite(spacing))
      throw UsageError("--scan-spacing: expected auto, full or a spacing > 0 in the session's units, got " + v);
  }
  if (text) *text = spacing == 0 ? "auto" : spacing < 0 ? "full" : fmt("%.17g", spacing);
  return spacing;
}

std::string describe_scan_reduction(const io::SessionData& d) {
  std::vector<int> before, after;
  for (const DecimateReport& r : d.scan_reductions)
    if (r.vertices_after != r.vertices_before) {
      before.push_back(r.vertices_before);
      after.push_back(r.vertices_after);
    }
  if (before.empty()) return "";
  auto median = [](std::vector<int> x) {
    std::nth_element(x.begin(), x.begin() + static_cast<std::ptrdiff_t>(x.size() / 2), x.end());
    return x[x.size() / 2];
  };
  return std::to_string(before.size()) + " of " + std::to_string(d.scan_reductions.size()) +
         " scans reduced to a spacing of " + fmt("%.2f", d.scan_spacing) + " " + to_string(d.session.units) + " (" +
         std::to_string(median(before)) + " -> " + std::to_string(median(after)) +
         " vertices at the median; --scan-spacing full keeps them as scanned)";
}

solver::Thresholds thresholds_from(const Args& a) {
  solver::Thresholds t;
  t.max_rms_mm = a.get_double("max-rms", 0.0);
  t.max_p95_mm = a.get_double("max-p95", 0.0);
  if (!(t.max_rms_mm >= 0) || !(t.max_p95_mm >= 0)) throw UsageError("--max-rms/--max-p95: expected a positive number of mm");
  const double missed = a.get_double("max-missed", 0.0);
  if (!(missed >= 0) || !(missed <= 100))
    throw UsageError("--max-missed: expected a share of the scan in per cent, 0 to 100, got " + a.get("max-missed", ""));
  t.max_missed = missed / 100.0;
  return t;
}

int default_corrective_sweeps() { return solver::RigFitOptions{}.corrective_sweeps; }

CorrectiveSweeps corrective_sweeps_from(const Args& a) {
  CorrectiveSweeps c;
  c.sweeps = default_corrective_sweeps();
  c.joint = a.flag("joint-refinement");
  if (a.has("corrective-sweeps")) {
    const std::string v = a.get("corrective-sweeps");
    c.sweeps = a.get_int("corrective-sweeps", c.sweeps);
    if (c.sweeps < 1) throw UsageError("--corrective-sweeps: expected 1 or more sweeps, got " + v);
    if (c.joint && c.sweeps < 2)
      throw UsageError("--joint-refinement refits the muscles in the sweeps after the first: it needs --corrective-sweeps 2 or more, got " + v);
  } else if (c.joint) {
    c.sweeps = std::max(c.sweeps, 2);
  }
  return c;
}

// ---------------------------------------------------------------------------------------- fit
int cmd_fit(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv,
                            {"out", "threads", "export", "max-rms", "max-p95", "max-missed", "template", "template-markers", "name", "units", "rule", "symmetry",
                             "corrective-sweeps", "scan-spacing", "shapes-from"},
                            {"write-aligned", "no-pose-refinement", "no-report", "drop-bad", "joint-refinement", "keep-stray-motion"});
  if (a.positional.size() != 1) throw UsageError("fit takes one SESSION (session.json, or a folder of scans)");
  std::vector<std::string> exports;
  {
    std::string list = a.get("export", "glb");
    std::stringstream ss(list);
    std::string item;
    while (std::getline(ss, item, ','))
      if (!item.empty()) {
        if (item != "glb" && item != "maya" && item != "blender" && item != "none")
          throw UsageError("--export: unknown format '" + item + "' (expected a comma list of glb, maya, blender, or none)");
        if (item != "none") exports.push_back(item);
      }
  }
  if (!a.has("out")) throw UsageError("fit needs -o OUT");
  const int threads = a.get_int("threads", 0);
  const double symmetry = a.get_double("symmetry", 0.0);
  if (!(symmetry >= 0) || !std::isfinite(symmetry))
    throw UsageError("--symmetry: expected a weight of 0 (off) or more, got " + a.get("symmetry", ""));
  const CorrectiveSweeps sweeps = corrective_sweeps_from(a);
  const double scan_spacing = scan_spacing_from(a);
  const solver::Thresholds thresholds = thresholds_from(a);
  const std::string shapes_from = a.get("shapes-from", "");
  if (a.has("shapes-from")) {
    if (shapes_from.empty()) throw UsageError("--shapes-from: expected a rig folder (neutral.obj, shapes/)");
    // These change how the muscles are fitted, and --shapes-from fits none.
    if (symmetry > 0) throw UsageError("--shapes-from keeps the muscle shapes as given: --symmetry would refit them");
    if (sweeps.joint) throw UsageError("--shapes-from keeps the muscle shapes as given: --joint-refinement would refit them");
    if (a.flag("keep-stray-motion")) throw UsageError("--shapes-from keeps the muscle shapes as given: --keep-stray-motion is about their fit");
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  std::vector<std::string> notes;
  const std::string session_path = session_from_folder_if_needed(a.positional[0], a, notes);
  for (const auto& n : notes) con.progress(n);
  io::SessionData d = load(session_path, con, threads, scan_spacing);
  refuse_scans_in_other_units(d);
  if (const TopologyReport tt = check_topology(d.template_mesh); !tt.manifold())
    con.warn(d.session.template_mesh_path + ": the template is not a manifold surface (" + tt.summary() +
             "); the fit goes on, but its smoothness terms are ill-defined there");
  const Rig kept = shapes_from.empty() ? Rig() : kept_shapes(shapes_from, d);  // refused before any fitting
  for (const auto& s : kept.shapes)
    if (std::none_of(d.session.shapes.begin(), d.session.shapes.end(), [&](const ShapeDecl& r) { return r.name == s.name; }))
      con.warn(shapes_from + "/shapes/" + s.name + ".obj: the session has no muscle action " + s.name + "; ignored");
  io::StagedDirectory out(a.get("out"));

  // 1. Alignment.
  solver::AlignOptions align_opt;
  align_opt.threads = threads;
  const auto alignment = solver::align_scans(d.scans, d.neutral, align_opt, [&](int i, int n, const std::string& name) {
    con.progress("[align " + std::to_string(i) + "/" + std::to_string(n) + "] " + name);
  });
  for (const auto& r : alignment)
    for (const auto& f : r.flags) con.warn("alignment of " + r.name + ": " + f);
  refuse_scans_off_the_neutral(d, alignment);
  con.progress("[align] done at " + fmt("%.1f", elapsed()) + " s");

  // 2. Neutral: fitted, or with --shapes-from the given rig's, its muscle shapes kept too.
  solver::NeutralFitResult nf;
  if (!shapes_from.empty()) {
    con.progress("[shapes] the neutral and " + std::to_string(d.session.shapes.size()) + " muscle shapes kept from " + shapes_from +
                 "; only the correctives are fitted");
  } else {
    solver::NeutralFitOptions nopt;
    nopt.threads = threads;
    nf = solver::fit_neutral(d.template_mesh, d.template_markers, d.neutral, nopt);
    con.progress("[neutral] " + std::to_string(nf.iterations) + " iterations, " + fmt("%.3f", nf.rms_mm) + " mm RMS to the scan, " +
                 fmt("%.0f", 100 * nf.coverage) + " % coverage, at " + fmt("%.1f", elapsed()) + " s");
  }

  // 3-4. Muscles and correctives.
  // The captures take the scans (held once); the validation gets them back.
  std::vector<solver::CaptureData> caps = solver::make_captures(std::move(d.scans), alignment);
  solver::RigFitOptions ropt;
  ropt.threads = threads;
  ropt.template_markers = d.template_markers;
  if (a.flag("no-pose-refinement")) ropt.refine_combination_poses = false;
  if (a.flag("keep-stray-motion")) ropt.refit_stray_motion = false;
  ropt.symmetry_weight = symmetry;
  ropt.corrective_sweeps = sweeps.sweeps;
  ropt.joint_refinement = sweeps.joint;
  auto fit = [&]() {
    const solver::FitProgress progress = [&](const std::string& s) { con.progress(s); };
    return shapes_from.empty() ? solver::fit_rig(nf.neutral, d.neutral, d.session, caps, ropt, progress)
                               : solver::fit_correctives(kept, d.neutral, d.session, caps, ropt, progress);
  };
  solver::RigFitResult fr = fit();
  con.progress("[fit] muscles and correctives done at " + fmt("%.1f", elapsed()) + " s");
  // Captures whose fitted motion disagrees with their name, and captures that do not match the neutral where
  // none of their actions moves skin (another person); --drop-bad refits without them.
  const std::string drop_note = a.flag("drop-bad") ? " (dropped)" : " (--drop-bad leaves it out)";
  std::vector<solver::ActivationFlag> flags = solver::check_activations(fr.rig, d.template_markers, caps);
  for (const auto& f : flags) con.warn("capture " + f.capture + ": " + f.reason + drop_note);
  // The identity check poses each scan as the alignment did (ICP on the skin that did not move): the fit's
  // re-pose of a combination against the model can move that skin by a millimetre.
  std::vector<RigidTransform> fit_poses;
  for (auto& c : caps) fit_poses.push_back(c.pose);
  for (size_t i = 0; i < caps.size() && i < alignment.size(); ++i) caps[i].pose = alignment[i].scan_to_neutral;
  const std::vector<solver::IdentityFlag> identity =
      solver::check_identity(fr.rig.neutral, d.template_markers, caps, fr.noise_sigma_mm, {}, threads);
  for (size_t i = 0; i < caps.size(); ++i) caps[i].pose = fit_poses[i];
  auto mesh_file = [&](const std::string& capture) {
    for (const auto& ref : d.session.scans)
      if (ref.name == capture) return ref.mesh_path;
    return std::string();
  };
  for (const auto& f : identity) {
    const std::string file = mesh_file(f.capture);
    con.warn("capture " + f.capture + (file.empty() ? "" : " (" + file + ")") + ": " + f.reason + drop_note);
  }
  std::vector<std::string> dropped;
  if (a.flag("drop-bad") && (!flags.empty() || !identity.empty())) {
    std::set<std::string> bad;
    for (const auto& f : flags) bad.insert(f.capture);
    for (const auto& f : identity) bad.insert(f.capture);
    for (size_t i = 0; i < caps.size(); ++i) {  // as make_captures gave them: the alignment's poses, all used
      caps[i].pose = alignment[i].scan_to_neutral;
      caps[i].use = true;
    }
    for (auto& c : caps)
      if (bad.count(c.name)) {
        c.use = false;
        dropped.push_back(c.name);
      }
    con.progress("[fit] refitting without " + std::to_string(dropped.size()) + " dropped capture(s)");
    fr = fit();
    con.progress("[fit] refitted at " + fmt("%.1f", elapsed()) + " s");
  }

  // 5. Outputs.
  json extra;
  extra["name"] = d.session.name;
  extra["provenance"] = {{"tool", "superpose"}, {"version", SUPERPOSE_VERSION_STRING}, {"session", d.session.file}};
  json caps_json = json::array();
  for (const auto& c : fr.captures)
    caps_json.push_back({{"name", c.name}, {"active", c.num_active}, {"pure_sum_rms_mm", c.pure_sum_rms_mm},
                         {"corrected_rms_mm", c.corrected_rms_mm}, {"coverage", c.coverage}, {"pose_change_mm", c.pose_change_mm},
                         {"scan_border_rings", c.scan_border_rings}});
  json sugg = json::array();
  for (const auto& s : fr.suggestions) sugg.push_back({{"members", s.members}, {"capture", s.capture}, {"rms_mm", s.rms_mm},
                                                        {"threshold_mm", s.threshold_mm}, {"declared", s.declared}, {"text", s.text}});
  extra["residuals"] = {{"noise_sigma_mm", fr.noise_sigma_mm}, {"scan_noise_sigma_mm", fr.scan_noise_sigma_mm},
                        {"neutral_rms_mm", shapes_from.empty() ? json(nf.rms_mm) : json(nullptr)}, {"captures", caps_json}};
  extra["interference"] = sugg;
  json flags_json = json::array();
  for (const auto& f : flags) flags_json.push_back({{"capture", f.capture}, {"shape", f.shape}, {"reason", f.reason}});
  extra["activation_flags"] = flags_json;
  // Shapes that move skin apart from their own action (after any refit: these judge the rig written).
  json stray_json = json::array();
  const std::vector<solver::StrayMotionFlag> stray = solver::check_stray_motion(fr.rig, d.template_markers, fr.scan_noise_sigma_mm);
  for (const auto& f : stray) {
    con.warn("shape " + f.shape + ": " + f.reason);
    stray_json.push_back({{"shape", f.shape}, {"motion_mm", f.motion_mm}, {"distance_mm", f.distance_mm}, {"vertices", f.vertices},
                          {"where", f.where}, {"main_region", f.main_region}, {"reason", f.reason}});
  }
  extra["stray_motion_flags"] = stray_json;
  json refits_json = json::array();
  for (const auto& r : fr.stray_motion_refits)
    refits_json.push_back({{"shape", r.shape}, {"motion_mm", r.motion_mm}, {"where", r.where}, {"held_vertices", r.held_vertices},
                           {"dropped_flow_targets", r.dropped_flow_targets}, {"rounds", r.rounds}});
  json identity_json = json::array();
  for (const auto& f : identity) {
    json e = {{"capture", f.capture}, {"file", mesh_file(f.capture)}, {"static_regions", f.measure.static_regions},
              {"static_area_share", f.measure.static_area_share}, {"data_share", f.measure.data_share},
              {"noise_sigma_mm", f.noise_sigma_mm}, {"reason", f.reason}};
    // Infinite when the closest matches all face another way (JSON has no infinity).
    e["static_misfit_mm"] = std::isfinite(f.measure.quantile_mm) ? json(f.measure.quantile_mm) : json(nullptr);
    e["static_misfit_sigmas"] = std::isfinite(f.measure.sigmas) ? json(f.measure.sigmas) : json(nullptr);
    identity_json.push_back(e);
  }
  extra["identity_flags"] = identity_json;
  extra["dropped_captures"] = dropped;
  const json neutral_json = shapes_from.empty() ? json{{"iterations", nf.iterations}, {"rms_mm", nf.rms_mm}, {"coverage", nf.coverage},
                                                       {"landmark_rms_mm", nf.landmark_rms_mm}, {"scan_border_rings", nf.scan_border_rings}}
                                                 : json{{"kept_from", shapes_from}};
  // How each field's fit ended (solver::FieldReport): what a "max_iterations" stop left moving.
  auto fields_json = [](const std::vector<solver::FieldReport>& reps) {
    json arr = json::array();
    for (const auto& r : reps) {
      json e = {{"name", r.name}, {"captures", r.captures}, {"iterations", r.iterations}, {"stiff_iterations", r.stiff_iterations},
                {"stop", r.stop}, {"data_rms_mm", r.data_rms_mm}, {"regulariser", r.regulariser},
                {"last_move_mm", r.change_history.empty() ? json(nullptr) : json(r.change_history.back())},
                {"last_move_p95_mm", r.change95_history.empty() ? json(nullptr) : json(r.change95_history.back())}};
      if (r.prior_r2 >= 0) e["attenuation"] = {{"beta", r.prior_beta}, {"gamma", r.prior_gamma}, {"r2", r.prior_r2}};
      arr.push_back(std::move(e));
    }
    return arr;
  };
  extra["fit"] = {{"neutral", neutral_json},
                  {"fields", {{"muscles", fields_json(fr.muscles)}, {"correctives", fields_json(fr.correctives)}}},
                  {"shapes_from", shapes_from.empty() ? json(nullptr) : json(shapes_from)},
                  {"muscle_smoothness_mm", ropt.muscle_smoothness_mm}, {"corrective_smoothness_mm", ropt.corrective_smoothness_mm},
                  {"field_membrane", ropt.field_membrane},
                  {"chord_lift", ropt.correspondences.chord_lift}, {"model_chord_lift", ropt.correspondences.model_chord_lift},
                  {"corrective_sweeps", ropt.corrective_sweeps}, {"joint_refinement", ropt.joint_refinement},
                  {"pose_refinement", ropt.refine_combination_poses},
                  {"symmetry_weight", ropt.symmetry_weight},
                  {"corrective_overlap_members", ropt.overlap_members},
                  {"corrective_attenuation_weight", ropt.corrective_attenuation_weight},
                  {"corrective_bulge_term", ropt.corrective_bulge_term},
                  {"corrective_model_in_holes", ropt.corrective_model_in_holes},
                  {"corrective_continue_unseen", {{"on", ropt.corrective_continue_unseen}, {"unseen_vertices", fr.unseen_vertices}}},
                  {"stray_motion_refit", ropt.refit_stray_motion},
                  {"stray_motion_refits", refits_json},
                  {"neutral_refinement", {{"smoothness_mm", fr.neutral_smoothness_mm}, {"scan_noise_mm", fr.alignment_noise_mm}}},
                  {"scan_spacing", {{"spacing", d.scan_spacing}, {"scans_reduced", d.num_scans_reduced()}}}};
  io::write_rig_files(out.path(), fr.rig, extra);
  json aj;
  aj["convention"] = "p_neutral = M[:3,:3] p_scan + M[:3,3] (row-major 4x4)";
  aj["scans"] = json::object();
  for (size_t i = 0; i < alignment.size(); ++i) {
    json e = alignment_json(alignment[i]);
    json m = json::array();
    const Eigen::Matrix4d M = caps[i].pose.matrix();
    for (int r = 0; r < 4; ++r) m.push_back({M(r, 0), M(r, 1), M(r, 2), M(r, 3)});
    e["fit_pose"] = m;
    aj["scans"][alignment[i].name] = e;
  }
  io::write_json(out.path() + "/alignment.json", aj);
  io::write_session(out.path() + "/session.json", d.session);  // the session this rig was fitted from
  if (a.flag("write-aligned")) {
    io::make_directories(out.path() + "/aligned");
    for (const auto& c : caps) {
      Mesh m = c.scan.mesh;
      transform_mesh(m, c.pose);
      io::write_ply(out.path() + "/aligned/" + c.name + ".ply", m);
    }
  }
  // 6. Validation and the report, on the fit's own poses.
  std::vector<solver::ThresholdViolation> violations;
  std::string unseen_line;
  if (!a.flag("no-report")) {
    std::vector<solver::AlignmentResult> poses = alignment;
    for (size_t i = 0; i < poses.size(); ++i) poses[i].scan_to_neutral = caps[i].pose;
    for (auto& c : caps) d.scans.push_back(std::move(c.scan));
    solver::ValidateOptions vo;
    vo.threads = threads;
    const solver::ValidationResult vr = solver::validate(fr.rig, d.scans, d.neutral, d.template_markers, vo, poses);
    unseen_line = unseen_summary(vr.summary);
    ReportSettings st;
    st.session_path = d.session.file;
    st.rig_path = out.final_path();
    st.threads = threads;
    st.thresholds = thresholds;
    for (const auto& sg : fr.suggestions) st.interference_suggestions.push_back(sg.text);
    for (const auto& r : fr.stray_motion_refits)
      st.notes.push_back("shape " + r.shape + ": its first fit moved skin " + fmt("%.2f", r.motion_mm) + " mm apart from its action (" + r.where +
                         "); fitted again with " + std::to_string(r.held_vertices) + " vertices there held still (--keep-stray-motion keeps the first fit)");
    for (const auto& f : stray) st.notes.push_back("shape " + f.shape + ": " + f.reason);
    if (!unseen_line.empty()) st.notes.push_back(unseen_line);
    io::make_directories(out.path() + "/report");
    violations = write_validation_report(out.path() + "/report", d, fr.rig, vr, st);
    con.progress("[validate] report written at " + fmt("%.1f", elapsed()) + " s");
  }
  // 7. Exports for DCC tools.
  if (!exports.empty()) io::make_directories(out.path() + "/export");
  for (const auto& e : exports) {
    if (e == "glb") io::write_gltf(out.path() + "/export/rig.glb", fr.rig);
    if (e == "maya") io::write_maya_script(out.path() + "/export/rig_maya.py", fr.rig);
    if (e == "blender") io::write_blender_script(out.path() + "/export/rig_blender.py", fr.rig);
  }
  check_interrupt();  // a Ctrl-C while the outputs were written: the earlier output stays
  out.commit();
  // Summary.
  std::ostringstream o;
  char line[256];
  std::snprintf(line, sizeof line, "%-42s %10s %10s %8s\n", "capture", "pure sum", "corrected", "coverage");
  o << line;
  for (const auto& c : fr.captures) {
    std::snprintf(line, sizeof line, "%-42s %8.3f mm %8.3f mm %7.0f %%\n", c.name.c_str(), c.pure_sum_rms_mm, c.corrected_rms_mm,
                  100 * c.coverage);
    o << line;
  }
  if (!unseen_line.empty()) o << unseen_line << "\n";
  for (const auto& s : fr.suggestions) o << "suggestion: " << s.text << "\n";
  for (const auto& f : flags) o << "check capture " << f.capture << ": " << f.reason << "\n";
  for (const auto& f : identity) o << "check capture " << f.capture << ": " << f.reason << "\n";
  for (const auto& n : dropped) o << "dropped: " << n << " (left out of the fit by --drop-bad)\n";
  o << "rig written to " << out.final_path() << " in " << fmt("%.1f", elapsed()) << " s\n";
  for (const auto& v : violations) o << "over threshold: " << v.capture << " (" << v.reason << ")\n";
  std::cout << o.str();
  return violations.empty() ? kOk : kThreshold;
}

}  // namespace superpose::app
