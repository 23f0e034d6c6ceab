// Per-face and per-vertex geometric quantities.
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <Eigen/Core>
#include <vector>

namespace superpose {

// #F by 3 unit face normals (zero for a degenerate face).
RowMatrix3d face_normals(const RowMatrix3d& V, const RowMatrix3i& F);

// #F triangle areas.
Eigen::VectorXd face_areas(const RowMatrix3d& V, const RowMatrix3i& F);

// #V by 3 area-weighted unit vertex normals (sum of unnormalised face normals of the incident
// faces); an isolated vertex gets a zero normal.
RowMatrix3d vertex_normals(const RowMatrix3d& V, const RowMatrix3i& F);

// Fills mesh.N with vertex_normals.
void compute_normals(Mesh& mesh);

BoundingBox bounding_box(const RowMatrix3d& V);

// Total surface area.
double surface_area(const RowMatrix3d& V, const RowMatrix3i& F);

// Median edge length (a robust spacing figure for thresholds).
double median_edge_length(const RowMatrix3d& V, const RowMatrix3i& F);
// Mean length over every face's three edges (interior edges count twice); 0 without faces.
double mean_edge_length(const RowMatrix3d& V, const RowMatrix3i& F);

// Per vertex: its distance from the least-squares plane through its edge neighbours (the vertex
// itself left out, so its own offset cannot tilt the plane); 0 with fewer than three neighbours.
// On a smooth surface it is the curvature's share (about edge^2 / 2 times the curvature), on a scan
// mostly its noise: a roughness measure that holds at a border too, where the neighbours lie on one
// side.
Eigen::VectorXd neighbour_plane_height(const RowMatrix3d& V, const RowMatrix3i& F);

// #V lumped vertex areas: a third of the area of each incident face.
Eigen::VectorXd vertex_areas(const RowMatrix3d& V, const RowMatrix3i& F);

// Vertex -> incident faces adjacency, CSR layout: faces of v are idx[off[v] .. off[v+1]).
struct VertexFaceAdjacency {
  std::vector<int> offsets;
  std::vector<int> faces;
};
VertexFaceAdjacency vertex_face_adjacency(int num_vertices, const RowMatrix3i& F);

// Vertex -> neighbouring vertices (1-ring), CSR layout, sorted, without the vertex itself.
struct VertexAdjacency {
  std::vector<int> offsets;
  std::vector<int> neighbours;
};
VertexAdjacency vertex_adjacency(int num_vertices, const RowMatrix3i& F);

}  // namespace superpose
