#include "superpose/mesh/closest_point.hpp"

#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/mesh/topology.hpp"

#include <algorithm>
#include <atomic>
#include <limits>
#include <stdexcept>
#include <string>

namespace superpose {

Eigen::Vector3d closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                          const Eigen::Vector3d& c, Eigen::Vector3d* bary) {
  // Voronoi-region walk over the triangle's vertices, edges and face.
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  auto out = [&](double u, double v, double w) {
    if (bary) *bary = Eigen::Vector3d(u, v, w);
    return Eigen::Vector3d(u * a + v * b + w * c);
  };
  if (d1 <= 0 && d2 <= 0) return out(1, 0, 0);
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return out(0, 1, 0);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double den = d1 - d3;
    const double t = den > 0 ? d1 / den : 0.0;
    return out(1 - t, t, 0);
  }
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return out(0, 0, 1);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double den = d2 - d6;
    const double t = den > 0 ? d2 / den : 0.0;
    return out(1 - t, 0, t);
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double den = (d4 - d3) + (d5 - d6);
    const double t = den > 0 ? (d4 - d3) / den : 0.0;
    return out(0, 1 - t, t);
  }
  const double den = va + vb + vc;
  if (!(std::abs(den) > 0)) {
    // Degenerate triangle that fell through: take the best of its three edges.
    Eigen::Vector3d best = a;
    double bd = (p - a).squaredNorm();
    Eigen::Vector3d bb(1, 0, 0);
    const Eigen::Vector3d P[3] = {a, b, c};
    for (int e = 0; e < 3; ++e) {
      const Eigen::Vector3d& s = P[e];
      const Eigen::Vector3d& t = P[(e + 1) % 3];
      const Eigen::Vector3d d = t - s;
      const double l2 = d.squaredNorm();
      const double u = l2 > 0 ? std::clamp((p - s).dot(d) / l2, 0.0, 1.0) : 0.0;
      const Eigen::Vector3d q = s + u * d;
      const double dist = (p - q).squaredNorm();
      if (dist < bd) {
        bd = dist;
        best = q;
        bb = Eigen::Vector3d::Zero();
        bb(e) = 1 - u;
        bb((e + 1) % 3) = u;
      }
    }
    if (bary) *bary = bb;
    return best;
  }
  const double v = vb / den, w = vc / den;
  return out(1 - v - w, v, w);
}

namespace {
double box_squared_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  double d = 0;
  for (int k = 0; k < 3; ++k) {
    if (p(k) < lo(k)) d += (lo(k) - p(k)) * (lo(k) - p(k));
    else if (p(k) > hi(k)) d += (p(k) - hi(k)) * (p(k) - hi(k));
  }
  return d;
}
constexpr int kLeafSize = 4;
}  // namespace

MeshSurface::MeshSurface(const RowMatrix3d& V, const RowMatrix3i& F) : V_(V), F_(F) {
  face_normals_ = face_normals(V_, F_);
  vertex_normals_ = superpose::vertex_normals(V_, F_);
  const int nf = static_cast<int>(F_.rows());
  border_edges_ = border_edge_bits(F_);
  border_ = boundary_vertices(static_cast<int>(V_.rows()), F_, border_edges_);
  order_.resize(static_cast<size_t>(nf));
  std::vector<Eigen::Vector3d> centroids(static_cast<size_t>(nf));
  for (int f = 0; f < nf; ++f) {
    order_[static_cast<size_t>(f)] = f;
    centroids[static_cast<size_t>(f)] = (V_.row(F_(f, 0)) + V_.row(F_(f, 1)) + V_.row(F_(f, 2))).transpose() / 3.0;
  }
  nodes_.reserve(static_cast<size_t>(2 * nf / kLeafSize + 2));
  if (nf > 0) build(0, nf, centroids);
  node_motion_.assign(nodes_.size(), 0.0);
}

// A node's box is its faces' (a leaf) or its children's (set once they are built, the same box).
int MeshSurface::build(int begin, int end, const std::vector<Eigen::Vector3d>& centroids) {
  Node node;
  node.lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  node.hi = -node.lo;
  node.begin = begin;
  node.end = end;
  const int id = static_cast<int>(nodes_.size());
  if (end - begin <= kLeafSize) {
    fit_leaf(node, nullptr);
    nodes_.push_back(node);
    return id;
  }
  nodes_.push_back(node);
  Eigen::Vector3d clo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), chi = -clo;
  for (int i = begin; i < end; ++i) {
    clo = clo.cwiseMin(centroids[static_cast<size_t>(order_[static_cast<size_t>(i)])]);
    chi = chi.cwiseMax(centroids[static_cast<size_t>(order_[static_cast<size_t>(i)])]);
  }
  int axis = 0;
  (chi - clo).maxCoeff(&axis);
  const int mid = (begin + end) / 2;
  std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end, [&](int x, int y) {
    const double cx = centroids[static_cast<size_t>(x)](axis), cy = centroids[static_cast<size_t>(y)](axis);
    return cx < cy || (cx == cy && x < y);
  });
  const int l = build(begin, mid, centroids);
  const int r = build(mid, end, centroids);
  Node& n = nodes_[static_cast<size_t>(id)];
  n.left = l;
  n.right = r;
  n.lo = nodes_[static_cast<size_t>(l)].lo.cwiseMin(nodes_[static_cast<size_t>(r)].lo);
  n.hi = nodes_[static_cast<size_t>(l)].hi.cwiseMax(nodes_[static_cast<size_t>(r)].hi);
  return id;
}

