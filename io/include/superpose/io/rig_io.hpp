// The fitted rig on disk: neutral.obj, shapes/<AU>.obj, correctives/<A+B>.obj and rig.json
// (schema in docs/rig-json.md).
#pragma once
#include "superpose/mesh/rig.hpp"

#include <nlohmann/json.hpp>
#include <string>

namespace superpose::io {

inline constexpr const char* kRigSchema = "superpose.rig/1";

// The rig description: names, labels, regions, sides, members, rule, drivers, units, frame.
// `extra` is merged in at the top level (provenance, fit options, residual summary...).
nlohmann::json rig_to_json(const Rig& rig, const nlohmann::json& extra = nlohmann::json::object());

// Writes the rig files into `folder` (which must exist): every file atomically.
void write_rig_files(const std::string& folder, const Rig& rig, const nlohmann::json& extra = nlohmann::json::object());

// Reads a rig folder back. Throws IoError/InvalidInputError naming the file: missing files, a
// target whose vertex count or faces differ from the neutral's, an unknown member or rule.
// A folder without rig.json (shapes/ and correctives/ only, e.g. sculpted by hand) is read with
// the product rule and the names of its files.
Rig read_rig(const std::string& folder, nlohmann::json* rig_json = nullptr);

}  // namespace superpose::io
