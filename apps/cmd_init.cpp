// superpose init: a session.json from a folder of scans named by what they capture.
#include "commands.hpp"
#include "init_folder.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/session_init.hpp"
#include "superpose/io/session_io.hpp"

#include <filesystem>
#include <iostream>

namespace fs = std::filesystem;

namespace superpose::app {

int cmd_init(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv, {"out", "template", "template-markers", "name", "units", "rule"}, {"force"});
  if (a.positional.size() != 1) throw UsageError("init takes one SCAN_FOLDER");
  require_template(a, "init");
  const std::string folder = a.positional[0];
  const std::string out = a.has("out") ? a.get("out") : (fs::path(folder) / "session.json").string();
  std::error_code ec;
  if (fs::exists(out, ec) && !a.flag("force"))
    throw UsageError(out + " exists (it may hold your edits); pass --force to replace it");
  const fs::path out_abs = fs::absolute(out).lexically_normal();
  io::InitReport rep;
  const Session s =
      io::init_session(folder, a.get("template"), a.get("template-markers"), init_options(a, out_abs.parent_path().string()), &rep);
  io::write_session(out_abs.string(), s);
  std::cout << "assumed:\n";
  for (const auto& l : init_report_lines(rep)) std::cout << "  " << l << "\n";
  std::cout << "wrote " << out_abs.string() << ": " << s.scans.size() << " captures, " << s.shapes.size() << " shapes, "
            << s.correctives.size() << " correctives, units " << to_string(s.units) << "\n";
  if (!rep.needs_activations.empty())
    con.warn(std::to_string(rep.needs_activations.size()) + " scan(s) need activations before they can be fitted (listed above)");
  return kOk;
}

}  // namespace superpose::app