void MeshSurface::update_positions(const RowMatrix3d& V) {
  Eigen::VectorXd moves;
  if (V.rows() != V_.rows()) {  // not the same surface any more
    id_ = SurfaceId();
    motion_ = 0.0;
    node_motion_.assign(nodes_.size(), 0.0);
  } else if (V.rows() > 0) {
    moves = (V - V_).rowwise().norm();
    motion_ += moves.maxCoeff();
  }
  V_ = V;
  face_normals_ = face_normals(V_, F_);
  vertex_normals_ = superpose::vertex_normals(V_, F_);
  if (!nodes_.empty()) refit(0, moves.size() ? &moves : nullptr);
}

// A leaf's box around its faces; returns the largest of `moves` (per vertex) over their
// vertices (0 without moves).
double MeshSurface::fit_leaf(Node& n, const Eigen::VectorXd* moves) const {
  n.lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  n.hi = -n.lo;
  double move = 0.0;
  for (int i = n.begin; i < n.end; ++i) {
    const int f = order_[static_cast<size_t>(i)];
    for (int k = 0; k < 3; ++k) {
      n.lo = n.lo.cwiseMin(V_.row(F_(f, k)).transpose());
      n.hi = n.hi.cwiseMax(V_.row(F_(f, k)).transpose());
      if (moves) move = std::max(move, (*moves)(F_(f, k)));
    }
  }
  return move;
}

// Refits the boxes below `id`; with `moves` (per vertex, this update's), also adds each node's
// largest move of a vertex of its faces to its odometer. Returns that move (0 without moves).
double MeshSurface::refit(int id, const Eigen::VectorXd* moves) {
  Node& n = nodes_[static_cast<size_t>(id)];
  double move = 0.0;
  if (n.left < 0) {
    move = fit_leaf(n, moves);
  } else {
    move = std::max(refit(n.left, moves), refit(n.right, moves));
    Node& m = nodes_[static_cast<size_t>(id)];
    const Node& a = nodes_[static_cast<size_t>(m.left)];
    const Node& b = nodes_[static_cast<size_t>(m.right)];
    m.lo = a.lo.cwiseMin(b.lo);
    m.hi = a.hi.cwiseMax(b.hi);
  }
  node_motion_[static_cast<size_t>(id)] += move;
  return move;
}

int MeshSurface::enclosing_node(const Eigen::Vector3d& c, double r) const {
  const double r2 = r * r;
  int id = 0;
  for (;;) {
    const Node& n = nodes_[static_cast<size_t>(id)];
    if (n.left < 0) return id;
    const Node& a = nodes_[static_cast<size_t>(n.left)];
    const Node& b = nodes_[static_cast<size_t>(n.right)];
    const bool in_a = box_squared_distance(c, a.lo, a.hi) <= r2, in_b = box_squared_distance(c, b.lo, b.hi) <= r2;
    if (in_a && in_b) return id;
    if (in_a) id = n.left;
    else if (in_b) id = n.right;
    else return id;  // nothing within r: any node bounds it
  }
}

// Tests face f: it becomes `best` when strictly closer than best_d, or as close with a lower index.
// Returns its squared distance, or a lower bound of it above `beyond` (>= best_d) when its plane
// alone puts it farther than that (then it could neither be best nor within the caller's reach).
double MeshSurface::try_face(const Eigen::Vector3d& p, int f, SurfaceHit& best, double& best_d, double beyond) const {
  const double h = face_normals_.row(f).dot(p - V_.row(F_(f, 0)).transpose());
  // The margin covers rounding: the exact test below may come out a hair under the plane's bound.
  if (h * h > beyond + 1e-6 * (1.0 + beyond)) return h * h;
  Eigen::Vector3d bc;
  const Eigen::Vector3d q = closest_point_on_triangle(p, V_.row(F_(f, 0)), V_.row(F_(f, 1)), V_.row(F_(f, 2)), &bc);
  const double d = (p - q).squaredNorm();
  if (d < best_d || (d == best_d && best.face >= 0 && f < best.face)) {
    best_d = d;
    best.face = f;
    best.point = q;
    best.barycentric = bc;
    best.squared_distance = d;
  }
  return d;
}

