// The FACS action-unit taxonomy: codes, muscle-action names, face regions, sidedness.
#pragma once
#include <optional>
#include <string>
#include <vector>

namespace superpose {

enum class FaceRegion { brows, eyes, nose, cheeks, mouth, chin };
std::string to_string(FaceRegion r);

struct ActionUnit {
  int code;              // 12 for AU12
  const char* name;      // "Lip Corner Puller", as in the FACS manual
  FaceRegion region;
  bool sided;            // commonly rigged as separate left and right actions
};

// The 44 main action units (AU01..AU46 without 3 and 40), in code order.
const std::vector<ActionUnit>& facs_table();
const ActionUnit* find_action_unit(int code);

enum class Side { none, left, right };

// A shape name split into its FACS parts: "AU12_L" -> {12, left}; "AU09" -> {9, none}.
struct ParsedShapeName {
  int code = 0;
  Side side = Side::none;
};
// Accepts AU<digits> with an optional _L / _R suffix (case-insensitive "au", "l", "r").
std::optional<ParsedShapeName> parse_shape_name(const std::string& name);
// Canonical spelling: AU + two digits + _L/_R ("au1_l" -> "AU01_L"); empty if not a FACS name.
std::string canonical_shape_name(const std::string& name);

// "Lip Corner Puller Left" for AU12_L; empty when the name is not in the table.
std::string facs_label(const std::string& name);
// The face region of a shape name, if it is a FACS name in the table.
std::optional<FaceRegion> facs_region(const std::string& name);

// A corrective's name: its members joined with '+' in the given (session) order.
std::string corrective_name(const std::vector<std::string>& members);
// Splits "A+B + C" into {"A","B","C"}, trimming spaces around each part.
std::vector<std::string> split_combination(const std::string& name);

// Table entries whose names are closest to `text` (for suggestions), best first.
std::vector<std::string> suggest_shape_names(const std::string& text, int max_results = 3);

}  // namespace superpose
