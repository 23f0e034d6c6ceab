// Mesh readers (OBJ, PLY ascii/binary, OFF, STL) and writers (OBJ, binary PLY).
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <string>
#include <vector>

namespace superpose::io {

struct ReadMeshOptions {
  bool allow_empty = false;        // a mesh with no faces is an error unless allowed
  bool compute_normals = true;     // fill Mesh::N with area-weighted vertex normals
  // Drop triangles with a repeated vertex index and repeats of an earlier triangle (the same three vertices in
  // any order): they have no surface of their own and would read as borders or double the sampling there.
  bool drop_degenerate_faces = true;
  std::vector<std::string>* warnings = nullptr;  // when set, gets a line naming the file and what was dropped
};

// Reads by extension (.obj .ply .off .stl, case-insensitive). Polygons are fanned into triangles; degenerate and
// repeated triangles are dropped (ReadMeshOptions::drop_degenerate_faces).
// Throws IoError naming the file and what was wrong: missing or unreadable file, unknown format,
// truncated data, a header whose counts the data does not hold, a NaN/Inf coordinate, a face
// index out of range, no faces.
Mesh read_mesh(const std::string& path, const ReadMeshOptions& options = {});
Mesh read_obj(const std::string& path, const ReadMeshOptions& options = {});
Mesh read_ply(const std::string& path, const ReadMeshOptions& options = {});
Mesh read_off(const std::string& path, const ReadMeshOptions& options = {});
Mesh read_stl(const std::string& path, const ReadMeshOptions& options = {});

// Parse from memory; `name` is used in messages.
Mesh parse_obj(const std::string& data, const std::string& name, const ReadMeshOptions& options = {});
Mesh parse_ply(const std::string& data, const std::string& name, const ReadMeshOptions& options = {});
Mesh parse_off(const std::string& data, const std::string& name, const ReadMeshOptions& options = {});
Mesh parse_stl(const std::string& data, const std::string& name, const ReadMeshOptions& options = {});

struct WriteMeshOptions {
  bool normals = true;   // write vertex normals when the mesh has them
  bool uvs = true;       // write texture coordinates when the mesh has them
  std::string comment;   // a header comment line
};

// Writes atomically (temporary name, then rename). Coordinates are written with the shortest
// representation that reads back bit-exact.
void write_obj(const std::string& path, const Mesh& mesh, const WriteMeshOptions& options = {});
void write_ply(const std::string& path, const Mesh& mesh, const WriteMeshOptions& options = {});
// By extension (.obj or .ply).
void write_mesh(const std::string& path, const Mesh& mesh, const WriteMeshOptions& options = {});

// Formats a double with the shortest round-trip representation.
std::string format_double(double x);

}  // namespace superpose::io
