#include "superpose/mesh/decimate.hpp"

#include "superpose/mesh/geometry.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

namespace superpose {

namespace {

// Half-edge collapses on an indexed triangle set: faces die, surviving faces have a vertex
// replaced; positions never change (the vertices kept are the scan's own samples).
class Collapser {
 public:
  Collapser(const Mesh& mesh, double spacing)
      : V_(mesh.V), faces_(static_cast<size_t>(mesh.num_faces())), face_alive_(faces_.size(), 1),
        vertex_faces_(static_cast<size_t>(mesh.num_vertices())), border_(vertex_faces_.size(), 0), locked_(vertex_faces_.size(), 0),
        // Botsch and Kobbelt's remeshing bounds for a target edge L (here the spacing): collapse
        // what is shorter than 4/5 L unless that makes an edge longer than 4/3 L.
        short2_(square(0.8 * spacing)), long2_(square(4.0 / 3.0 * spacing)), min_cos_(std::cos(45.0 * M_PI / 180.0)) {
    for (int f = 0; f < mesh.num_faces(); ++f) {
      faces_[static_cast<size_t>(f)] = {mesh.F(f, 0), mesh.F(f, 1), mesh.F(f, 2)};
      for (int k = 0; k < 3; ++k) vertex_faces_[static_cast<size_t>(mesh.F(f, k))].push_back(f);
    }
    // Edges with one face are the border; with more than two, the surface is not a manifold there
    // and its vertices are left alone.
    std::vector<std::uint64_t> edges;
    edges.reserve(faces_.size() * 3);
    for (size_t f = 0; f < faces_.size(); ++f)
      for (int k = 0; k < 3; ++k) {
        const auto a = static_cast<std::uint32_t>(faces_[f][static_cast<size_t>(k)]);
        const auto b = static_cast<std::uint32_t>(faces_[f][static_cast<size_t>((k + 1) % 3)]);
        edges.push_back(static_cast<std::uint64_t>(std::min(a, b)) << 32 | std::max(a, b));
      }
    std::sort(edges.begin(), edges.end());
    for (size_t i = 0; i < edges.size();) {
      size_t j = i;
      while (j < edges.size() && edges[j] == edges[i]) ++j;
      const auto a = static_cast<size_t>(edges[i] >> 32), b = static_cast<size_t>(edges[i] & 0xffffffffu);
      if (j - i == 1) border_[a] = border_[b] = 1;
      if (j - i > 2) locked_[a] = locked_[b] = 1;
      i = j;
    }
  }

  // Sweeps with a bound that grows by a quarter each time up to the final one (then one more
  // sweep at it). Each sweep visits the vertices in the order of their shortest edge below the
  // bound and collapses it when legal: about the shortest-first order of a priority queue over
  // every edge, at a fraction of its cost (the queue spent most of its time in the heap on a
  // 500k-vertex scan, and visiting in index order instead left a scanline pattern).
  void run(double start_edge) {
    std::vector<double> bounds;
    for (double b = 1.25 * start_edge; b * b < short2_; b *= 1.25) bounds.push_back(b * b);
    bounds.insert(bounds.end(), 2, short2_);
    const int nv = static_cast<int>(vertex_faces_.size());
    std::vector<std::pair<double, int>> order;
    for (const double bound2 : bounds) {
      order.clear();
      for (int u = 0; u < nv; ++u)
        if (const double l2 = shortest_edge2(u, bound2).first; l2 < bound2) order.emplace_back(l2, u);
      std::sort(order.begin(), order.end());
      int collapsed = 0;
      for (const auto& entry : order) {
        const int u = entry.second, w = shortest_edge2(u, bound2).second;  // it may have changed since
        if (w >= 0 && collapse_edge(u, w)) ++collapsed;
      }
      if (collapsed == 0 && bound2 == short2_) break;
    }
  }

  int locked_vertices() const { return static_cast<int>(std::count(locked_.begin(), locked_.end(), 1)); }