SurfaceHit MeshSurface::closest(const Eigen::Vector3d& p, double max_distance, int hint_face) const {
  const double max2 = max_distance > 0 ? max_distance * max_distance : std::numeric_limits<double>::infinity();
  return search(p, max2, hint_face, -1.0, nullptr);
}

// The tree search. The hint only tightens the bound: boxes at exactly the bound are still visited
// and ties go to the lower face index, so the result is the one the search without a hint finds.
// With slack >= 0 and `near`, it also collects every face within the current best distance plus
// the slack (the bound only shrinks, so nothing within the final one is pruned).
SurfaceHit MeshSurface::search(const Eigen::Vector3d& p, double max2, int hint, double slack, NearFaces* near,
                               const Facing* facing) const {
  SurfaceHit best;
  double best_d = max2;
  const bool collect = near != nullptr && slack >= 0;
  auto bound = [&]() {
    if (!collect || !std::isfinite(best_d)) return best_d;
    const double r = std::sqrt(best_d) + slack;
    return r * r;
  };
  double reach = bound();
  auto test = [&](int f) {
    if (facing && face_normals_.row(f).dot(facing->normal) < facing->min_cos) return std::numeric_limits<double>::infinity();
    return try_face(p, f, best, best_d, reach);
  };
  if (hint >= 0 && hint < F_.rows()) test(hint);
  reach = bound();
  if (nodes_.empty()) return best;
  // Each stacked node with its box's distance, so that a node popped after the bound shrank is
  // judged without measuring its box again.
  int stack[128];
  double stack_d[128];
  int top = 0;
  stack[top] = 0;
  stack_d[top++] = box_squared_distance(p, nodes_[0].lo, nodes_[0].hi);
  while (top > 0) {
    --top;
    if (stack_d[top] > reach) continue;
    const Node& n = nodes_[static_cast<size_t>(stack[top])];
    if (n.left < 0) {
      for (int i = n.begin; i < n.end; ++i) {
        const int f = order_[static_cast<size_t>(i)];
        const double d = test(f);
        reach = bound();
        if (collect && d <= reach) near->add(f, d, reach);
      }
      continue;
    }
    // Visit the nearer child first (pushed last).
    const Node& a = nodes_[static_cast<size_t>(n.left)];
    const Node& b = nodes_[static_cast<size_t>(n.right)];
    const double da = box_squared_distance(p, a.lo, a.hi), db = box_squared_distance(p, b.lo, b.hi);
    auto push = [&](int child, double d) {
      if (d <= reach) {
        stack[top] = child;
        stack_d[top++] = d;
      }
    };
    if (da <= db) {
      push(n.right, db);
      push(n.left, da);
    } else {
      push(n.left, da);
      push(n.right, db);
    }
  }
  if (collect) near->reach = reach;
  return best;
}

SurfaceHit MeshSurface::closest_facing(const Eigen::Vector3d& p, const Eigen::Vector3d& n, double min_cos,
                                       double max_distance) const {
  if (!(max_distance > 0)) return SurfaceHit();
  const Facing facing{n, min_cos};
  return search(p, max_distance * max_distance, -1, -1.0, nullptr, &facing);
}

void MeshSurface::NearFaces::add(int f, double d, double reach_now) {
  if (overflow) return;
  if (count == kCollect) {  // drop the faces the shrunk reach has left behind
    int w = 0;
    for (int k = 0; k < count; ++k)
      if (dist[k] <= reach_now) {
        face[w] = face[k];
        dist[w++] = dist[k];
      }
    count = w;
  }
  if (count == kCollect) {
    overflow = true;
    return;
  }
  face[count] = f;
  dist[count++] = d;
}

SurfaceId::SurfaceId() {
  static std::atomic<std::uint64_t> next{1};
  value_ = next.fetch_add(1, std::memory_order_relaxed);
}

long long ClosestPointCache::hits() const {
  long long n = 0;
  for (const Entry& e : entries_) n += e.hits;
  return n;
}

long long ClosestPointCache::misses() const {
  long long n = 0;
  for (const Entry& e : entries_) n += e.misses;
  return n;
}

void ClosestPointCache::prepare(const MeshSurface& surface, size_t queries) {
  if (surface_id_ != surface.id() || entries_.size() != queries) {
    entries_.assign(queries, Entry());
    surface_id_ = surface.id();
  }
}

