#include "superpose/io/json_util.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/mesh/errors.hpp"

#include <set>
#include <vector>

namespace superpose::io {

nlohmann::json parse_json(const std::string& text, const std::string& file) {
  // Track the keys of every open object to catch duplicates (nlohmann keeps the last one silently). Each open
  // container remembers only where its current child sits, so that the path of a duplicate can be spelled out
  // when one is found; nesting deeper than kMaxDepth is refused (nobody writes that, and it would only cost memory).
  constexpr int kMaxDepth = 512;
  struct Frame {
    bool object = false;
    std::set<std::string> keys;
    std::string last_key;  // objects: the member being parsed
    size_t index = 0;      // arrays: the element being parsed
  };
  std::vector<Frame> stack;
  std::string duplicate, duplicate_in;
  auto path_of_top = [&]() {
    std::string p;
    for (size_t i = 0; i + 1 < stack.size(); ++i) {
      const Frame& f = stack[i];
      if (f.object) p += (p.empty() ? "" : ".") + f.last_key;
      else p += "[" + std::to_string(f.index) + "]";
    }
    return p;
  };
  auto element_done = [&]() {
    if (!stack.empty() && !stack.back().object) ++stack.back().index;
  };
  auto cb = [&](int depth, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
    using E = nlohmann::json::parse_event_t;
    switch (event) {
      case E::object_start:
      case E::array_start: {
        if (depth >= kMaxDepth) throw IoError(file + ": JSON nested deeper than " + std::to_string(kMaxDepth) + " levels");
        Frame f;
        f.object = event == E::object_start;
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
            duplicate_in = path_of_top();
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
