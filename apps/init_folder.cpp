// Helpers shared by `init`, `fit FOLDER` and `batch` (apps/init_folder.hpp).
#include "init_folder.hpp"

#include "commands.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/session_io.hpp"

#include <filesystem>

namespace fs = std::filesystem;

namespace superpose::app {

io::InitOptions init_options(const Args& a, const std::string& session_folder) {
  io::InitOptions o;
  o.session_folder = session_folder;
  o.name = a.get("name");
  if (a.has("units")) {
    const std::string u = a.get("units");
    if (u == "mm") o.units = Units::mm;
    else if (u == "cm") o.units = Units::cm;
    else if (u == "m") o.units = Units::m;
    else throw UsageError("--units must be mm, cm or m, not '" + u + "'");
  }
  if (a.has("rule")) o.rule = parse_rule(a.get("rule"));
  return o;
}

void require_template(const Args& a, const std::string& what) {
  if (!a.has("template") || !a.has("template-markers"))
    throw UsageError(what + " needs --template TEMPLATE.obj and --template-markers MARKERS.json");
}

std::vector<std::string> init_report_lines(const io::InitReport& r) {
  std::vector<std::string> lines = r.assumptions;
  for (const auto& u : r.needs_activations) {
    std::string s = "needs activations: " + u.file;
    if (!u.suggestions.empty()) {
      s += " (FACS names close to it:";
      for (const auto& x : u.suggestions) s += " " + x;
      s += ")";
    }
    lines.push_back(s);
  }
  return lines;
}

std::string session_from_folder_if_needed(const std::string& arg, const Args& a, std::vector<std::string>& notes) {
  std::error_code ec;
  if (!fs::is_directory(arg, ec)) return arg;
  const fs::path inside = fs::path(arg) / "session.json";
  if (fs::is_regular_file(inside, ec)) {
    notes.push_back(arg + ": using its session.json");
    return inside.string();
  }
  require_template(a, "a folder of scans");
  // Kept beside the output folder (not inside it: the output is swapped in whole at the end).
  fs::path out = fs::absolute(a.has("out") ? a.get("out") : arg).lexically_normal();
  if (out.filename().empty()) out = out.parent_path();
  const fs::path work = out.parent_path() / ("." + out.filename().string() + ".init");
  io::make_directories(work.string());
  io::InitReport rep;
  const Session s = io::init_session(arg, a.get("template"), a.get("template-markers"), init_options(a, work.string()), &rep);
  const std::string path = (work / "session.json").string();
  io::write_session(path, s);
  notes.push_back(arg + ": no session.json; built one from the file names (" + path + "):");
  for (const auto& l : init_report_lines(rep)) notes.push_back("  " + l);
  return path;
}

}  // namespace superpose::app