  Mesh result(const Mesh& source) const {
    Mesh out;
    std::vector<int> index(vertex_faces_.size(), -1);
    int nv = 0, nf = 0;
    for (size_t f = 0; f < faces_.size(); ++f)
      if (face_alive_[f]) {
        ++nf;
        for (int v : faces_[f]) index[static_cast<size_t>(v)] = 0;  // used
      }
    // Kept vertices in their input order.
    for (size_t v = 0; v < index.size(); ++v)
      if (index[v] >= 0) index[v] = nv++;
    out.V.resize(nv, 3);
    const bool normals = source.has_normals();
    if (normals) out.N.resize(nv, 3);
    for (size_t v = 0; v < index.size(); ++v)
      if (index[v] >= 0) {
        out.V.row(index[v]) = V_.row(static_cast<Eigen::Index>(v));
        if (normals) out.N.row(index[v]) = source.N.row(static_cast<Eigen::Index>(v));
      }
    out.F.resize(nf, 3);
    nf = 0;
    for (size_t f = 0; f < faces_.size(); ++f)
      if (face_alive_[f]) {
        for (int k = 0; k < 3; ++k) out.F(nf, k) = index[static_cast<size_t>(faces_[f][static_cast<size_t>(k)])];
        ++nf;
      }
    return out;
  }

 private:
  static double square(double x) { return x * x; }
  double length2(int a, int b) const { return (V_.row(a) - V_.row(b)).squaredNorm(); }

  // The live faces of v (dead entries dropped as a side effect).
  std::vector<int>& faces_of(int v) {
    auto& list = vertex_faces_[static_cast<size_t>(v)];
    const auto dead = [&](int f) { return !face_alive_[static_cast<size_t>(f)]; };
    if (std::any_of(list.begin(), list.end(), dead)) list.erase(std::remove_if(list.begin(), list.end(), dead), list.end());
    return list;
  }
  // The shortest edge at u below bound2 (squared length, other end), or (bound2, -1).
  std::pair<double, int> shortest_edge2(int u, double bound2) {
    std::pair<double, int> best{bound2, -1};
    for (int f : faces_of(u))
      for (int w : faces_[static_cast<size_t>(f)])
        if (w != u && length2(u, w) < best.first) best = {length2(u, w), w};
    return best;
  }
  // The vertices sharing a face with v, sorted, into `out`.
  void neighbours(int v, std::vector<int>& out) const {
    out.clear();
    for (int f : vertex_faces_[static_cast<size_t>(v)])
      for (int w : faces_[static_cast<size_t>(f)])
        if (w != v) out.push_back(w);
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
  }
  static bool has(const std::array<int, 3>& f, int v) { return f[0] == v || f[1] == v || f[2] == v; }

  // Tries u -> v and v -> u, the legal one that makes the shorter longest edge.
  bool collapse_edge(int a, int b) {
    if (faces_of(a).empty() || faces_of(b).empty()) return false;
    int shared = 0;
    for (int f : vertex_faces_[static_cast<size_t>(a)]) shared += has(faces_[static_cast<size_t>(f)], b) ? 1 : 0;
    if (shared == 0 || shared > 2) return false;  // the edge is gone, or not a manifold's
    // Link condition: the vertices next to both must be exactly the far corners of the faces on
    // the edge, or the collapse pinches the surface (the same test both ways).
    neighbours(a, scratch_u_);
    neighbours(b, scratch_v_);
    int common = 0;
    for (size_t i = 0, j = 0; i < scratch_u_.size() && j < scratch_v_.size();) {
      if (scratch_u_[i] < scratch_v_[j]) ++i;
      else if (scratch_v_[j] < scratch_u_[i]) ++j;
      else {
        ++common;
        ++i;
        ++j;
      }
    }
    if (common != shared) return false;
    double ab = 0, ba = 0;
    const bool forward = legal(a, b, shared, scratch_u_, ab), backward = legal(b, a, shared, scratch_v_, ba);
    if (forward && (!backward || ab <= ba)) apply(a, b);
    else if (backward) apply(b, a);
    return forward || backward;
  }

  // May u be removed onto v (the link condition already holds)? `nu` holds u's neighbours;
  // `longest2` gets the longest new edge's squared length.
  bool legal(int u, int v, int shared, const std::vector<int>& nu, double& longest2) {
    if (locked_[static_cast<size_t>(u)]) return false;
    const bool border_edge = shared == 1;
    if (border_[static_cast<size_t>(u)] && (!border_[static_cast<size_t>(v)] || !border_edge)) return false;
    // An isolated triangle is not collapsed away (both ends of its border edge have it alone).
    if (border_edge && vertex_faces_[static_cast<size_t>(u)].size() == 1 && vertex_faces_[static_cast<size_t>(v)].size() == 1) return false;
    longest2 = 0;
    for (int w : nu)
      if (w != v) longest2 = std::max(longest2, length2(v, w));
    if (longest2 > long2_) return false;
    // No face turns by more than 45 degrees or degenerates.
    for (int f : vertex_faces_[static_cast<size_t>(u)]) {
      const auto& t = faces_[static_cast<size_t>(f)];
      if (has(t, v)) continue;
      const Eigen::Vector3d n0 = normal(t, -1, -1);
      const Eigen::Vector3d n1 = normal(t, u, v);
      const double a0 = n0.norm(), a1 = n1.norm();
      if (!(a1 > 1e-12 * std::max(a0, 1e-300))) return false;
      if (a0 > 0 && n0.dot(n1) < min_cos_ * a0 * a1) return false;
    }
    return true;
  }

