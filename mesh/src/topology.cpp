#include "superpose/mesh/topology.hpp"

#include "superpose/mesh/geometry.hpp"

#include <OpenMesh/Core/Mesh/PolyMesh_ArrayKernelT.hh>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <algorithm>
#include <array>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

namespace superpose {
namespace {

struct EdgeKey {
  static long long make(int a, int b) {
    if (a > b) std::swap(a, b);
    return (static_cast<long long>(a) << 32) | static_cast<unsigned int>(b);
  }
};

std::unordered_map<long long, int> edge_face_counts(const RowMatrix3i& F) {
  std::unordered_map<long long, int> count;
  count.reserve(static_cast<size_t>(F.rows()) * 2);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) ++count[EdgeKey::make(F(f, k), F(f, (k + 1) % 3))];
  return count;
}

}  // namespace

std::vector<unsigned char> border_edge_bits(const RowMatrix3i& F) {
  // Each face side is filed under its lower vertex (a counting sort, linear in the faces), then
  // the few sides filed under one vertex are matched by their other vertex: a side no other side
  // matches is a border edge. Cheaper than sorting every side (a scan's search tree is built with
  // this for each capture), and far cheaper than hashing every edge.
  const Eigen::Index nf = F.rows();
  std::vector<unsigned char> bits(static_cast<size_t>(nf), 0);
  if (nf == 0) return bits;
  if (F.minCoeff() < 0) throw std::invalid_argument("border_edge_bits: a face has a negative vertex index");
  const int nv = F.maxCoeff() + 1;
  std::vector<int> start(static_cast<size_t>(nv) + 1, 0);
  for (Eigen::Index f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k) ++start[static_cast<size_t>(std::min(F(f, k), F(f, (k + 1) % 3))) + 1];
  for (int v = 0; v < nv; ++v) start[static_cast<size_t>(v) + 1] += start[static_cast<size_t>(v)];
  const size_t ns = 3 * static_cast<size_t>(nf);
  std::vector<int> other(ns), side(ns);
  std::vector<int> fill(start.begin(), start.end() - 1);
  for (Eigen::Index f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k) {
      const int a = F(f, k), b = F(f, (k + 1) % 3);
      const size_t at = static_cast<size_t>(fill[static_cast<size_t>(std::min(a, b))]++);
      other[at] = std::max(a, b);
      side[at] = static_cast<int>(3 * f + k);
    }
  std::vector<std::pair<int, int>> bucket;
  for (int v = 0; v < nv; ++v) {
    const int b = start[static_cast<size_t>(v)], e = start[static_cast<size_t>(v) + 1];
    if (e - b <= 16) {  // the usual valence: compare every pair
      for (int i = b; i < e; ++i) {
        bool shared = false;
        for (int j = b; j < e && !shared; ++j) shared = j != i && other[static_cast<size_t>(j)] == other[static_cast<size_t>(i)];
        if (!shared) bits[static_cast<size_t>(side[static_cast<size_t>(i)] / 3)] |= static_cast<unsigned char>(1u << (side[static_cast<size_t>(i)] % 3));
      }
      continue;
    }
    bucket.clear();  // a pole or a fan: sort its sides by their other vertex
    for (int i = b; i < e; ++i) bucket.emplace_back(other[static_cast<size_t>(i)], side[static_cast<size_t>(i)]);
    std::sort(bucket.begin(), bucket.end());
    for (size_t i = 0; i < bucket.size();) {
      size_t j = i + 1;
      while (j < bucket.size() && bucket[j].first == bucket[i].first) ++j;
      if (j - i == 1) bits[static_cast<size_t>(bucket[i].second / 3)] |= static_cast<unsigned char>(1u << (bucket[i].second % 3));
      i = j;
    }
  }
  return bits;
}

std::vector<bool> boundary_vertices(int num_vertices, const RowMatrix3i& F) {
  return boundary_vertices(num_vertices, F, border_edge_bits(F));
}

