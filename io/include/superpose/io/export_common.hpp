// What every DCC exporter needs before it writes: a rig checked for one shared topology, a
// float32-friendly centre, the per-corner UV split, and the plan's drivers in a neutral form.
#pragma once
#include "superpose/mesh/rig.hpp"

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace superpose::io {

// Throws InvalidInputError naming the target when a shape's or corrective's delta does not have
// the neutral's vertex count (targets must share the template's topology), when a face index is
// out of range, or when a coordinate is not finite.
void check_exportable(const Rig& rig);

// The point the exported mesh is stored relative to (the rest goes on the node/object/transform):
// the centre of the neutral's bounding box rounded to whole units, so that it is exact in float32
// and the stored coordinates stay small (a rig ~1.5 m from the scanner origin keeps ~1e-5 mm).
Eigen::Vector3d export_centre(const Rig& rig);

// Vertices split where one vertex carries several UVs (template UVs are per corner).
//   vertex_map[o] = original vertex of output vertex o; uv[o] its UV; F the re-indexed faces.
// Without UVs the map is the identity and F the rig's faces.
struct SplitVertices {
  std::vector<int> vertex_map;
  RowMatrix2d uv;  // #out by 2, empty without UVs
  RowMatrix3i F;
  bool identity() const;
};
SplitVertices split_uv_seams(const Mesh& mesh);

// The plan's driver of corrective c as JSON: {"kind": "product"|"min", "inputs": [{"shape": n} |
// {"corrective": n}]} (the form rig.json uses).
nlohmann::json driver_json(const Rig& rig, const ActivationPlan& plan, int c);

// The unit's length in metres ("mm" -> 0.001, "cm" -> 0.01, "m" -> 1); InvalidInputError otherwise.
double metres_per_unit(const std::string& units);

}  // namespace superpose::io
