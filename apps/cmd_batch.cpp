// superpose batch: fit many actors, each in a child process of this binary, with a summary and reruns
// that skip the actors whose inputs and options have not changed.
#include "commands.hpp"
#include "init_folder.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/report.hpp"
#include "superpose/io/session_init.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/solver/results_version.hpp"

#include <algorithm>
#include <cmath>
#include <cerrno>
#include <cctype>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fcntl.h>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>
#include <signal.h>
#include <sstream>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>

#ifndef SUPERPOSE_VERSION
#define SUPERPOSE_VERSION "0.0.0"
#endif

namespace fs = std::filesystem;
using nlohmann::json;

namespace superpose::app {

namespace {

using io::csv_field;
using io::html_escape;

const char* kHashFile = ".superpose-input-hash";

// FNV-1a, 64 bits.
struct Fnv {
  std::uint64_t h = 1469598103934665603ULL;
  void add(const std::string& bytes) {
    for (unsigned char c : bytes) {
      h ^= c;
      h *= 1099511628211ULL;
    }
    add_separator();
  }
  void add_separator() {
    h ^= 0xff;
    h *= 1099511628211ULL;
  }
  std::string hex() const {
    char b[17];
    std::snprintf(b, sizeof b, "%016llx", static_cast<unsigned long long>(h));
    return b;
  }
};

struct Actor {
  std::string input;       // as given
  std::string session;     // session.json to fit
  std::string name;        // folder under OUT_ROOT
  std::string hash;
  std::vector<std::pair<std::string, std::string>> records;  // what the hash is of (fit_inputs)
  std::string status = "pending";  // ok, skipped, failed
  std::string error;
  int exit_code = 0;
  double seconds = 0;
  int captures = 0;
  double worst_rms = -1;
  std::string worst_capture;
  std::vector<std::string> flags;
};

std::string sanitize(const std::string& s) {
  std::string o;
  for (char c : s) o += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.') ? c : '_';
  if (o.empty() || o == "." || o == "..") o = "actor";
  return o;
}

std::string read_hash(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_regular_file(dir / kHashFile, ec)) return "";
  std::string t = io::read_file((dir / kHashFile).string());
  t = t.substr(0, t.find('\n'));  // the hash; the records follow
  while (!t.empty() && (t.back() == '\r' || t.back() == ' ')) t.pop_back();
  return t;
}

// Fills captures, worst residual and flags from a rig.json fit wrote; false when it is not a complete rig.
bool read_rig_summary(const fs::path& dir, Actor& a) {
  std::error_code ec;
  if (!fs::is_regular_file(dir / "rig.json", ec) || !fs::is_regular_file(dir / "neutral.obj", ec)) return false;
  try {
    const json r = io::read_json((dir / "rig.json").string());
    if (!r.contains("residuals") || !r["residuals"].contains("captures")) return false;
    const json& caps = r["residuals"]["captures"];
    a.captures = static_cast<int>(caps.size());
    a.worst_rms = -1;
    for (const auto& c : caps) {
      const double v = c.value("corrected_rms_mm", -1.0);
      if (v > a.worst_rms) {
        a.worst_rms = v;
        a.worst_capture = c.value("name", "");
      }
    }
    if (r.contains("interference") && r["interference"].is_array()) {
      int undeclared = 0;
      for (const auto& s : r["interference"]) undeclared += s.value("declared", false) ? 0 : 1;
      if (undeclared) a.flags.push_back(std::to_string(undeclared) + " undeclared interference");
    }
    return true;
  } catch (const Error&) {
    return false;
  }
}

// The last "superpose: error: ..." of a child's log (with its continuation lines), else its last line.
std::string error_from_log(const std::string& log) {
  std::istringstream in(log);
  std::string line, last, err;
  bool in_err = false;
  while (std::getline(in, line)) {
    if (line.rfind("superpose: error: ", 0) == 0) {
      err = line.substr(18);
      in_err = true;
    } else if (in_err && line.rfind("  ", 0) == 0) {
      err += "; " + line.substr(2);
    } else {
      in_err = false;
    }
    if (!line.empty()) last = line;
  }
  return err.empty() ? last : err;
}

int count_warnings(const std::string& log) {
  int n = 0;
  std::istringstream in(log);
  std::string line;
  while (std::getline(in, line)) n += line.rfind("warning: ", 0) == 0 ? 1 : 0;
  return n;
}


std::string fmt(const char* f, double x) {
  char b[64];
  std::snprintf(b, sizeof b, f, x);
  return b;
}

std::string join(const std::vector<std::string>& v, const std::string& sep) {
  std::string o;
  for (const auto& x : v) o += (o.empty() ? "" : sep) + x;
  return o;
}

void write_summaries(const fs::path& root, const std::vector<Actor>& actors) {
  std::ostringstream csv;
  csv << "actor,input,status,captures,worst_corrected_rms_mm,worst_capture,flags,seconds,exit_code,error\n";
  for (const auto& a : actors)
    csv << csv_field(a.name) << "," << csv_field(a.input) << "," << a.status << "," << a.captures << ","
        << (a.worst_rms >= 0 ? fmt("%.4f", a.worst_rms) : "") << "," << csv_field(a.worst_capture) << ","
        << csv_field(join(a.flags, "; ")) << "," << fmt("%.1f", a.seconds) << "," << a.exit_code << "," << csv_field(a.error) << "\n";
  io::write_text_atomic((root / "summary.csv").string(), csv.str());
  std::ostringstream h;
  int failed = 0;
  for (const auto& a : actors) failed += a.status == "failed" ? 1 : 0;
  h << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>superpose batch</title>\n<style>body{font-family:sans-serif}"
       "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}"
       "tr.failed{background:#fdd}tr.skipped{color:#666}</style></head><body>\n"
    << "<h1>superpose batch</h1>\n<p>" << actors.size() << " actors, " << failed << " failed (superpose " SUPERPOSE_VERSION ")</p>\n"
    << "<table><tr><th>actor</th><th>status</th><th>captures</th><th>worst corrected RMS (mm)</th><th>flags</th>"
       "<th>time (s)</th><th>error</th></tr>\n";
  for (const auto& a : actors) {
    h << "<tr class=\"" << a.status << "\"><td>";
    if (a.status != "failed") h << "<a href=\"" << html_escape(a.name) << "/rig.json\">" << html_escape(a.name) << "</a>";
    else h << html_escape(a.name);
    h << "</td><td>" << a.status << "</td><td>" << a.captures << "</td><td>"
      << (a.worst_rms >= 0 ? fmt("%.3f", a.worst_rms) + " (" + html_escape(a.worst_capture) + ")" : "") << "</td><td>"
      << html_escape(join(a.flags, "; ")) << "</td><td>" << fmt("%.1f", a.seconds) << "</td><td>" << html_escape(a.error)
      << "</td></tr>\n";
  }
  h << "</table>\n</body></html>\n";
  io::write_text_atomic((root / "summary.html").string(), h.str());
}

// What a fit's result depends on, as (key, value) records in a fixed order: the results version,
// the options that change a fit, the session's content (its fields, not its bytes or paths) and a
// digest of every file it names (with the extension, which picks the reader). Paths, the session's
// formatting and the binary are left out: moving an actor's folder, re-indenting its session or
// rebuilding superpose does not refit, editing an activation or a scan does.
using Record = std::pair<std::string, std::string>;

std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r' || c == '\t') c = ' ';
  return s;
}