SurfaceHit MeshSurface::closest(const Eigen::Vector3d& p, double max_distance, ClosestPointCache& cache, size_t query) const {
  ClosestPointCache::Entry& e = cache.entries_[query];
  const double max2 = max_distance > 0 ? max_distance * max_distance : std::numeric_limits<double>::infinity();
  if (e.radius >= 0) {
    // Every face within `radius` of `centre` at the entry's time is listed. A face f with
    // |p - f| <= d now was within d + |p - centre| + (motion since) of the centre then, so when
    // that is at most the radius, the listed faces hold every face at least as close as the best
    // listed one: the best listed face is the closest of all (ties to the lower index as below).
    // An unlisted face in subtree `node` was beyond `radius` then and moved at most that
    // subtree's odometer's advance; any other was beyond `outer` and moved at most the surface's.
    const double shift = (p - e.centre).norm();
    const double moved = shift + (node_motion_[static_cast<size_t>(e.node)] - e.node_motion);
    const double moved_far = shift + (motion_ - e.motion);
    if (moved < e.radius && moved_far < e.outer) {
      SurfaceHit best;
      double best_d = std::numeric_limits<double>::infinity();
      for (int k = 0; k < e.count; ++k) try_face(p, e.faces[k], best, best_d, best_d);
      const double d = std::sqrt(best_d);
      if (best.face >= 0 && d + moved <= e.radius * (1.0 - 1e-12) && d + moved_far <= e.outer * (1.0 - 1e-12)) {
        ++e.hits;
        e.hint = best.face;
        if (!(best_d < max2)) return SurfaceHit();  // nothing within max_distance
        return best;
      }
    }
  }
  ++e.misses;
  NearFaces near;
  const SurfaceHit best = search(p, max2, e.hint, cache.slack_, &near);
  // The entry: the faces within the final reach (the closest among them). No entry when they do
  // not fit, or when nothing lies within max_distance.
  e.radius = -1.0;
  e.count = 0;
  if (best.face >= 0) {
    e.hint = best.face;
    int count = 0;
    bool fits = !near.overflow;
    for (int k = 0; k < near.count && fits; ++k) {
      if (near.dist[k] > near.reach) continue;
      if (count == ClosestPointCache::kCapacity) fits = false;
      else e.faces[count++] = near.face[k];
    }
    if (fits && count > 0) {
      e.count = count;
      e.centre = p;
      e.motion = motion_;
      e.radius = std::sqrt(best.squared_distance) + cache.slack_;
      e.outer = e.radius + ClosestPointCache::kOuterSlacks * cache.slack_;
      e.node = enclosing_node(p, e.outer);
      e.node_motion = node_motion_[static_cast<size_t>(e.node)];
    }
  }
  return best;
}

std::vector<SurfaceHit> MeshSurface::closest_all(const RowMatrix3d& Q, double max_distance, int threads) const {
  std::vector<SurfaceHit> hits(static_cast<size_t>(Q.rows()));
  parallel_for(static_cast<int>(Q.rows()), threads, [&](int i) {
    hits[static_cast<size_t>(i)] = closest(Q.row(i).transpose(), max_distance);
  });
  return hits;
}

Eigen::Vector3d MeshSurface::normal_at(const SurfaceHit& hit) const {
  Eigen::Vector3d n = Eigen::Vector3d::Zero();
  for (int k = 0; k < 3; ++k) n += hit.barycentric(k) * vertex_normals_.row(F_(hit.face, k)).transpose();
  const double len = n.norm();
  return len > 0 ? Eigen::Vector3d(n / len) : face_normal(hit.face);
}

bool MeshSurface::on_border(const SurfaceHit& hit) const {
  const unsigned char edges = border_edges_[static_cast<size_t>(hit.face)];
  for (int k = 0; k < 3; ++k) {
    // Edge (k, k+1) holds the point when the barycentric weight of the opposite vertex is zero.
    if ((edges & (1u << k)) && hit.barycentric((k + 2) % 3) <= 1e-12) return true;
    // At a vertex: the other two weights vanish.
    if (border_[static_cast<size_t>(F_(hit.face, k))] && hit.barycentric(k) >= 1.0 - 1e-12) return true;
  }
  return false;
}

void MeshSurface::set_vertex_weights(Eigen::VectorXd weights) {
  if (weights.size() != 0 && weights.size() != V_.rows())
    throw std::invalid_argument("MeshSurface::set_vertex_weights: " + std::to_string(weights.size()) + " weights for " +
                                std::to_string(V_.rows()) + " vertices");
  weights_ = std::move(weights);
}

double MeshSurface::weight_at(const SurfaceHit& hit) const {
  if (weights_.size() == 0) return 1.0;
  double w = 0;
  for (int k = 0; k < 3; ++k) w += hit.barycentric(k) * weights_(F_(hit.face, k));
  return w;
}

bool MeshSurface::touches_border(const SurfaceHit& hit) const {
  for (int k = 0; k < 3; ++k)
    if (border_[static_cast<size_t>(F_(hit.face, k))]) return true;
  return false;
}

}  // namespace superpose
