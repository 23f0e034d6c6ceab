// Blender export: a Python script for bpy that rebuilds the rig in the current scene.
//
// The script carries the data (neutral relative to export_centre(), per-corner UVs, sparse
// deltas) and, when run, sets the scene's units to the rig's, creates the mesh with the centre on
// the object's location, a shape key per muscle action (FACS name; label, region and side in the
// Key's custom property "superpose") and per corrective, and a driver on every corrective key
// computing the rig's rule from the plan's inputs: a SCRIPTED product "x0*x1*..." (a Blender
// "simple expression": no Python auto-run needed) or a MIN driver. Driven keys cannot be set by
// hand; they are also marked (custom property, lock_shape where the Blender version has it).
//
//   blender -b --python rig.py                      builds the rig in the default scene
//   blender -b --python rig.py -- --save rig.blend  builds it in an empty scene and saves
// Imported as a module (runpy / import) it defines build(name=None) -> the object.
#pragma once
#include "superpose/mesh/rig.hpp"

#include <string>

namespace superpose::io {

struct BlenderExportOptions {
  std::string object_name = "superpose_rig";
};

// The script text. Throws InvalidInputError (check_exportable) for a rig that cannot be exported.
std::string blender_script(const Rig& rig, const BlenderExportOptions& options = {});
void write_blender_script(const std::string& path, const Rig& rig, const BlenderExportOptions& options = {});

// Blender's shape-key name for a target: the name itself when it fits Blender's 63 bytes, else a
// deterministic shortening "<first 50 bytes>~<index>" (the full name stays in the metadata).
std::string blender_key_name(const std::string& name, int index);

struct BlendFileOptions {
  std::string blender = "blender";  // executable (looked up on PATH)
  std::string log;                  // if set, Blender's output is written here
};

// Runs Blender headless on the script to save a .blend at `blend_path` (atomically: saved under a
// temporary name, renamed into place). Throws IoError "blender was not found on PATH ..." when it
// is not installed, or naming Blender's failure.
void write_blend_file(const std::string& blend_path, const Rig& rig, const BlenderExportOptions& options = {},
                      const BlendFileOptions& run = {});

// True when `blender` (or the given executable) can be found on PATH.
bool blender_available(const std::string& blender = "blender");

}  // namespace superpose::io
