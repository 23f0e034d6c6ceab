// Maya export: a Python script for maya.cmds that rebuilds the rig.
//
// The script carries the data (neutral relative to export_centre(), per-corner UVs, sparse
// deltas). Run in Maya (Script Editor, or `mayapy` after maya.standalone.initialize()) it sets the
// linear unit to the rig's, imports the neutral and every target through Maya's OBJ translator
// (written to a temporary folder), renames them to their Maya names, creates one blendShape node
// with every target (FACS-named weights), deletes the target meshes, and drives every corrective
// weight from the plan's inputs:
//   product rule  combinationShape, combinationMethod 0 (multiply), inputWeight[i] <- member weights
//   min rule      combinationShape, combinationMethod 1 (lowest weighting)
//   hierarchical  multiplyDivide (operation 1): input1X, input2X <- the two parts (a member weight or
//                 a smaller corrective's weight), outputX -> the corrective weight
// The centre goes on the mesh transform's translate. A "network" node
// "<mesh>_info" holds the description (JSON string attribute superposeRig: original names, Maya names, labels, drivers).
//
// Back from a sculpt: the script also defines write_rig_folder(folder, mesh=None) (run again in a
// scene that holds the rig it defines the function without building a second rig). It finds the
// rig through the network node, sets every muscle weight to 0 and then each to 1 in turn (checking
// that every driven corrective weight is 0 there), reads the deformed mesh's object-space points
// (xform), adds the centre back and writes FOLDER/neutral.obj and FOLDER/shapes/<AU>.obj (FACS
// names, the rig's units, the template's faces and UVs, each file renamed into place), then sets
// every weight back: a rig folder for `superpose fit --shapes-from FOLDER`.
#pragma once
#include "superpose/mesh/rig.hpp"

#include <string>
#include <vector>

namespace superpose::io {

struct MayaExportOptions {
  std::string mesh_name = "superpose_rig";
  std::string blendshape_name = "superpose_blendShape";
};

// A Maya-safe node/attribute name for a target: letters, digits and '_' only, not starting with a
// digit. '+' becomes "__", any other character c becomes "_xHH_" (its bytes in hex), a leading
// digit gets the prefix "n", and names of the blendShape node's own attributes (weight, envelope,
// ...) the prefix "t_". Deterministic; the original name is kept in the script's metadata.
std::string maya_name(const std::string& name);
// maya_name for all targets, made unique by appending "_2", "_3", ... in order.
std::vector<std::string> maya_names(const std::vector<std::string>& names);

std::string maya_script(const Rig& rig, const MayaExportOptions& options = {});
void write_maya_script(const std::string& path, const Rig& rig, const MayaExportOptions& options = {});

}  // namespace superpose::io
