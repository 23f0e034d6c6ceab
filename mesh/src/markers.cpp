#include "superpose/mesh/markers.hpp"

#include <algorithm>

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

std::vector<std::string> rigid_marker_names(const MarkerSet& scan, const MarkerSet& neutral) {
  const std::vector<std::string> shared = shared_marker_names(scan, neutral);
  std::vector<std::string> physical;
  for (const auto& n : shared)
    if (is_physical_marker(n)) physical.push_back(n);
  return physical.size() >= 3 ? physical : shared;
}

double marker_scale_ratio(const MarkerSet& a, const MarkerSet& b) {
  const auto names = rigid_marker_names(a, b);  // an expression scan's landmarks move with the skin
  std::vector<double> ratios;
  for (size_t i = 0; i < names.size(); ++i)
    for (size_t j = i + 1; j < names.size(); ++j) {
      const double db = (b.at(names[i]) - b.at(names[j])).norm();
      const double da = (a.at(names[i]) - a.at(names[j])).norm();
      if (db > 1e-9) ratios.push_back(da / db);
    }
  if (ratios.empty()) return 1.0;
  std::nth_element(ratios.begin(), ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2), ratios.end());
  return ratios[ratios.size() / 2];
}

bool is_physical_marker(const std::string& name) { return name.rfind("mk_", 0) == 0; }

}  // namespace superpose
