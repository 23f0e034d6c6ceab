// superpose: from a folder of face scans to a FACS blendshape rig with correctives.
#include "cli.hpp"
#include "commands.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/parallel.hpp"

#include <csignal>
#include <cstring>
#include <iostream>
#include <string>

#ifndef SUPERPOSE_VERSION
#define SUPERPOSE_VERSION "0.0.0"
#endif

namespace {

const char* kHelp = R"(superpose )" SUPERPOSE_VERSION R"( - fit a superposed FACS blendshape rig (muscle actions + correctives) to face scans

usage: superpose COMMAND [ARGS] [OPTIONS]

commands:
  info SESSION                 summarise a capture session: captures, markers, activations,
                               correctives, which muscle actions have a capture of their own
                               (--json: the same as one JSON object on stdout)
  align SESSION -o OUT         bring every scan into the neutral scan's frame:
                               OUT/aligned/<capture>.ply and OUT/alignment.json
  fit SESSION -o OUT           the whole fit: align, neutral, muscles, correctives, validation,
                               export (OUT/neutral.obj, shapes/, correctives/, rig.json, report);
                               --shapes-from RIG_DIR keeps that rig's neutral and muscle shapes
                               (fitted, or sculpted by hand) and fits only the correctives
  validate SESSION RIG_DIR     residuals of a rig against the captures: report.html/json/csv in
                               RIG_DIR/report or -o DIR; --max-rms MM, --max-p95 MM, --max-missed
                               PERCENT (of the scan farther than --miss-mm, 1 mm) exit 6 naming
                               the captures over them; --alignment FILE reuses an alignment.json
                               (default: RIG_DIR/alignment.json if present, --realign to redo it);
                               --holdout refits without each combination capture (leave-one-out)
  export RIG_DIR --format F -o FILE   a fitted rig for DCC tools: obj (folder), glb, maya (.py),
                               blender (.py), blend (runs Blender), json (rig.json alone)
  init SCAN_FOLDER --template T.obj --template-markers M.json [-o session.json]
                               a session from scans named by FACS shape (AU12_L.ply, AU01_L+AU01_R.ply,
                               neutral.ply) with markers beside them; prints what it assumed
  batch SESSIONS_OR_FOLDERS... -o OUT_ROOT [--jobs N]   fit each actor in its own process into
                               OUT_ROOT/<actor>, summary.csv/html; unchanged actors are skipped
  view RIG_DIR                 the rig in a browser: sliders, corrective meters, capture presets
                               (--session SESSION); serves 127.0.0.1:PORT (--port N, default 8173)
                               until Ctrl-C, or writes the page folder with --out DIR

common options:
  -o, --out PATH               output folder (written under a temporary name, swapped in at the end;
                               a failed run leaves an earlier result intact)
  -j, --threads N              worker threads (default: all cores, or SUPERPOSE_THREADS)
  -q, --quiet                  no progress lines on stderr
  --json-errors                print errors as one JSON object on stderr
  -h, --help                   this text;  --version  the version

exit codes:
  0   success
  1   unexpected internal error
  2   bad command line
  3   invalid input: the session, a scan, markers or a rig is wrong (the message names the file and field)
  4   a file could not be read or written (missing, unreadable, disk full, folder not writable)
  5   a solver stage could not produce a result
  6   validation thresholds exceeded, or some actors of a batch failed
  130 interrupted (Ctrl-C); nothing half-written is left in place

The session format, the outputs and the options of each stage are documented in docs/.
)";

void on_signal(int) { superpose::interrupt_flag().store(true); }

std::string json_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') { o += '\\'; o += c; }
    else if (c == '\n') o += "\\n";
    else if (static_cast<unsigned char>(c) < 0x20) o += ' ';
    else o += c;
  }
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace superpose::app;
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  bool json_errors = false;
  bool quiet = false;
  // Global flags may appear anywhere; strip them before the command parses its own.
  std::vector<char*> rest;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--json-errors") json_errors = true;
    else if (a == "--quiet" || a == "-q") quiet = true;
    else rest.push_back(argv[i]);
  }
  auto report = [&](int code, const char* kind, const std::string& msg) {
    if (json_errors)
      std::cerr << "{\"error\": {\"code\": " << code << ", \"kind\": \"" << kind << "\", \"message\": \"" << json_escape(msg)
                << "\"}}\n";
    else
      std::cerr << "superpose: error: " << msg << "\n";
    return code;
  };
  if (rest.empty()) {
    std::cerr << kHelp;
    return kUsage;
  }
  const std::string cmd = rest[0];
  if (cmd == "-h" || cmd == "--help" || cmd == "help") {
    std::cout << kHelp;
    return kOk;
  }
  if (cmd == "--version" || cmd == "version") {
    std::cout << "superpose " << SUPERPOSE_VERSION << "\n";
    return kOk;
  }
  Console con;
  con.quiet = quiet;
  const int n = static_cast<int>(rest.size()) - 1;
  char** sub = rest.data() + 1;
  try {
    if (cmd == "info") return cmd_info(n, sub, con);
    if (cmd == "align") return cmd_align(n, sub, con);
    if (cmd == "fit") return cmd_fit(n, sub, con);
    if (cmd == "validate") return cmd_validate(n, sub, con);
    if (cmd == "export") return cmd_export(n, sub, con);
    if (cmd == "init") return cmd_init(n, sub, con);
    if (cmd == "batch") return cmd_batch(n, sub, con);
    if (cmd == "view") return cmd_view(n, sub, con);
    return report(kUsage, "usage", "unknown command '" + cmd + "' (see superpose --help)");
  } catch (const UsageError& e) {
    return report(kUsage, "usage", std::string(e.what()) + " (see superpose --help)");
  } catch (const superpose::InterruptedError& e) {
    return report(kInterrupted, "interrupted", "interrupted; outputs of this run were not put in place");
  } catch (const superpose::InvalidInputError& e) {
    return report(kInvalidInput, "invalid_input", e.what());
  } catch (const superpose::IoError& e) {
    return report(kIoError, "io", e.what());
  } catch (const superpose::SolverError& e) {
    return report(kSolverError, "solver", e.what());
  } catch (const std::bad_alloc&) {
    return report(kFailure, "internal", "out of memory");
  } catch (const std::exception& e) {
    return report(kFailure, "internal", std::string("internal error: ") + e.what());
  }
}
