#include "cli.hpp"

#include <cstdlib>

namespace superpose::app {

std::string Args::get(const std::string& o, const std::string& def) const {
  const auto it = options.find(o);
  return it == options.end() ? def : it->second;
}

double Args::get_double(const std::string& o, double def) const {
  if (!has(o)) return def;
  const std::string v = get(o);
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || end != v.c_str() + v.size()) throw UsageError("--" + o + ": expected a number, got '" + v + "'");
  return x;
}

int Args::get_int(const std::string& o, int def) const {
  if (!has(o)) return def;
  const std::string v = get(o);
  char* end = nullptr;
  const long x = std::strtol(v.c_str(), &end, 10);
  if (v.empty() || end != v.c_str() + v.size()) throw UsageError("--" + o + ": expected a whole number, got '" + v + "'");
  return static_cast<int>(x);
}

Args parse_args(int argc, char** argv, const std::set<std::string>& value_options, const std::set<std::string>& flag_options) {
  Args a;
  for (int i = 0; i < argc; ++i) {
    std::string s = argv[i];
    if (s == "-o") s = "--out";
    if (s == "-j") s = "--threads";  // as documented in --help (validate also takes --jobs)
    if (s == "-q") s = "--quiet";
    if (s.size() > 2 && s.rfind("--", 0) == 0) {
      std::string key = s.substr(2), value;
      const auto eq = key.find('=');
      const bool has_eq = eq != std::string::npos;
      if (has_eq) {
        value = key.substr(eq + 1);
        key = key.substr(0, eq);
      }
      if (value_options.count(key)) {
        if (!has_eq) {
          if (i + 1 >= argc) throw UsageError("--" + key + " needs a value");
          value = argv[++i];
        }
        a.options[key] = value;
      } else if (flag_options.count(key)) {
        if (has_eq) throw UsageError("--" + key + " takes no value");
        a.flags.insert(key);
      } else {
        throw UsageError("unknown option --" + key);
      }
    } else if (s.size() > 1 && s[0] == '-' && s != "-") {
      throw UsageError("unknown option " + s);
    } else {
      a.positional.push_back(s);
    }
  }
  return a;
}

}  // namespace superpose::app
