// A scan's working resolution: scanners give anything from 30k to millions of vertices, and the
// fit needs the scan's surface at about the template's resolution, not its every sample.
#pragma once
#include "superpose/mesh/mesh.hpp"

namespace superpose {

struct DecimateReport {
  int vertices_before = 0, vertices_after = 0;
  int faces_before = 0, faces_after = 0;
  // Vertices on edges with more than two faces (where the scan is not a manifold): kept as they
  // are, with their faces. 0 for a manifold scan.
  int vertices_locked = 0;
  double median_edge_before = 0.0, median_edge_after = 0.0;
};

// Reduces a mesh to edges of about `spacing` by half-edge collapses, shortest edge first: an edge
// shorter than 4/5 of it is collapsed unless that makes an edge longer than 4/3 of it (the bounds
// of Botsch and Kobbelt's isotropic remeshing), so the result is even and its median edge near
// `spacing`. The vertices kept are the mesh's own, at their measured positions: the noise and the
// surface stay the scanner's. A collapse is refused when it would pinch the surface (the link
// condition), move a border vertex off its rim (holes and the trim keep their rims, along which
// they thin out), turn a face by more than 45 degrees, or touch an edge with more than two faces.
// Vertex normals given with the mesh stay with the vertices kept; UVs are dropped. spacing <= 0
// returns the mesh unchanged. Deterministic; linear in the mesh's size (a few hundred thousand
// collapses a second).
Mesh decimate_to_spacing(const Mesh& mesh, double spacing, DecimateReport* report = nullptr);

// The spacing scans are reduced to when they are much denser (io::LoadOptions::scan_spacing):
// half the template's median edge length, two scan samples per template edge. A scan is only
// reduced when its own median edge is below kDecimateBelow times that (it would lose at least
// half its vertices); the bundled datasets' scans are coarser than that and stay as they are.
double scan_working_spacing(const Mesh& template_mesh);
constexpr double kDecimateBelow = 0.7;
// A scan at the working spacing: decimate_to_spacing when its median edge is below kDecimateBelow
// times `spacing` (> 0), else the scan as it is; `report` says which (vertices_after ==
// vertices_before for a scan left as it was).
Mesh reduce_to_working_spacing(Mesh scan, double spacing, DecimateReport* report = nullptr);

}  // namespace superpose
