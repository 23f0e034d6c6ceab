// Building a session from a folder of scans for the commands: options from the command line,
// the report as lines, and `fit FOLDER` (session_from_folder_if_needed, declared in commands.hpp).
#pragma once
#include "cli.hpp"
#include "superpose/io/session_init.hpp"

#include <string>
#include <vector>

namespace superpose::app {

// --name, --units (mm, cm, m), --rule; paths of the session relative to session_folder.
io::InitOptions init_options(const Args& a, const std::string& session_folder);
// UsageError naming `what` unless --template and --template-markers are given.
void require_template(const Args& a, const std::string& what);
// The assumptions, then one line per capture needing activations (with FACS suggestions).
std::vector<std::string> init_report_lines(const io::InitReport& r);

}  // namespace superpose::app