std::vector<bool> boundary_vertices(int num_vertices, const RowMatrix3i& F, const std::vector<unsigned char>& bits) {
  std::vector<bool> on(static_cast<size_t>(num_vertices), false);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      if (bits[static_cast<size_t>(f)] & (1u << k)) {
        on[static_cast<size_t>(F(f, k))] = true;
        on[static_cast<size_t>(F(f, (k + 1) % 3))] = true;
      }
  return on;
}

std::vector<bool> dilate(const std::vector<bool>& mask, const RowMatrix3i& F, int rings) {
  std::vector<bool> cur = mask;
  for (int r = 0; r < rings; ++r) {
    std::vector<bool> next = cur;
    for (Eigen::Index f = 0; f < F.rows(); ++f) {
      const bool any = cur[static_cast<size_t>(F(f, 0))] || cur[static_cast<size_t>(F(f, 1))] ||
                       cur[static_cast<size_t>(F(f, 2))];
      if (any)
        for (int k = 0; k < 3; ++k) next[static_cast<size_t>(F(f, k))] = true;
    }
    cur.swap(next);
  }
  return cur;
}

std::vector<int> rings_from_border(int num_vertices, const RowMatrix3i& F, int cap) {
  std::vector<int> ring(static_cast<size_t>(num_vertices), cap);
  std::vector<bool> reached = boundary_vertices(num_vertices, F);
  for (int r = 0; r < cap; ++r) {
    for (int v = 0; v < num_vertices; ++v)
      if (reached[static_cast<size_t>(v)] && ring[static_cast<size_t>(v)] == cap) ring[static_cast<size_t>(v)] = r;
    if (r + 1 < cap) reached = dilate(reached, F, 1);
  }
  return ring;
}

std::vector<bool> longest_border_loop(int num_vertices, const RowMatrix3i& F) {
  const auto count = edge_face_counts(F);
  std::vector<std::vector<int>> next(static_cast<size_t>(num_vertices));  // border-edge neighbours
  for (const auto& [key, n] : count) {
    if (n != 1) continue;
    const int a = static_cast<int>(key >> 32), b = static_cast<int>(key & 0xffffffffLL);
    next[static_cast<size_t>(a)].push_back(b);
    next[static_cast<size_t>(b)].push_back(a);
  }
  std::vector<int> loop(static_cast<size_t>(num_vertices), -1), stack;
  int best = -1;
  size_t best_size = 0;
  for (int v = 0, id = 0; v < num_vertices; ++v) {
    if (next[static_cast<size_t>(v)].empty() || loop[static_cast<size_t>(v)] >= 0) continue;
    size_t size = 0;
    loop[static_cast<size_t>(v)] = id;
    stack.assign(1, v);
    while (!stack.empty()) {
      const int x = stack.back();
      stack.pop_back();
      ++size;
      for (int u : next[static_cast<size_t>(x)])
        if (loop[static_cast<size_t>(u)] < 0) {
          loop[static_cast<size_t>(u)] = id;
          stack.push_back(u);
        }
    }
    if (size > best_size) {  // ties: the first loop found (lowest vertex index), deterministic
      best_size = size;
      best = id;
    }
    ++id;
  }
  std::vector<bool> out(static_cast<size_t>(num_vertices), false);
  for (int v = 0; v < num_vertices; ++v) out[static_cast<size_t>(v)] = best >= 0 && loop[static_cast<size_t>(v)] == best;
  return out;
}

std::vector<bool> flood_fill(const std::vector<bool>& seeds, const std::vector<bool>& allowed, const RowMatrix3i& F) {
  const int nv = static_cast<int>(allowed.size());
  const VertexAdjacency adj = vertex_adjacency(nv, F);
  std::vector<bool> out(static_cast<size_t>(nv), false);
  std::vector<int> stack;
  for (int v = 0; v < nv; ++v)
    if (seeds[static_cast<size_t>(v)] && allowed[static_cast<size_t>(v)]) {
      out[static_cast<size_t>(v)] = true;
      stack.push_back(v);
    }
  while (!stack.empty()) {
    const int x = stack.back();
    stack.pop_back();
    for (int k = adj.offsets[static_cast<size_t>(x)]; k < adj.offsets[static_cast<size_t>(x) + 1]; ++k) {
      const int u = adj.neighbours[static_cast<size_t>(k)];
      if (allowed[static_cast<size_t>(u)] && !out[static_cast<size_t>(u)]) {
        out[static_cast<size_t>(u)] = true;
        stack.push_back(u);
      }
    }
  }
  return out;
}

