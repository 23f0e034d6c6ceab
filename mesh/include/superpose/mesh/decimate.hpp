// A scan's reading resolution: scanners give anything from 30k to millions of vertices a scan. The
// fit uses every sample it is given (denser scans make better rigs, docs/benchmarks.md "Scan
// density"), so scans are reduced only where memory demands it.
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
  double spacing = 0.0;  // the spacing it was reduced to (0: left as it was)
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

// How many scan vertices a session is read with by default (io::LoadOptions::scan_vertex_budget),
// all scans together: dense scans carry information the fit uses, so a session keeps every sample
// up to this, and only a scan past kShareSlack times its share (budget / scans) is reduced, to
// its share. Past its share only: the collapses cannot take off a few per cent (a scan 0.1 % over
// its share lost a quarter of its vertices), so the budget leaves room for the slack. From the
// memory target of 1.5 GB: `superpose fit` with ict-dev's 8k-vertex template peaks at about
// 0.14 GB plus 0.36 GB per million scan vertices, so 1.2 x 3M vertices come to 1.44 GB
// (docs/benchmarks.md, "Scan density").
constexpr double kScanVertexBudget = 3.0e6;
constexpr double kShareSlack = 1.2;
// The spacing at which `scan`, reduced by decimate_to_spacing, holds at most about `max_vertices`
// vertices; 0 when it already does. The larger of two estimates: an even mesh over the scan's area
// (2 / (sqrt(3) s^2) vertices per unit area) and the scan's own count thinned by the square of
// its median edge over the spacing. Uneven scans reduce further than either says.
double spacing_for_vertices(const Mesh& scan, double max_vertices);
// A scan at `spacing` (> 0): decimate_to_spacing when its median edge is below the spacing, else
// the scan as it is. `report` says which (vertices_after == vertices_before and spacing 0 for a
// scan left as it was).
Mesh reduce_to_spacing(Mesh scan, double spacing, DecimateReport* report = nullptr);
// A session's scan at its reading resolution (io::LoadOptions::scan_spacing): spacing > 0 that
// spacing (reduce_to_spacing); 0 (auto) every sample unless the scan has more than kShareSlack
// times `max_vertices` (its share), then reduced to spacing_for_vertices(max_vertices); < 0 every
// sample.
Mesh reduce_scan(Mesh scan, double spacing, double max_vertices, DecimateReport* report = nullptr);

}  // namespace superpose
