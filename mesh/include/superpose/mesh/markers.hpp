// Named 3D markers on a scan and named vertices on the template.
#pragma once
#include <Eigen/Core>
#include <map>
#include <string>
#include <vector>

namespace superpose {

// name -> position in the scan's own frame.
using MarkerSet = std::map<std::string, Eigen::Vector3d>;
// name -> template vertex index.
using TemplateMarkers = std::map<std::string, int>;

// Names present in both (sorted).
std::vector<std::string> shared_marker_names(const MarkerSet& a, const MarkerSet& b);
std::vector<std::string> shared_marker_names(const MarkerSet& a, const TemplateMarkers& b);

// Physical markers (rigidly attached to the head) are named with the "mk_" prefix in the session
// format; all other names are facial landmarks that only the neutral carries.
bool is_physical_marker(const std::string& name);

}  // namespace superpose
