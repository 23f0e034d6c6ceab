// Marker files: scan markers {"markers": {name: [x, y, z]}} and template markers {name: vertex_index}.
#pragma once
#include "superpose/mesh/markers.hpp"

#include <string>

namespace superpose::io {

// Throws IoError naming the file and the marker: not an object, a position that is not three
// finite numbers, a duplicated name.
MarkerSet read_markers(const std::string& path);
MarkerSet parse_markers(const std::string& text, const std::string& name);
void write_markers(const std::string& path, const MarkerSet& markers);

// Throws IoError for a value that is not a non-negative integer, or (when num_vertices >= 0) an
// index outside [0, num_vertices).
TemplateMarkers read_template_markers(const std::string& path, int num_vertices = -1);
TemplateMarkers parse_template_markers(const std::string& text, const std::string& name, int num_vertices = -1);

}  // namespace superpose::io
