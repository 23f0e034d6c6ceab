// Building a session from a folder of scans named by what they capture (`superpose init`).
//
// Every scan file (.ply, .obj, .off, .stl) in the folder is a capture named by its file: a FACS
// shape name ("AU12_L", any case: "au12_l") or a combination of them joined by '+' (spaces around
// '+' allowed: "AU01_L + AU01_R"), parsed into weight-1 activations with canonical names. The neutral
// is the scan named neutral, rest or default (any case). Other names ("smile.obj") cannot be given
// activations automatically: they are left out of the session and listed in the report with FACS
// names suggested. Markers are found beside each scan: <stem>.markers.json (the session format), a
// CSV or whitespace list "name x y z" (<stem>.markers.csv/.txt, <stem>.csv/.txt) or MeshLab's
// picked points (<stem>.pp, <stem>.markers.pp); markers not in JSON are converted to JSON files in
// InitOptions::converted_markers_folder so that the session stays in the documented format.
// Every combination capture proposes the corrective of its members (file-name order). Shapes are
// in FACS code order (then no side, left, right); scans are the single actions in shape order, then
// the combinations by number of members and file name. Units are guessed from the spread of the
// neutral's markers against a head's size. Every assumption made is written to the InitReport.
#pragma once
#include "superpose/mesh/markers.hpp"
#include "superpose/mesh/session.hpp"

#include <optional>
#include <string>
#include <vector>

namespace superpose::io {

struct InitOptions {
  std::string name;                      // session name; default: the scan folder's name (its parent's for "scans")
  std::string session_folder;            // folder the session's paths are relative to; default: the scan folder
  std::string converted_markers_folder;  // where non-JSON markers are converted; default: <session_folder>/markers
  Rule rule = Rule::product;             // activation rule written to the session
  std::optional<Units> units;            // forced units; default: guessed from the markers
  double head_size_mm = 180.0;           // typical spread of a head's markers, for the units guess
};

// A capture whose file name is not a FACS name or combination.
struct UnnamedCapture {
  std::string file;
  std::vector<std::string> suggestions;  // FACS shape names close to the file's name
};

struct InitReport {
  std::vector<std::string> assumptions;     // one line per assumption, in the order they were made
  std::vector<UnnamedCapture> needs_activations;
  std::vector<std::string> converted_markers;  // JSON files written from CSV / .pp markers
  Units units = Units::mm;
  bool units_guessed = false;
  double marker_spread = 0;                 // neutral's largest marker distance, in file units
};

// What a capture's file name says: canonical members in file-name order. Empty when any part of
// the name is not a FACS shape name or a member repeats.
std::vector<std::string> parse_capture_name(const std::string& stem);
bool is_neutral_name(const std::string& stem);

// Markers of any supported format, chosen by the file name (.json, .pp, else a point list).
// IoError naming the file and line: a malformed line, a number that is not finite, a repeated name.
MarkerSet read_marker_file(const std::string& path);
MarkerSet parse_point_list(const std::string& text, const std::string& name);    // CSV / whitespace
MarkerSet parse_picked_points(const std::string& text, const std::string& name); // MeshLab .pp

// The units whose scale brings the markers' largest pairwise distance closest to head_size_mm
// (compared on a log scale). `spread` receives that distance in file units. Fewer than two markers:
// mm and spread 0.
Units guess_units(const MarkerSet& markers, double head_size_mm = 180.0, double* spread = nullptr);

// Builds the session (nothing is fitted). Throws InvalidInputError listing every problem at once:
// no neutral or several, a capture without markers, two files naming the same capture, a scan
// folder that does not exist; IoError for unreadable marker files.
Session init_session(const std::string& scan_folder, const std::string& template_mesh,
                     const std::string& template_markers, const InitOptions& options = {},
                     InitReport* report = nullptr);

}  // namespace superpose::io