std::string file_digest(const std::string& path) {
  Fnv f;
  f.add(io::read_file(path));
  std::string ext = fs::path(path).extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return (ext.empty() ? std::string("(none)") : ext) + " " + f.hex();
}

std::vector<Record> fit_inputs(const Session& s, const std::vector<Record>& options) {
  std::vector<Record> r;
  r.emplace_back("results_version", solver::kFitResultsVersion);
  for (const auto& o : options) r.emplace_back("option " + o.first, o.second);
  r.emplace_back("session name", one_line(s.name));
  r.emplace_back("session units", to_string(s.units));
  r.emplace_back("session rule", to_string(s.rule));
  std::string shapes;
  for (const auto& d : s.shapes) shapes += (shapes.empty() ? "" : "; ") + one_line(d.name) + " = " + one_line(d.label);
  r.emplace_back("session shapes", shapes);
  std::string corr;
  for (const auto& c : s.correctives) corr += (corr.empty() ? "" : "; ") + one_line(corrective_name(c));
  r.emplace_back("session correctives", corr);
  r.emplace_back("template mesh", file_digest(s.template_mesh_path));
  r.emplace_back("template markers", file_digest(s.template_markers_path));
  r.emplace_back("neutral mesh", file_digest(s.neutral.mesh_path));
  r.emplace_back("neutral markers", file_digest(s.neutral.markers_path));
  std::string order;
  for (const auto& sc : s.scans) order += (order.empty() ? "" : " ") + one_line(sc.name);
  r.emplace_back("session scans", order);
  for (const auto& sc : s.scans) {
    const std::string k = "scan " + one_line(sc.name);
    std::ostringstream act;
    act.precision(17);
    for (const auto& [name, w] : sc.activations) act << (act.tellp() > 0 ? " " : "") << one_line(name) << "=" << w;
    r.emplace_back(k + " activations", act.str());
    r.emplace_back(k + " mesh", file_digest(sc.mesh_path));
    r.emplace_back(k + " markers", file_digest(sc.markers_path));
  }
  return r;
}