std::string TopologyReport::summary() const {
  std::ostringstream s;
  s << num_boundary_loops << " border loops, " << num_non_manifold_edges << " non-manifold edges, "
    << num_non_manifold_vertices << " non-manifold vertices, " << num_degenerate_faces << " degenerate faces, "
    << num_duplicate_faces << " duplicate faces, " << num_isolated_vertices << " isolated vertices";
  return s.str();
}

TopologyReport check_topology(const Mesh& mesh, double min_area) {
  TopologyReport rep;
  const RowMatrix3i& F = mesh.F;
  const int nv = mesh.num_vertices();
  const Eigen::VectorXd area = face_areas(mesh.V, F);
  std::set<std::array<int, 3>> seen;
  std::vector<bool> used(static_cast<size_t>(nv), false);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    std::array<int, 3> k{F(f, 0), F(f, 1), F(f, 2)};
    for (int i : k) used[static_cast<size_t>(i)] = true;
    if (k[0] == k[1] || k[1] == k[2] || k[0] == k[2] || area(f) <= min_area) ++rep.num_degenerate_faces;
    std::sort(k.begin(), k.end());
    if (!seen.insert(k).second) ++rep.num_duplicate_faces;
  }
  rep.num_isolated_vertices = static_cast<int>(std::count(used.begin(), used.end(), false));
  const auto count = edge_face_counts(F);
  for (const auto& [key, n] : count) {
    if (n == 1) ++rep.num_boundary_edges;
    if (n > 2) ++rep.num_non_manifold_edges;
  }

  // Half-edge structure: OpenMesh refuses faces that would make an edge or vertex complex.
  omerr().disable();
  OpenMesh::PolyMesh_ArrayKernelT<> om;
  om.request_vertex_status();
  std::vector<OpenMesh::VertexHandle> vh(static_cast<size_t>(nv));
  for (int v = 0; v < nv; ++v) vh[static_cast<size_t>(v)] = om.add_vertex(OpenMesh::Vec3f(0, 0, 0));
  std::vector<bool> touched_by_rejected(static_cast<size_t>(nv), false);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    if (F(f, 0) == F(f, 1) || F(f, 1) == F(f, 2) || F(f, 0) == F(f, 2)) continue;
    std::vector<OpenMesh::VertexHandle> fv{vh[static_cast<size_t>(F(f, 0))], vh[static_cast<size_t>(F(f, 1))],
                                           vh[static_cast<size_t>(F(f, 2))]};
    // OpenMesh logs a complex face to omerr; the count below is what we report instead.
    const auto fh = om.add_face(fv);
    if (!fh.is_valid())
      for (int k = 0; k < 3; ++k) touched_by_rejected[static_cast<size_t>(F(f, k))] = true;
  }
  int nm_vertices = 0;
  for (auto v : om.vertices())
    if (!om.is_manifold(v)) ++nm_vertices;
  // Faces OpenMesh had to reject mark vertices (or edges) where the surface is not a manifold.
  for (int v = 0; v < nv; ++v)
    if (touched_by_rejected[static_cast<size_t>(v)]) ++nm_vertices;
  rep.num_non_manifold_vertices = nm_vertices;
  omerr().enable();

  // Border loops: walk the boundary halfedges of the accepted faces.
  std::set<int> visited;
  for (auto he : om.halfedges()) {
    if (!om.is_boundary(he) || visited.count(he.idx())) continue;
    ++rep.num_boundary_loops;
    auto h = he;
    int guard = 0;
    do {
      visited.insert(h.idx());
      h = om.next_halfedge_handle(h);
    } while (h != he && ++guard < 10 * static_cast<int>(F.rows()) + 10);
  }
  return rep;
}

}  // namespace superpose
