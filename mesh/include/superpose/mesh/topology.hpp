// Combinatorial checks: borders and holes, manifoldness, degenerate and duplicate faces.
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <string>
#include <vector>

namespace superpose {

// #V flags: true for a vertex on a border edge (an edge used by exactly one face). Scans have
// trimmed borders and holes; correspondences that land there are unreliable.
std::vector<bool> boundary_vertices(int num_vertices, const RowMatrix3i& F);

// Per face: bit k set when its edge (k, k+1) is a border edge (used by this face only).
std::vector<unsigned char> border_edge_bits(const RowMatrix3i& F);
// boundary_vertices from those bits.
std::vector<bool> boundary_vertices(int num_vertices, const RowMatrix3i& F, const std::vector<unsigned char>& border_bits);

// Grows a vertex mask by `rings` 1-rings.
std::vector<bool> dilate(const std::vector<bool>& mask, const RowMatrix3i& F, int rings);

// Per vertex: how many 1-rings it lies from the border (0 on a border edge, 1 in the next ring,
// ...), capped at `cap` (every vertex farther away, and every vertex of a mesh without a border,
// gets `cap`).
std::vector<int> rings_from_border(int num_vertices, const RowMatrix3i& F, int cap);

// #V flags: the vertices of the longest border loop (most border edges), found by following
// border edges; for a face or head mesh its outer border, the other loops being its openings and
// holes. All false when the mesh has no border.
std::vector<bool> longest_border_loop(int num_vertices, const RowMatrix3i& F);

// The vertices reachable from `seeds` through edges between vertices of `allowed` (a seed outside
// `allowed` does not count).
std::vector<bool> flood_fill(const std::vector<bool>& seeds, const std::vector<bool>& allowed, const RowMatrix3i& F);

// What a topology check found. The template must be clean; scans may have some of it.
struct TopologyReport {
  int num_boundary_loops = 0;           // closed border loops (outer border plus holes)
  int num_boundary_edges = 0;
  int num_non_manifold_edges = 0;       // edges with more than two faces
  int num_non_manifold_vertices = 0;    // vertices whose faces do not form one fan
  int num_degenerate_faces = 0;         // zero area or repeated index
  int num_duplicate_faces = 0;          // the same three vertices as an earlier face
  int num_isolated_vertices = 0;        // used by no face
  bool manifold() const { return num_non_manifold_edges == 0 && num_non_manifold_vertices == 0; }
  std::string summary() const;
};

// Builds the half-edge structure (OpenMesh) and counts what is wrong.
TopologyReport check_topology(const Mesh& mesh, double min_area = 1e-12);

}  // namespace superpose