  // The (unnormalised) normal of face t with vertex `from` replaced by `to` (from < 0: as it is).
  Eigen::Vector3d normal(const std::array<int, 3>& t, int from, int to) const {
    Eigen::Vector3d p[3];
    for (int k = 0; k < 3; ++k) p[k] = V_.row(t[static_cast<size_t>(k)] == from ? to : t[static_cast<size_t>(k)]).transpose();
    return (p[1] - p[0]).cross(p[2] - p[0]);
  }

  void apply(int u, int v) {
    auto& fv = vertex_faces_[static_cast<size_t>(v)];
    for (int f : vertex_faces_[static_cast<size_t>(u)]) {
      auto& t = faces_[static_cast<size_t>(f)];
      if (has(t, v)) {
        face_alive_[static_cast<size_t>(f)] = 0;
        continue;
      }
      for (int& w : t)
        if (w == u) w = v;
      fv.push_back(f);
    }
    vertex_faces_[static_cast<size_t>(u)].clear();
  }

  RowMatrix3d V_;
  std::vector<std::array<int, 3>> faces_;
  std::vector<char> face_alive_;
  std::vector<std::vector<int>> vertex_faces_;
  std::vector<char> border_, locked_;
  std::vector<int> scratch_u_, scratch_v_;  // collapse_edge()'s neighbour lists, kept to save allocations
  double short2_, long2_, min_cos_;
};

}  // namespace

Mesh decimate_to_spacing(const Mesh& mesh, double spacing, DecimateReport* report) {
  DecimateReport r;
  r.vertices_before = mesh.num_vertices();
  r.faces_before = mesh.num_faces();
  r.median_edge_before = median_edge_length(mesh.V, mesh.F);
  Mesh out;
  if (!(spacing > 0) || mesh.num_faces() == 0) {
    out = mesh;
  } else {
    Collapser c(mesh, spacing);
    c.run(r.median_edge_before);
    r.vertices_locked = c.locked_vertices();
    out = c.result(mesh);
  }
  r.vertices_after = out.num_vertices();
  r.faces_after = out.num_faces();
  r.median_edge_after = median_edge_length(out.V, out.F);
  if (report) *report = r;
  return out;
}

double spacing_for_vertices(const Mesh& scan, double max_vertices) {
  const double n = scan.num_vertices();
  if (!(max_vertices > 0) || n <= max_vertices || scan.num_faces() == 0) return 0.0;
  const double even = std::sqrt(2.0 / std::sqrt(3.0) * surface_area(scan.V, scan.F) / max_vertices);
  const double thinned = median_edge_length(scan.V, scan.F) * std::sqrt(n / max_vertices);
  return std::max(even, thinned);
}

Mesh reduce_to_spacing(Mesh scan, double spacing, DecimateReport* report) {
  const double edge = median_edge_length(scan.V, scan.F);
  if (spacing > 0 && edge < spacing) {
    Mesh out = decimate_to_spacing(scan, spacing, report);
    if (report) report->spacing = spacing;
    return out;
  }
  if (report) {
    *report = DecimateReport();
    report->vertices_before = report->vertices_after = scan.num_vertices();
    report->faces_before = report->faces_after = scan.num_faces();
    report->median_edge_before = report->median_edge_after = edge;
  }
  return scan;
}

Mesh reduce_scan(Mesh scan, double spacing, double max_vertices, DecimateReport* report) {
  const bool past_share = scan.num_vertices() > kShareSlack * max_vertices;
  const double s = spacing > 0 ? spacing : spacing == 0 && past_share ? spacing_for_vertices(scan, max_vertices) : 0.0;
  return reduce_to_spacing(std::move(scan), s, report);
}

}  // namespace superpose
