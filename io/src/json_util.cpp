#include "superpose/io/json_util.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/mesh/errors.hpp"

#include <set>
#include <vector>

namespace superpose::io {

nlohmann::json parse_json(const std::string& text, const std::string& file) {
  // Track the keys of every open object to catch duplicates (nlohmann keeps the last one silently), and where
  // each container sits so that the message can say which object holds the duplicate.
  struct Frame {
    bool object = false;
    std::string path;      // "scans[3].activations"; "" at the top level
    std::set<std::string> keys;
    std::string last_key;  // objects: the member being parsed
    size_t index = 0;      // arrays: the element being parsed
  };
  std::vector<Frame> stack;
  std::string duplicate, duplicate_in;
  auto child_path = [&]() -> std::string {
    if (stack.empty()) return {};
    const Frame& f = stack.back();
    if (f.object) return f.path.empty() ? f.last_key : f.path + "." + f.last_key;
    return f.path + "[" + std::to_string(f.index) + "]";
  };
  auto element_done = [&]() {
    if (!stack.empty() && !stack.back().object) ++stack.back().index;
  };
  auto cb = [&](int /*depth*/, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
    using E = nlohmann::json::parse_event_t;
    switch (event) {
      case E::object_start:
      case E::array_start: {
        Frame f;
        f.object = event == E::object_start;
        f.path = child_path();
        stack.push_back(std::move(f));
        break;
      }
      case E::object_end:
      case E::array_end:
        if (!stack.empty()) stack.pop_back();
        element_done();
        break;
      case E::key:
        if (!stack.empty()) {
          Frame& f = stack.back();
          f.last_key = parsed.get<std::string>();
          if (!f.keys.insert(f.last_key).second && duplicate.empty()) {
            duplicate = f.last_key;
            duplicate_in = f.path;
          }
        }
        break;
      case E::value:
        element_done();
        break;
    }
    return true;
  };
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text, cb);
  } catch (const nlohmann::json::parse_error& e) {
    if (text.find_first_not_of(" \t\r\n") == std::string::npos)
      throw IoError(file + ": invalid JSON: the file is empty");
    throw IoError(file + ": invalid JSON at byte " + std::to_string(e.byte) + " (" + e.what() + ")");
  } catch (const nlohmann::json::exception& e) {
    throw IoError(file + ": invalid JSON (" + std::string(e.what()) + ")");
  }
  if (!duplicate.empty())
    throw IoError(file + ": duplicate key '" + duplicate + "' in " + (duplicate_in.empty() ? "the top-level object" : duplicate_in) +
                  " (JSON readers would keep only one of them)");
  return j;
}

nlohmann::json read_json(const std::string& path) { return parse_json(read_file(path), path); }

void write_json(const std::string& path, const nlohmann::json& j) { write_text_atomic(path, j.dump(1) + "\n"); }

}  // namespace superpose::io
