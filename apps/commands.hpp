// The subcommands of the superpose executable.
#pragma once
#include "cli.hpp"

#include <string>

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

}  // namespace superpose::app
