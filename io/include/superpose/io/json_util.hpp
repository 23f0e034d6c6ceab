// JSON parsing that names the file and rejects what nlohmann accepts silently (duplicate keys).
#pragma once
#include <nlohmann/json.hpp>
#include <string>

namespace superpose::io {

// Parses `text`; IoError "<file>: invalid JSON at byte N: ..." or "<file>: duplicate key 'k' in <path>".
nlohmann::json parse_json(const std::string& text, const std::string& file);
// Reads and parses a file.
nlohmann::json read_json(const std::string& path);
// Writes pretty JSON atomically.
void write_json(const std::string& path, const nlohmann::json& j);

}  // namespace superpose::io
