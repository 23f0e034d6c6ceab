// Command-line parsing and the mapping of errors to exit codes.
#pragma once
#include <map>
#include <set>
#include <string>
#include <vector>

namespace superpose::app {

// Exit codes (documented in `superpose --help` and docs/cli.md).
enum ExitCode : int {
  kOk = 0,
  kFailure = 1,         // unexpected internal error
  kUsage = 2,           // bad command line
  kInvalidInput = 3,    // the session, a scan, markers or a rig is wrong
  kIoError = 4,         // a file could not be read or written
  kSolverError = 5,     // a stage could not produce a result
  kThreshold = 6,       // validation thresholds exceeded, or a batch had failures
  kInterrupted = 130,   // SIGINT / SIGTERM
};

struct Args {
  std::string command;
  std::vector<std::string> positional;
  std::map<std::string, std::string> options;  // --key value
  std::set<std::string> flags;                 // --flag

  bool flag(const std::string& f) const { return flags.count(f) > 0; }
  bool has(const std::string& o) const { return options.count(o) > 0; }
  std::string get(const std::string& o, const std::string& def = "") const;
  double get_double(const std::string& o, double def) const;  // UsageError on a bad number
  int get_int(const std::string& o, int def) const;
};

class UsageError : public std::exception {
 public:
  explicit UsageError(std::string m) : msg_(std::move(m)) {}
  const char* what() const noexcept override { return msg_.c_str(); }

 private:
  std::string msg_;
};

// Parses argv after the command. `value_options` take a value, `flag_options` do not; anything
// else starting with '-' is a UsageError. "-o" is accepted for "--out", "-j" for "--threads", "-q" for "--quiet".
Args parse_args(int argc, char** argv, const std::set<std::string>& value_options, const std::set<std::string>& flag_options);

}  // namespace superpose::app
