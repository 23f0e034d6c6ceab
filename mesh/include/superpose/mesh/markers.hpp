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
// The markers a rigid alignment of `scan` onto `neutral` may use: the names both carry, without
// the facial landmarks (any name but a physical marker's mk_*) when at least three physical ones
// are shared. An expression scan's landmarks (a mouth corner) move with the skin, and a robust
// fit cannot tell them from still markers once they are the majority.
std::vector<std::string> rigid_marker_names(const MarkerSet& scan, const MarkerSet& neutral);

// How much larger `a` is than `b`: the median, over the pairs of the markers a rigid alignment of
// `a` onto `b` uses (rigid_marker_names), of the ratio of their distances (about 1 when both are in
// the same units); 1 when they share fewer than two markers.
double marker_scale_ratio(const MarkerSet& a, const MarkerSet& b);

// Physical markers (rigidly attached to the head) are named with the "mk_" prefix in the session
// format; all other names are facial landmarks that only the neutral carries.
bool is_physical_marker(const std::string& name);

}  // namespace superpose
