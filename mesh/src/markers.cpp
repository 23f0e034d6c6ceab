#include "superpose/mesh/markers.hpp"

namespace superpose {

std::vector<std::string> shared_marker_names(const MarkerSet& a, const MarkerSet& b) {
  std::vector<std::string> out;
  for (const auto& [name, p] : a)
    if (b.count(name)) out.push_back(name);
  return out;
}

std::vector<std::string> shared_marker_names(const MarkerSet& a, const TemplateMarkers& b) {
  std::vector<std::string> out;
  for (const auto& [name, p] : a)
    if (b.count(name)) out.push_back(name);
  return out;
}

bool is_physical_marker(const std::string& name) { return name.rfind("mk_", 0) == 0; }

}  // namespace superpose