std::string records_hash(const std::vector<Record>& records) {
  Fnv f;
  for (const auto& [k, v] : records) {
    f.add(k);
    f.add(v);
  }
  return f.hex();
}

// The hash file: the hash on the first line, then one "key<TAB>value" line per record (for the
// message saying what changed on a rerun).
std::string hash_file_text(const std::string& hash, const std::vector<Record>& records) {
  std::string t = hash + "\n# what this rig was fitted from (superpose batch refits when a line changes)\n";
  for (const auto& [k, v] : records) t += k + "\t" + v + "\n";
  return t;
}

std::map<std::string, std::string> read_records(const fs::path& dir) {
  std::map<std::string, std::string> m;
  std::error_code ec;
  if (!fs::is_regular_file(dir / kHashFile, ec)) return m;
  std::istringstream in(io::read_file((dir / kHashFile).string()));
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    const size_t tab = line.find('\t');
    if (line.empty() || line[0] == '#' || tab == std::string::npos) continue;
    m[line.substr(0, tab)] = line.substr(tab + 1);
  }
  return m;
}

// Why a rig is refitted: the records that differ from those stored beside it.
std::string what_changed(const fs::path& dir, const std::vector<Record>& now) {
  std::error_code ec;
  if (!fs::is_regular_file(dir / kHashFile, ec)) return "";
  const auto before = read_records(dir);
  if (before.empty()) return "inputs changed (no record of the previous ones)";
  std::vector<std::string> changed;
  std::set<std::string> seen;
  for (const auto& [k, v] : now) {
    seen.insert(k);
    auto it = before.find(k);
    if (it == before.end()) changed.push_back(k + " (new)");
    else if (it->second != v) changed.push_back(k);
  }
  for (const auto& [k, v] : before)
    if (!seen.count(k)) changed.push_back(k + " (gone)");
  if (changed.empty()) return "";
  std::string s = "changed since the last fit: ";
  for (size_t i = 0; i < changed.size() && i < 4; ++i) s += (i ? ", " : "") + changed[i];
  if (changed.size() > 4) s += " and " + std::to_string(changed.size() - 4) + " more";
  return s;
}

pid_t spawn(const std::string& binary, const std::vector<std::string>& args, const std::string& log) {
  const pid_t pid = fork();
  if (pid < 0) throw IoError("cannot start a fit process: fork failed");
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      dup2(fd, 1);
      dup2(fd, 2);
      close(fd);
    }
    std::vector<char*> argv;
    argv.push_back(const_cast<char*>(binary.c_str()));
    for (const auto& s : args) argv.push_back(const_cast<char*>(s.c_str()));
    argv.push_back(nullptr);
    execv(binary.c_str(), argv.data());
    std::fprintf(stderr, "superpose: error: cannot run %s\n", binary.c_str());
    _exit(1);
  }
  return pid;
}

}  // namespace

