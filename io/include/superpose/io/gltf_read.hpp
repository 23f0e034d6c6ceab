// A reader for the .glb files superpose writes (and other single-mesh glTF 2.0 binaries): the
// first mesh primitive's positions, normals, UVs, morph targets (dense or sparse accessors), the
// target names and the superpose extras, and an evaluation that applies the carried drivers.
// Used for round trips: it relies on the file alone, never on the Rig that was exported.
#pragma once
#include "superpose/mesh/rig.hpp"

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace superpose::io {

struct GltfMesh {
  RowMatrix3d V;                         // world positions of the node (translation applied), in metres
  RowMatrix3d N;                         // normals, or empty
  RowMatrix2d UV;                        // TEXCOORD_0, or empty
  RowMatrix3i F;
  std::vector<std::string> target_names;  // mesh.extras.targetNames
  std::vector<RowMatrix3d> position_deltas;  // per target, metres
  std::vector<RowMatrix3d> normal_deltas;    // per target (empty matrices when absent)
  nlohmann::json extras;                 // mesh.extras
  nlohmann::json document;               // the whole JSON chunk
};

// Parses .glb bytes; `name` is used in messages. Throws IoError naming the file and the field:
// bad magic/version/length, a chunk that runs past the end, an accessor or bufferView out of
// range, an unsupported component type, a mesh without POSITION.
GltfMesh parse_glb(const std::string& bytes, const std::string& name);
GltfMesh read_glb(const std::string& path);

// The rig's positions (rig units, rig frame, original vertex order via extras.superpose.vertex_map)
// for muscle weights by name: neutral + sum w_k target_k + sum_c a_c target_c, with a_c computed
// from the drivers in extras.superpose (product/min of shapes and earlier correctives). With
// correctives = false the pure sum of the muscle targets. InvalidInputError when the extras are
// missing or name an unknown target.
RowMatrix3d evaluate_glb(const GltfMesh& g, const Activations& weights, bool correctives = true);

}  // namespace superpose::io
