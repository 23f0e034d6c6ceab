#include "superpose/io/json_util.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/mesh/errors.hpp"

#include <set>
#include <vector>

namespace superpose::io {

nlohmann::json parse_json(const std::string& text, const std::string& file) {
  // Track the keys of every open object to catch duplicates (the last one would win silently).
  std::vector<std::set<std::string>> keys;
  std::string duplicate;
  auto cb = [&](int /*depth*/, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
    using E = nlohmann::json::parse_event_t;
    if (event == E::object_start) keys.emplace_back();
    else if (event == E::object_end) { if (!keys.empty()) keys.pop_back(); }
    else if (event == E::key && !keys.empty() && duplicate.empty()) {
      const std::string k = parsed.get<std::string>();
      if (!keys.back().insert(k).second) duplicate = k;
    }
    return true;
  };
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text, cb);
  } catch (const nlohmann::json::parse_error& e) {
    throw IoError(file + ": invalid JSON at byte " + std::to_string(e.byte) + " (" + e.what() + ")");
  }
  if (!duplicate.empty()) throw IoError(file + ": duplicate key '" + duplicate + "'");
  return j;
}

nlohmann::json read_json(const std::string& path) { return parse_json(read_file(path), path); }

void write_json(const std::string& path, const nlohmann::json& j) { write_text_atomic(path, j.dump(1) + "\n"); }

}  // namespace superpose::io