int cmd_batch(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv,
                            {"out", "jobs", "threads", "template", "template-markers", "symmetry", "corrective-sweeps", "scan-spacing"},
                            {"no-pose-refinement", "force", "joint-refinement", "keep-stray-motion"});
  if (a.positional.empty()) throw UsageError("batch takes one or more SESSIONS_OR_FOLDERS");
  if (!a.has("out")) throw UsageError("batch needs -o OUT_ROOT");
  const int jobs = std::max(1, a.get_int("jobs", 1));
  const unsigned hw = std::max(1u, std::thread::hardware_concurrency());
  const int threads = a.has("threads") ? a.get_int("threads", 1) : std::max(1, static_cast<int>(hw) / jobs);
  const fs::path root = fs::absolute(a.get("out")).lexically_normal();
  io::make_directories(root.string());
  io::make_directories((root / "logs").string());
  std::error_code ec;
  const std::string binary = fs::read_symlink("/proc/self/exe", ec).string();
  if (ec) throw IoError("/proc/self/exe: cannot find this program to run the fits (" + ec.message() + ")");
  // Options that change a fit's result, with their effective values (defaults included), and the
  // arguments that pass them on. Threads do not change a result: fits are deterministic.
  const bool pose_refinement = !a.flag("no-pose-refinement");
  const bool stray_refit = !a.flag("keep-stray-motion");
  const double symmetry = a.get_double("symmetry", 0.0);
  if (!(symmetry >= 0) || !std::isfinite(symmetry))
    throw UsageError("--symmetry: expected a weight of 0 (off) or more, got " + a.get("symmetry", ""));
  char symmetry_text[32];
  std::snprintf(symmetry_text, sizeof symmetry_text, "%.17g", symmetry);
  const CorrectiveSweeps sweeps = corrective_sweeps_from(a);
  std::string scan_spacing;
  scan_spacing_from(a, &scan_spacing);
  const std::vector<Record> options = {{"pose_refinement", pose_refinement ? "on" : "off"},
                                       {"symmetry_weight", symmetry_text},
                                       {"corrective_sweeps", std::to_string(sweeps.sweeps)},
                                       {"joint_refinement", sweeps.joint ? "on" : "off"},
                                       {"stray_motion_refit", stray_refit ? "on" : "off"},
                                       {"scan_spacing", scan_spacing}};
  std::vector<std::string> fit_options;
  if (!pose_refinement) fit_options.push_back("--no-pose-refinement");
  if (!stray_refit) fit_options.push_back("--keep-stray-motion");
  if (symmetry > 0) {
    fit_options.push_back("--symmetry");
    fit_options.push_back(symmetry_text);
  }
  if (sweeps.sweeps != default_corrective_sweeps()) {
    fit_options.push_back("--corrective-sweeps");
    fit_options.push_back(std::to_string(sweeps.sweeps));
  }
  if (sweeps.joint) fit_options.push_back("--joint-refinement");
  if (scan_spacing != "auto") {
    fit_options.push_back("--scan-spacing");
    fit_options.push_back(scan_spacing);
  }

  // Resolve each input to a session and a unique actor name; failures here are that actor's failure.
  std::vector<Actor> actors;
  std::set<std::string> used;
  std::vector<Session> sessions;
  for (const auto& in : a.positional) {
    Actor act;
    act.input = in;
    Session s;
    std::string base = fs::path(in).filename().string();
    if (base.empty()) base = fs::path(in).parent_path().filename().string();
    if (base == "session.json" || base == "scans") {
      fs::path abs_in = fs::absolute(in).lexically_normal();
      if (abs_in.filename().empty()) abs_in = abs_in.parent_path();
      base = abs_in.parent_path().filename().string();
    }
    std::string name = sanitize(base);
    for (int k = 2; used.count(name); ++k) name = sanitize(base) + "_" + std::to_string(k);
    used.insert(name);
    act.name = name;
    try {
      std::string path = in;
      if (fs::is_directory(in, ec)) {
        if (fs::is_regular_file(fs::path(in) / "session.json", ec)) {
          path = (fs::path(in) / "session.json").string();
        } else {
          if (!a.has("template") || !a.has("template-markers"))
            throw UsageError(in + " is a folder of scans: batch needs --template and --template-markers for it");
          const fs::path work = root / ".sessions" / name;
          io::make_directories(work.string());
          io::InitOptions io_opt;
          io_opt.session_folder = work.string();
          io::InitReport rep;
          const Session built = io::init_session(in, a.get("template"), a.get("template-markers"), io_opt, &rep);
          path = (work / "session.json").string();
          io::write_session(path, built);
          con.progress("[" + name + "] session built from the file names: " + path);
          for (const auto& l : init_report_lines(rep)) con.progress("  " + l);
        }
      }
      s = io::read_session(path);
      act.session = fs::absolute(path).string();
      act.records = fit_inputs(s, options);
      act.hash = records_hash(act.records);
    } catch (const UsageError&) {
      throw;
    } catch (const Error& e) {
      act.status = "failed";
      act.exit_code = dynamic_cast<const InvalidInputError*>(&e) ? kInvalidInput : kIoError;
      act.error = e.what();
    }
    actors.push_back(act);
  }

  // Skip the unchanged, run the rest, at most `jobs` at a time.
  std::vector<size_t> todo;
  for (size_t i = 0; i < actors.size(); ++i) {
    Actor& act = actors[i];
    if (act.status == "failed") continue;
    const fs::path dir = root / act.name;
    if (!a.flag("force") && read_hash(dir) == act.hash && read_rig_summary(dir, act)) {
      act.status = "skipped";
      act.flags.push_back("unchanged since the last run");
      con.progress("[" + act.name + "] unchanged, skipped");
      continue;
    }
    std::string why = a.flag("force") ? "" : what_changed(dir, act.records);
    if (!a.flag("force") && why.empty() && read_hash(dir) == act.hash)
      why = "inputs unchanged, but " + dir.string() + " holds no complete rig";
    if (!why.empty()) {
      act.flags.push_back("refitted: " + why);
      con.progress("[" + act.name + "] " + why);
    }
    todo.push_back(i);
  }
  std::map<pid_t, std::pair<size_t, std::chrono::steady_clock::time_point>> running;
  size_t next = 0;
  bool interrupted = false;
  while (next < todo.size() || !running.empty()) {
    while (!interrupted && next < todo.size() && static_cast<int>(running.size()) < jobs) {
      Actor& act = actors[todo[next++]];
      const std::string log = (root / "logs" / (act.name + ".log")).string();
      std::vector<std::string> args = {"fit", act.session, "-o", (root / act.name).string(), "--threads", std::to_string(threads)};
      args.insert(args.end(), fit_options.begin(), fit_options.end());
      con.progress("[" + act.name + "] fitting " + act.session + " (log: " + log + ")");
      running[spawn(binary, args, log)] = {static_cast<size_t>(&act - actors.data()), std::chrono::steady_clock::now()};
    }
    int st = 0;
    const pid_t pid = waitpid(-1, &st, 0);
    if (pid < 0) {
      if (errno == EINTR) {
        if (interrupt_flag().load()) interrupted = true;
        continue;
      }
      break;
    }
    auto it = running.find(pid);
    if (it == running.end()) continue;
    Actor& act = actors[it->second.first];
    act.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - it->second.second).count();
    running.erase(it);
    const std::string log = io::read_file((root / "logs" / (act.name + ".log")).string());
    act.exit_code = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + (WIFSIGNALED(st) ? WTERMSIG(st) : 0);
    const fs::path dir = root / act.name;
    if (act.exit_code == 0 && read_rig_summary(dir, act)) {
      act.status = "ok";
      io::write_text_atomic((dir / kHashFile).string(), hash_file_text(act.hash, act.records));
    } else {
      act.status = "failed";
      act.error = error_from_log(log);
      if (act.exit_code == 0) act.error = "fit exited 0 but " + dir.string() + " holds no complete rig";
    }
    const int w = count_warnings(log);
    if (w) act.flags.push_back(std::to_string(w) + " warnings (see logs/" + act.name + ".log)");
    con.progress("[" + act.name + "] " + act.status + " in " + fmt("%.1f", act.seconds) + " s" +
                 (act.error.empty() ? "" : ": " + act.error));
    if (interrupt_flag().load()) interrupted = true;
  }
  for (auto& act : actors)
    if (act.status == "pending") {
      act.status = "failed";
      act.error = "not run: the batch was interrupted";
    }
  write_summaries(root, actors);
  int failed = 0;
  for (const auto& act : actors) failed += act.status == "failed" ? 1 : 0;
  std::cout << actors.size() - static_cast<size_t>(failed) << " of " << actors.size() << " actors fitted or unchanged; summary: "
            << (root / "summary.csv").string() << ", " << (root / "summary.html").string() << "\n";
  for (const auto& act : actors)
    if (act.status == "failed") std::cout << "  failed: " << act.name << " (" << act.input << "): " << act.error << "\n";
  if (interrupted) throw InterruptedError("batch interrupted");
  return failed ? kThreshold : kOk;
}

}  // namespace superpose::app
