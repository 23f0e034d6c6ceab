// A capture session: what io::read_session validates and every stage consumes.
#pragma once
#include "superpose/mesh/markers.hpp"
#include "superpose/mesh/mesh.hpp"
#include "superpose/mesh/rig.hpp"

#include <string>
#include <vector>

namespace superpose {

enum class Units { mm, cm, m };
std::string to_string(Units u);
// Millimetres per unit.
double millimetres_per_unit(Units u);

// A scan as named by the session (paths resolved against the session's folder).
struct ScanRef {
  std::string name;          // capture name, "AU01_L+AU01_R"
  std::string mesh_path;
  std::string markers_path;
  Activations activations;   // empty for the neutral
};

struct ShapeDecl {
  std::string name;
  std::string label;
};

struct Session {
  std::string file;          // the session.json it came from ("" when built in memory)
  std::string folder;        // paths are relative to this
  std::string name;
  Units units = Units::mm;
  Rule rule = Rule::product;
  std::string template_mesh_path;
  std::string template_markers_path;
  ScanRef neutral;
  std::vector<ShapeDecl> shapes;
  std::vector<std::vector<std::string>> correctives;  // members, session order
  std::vector<ScanRef> scans;

  int shape_index(const std::string& name) const;  // -1 if absent
};

// A scan in memory.
struct Scan {
  std::string name;
  Mesh mesh;
  MarkerSet markers;
  Activations activations;
};

}  // namespace superpose
