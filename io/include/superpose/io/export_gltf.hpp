// glTF 2.0 binary (.glb) export of a rig: the neutral with normals (and UVs, vertices split at
// UV seams), one morph target per muscle action and per corrective (POSITION and NORMAL deltas,
// sparse accessors when a target moves few vertices), mesh.extras.targetNames, and the rule,
// members and driver of every corrective in mesh.extras.superpose (schema in docs/rig-json.md).
//
// glTF is in metres with +Y up; the rig keeps its own frame (the neutral scan's) and is scaled to
// metres. Positions are stored relative to export_centre() with the centre on the node's
// translation, so float32 keeps ~1e-5 mm.
#pragma once
#include "superpose/mesh/rig.hpp"

#include <string>
#include <utility>
#include <vector>

namespace superpose::io {

// One keyframe of the optional weight animation: a capture's name and its muscle activations.
using GltfKeyframe = std::pair<std::string, Activations>;

struct GltfExportOptions {
  bool normals = true;         // NORMAL on the neutral and NORMAL deltas on every target
  bool target_normals = true;  // with normals: also the targets' NORMAL deltas (false: the neutral's
                               // NORMAL only, for a client that computes the normals of the evaluated
                               // mesh itself, as the rig viewer does: about half the file)
  bool uvs = true;             // TEXCOORD_0 when the neutral has UVs
  double sparse_ratio = 0.5;   // a target is stored sparse when it touches at most this fraction of vertices
  std::string generator = "superpose";
  // Optional: an animation "captures" stepping through these activations, one per second
  // (STEP interpolation); every morph weight is keyed, the correctives by the plan's drivers, so a
  // player without the superpose extras shows the full rig. Names go to animation.extras.
  std::vector<GltfKeyframe> animation;
};

// The .glb bytes. Throws InvalidInputError (check_exportable) for a rig that cannot be exported.
std::string gltf_bytes(const Rig& rig, const GltfExportOptions& options = {});

// Writes the .glb atomically.
void write_gltf(const std::string& path, const Rig& rig, const GltfExportOptions& options = {});

}  // namespace superpose::io
