#include "superpose/solver/surface_fit.hpp"
#include "robust_stats.hpp"

#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/kdtree.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/mesh/topology.hpp"

#include <Eigen/CholmodSupport>
#include <Eigen/Eigenvalues>
#include <Eigen/SparseCholesky>
#include <cholmod.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <utility>

namespace superpose::solver {

namespace {
using detail::median_of;

// -1 when the upper median of the flagged dots is negative (the scan wound the other way round),
// else 1. The upper median of n values is negative exactly when n / 2 + 1 of them are, so a
// count gives it without a copy or a partial sort.
double majority_orientation(const std::vector<double>& dots, const std::vector<char>& flagged) {
  size_t n = 0, negative = 0;
  for (size_t i = 0; i < dots.size(); ++i)
    if (flagged[i]) {
      ++n;
      negative += dots[i] < 0 ? 1 : 0;
    }
  return n > 0 && negative >= n / 2 + 1 ? -1.0 : 1.0;
}

// A CHOLMOD view of the lower triangle of a symmetric matrix stored in full (no copy; CHOLMOD
// only reads it).
cholmod_sparse lower_view(const SparseMatrix& A) {
  cholmod_sparse m = Eigen::viewAsCholmod(Eigen::Ref<SparseMatrix>(const_cast<SparseMatrix&>(A)));
  m.stype = -1;
  return m;
}
}  // namespace

ScanBorder check_scan_border(const Mesh& scan, const CorrespondenceOptions& o) {
  ScanBorder out;
  const int nv = scan.num_vertices();
  const int cap = std::max(0, o.border_max_rings);
  out.weight = Eigen::VectorXd::Ones(nv);
  if (cap == 0 || nv == 0 || !(o.border_roughness_ratio > 0)) return out;
  const std::vector<int> ring = rings_from_border(nv, scan.F, cap);
  const Eigen::VectorXd h = neighbour_plane_height(scan.V, scan.F);
  std::vector<std::vector<double>> by_ring(static_cast<size_t>(cap) + 1);
  for (int v = 0; v < nv; ++v) by_ring[static_cast<size_t>(ring[static_cast<size_t>(v)])].push_back(h(v));
  std::vector<double> inside = by_ring[static_cast<size_t>(cap)];
  if (inside.size() < 100) inside.assign(h.data(), h.data() + nv);
  const double ref = median_of(inside);
  std::vector<double> ring_weight(static_cast<size_t>(cap) + 1, 1.0);
  for (int r = 0; r < cap; ++r) {
    const auto& hr = by_ring[static_cast<size_t>(r)];
    const double ratio = hr.empty() || !(ref > 0) ? 1.0 : median_of(hr) / ref;
    out.roughness_ratio.push_back(ratio);
    if (out.rough_rings == r && ratio > o.border_roughness_ratio) {
      ring_weight[static_cast<size_t>(r)] = std::min(1.0, 1.0 / (ratio * ratio));
      out.rough_rings = r + 1;
    }
  }
  for (int v = 0; v < nv; ++v) out.weight(v) = ring_weight[static_cast<size_t>(ring[static_cast<size_t>(v)])];
  return out;
}

void ScanBorder::mark(MeshSurface& surface) const {
  if (rough_rings > 0) surface.set_vertex_weights(weight);
}

Eigen::VectorXd mean_curvature(const RowMatrix3d& X, const RowMatrix3d& N, const RowMatrix3i& F, const std::vector<bool>& border) {
  Eigen::VectorXd kappa_sum = Eigen::VectorXd::Zero(X.rows()), edges = Eigen::VectorXd::Zero(X.rows());
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int i = F(f, k), j = F(f, (k + 1) % 3);
      const Eigen::RowVector3d e = X.row(i) - X.row(j);
      const double len2 = e.squaredNorm();
      if (!(len2 > 1e-300)) continue;
      const double kappa = (N.row(i) - N.row(j)).dot(e) / len2;
      kappa_sum(i) += kappa;
      kappa_sum(j) += kappa;
      edges(i) += 1;
      edges(j) += 1;
    }
  // A border vertex's normal sees one side only: no curvature on it or on its neighbours.
  const std::vector<bool> near_border = dilate(border, F, 1);
  Eigen::VectorXd k(X.rows());
  for (Eigen::Index i = 0; i < X.rows(); ++i)
    k(i) = edges(i) > 0 && !near_border[static_cast<size_t>(i)] ? std::clamp(kappa_sum(i) / edges(i), -1.0, 1.0) : 0.0;
  return k;
}

BorderCurvatureFill::BorderCurvatureFill(const RowMatrix3i& F, const std::vector<bool>& border, int num_vertices, int rings)
    : num_vertices_(num_vertices) {
  std::vector<bool> known = dilate(border, F, 1);
  known.flip();
  const VertexAdjacency adj = vertex_adjacency(num_vertices, F);
  offsets_.push_back(0);
  for (int r = 0; r < rings; ++r) {
    std::vector<bool> now = known;
    for (int v = 0; v < num_vertices; ++v) {
      if (known[static_cast<size_t>(v)]) continue;
      const size_t before = sources_.size();
      for (int e = adj.offsets[static_cast<size_t>(v)]; e < adj.offsets[static_cast<size_t>(v) + 1]; ++e) {
        const int u = adj.neighbours[static_cast<size_t>(e)];
        if (known[static_cast<size_t>(u)]) sources_.push_back(u);
      }
      if (sources_.size() > before) {
        filled_.push_back(v);
        offsets_.push_back(static_cast<int>(sources_.size()));
        now[static_cast<size_t>(v)] = true;
      }
    }
    known = std::move(now);
  }
}

Eigen::VectorXd BorderCurvatureFill::apply(const Eigen::VectorXd& k) const {
  if (k.size() != num_vertices_)
    throw SolverError("BorderCurvatureFill: curvature of " + std::to_string(k.size()) + " vertices, planned for " + std::to_string(num_vertices_));
  Eigen::VectorXd out = k;
  // Within a ring every source is known from an earlier ring (or the interior), so the order of
  // the fill within a ring does not matter and a single pass in plan order is the ring-by-ring fill.
  for (size_t i = 0; i < filled_.size(); ++i) {
    double sum = 0;
    for (int e = offsets_[i]; e < offsets_[i + 1]; ++e) sum += out(sources_[static_cast<size_t>(e)]);
    out(filled_[i]) = sum / (offsets_[i + 1] - offsets_[i]);
  }
  return out;
}

Eigen::VectorXd curvature_into_border(const Eigen::VectorXd& k, const RowMatrix3i& F, const std::vector<bool>& border, int rings) {
  return BorderCurvatureFill(F, border, static_cast<int>(k.size()), rings).apply(k);
}

namespace {

// A curvature handed to a correspondence search: none or empty (no lift), or one value a vertex
// of the surface it describes; anything else is the caller's mix-up, not a reason to drop the lift.
void check_curvature(const Eigen::VectorXd* curvature, Eigen::Index vertices, const char* who) {
  if (curvature && curvature->size() > 0 && curvature->size() != vertices)
    throw SolverError(std::string(who) + ": curvature of " + std::to_string(curvature->size()) + " vertices for a surface of " +
                      std::to_string(vertices));
}

}  // namespace

Correspondences find_correspondences(const RowMatrix3d& X, const RowMatrix3d& NX, const MeshSurface& scan,
                                     const std::vector<bool>& active, const CorrespondenceOptions& o, int threads,
                                     ClosestPointCache* cache, const MeshSurface* model, const Eigen::VectorXd* curvature) {
  const int nv = static_cast<int>(X.rows());
  check_curvature(curvature, X.rows(), "find_correspondences");
  if (cache) scan.prepare_cache(*cache, static_cast<size_t>(nv));
  Correspondences c;
  c.target = X;
  c.weight = Eigen::VectorXd::Zero(nv);
  c.residual = Eigen::VectorXd::Zero(nv);
  const double cos_max = std::cos(o.max_normal_angle_deg * M_PI / 180.0);
  std::vector<char> ok(static_cast<size_t>(nv), 0);
  std::vector<Eigen::Vector3d> q(static_cast<size_t>(nv)), n(static_cast<size_t>(nv));
  std::vector<double> dots(static_cast<size_t>(nv), 0.0), trust(static_cast<size_t>(nv), 1.0);
  parallel_for(nv, threads, [&](int i) {
    if (!active.empty() && !active[static_cast<size_t>(i)]) return;
    const Eigen::Vector3d x = X.row(i).transpose();
    const SurfaceHit h = cache ? scan.closest(x, o.max_distance_mm, *cache, static_cast<size_t>(i)) : scan.closest(x, o.max_distance_mm);
    if (!h.valid()) return;
    if (o.reject_border && scan.on_border(h)) return;
    // A model point within ratio * len of the scan point lies within (1 + ratio) * len of the
    // vertex, so short pairs cannot fail the test and need no search.
    if (model && o.reciprocal_ratio > 0 && (1.0 + o.reciprocal_ratio) * (1.0 + o.reciprocal_ratio) * h.squared_distance >
                                               o.reciprocal_gap_mm * o.reciprocal_gap_mm) {
      const SurfaceHit back = model->closest(h.point, o.reciprocal_ratio * std::sqrt(h.squared_distance));
      if (back.valid() && (back.point - x).norm() > o.reciprocal_gap_mm) return;
    }
    const Eigen::Vector3d sn = scan.normal_at(h);
    const Eigen::Vector3d mn = NX.row(i).transpose();
    dots[static_cast<size_t>(i)] = mn.squaredNorm() > 0.5 ? sn.dot(mn) : 1.0;
    q[static_cast<size_t>(i)] = h.point;
    if (o.chord_lift > 0 && curvature && curvature->size() > 0 && mn.squaredNorm() > 0.5) {  // the chord's sagitta (CorrespondenceOptions::chord_lift)
      double s2 = 0, longest2 = 0;
      for (int k = 0; k < 3; ++k) {
        const auto pk = scan.vertices().row(scan.faces()(h.face, k));
        s2 += h.barycentric(k) * (pk.transpose() - h.point).squaredNorm();
        longest2 = std::max(longest2, (pk - scan.vertices().row(scan.faces()(h.face, (k + 1) % 3))).squaredNorm());
      }
      const double kv = (*curvature)(i);
      if (kv * kv * longest2 <= o.chord_lift_max_bend * o.chord_lift_max_bend) q[static_cast<size_t>(i)] += o.chord_lift * 0.5 * kv * s2 * mn;
    }
    trust[static_cast<size_t>(i)] = scan.weight_at(h);
    n[static_cast<size_t>(i)] = sn;
    ok[static_cast<size_t>(i)] = 1;
  });
  // The scan may be wound the other way round: take the orientation the majority agrees on, then
  // reject pairs facing the other way (the far wall of a nostril, the inside of a lip).
  {
    const double orientation = majority_orientation(dots, ok);
    for (int i = 0; i < nv; ++i)
      if (ok[static_cast<size_t>(i)] && orientation * dots[static_cast<size_t>(i)] < cos_max) ok[static_cast<size_t>(i)] = 0;
  }
  std::vector<double> absr;
  for (int i = 0; i < nv; ++i) {
    if (!ok[static_cast<size_t>(i)]) continue;
    const Eigen::Vector3d x = X.row(i).transpose();
    const double r = n[static_cast<size_t>(i)].dot(x - q[static_cast<size_t>(i)]);
    c.residual(i) = r;
    absr.push_back(std::abs(r));
  }
  c.num_valid = static_cast<int>(absr.size());
  c.robust_sigma = std::max(o.min_robust_scale_mm / o.robust_scale_factor, 1.4826 * median_of(std::move(absr)));
  const double scale = std::max(o.min_robust_scale_mm, o.robust_scale_factor * c.robust_sigma);
  double wsum = 0, wr2 = 0;
  for (int i = 0; i < nv; ++i) {
    if (!ok[static_cast<size_t>(i)]) continue;
    const Eigen::Vector3d x = X.row(i).transpose();
    const double r = c.residual(i);
    const double u = r / scale;
    const double w = trust[static_cast<size_t>(i)] / (1.0 + u * u);  // Cauchy, times the scan's trust there
    c.weight(i) = w;
    const Eigen::Vector3d on_plane = x - r * n[static_cast<size_t>(i)];
    c.target.row(i) = ((1.0 - o.point_to_point) * on_plane + o.point_to_point * q[static_cast<size_t>(i)]).transpose();
    wsum += w;
    wr2 += w * r * r;
  }
  c.weighted_rms = wsum > 0 ? std::sqrt(wr2 / wsum) : 0.0;
  return c;
}

ScanToModel find_scan_to_model(const RowMatrix3d& X, const RowMatrix3i& F, const RowMatrix3d& P, const RowMatrix3d& NP,
                               const Eigen::VectorXd& areas, const std::vector<bool>& usable, const CorrespondenceOptions& o,
                               int threads) {
  return find_scan_to_model(MeshSurface(X, F), P, NP, areas, usable, o, threads);
}

ScanToModel find_scan_to_model(const MeshSurface& model, const RowMatrix3d& P, const RowMatrix3d& NP, const Eigen::VectorXd& areas,
                               const std::vector<bool>& usable, const CorrespondenceOptions& o, int threads,
                               ClosestPointCache* cache, const std::vector<bool>* facing_vertices, const Eigen::VectorXd* curvature) {
  ScanToModel out;
  const RowMatrix3i& F = model.faces();
  const int np = static_cast<int>(P.rows());
  check_curvature(curvature, model.vertices().rows(), "find_scan_to_model");
  if (cache) model.prepare_cache(*cache, static_cast<size_t>(np));
  const double cos_max = std::cos(o.max_normal_angle_deg * M_PI / 180.0);
  std::vector<SurfaceHit> hits(static_cast<size_t>(np));
  std::vector<Eigen::Vector3d> normals(static_cast<size_t>(np));  // the model's normal at each hit
  std::vector<double> dots(static_cast<size_t>(np), 0.0), r(static_cast<size_t>(np), 0.0);
  std::vector<char> ok(static_cast<size_t>(np), 0), retry(static_cast<size_t>(np), 0), refound(static_cast<size_t>(np), 0);
  parallel_for(np, threads, [&](int i) {
    if (!usable.empty() && !usable[static_cast<size_t>(i)]) return;
    const Eigen::Vector3d p = P.row(i).transpose();
    const SurfaceHit h = cache ? model.closest(p, o.max_distance_mm, *cache, static_cast<size_t>(i)) : model.closest(p, o.max_distance_mm);
    if (!h.valid()) return;
    if (o.reject_border && model.on_border(h)) {
      hits[static_cast<size_t>(i)] = h;
      retry[static_cast<size_t>(i)] = 1;
      return;
    }
    const Eigen::Vector3d mn = model.normal_at(h);
    dots[static_cast<size_t>(i)] = NP.row(i).squaredNorm() > 0.5 ? mn.dot(NP.row(i).transpose()) : 1.0;
    r[static_cast<size_t>(i)] = mn.dot(h.point - p);
    hits[static_cast<size_t>(i)] = h;
    normals[static_cast<size_t>(i)] = mn;
    ok[static_cast<size_t>(i)] = 1;
  });
  // The model's chords (CorrespondenceOptions::model_chord_lift): each pair's residual to the skin
  // through its triangle's corners rather than to the flat triangle.
  std::vector<double> lift(static_cast<size_t>(np), 0.0);
  if (o.model_chord_lift > 0 && curvature && curvature->size() > 0) {
    const RowMatrix3d& X = model.vertices();
    parallel_for(np, threads, [&](int i) {
      const size_t k = static_cast<size_t>(i);
      if (!ok[k]) return;
      const SurfaceHit& h = hits[k];
      double s2 = 0, longest2 = 0, kv = 0;
      for (int c = 0; c < 3; ++c) {
        const int v = F(h.face, c);
        s2 += h.barycentric(c) * (X.row(v).transpose() - h.point).squaredNorm();
        longest2 = std::max(longest2, (X.row(v) - X.row(F(h.face, (c + 1) % 3))).squaredNorm());
        kv += h.barycentric(c) * (*curvature)(v);
      }
      if (kv * kv * longest2 <= o.chord_lift_max_bend * o.chord_lift_max_bend) {
        lift[k] = o.model_chord_lift * 0.5 * kv * s2;
        r[k] += lift[k];
      }
    });
  }
  std::vector<double> absr;
  const double orientation = majority_orientation(dots, ok);
  if (o.facing_search) {
    parallel_for(np, threads, [&](int i) {
      const size_t k = static_cast<size_t>(i);
      // Searched again: a pair facing away, or a point whose closest model point is on the border
      // (unusable points and points with no model within reach have neither).
      const bool away = ok[k] && orientation * dots[k] < cos_max;
      if (!(away || retry[k]) || NP.row(i).squaredNorm() < 0.5) return;
      if (facing_vertices && !facing_vertices->empty()) {
        const SurfaceHit& first = hits[k];
        bool near = false;
        for (int c = 0; c < 3; ++c) near = near || (*facing_vertices)[static_cast<size_t>(F(first.face, c))];
        if (!near) return;
      }
      const Eigen::Vector3d p = P.row(i).transpose();
      const Eigen::Vector3d n = orientation * NP.row(i).transpose();
      const SurfaceHit h = model.closest_facing(p, n, cos_max, o.max_distance_mm);
      if (!h.valid() || (o.reject_border && model.on_border(h))) return;
      const Eigen::Vector3d mn = model.normal_at(h);
      dots[k] = mn.dot(NP.row(i).transpose());
      r[k] = mn.dot(h.point - p);
      lift[k] = 0.0;
      hits[k] = h;
      normals[k] = mn;
      ok[k] = 1;
      refound[k] = 1;
    });
  }
  for (int i = 0; i < np; ++i) {
    if (ok[static_cast<size_t>(i)] && orientation * dots[static_cast<size_t>(i)] < cos_max) ok[static_cast<size_t>(i)] = 0;
    if (ok[static_cast<size_t>(i)]) absr.push_back(std::abs(r[static_cast<size_t>(i)]));
  }
  out.constraints.reserve(absr.size());
  const double spread = absr.empty() ? 0.0 : 1.4826 * median_of(std::move(absr));
  const double sigma = std::max(o.min_robust_scale_mm / o.robust_scale_factor, spread);
  const double scale = std::max(o.min_robust_scale_mm, o.robust_scale_factor * sigma);
  double wsum = 0, wr2 = 0;
  for (int i = 0; i < np; ++i) {
    if (!ok[static_cast<size_t>(i)]) continue;
    const SurfaceHit& h = hits[static_cast<size_t>(i)];
    const double ri = r[static_cast<size_t>(i)];
    const double u = ri / scale;
    const double w = 1.0 / (1.0 + u * u);
    BaryConstraint c;
    for (int k = 0; k < 3; ++k) {
      c.v[k] = F(h.face, k);
      c.b[k] = h.barycentric(k);
    }
    c.face = h.face;
    const Eigen::Vector3d& mn = normals[static_cast<size_t>(i)];
    const Eigen::Vector3d on_plane = h.point - ri * mn;
    // A pair of the facing search pulls point to point: its scan point lies past the edge of the
    // skin it found (a lid's rim), where that skin's tangent plane is not the scan's surface.
    const double p2p = refound[static_cast<size_t>(i)] ? 1.0 : o.point_to_point;
    c.target = (1.0 - p2p) * on_plane + p2p * (P.row(i).transpose() - lift[static_cast<size_t>(i)] * mn);
    c.weight = w * areas(i);
    out.constraints.push_back(c);
    wsum += w;
    wr2 += w * ri * ri;
  }
  out.num_valid = static_cast<int>(out.constraints.size());
  out.weighted_rms = wsum > 0 ? std::sqrt(wr2 / wsum) : 0.0;
  out.robust_sigma = spread;
  return out;
}

std::vector<double> distance_to_openings(const RowMatrix3d& V, const RowMatrix3i& F, const std::function<bool(int)>& rim) {
  const int nv = static_cast<int>(V.rows());
  const std::vector<bool> outer = longest_border_loop(nv, F);
  const std::vector<bool> border = boundary_vertices(nv, F);
  std::vector<int> openings;
  for (int v = 0; v < nv; ++v)
    if (border[static_cast<size_t>(v)] && !outer[static_cast<size_t>(v)] && (!rim || rim(v))) openings.push_back(v);
  if (openings.empty()) return {};
  RowMatrix3d P(static_cast<Eigen::Index>(openings.size()), 3);
  for (size_t k = 0; k < openings.size(); ++k) P.row(static_cast<Eigen::Index>(k)) = V.row(openings[k]);
  const KdTree tree(P);
  std::vector<double> out(static_cast<size_t>(nv));
  for (int v = 0; v < nv; ++v) {
    double d2 = 0;
    tree.nearest(V.row(v).transpose(), &d2);
    out[static_cast<size_t>(v)] = std::sqrt(d2);
  }
  return out;
}

std::vector<bool> near_openings(const RowMatrix3d& V, const RowMatrix3i& F, double reach_mm) {
  std::vector<bool> out(static_cast<size_t>(V.rows()), false);
  if (!(reach_mm > 0)) return out;
  const std::vector<double> d = distance_to_openings(V, F);
  for (size_t v = 0; v < d.size(); ++v) out[v] = d[v] <= reach_mm;
  return out;
}

FieldSolver::FieldSolver(const RowMatrix3d& rest, const RowMatrix3i& F, double membrane) : membrane_(membrane) {
  if (!(membrane >= 0.0) || !std::isfinite(membrane)) throw InvalidInputError("FieldSolver: membrane weight must be finite and >= 0");
  const SparseMatrix L = cotangent_laplacian(rest, F);
  mass_ = superpose::vertex_areas(rest, F);
  const double mean_area = mass_.sum() / std::max<Eigen::Index>(1, mass_.size());
  Eigen::VectorXd inv(mass_.size());
  for (Eigen::Index i = 0; i < mass_.size(); ++i) inv(i) = 1.0 / std::max(mass_(i), 1e-6 * mean_area);
  const SparseMatrix K = SparseMatrix(L.transpose() * inv.asDiagonal() * L);
  L_ = L;
  rest_ = rest;
  LP_ = L_ * rest_;
  const SparseMatrix S = SparseMatrix(-L);
  SparseMatrix I(K.rows(), K.cols());
  I.setIdentity();
  // The union of the patterns with explicit entries; K and S are stored on it so that their value
  // arrays run in step with the assembled matrix's.
  pattern_ = SparseMatrix(K + S + I);
  pattern_.makeCompressed();
  auto on_pattern = [&](const SparseMatrix& X) {
    SparseMatrix out = pattern_;
    for (int k = 0; k < out.outerSize(); ++k) {
      SparseMatrix::InnerIterator xi(X, k);
      for (SparseMatrix::InnerIterator it(out, k); it; ++it) {
        while (xi && xi.row() < it.row()) ++xi;
        it.valueRef() = (xi && xi.row() == it.row()) ? xi.value() : 0.0;
      }
    }
    return out;
  };
  K_ = on_pattern(K);
  S_ = on_pattern(S);
  K_.makeCompressed();  // regulariser() walks their value arrays in step
  S_.makeCompressed();
  // Every corner pair of a face is an entry of S (cotangent_laplacian emits each face's edges and
  // corners, zero weights too), so these lookups find entries and never insert one.
  F_ = F;
  face_slots_.resize(static_cast<size_t>(F.rows()));
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k)
        face_slots_[static_cast<size_t>(f)][static_cast<size_t>(3 * j + k)] =
            static_cast<int>(&pattern_.coeffRef(F(f, j), F(f, k)) - pattern_.valuePtr());
  // The fill-reducing order of the whole pattern, once: nested dissection (METIS through
  // CHOLMOD), else CHOLMOD's default. A support's factorisation uses the order induced on its
  // vertices; a separator of the mesh still separates the part of it inside a support, so the
  // fill stays low without ordering every support afresh (ordering took 200 ms a support with
  // METIS on the 32k template, AMD gave 30 % more factorisation work there).
  rank_.assign(static_cast<size_t>(pattern_.rows()), 0);
  if (pattern_.rows() > 0) {
    cholmod_common c;
    cholmod_start(&c);
    c.print = 0;
    c.nmethods = 1;
    c.method[0].ordering = CHOLMOD_METIS;
    c.postorder = 1;
    cholmod_sparse m = lower_view(pattern_);
    cholmod_factor* f = cholmod_analyze(&m, &c);
    if (!f || c.status != CHOLMOD_OK) {
      if (f) cholmod_free_factor(&f, &c);
      c.nmethods = 0;  // CHOLMOD's default choice (AMD, and others when it fills badly)
      f = cholmod_analyze(&m, &c);
    }
    if (!f) {
      cholmod_finish(&c);
      throw SolverError("field solve: CHOLMOD could not order the template's system");
    }
    const int* perm = static_cast<const int*>(f->Perm);
    for (int k = 0; k < static_cast<int>(f->n); ++k) rank_[static_cast<size_t>(perm[k])] = k;
    cholmod_free_factor(&f, &c);
    cholmod_finish(&c);
  }
}

// Simplicial LL' Cholesky with a given fill-reducing order (CHOLMOD). Simplicial, not
// supernodal: these systems are banded and small (a support of a few thousand vertices), where
// supernodal BLAS calls on tiny blocks cost more than they save. Measured on ict-dev (factorise +
// CG + back-substitute, thread-s): supernodal 24.5, simplicial LLT 15.8, simplicial LDLT 19.0,
// Eigen SimplicialLLT (AMD) 23.8; CHOLMOD's own choice per system (supernodal_switch 40) 20.6
// against 14.3, and on the 32k template 138.5 against 127.2.
struct FieldSolver::Workspace::Factor {
  cholmod_common common;
  cholmod_factor* L = nullptr;
  Factor() {
    cholmod_start(&common);
    common.supernodal = CHOLMOD_SIMPLICIAL;
    common.final_asis = 0;
    common.final_ll = 1;
    common.nmethods = 1;
    common.method[0].ordering = CHOLMOD_GIVEN;
    common.postorder = 1;
    common.print = 0;
  }
  ~Factor() {
    if (L) cholmod_free_factor(&L, &common);
    cholmod_finish(&common);
  }
  Factor(const Factor&) = delete;
  Factor& operator=(const Factor&) = delete;
  void analyse(const SparseMatrix& A, std::vector<int>& order) {
    if (L) cholmod_free_factor(&L, &common);
    cholmod_sparse m = lower_view(A);
    L = cholmod_analyze_p(&m, order.data(), nullptr, 0, &common);
    if (!L) throw SolverError("field solve: CHOLMOD could not analyse the system");
  }
  bool factorise(const SparseMatrix& A) {
    cholmod_sparse m = lower_view(A);
    return cholmod_factorize(&m, L, &common) && common.status == CHOLMOD_OK && L->minor == L->n;
  }
  Eigen::MatrixXd solve(const Eigen::MatrixXd& b) {
    // A view, not a copy (this runs for every CG step); CHOLMOD only reads the right-hand side.
    cholmod_dense rhs = Eigen::viewAsCholmod(const_cast<Eigen::MatrixXd&>(b));
    cholmod_dense* x = cholmod_solve(CHOLMOD_A, L, &rhs, &common);
    if (!x) throw SolverError("field solve: CHOLMOD could not solve the system");
    Eigen::MatrixXd out = Eigen::Map<Eigen::MatrixXd>(static_cast<double*>(x->x), b.rows(), b.cols());
    cholmod_free_dense(&x, &common);
    return out;
  }
};
FieldSolver::Workspace::Workspace() = default;
FieldSolver::Workspace::~Workspace() = default;
FieldSolver::Workspace::Workspace(Workspace&&) noexcept = default;
FieldSolver::Workspace& FieldSolver::Workspace::operator=(Workspace&&) noexcept = default;

RowMatrix3d FieldSolver::solve(const std::vector<FieldData>& data, double smoothness_length_mm,
                               const Eigen::VectorXd& magnitude) const {
  Workspace w;
  return solve(data, smoothness_length_mm, magnitude, w);
}

RowMatrix3d FieldSolver::solve(const std::vector<FieldData>& data, double smoothness_length_mm, const Eigen::VectorXd& magnitude,
                               Workspace& ws) const {
  return solve(data, smoothness_length_mm, magnitude, ws, {});
}

void FieldSolver::assemble(const std::vector<FieldData>& data, double smoothness_length_mm, const Eigen::VectorXd& magnitude,
                           const std::vector<int>& support, SparseMatrix& A, Eigen::MatrixXd& b, Workspace* ws,
                           const RowMatrix3d* regulariser_rhs) const {
  const int nv = num_vertices();
  const bool restricted = !support.empty() && static_cast<int>(support.size()) < nv;
  // Local index of each vertex in the unknowns (-1: held at zero).
  std::vector<int> local(static_cast<size_t>(nv), -1);
  if (restricted) {
    for (size_t j = 0; j < support.size(); ++j) local[static_cast<size_t>(support[j])] = static_cast<int>(j);
  } else {
    for (int i = 0; i < nv; ++i) local[static_cast<size_t>(i)] = i;
  }
  const int nu = restricted ? static_cast<int>(support.size()) : nv;
  Workspace scratch;
  Workspace& work = ws ? *ws : scratch;
  const double lambda = std::pow(smoothness_length_mm, 4);
  Eigen::VectorXd diag = Eigen::VectorXd::Zero(nv);
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(nv, 3);
  for (const FieldData& d : data) {
    const double a = d.coefficient;
    if (d.correspondences) {
      const Correspondences& c = *d.correspondences;
      for (int i = 0; i < nv; ++i) {
        const double w = c.weight(i) * mass_(i);
        if (w <= 0) continue;
        diag(i) += a * a * w;
        rhs.row(i) += a * w * (c.target.row(i) - d.base->row(i));
      }
    }
    for (const PointConstraint& p : d.points) {
      diag(p.vertex) += a * a * p.weight;
      rhs.row(p.vertex) += a * p.weight * (p.position.transpose() - d.base->row(p.vertex));
    }
    if (d.scan_to_model)
      for (const BaryConstraint& c : d.scan_to_model->constraints) {
        Eigen::RowVector3d xb = Eigen::RowVector3d::Zero();
        for (int j = 0; j < 3; ++j) xb += c.b[j] * d.base->row(c.v[j]);
        const Eigen::RowVector3d res = c.target.transpose() - xb;
        for (int j = 0; j < 3; ++j) rhs.row(c.v[j]) += a * c.weight * c.b[j] * res;
      }
  }
  for (int i = 0; i < nv; ++i) diag(i) += (magnitude.size() == 1 ? magnitude(0) : magnitude(i)) * mass_(i);
  if (regulariser_rhs) rhs += *regulariser_rhs;
  // Assemble lambda K + kappa S + diag (+ the scan-to-model couplings) over the unknowns.
  const double kappa = membrane_ * smoothness_length_mm * smoothness_length_mm;
  if (!restricted) {
    A = pattern_;
    const double* kv = K_.valuePtr();
    const double* sv = S_.valuePtr();
    for (int k = 0; k < A.outerSize(); ++k)
      for (SparseMatrix::InnerIterator it(A, k); it; ++it) {
        const Eigen::Index n = &it.valueRef() - A.valuePtr();
        double v = lambda * kv[n] + kappa * sv[n];
        if (it.row() == it.col()) v += diag(it.row());
        it.valueRef() = v;
      }
  } else {
    // The regulariser's pattern restricted to the support, built once per support and kept in the
    // workspace (each column's rows stay in K_'s order: `local` keeps the vertex order), then
    // filled by a value copy as the full pattern is.
    if (work.pattern_support != support || work.restricted_pattern.rows() != nu) {
      SparseMatrix P(nu, nu);
      P.reserve(static_cast<Eigen::Index>(nu) * 20);
      work.restricted_source.clear();
      for (int j = 0; j < nu; ++j) {
        P.startVec(j);
        for (SparseMatrix::InnerIterator it(K_, support[static_cast<size_t>(j)]); it; ++it) {
          const int r = local[static_cast<size_t>(it.row())];
          if (r < 0) continue;
          P.insertBack(r, j) = 0.0;
          work.restricted_source.push_back(&it.value() - K_.valuePtr());
        }
      }
      P.finalize();
      work.restricted_pattern = std::move(P);
      work.pattern_support = support;
      work.restricted_slot.assign(static_cast<size_t>(pattern_.nonZeros()), -1);
      for (size_t n = 0; n < work.restricted_source.size(); ++n)
        work.restricted_slot[static_cast<size_t>(work.restricted_source[n])] = static_cast<int>(n);
    }
    A = work.restricted_pattern;
    const double* kv = K_.valuePtr();
    const double* sv = S_.valuePtr();
    double* av = A.valuePtr();
    for (int j = 0; j < nu; ++j)
      for (Eigen::Index n = A.outerIndexPtr()[j]; n < A.outerIndexPtr()[j + 1]; ++n) {
        const Eigen::Index src = work.restricted_source[static_cast<size_t>(n)];
        double v = lambda * kv[src] + kappa * sv[src];
        if (A.innerIndexPtr()[n] == j) v += diag(support[static_cast<size_t>(j)]);
        av[n] = v;
      }
  }
  // The scan-to-model couplings, at their face's slots where the pair names a face of F (each slot
  // gets the same additions in the same order as a lookup would give it), else looked up.
  const std::vector<int>& slot_map = work.restricted_slot;  // built with the restricted pattern above
  double* const values = A.valuePtr();
  for (const FieldData& d : data) {
    if (!d.scan_to_model) continue;
    const double a2 = d.coefficient * d.coefficient;
    for (const BaryConstraint& c : d.scan_to_model->constraints) {
      const bool known = c.face >= 0 && c.face < F_.rows() && F_(c.face, 0) == c.v[0] && F_(c.face, 1) == c.v[1] &&
                         F_(c.face, 2) == c.v[2];
      for (int j = 0; j < 3; ++j) {
        const int r = local[static_cast<size_t>(c.v[j])];
        if (r < 0) continue;
        for (int k = 0; k < 3; ++k) {
          const int q = local[static_cast<size_t>(c.v[k])];
          if (q < 0) continue;
          const double v = a2 * c.weight * c.b[j] * c.b[k];
          if (known) {
            const int full = face_slots_[static_cast<size_t>(c.face)][static_cast<size_t>(3 * j + k)];
            values[restricted ? slot_map[static_cast<size_t>(full)] : full] += v;
          } else {
            A.coeffRef(r, q) += v;
          }
        }
      }
    }
  }
  b.resize(nu, 3);
  for (int i = 0; i < nv; ++i)
    if (local[static_cast<size_t>(i)] >= 0) b.row(local[static_cast<size_t>(i)]) = rhs.row(i);
}

RowMatrix3d FieldSolver::solve(const std::vector<FieldData>& data, double smoothness_length_mm, const Eigen::VectorXd& magnitude,
                               Workspace& ws, const std::vector<int>& support, const RowMatrix3d* regulariser_rhs) const {
  const auto t_start = std::chrono::steady_clock::now();
  const int nv = num_vertices();
  const bool restricted = !support.empty() && static_cast<int>(support.size()) < nv;
  SparseMatrix A;
  Eigen::MatrixXd b;
  assemble(data, smoothness_length_mm, magnitude, restricted ? support : std::vector<int>{}, A, b, &ws, regulariser_rhs);
  const auto t_assembled = std::chrono::steady_clock::now();
  ws.seconds_assemble += std::chrono::duration<double>(t_assembled - t_start).count();
  if (!ws.factor) ws.factor = std::make_unique<Workspace::Factor>();
  auto& factor = *ws.factor;
  const std::vector<int> key = restricted ? support : std::vector<int>{};
  Eigen::MatrixXd x;
  bool solved = false;
  // Between ICP iterations of one smoothing level only the data weights change: the last
  // factorisation preconditions conjugate gradients from the last solution, which usually
  // converge in a few back-substitutions; otherwise (or when they do not) factorise afresh.
  if (ws.reuse_tolerance > 0 && ws.analysed && ws.support == key && ws.factored_smoothness == smoothness_length_mm &&
      ws.last_solution.rows() == A.rows()) {
    x = ws.last_solution;
    Eigen::MatrixXd r = b - A * x;
    const Eigen::ArrayXd bnorm = b.colwise().norm().transpose().array().max(1e-300);
    const auto converged = [&] { return (r.colwise().norm().transpose().array() / bnorm <= ws.reuse_tolerance).all(); };
    // Each residual is tested before it is preconditioned: a back-substitution is made only for
    // a step that will be taken.
    solved = converged();
    if (!solved && ws.reuse_max_iterations > 0) {
      Eigen::MatrixXd z = factor.solve(r);
      ++ws.back_substitutions;
      Eigen::MatrixXd p = z;
      Eigen::ArrayXd rz = (r.array() * z.array()).colwise().sum().transpose();
      for (int k = 0; k < ws.reuse_max_iterations; ++k) {
        const Eigen::MatrixXd Ap = A * p;
        const Eigen::ArrayXd pAp = (p.array() * Ap.array()).colwise().sum().transpose();
        for (int c = 0; c < 3; ++c) {
          if (!(pAp(c) > 0)) continue;
          const double alpha = rz(c) / pAp(c);
          x.col(c) += alpha * p.col(c);
          r.col(c) -= alpha * Ap.col(c);
        }
        solved = converged();
        if (solved || k + 1 == ws.reuse_max_iterations) break;
        z = factor.solve(r);
        ++ws.back_substitutions;
        const Eigen::ArrayXd rz_new = (r.array() * z.array()).colwise().sum().transpose();
        for (int c = 0; c < 3; ++c) p.col(c) = z.col(c) + (rz(c) > 0 ? rz_new(c) / rz(c) : 0.0) * p.col(c);
        rz = rz_new;
      }
    }
    if (solved) ++ws.solves_reused;
  }
  if (!solved) {
    if (!ws.analysed || ws.support != key) {
      // The unknowns in the order the whole mesh's ordering induces on them.
      std::vector<int> order(static_cast<size_t>(A.rows()));
      std::iota(order.begin(), order.end(), 0);
      auto vertex = [&](int j) { return restricted ? support[static_cast<size_t>(j)] : j; };
      std::sort(order.begin(), order.end(), [&](int p, int q) { return rank_[static_cast<size_t>(vertex(p))] < rank_[static_cast<size_t>(vertex(q))]; });
      factor.analyse(A, order);
      ws.analysed = true;
      ws.support = key;
    }
    if (!factor.factorise(A))
      throw SolverError("field solve: the system is not positive definite (no data and no magnitude prior?)");
    x = factor.solve(b);
    ++ws.back_substitutions;
    ws.factored_smoothness = smoothness_length_mm;
    ++ws.solves_factorised;
  }
  ws.last_solution = x;
  ws.seconds_factorise += std::chrono::duration<double>(std::chrono::steady_clock::now() - t_assembled).count();
  RowMatrix3d out = RowMatrix3d::Zero(nv, 3);
  if (restricted) {
    for (size_t j = 0; j < support.size(); ++j) out.row(support[j]) = x.row(static_cast<Eigen::Index>(j));
  } else {
    out = x;
  }
  return out;
}

namespace {
// The rotation nearest to C (maximising trace(R^T C), as Kabsch's with the reflection fixed):
// R = sum_k u_k v_k^T over C^T C = V diag(lambda) V^T, u_k = C v_k / sqrt(lambda_k), and the
// smallest direction's u completed by a cross product (a one-ring's edges are nearly coplanar, so C
// is close to rank 2 and that direction carries no information of its own). The eigen
// decomposition of a 3x3 in closed form is an order of magnitude faster than a Jacobi SVD, which
// took a third of the field fits' solve time.
Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& C) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
  es.computeDirect(C.transpose() * C);
  const Eigen::Vector3d lambda = es.eigenvalues();  // ascending
  if (!(lambda(1) > 1e-12 * std::max(lambda(2), 1e-300)) || !lambda.allFinite()) return Eigen::Matrix3d::Identity();
  const Eigen::Vector3d v1 = es.eigenvectors().col(1).normalized(), v2 = es.eigenvectors().col(2).normalized();
  const Eigen::Vector3d v0 = v1.cross(v2);
  const Eigen::Vector3d u2 = (C * v2).normalized(), u1raw = C * v1;
  const Eigen::Vector3d u1 = (u1raw - u1raw.dot(u2) * u2).normalized();
  const Eigen::Vector3d u0 = u1.cross(u2);
  const Eigen::Matrix3d R = u0 * v0.transpose() + u1 * v1.transpose() + u2 * v2.transpose();
  return R.allFinite() ? R : Eigen::Matrix3d::Identity();
}
}  // namespace

RowMatrix3d FieldSolver::rotated_membrane_rhs(const RowMatrix3d& D, double smoothness_length_mm, Rotations* rotations) const {
  const int nv = num_vertices();
  RowMatrix3d out = RowMatrix3d::Zero(nv, 3);
  std::vector<Eigen::Matrix3d> R(static_cast<size_t>(nv), Eigen::Matrix3d::Identity());
  const double kappa = membrane_ * smoothness_length_mm * smoothness_length_mm;
  if (!(kappa > 0)) {  // no membrane term: nothing for the rotations to act on
    if (rotations) rotations->R = std::move(R);
    return out;
  }
  std::vector<char> turned(static_cast<size_t>(nv), 0);
  // Local step: each vertex's rotation from its rest one-ring to the deformed one (weights |w_ij|:
  // the cotangent weights of obtuse triangles are negative). A one-ring that did not move keeps I.
  for (int i = 0; i < nv; ++i) {
    bool moved = D.row(i).squaredNorm() > 0;
    for (SparseMatrix::InnerIterator it(L_, i); it && !moved; ++it) moved = D.row(it.row()).squaredNorm() > 0;
    if (!moved) continue;
    Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
    for (SparseMatrix::InnerIterator it(L_, i); it; ++it) {
      const Eigen::Index j = it.row();
      if (j == i) continue;
      const Eigen::RowVector3d e = rest_.row(i) - rest_.row(j);
      C += std::abs(it.value()) * (e + D.row(i) - D.row(j)).transpose() * e;
    }
    R[static_cast<size_t>(i)] = nearest_rotation(C);
    turned[static_cast<size_t>(i)] = 1;
  }
  // Global step's right-hand side: the half-gradient of the term is
  //   (S D)_k - sum_j w_kj ((R_k + R_j)/2 - I)(p_k - p_j)
  //   = (S D)_k + 1/2 (R_k - I)(L P)_k - 1/2 sum_j w_kj (R_j - I)(p_k - p_j)
  // ((L P)_k = sum_j w_kj (p_j - p_k)); the right-hand side gets the negated rotation terms.
  {
    for (int k = 0; k < nv; ++k) {
      // Only a turned vertex or a turned neighbour contributes (a vertex next to a turned one is
      // itself turned unless its ring has no motion at all, so the test is cheap).
      bool any = turned[static_cast<size_t>(k)] != 0;
      for (SparseMatrix::InnerIterator it(L_, k); it && !any; ++it) any = turned[static_cast<size_t>(it.row())] != 0;
      if (!any) continue;
      const Eigen::Matrix3d& Rk = R[static_cast<size_t>(k)];
      Eigen::Vector3d acc = -0.5 * (Rk * LP_.row(k).transpose() - LP_.row(k).transpose());
      for (SparseMatrix::InnerIterator it(L_, k); it; ++it) {
        const Eigen::Index j = it.row();
        if (j == k || !turned[static_cast<size_t>(j)]) continue;
        const Eigen::Vector3d e = (rest_.row(k) - rest_.row(j)).transpose();
        acc += 0.5 * it.value() * (R[static_cast<size_t>(j)] * e - e);
      }
      out.row(k) = kappa * acc.transpose();
    }
  }
  if (rotations) rotations->R = std::move(R);
  return out;
}

RowMatrix3d FieldSolver::membrane_times(const RowMatrix3d& D, double smoothness_length_mm, const std::vector<double>& share) const {
  const double kappa = membrane_ * smoothness_length_mm * smoothness_length_mm;
  RowMatrix3d out = RowMatrix3d::Zero(D.rows(), 3);
  if (kappa <= 0) return out;
  // (S D)_i = sum_j w_ij (d_i - d_j): L_ holds the cotangent weights w_ij off its diagonal.
  for (int i = 0; i < num_vertices(); ++i)
    for (SparseMatrix::InnerIterator it(L_, i); it; ++it) {
      const Eigen::Index j = it.row();
      if (j == i) continue;
      const double f = share.empty() ? 1.0 : std::min(share[static_cast<size_t>(i)], share[static_cast<size_t>(j)]);
      if (f <= 0) continue;
      out.row(i) += kappa * f * it.value() * (D.row(i) - D.row(j));
    }
  return out;
}

RowMatrix3d FieldSolver::continue_field(const RowMatrix3d& D, const std::vector<bool>& unknown, double smoothness_length_mm) const {
  const int nv = num_vertices();
  if (D.rows() != nv || unknown.size() != static_cast<size_t>(nv))
    throw SolverError("continue_field: a field of " + std::to_string(D.rows()) + " rows and a mask of " + std::to_string(unknown.size()) +
                      " vertices for a template of " + std::to_string(nv));
  std::vector<int> slot(static_cast<size_t>(nv), -1);
  int nu = 0;
  for (int v = 0; v < nv; ++v)
    if (unknown[static_cast<size_t>(v)]) slot[static_cast<size_t>(v)] = nu++;
  if (nu == 0) return D;
  const double l2 = smoothness_length_mm * smoothness_length_mm;
  const SparseMatrix A = l2 * l2 * K_ + membrane_ * l2 * S_;
  std::vector<Eigen::Triplet<double>> t;
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(nu, 3);
  double largest = 0;
  for (Eigen::Index col = 0; col < A.outerSize(); ++col)
    for (SparseMatrix::InnerIterator it(A, col); it; ++it) {
      const int i = slot[static_cast<size_t>(it.row())];
      if (i < 0) continue;
      const int j = slot[static_cast<size_t>(it.col())];
      if (j >= 0) {
        t.emplace_back(i, j, it.value());
        if (i == j) largest = std::max(largest, it.value());
      } else {
        rhs.row(i) -= it.value() * D.row(it.col());
      }
    }
  // A vanishing magnitude keeps the system definite where unknown skin touches no held vertex.
  for (int i = 0; i < nu; ++i) t.emplace_back(i, i, 1e-12 * std::max(largest, 1e-300));
  SparseMatrix Auu(nu, nu);
  Auu.setFromTriplets(t.begin(), t.end());
  Eigen::SimplicialLDLT<SparseMatrix> ldlt(Auu);
  if (ldlt.info() != Eigen::Success) throw SolverError("continue_field: the regulariser's system over the unknown skin could not be factorised");
  const Eigen::MatrixXd x = ldlt.solve(rhs);
  RowMatrix3d out = D;
  for (int v = 0; v < nv; ++v)
    if (slot[static_cast<size_t>(v)] >= 0) out.row(v) = x.row(slot[static_cast<size_t>(v)]);
  return out;
}

double FieldSolver::regulariser(const RowMatrix3d& D, double smoothness_length_mm, const Eigen::VectorXd& magnitude,
                                const Rotations* rotations) const {
  const double lambda = std::pow(smoothness_length_mm, 4);
  const double kappa = membrane_ * smoothness_length_mm * smoothness_length_mm;
  const bool rotated = rotations && rotations->R.size() == static_cast<size_t>(num_vertices());
  double e = 0;
  // One pass over the shared pattern for both operators and all three coordinates, skipping the
  // columns where the field is zero (a field on a local support is zero over most of the face):
  // sum_ij (lambda K_ij + kappa S_ij) d_i . d_j.
  const double kappa_here = rotated ? 0.0 : kappa;
  const double* kv = K_.valuePtr();
  const double* sv = S_.valuePtr();
  const auto* outer = K_.outerIndexPtr();
  const auto* inner = K_.innerIndexPtr();
  for (Eigen::Index j = 0; j < K_.outerSize(); ++j) {
    const Eigen::RowVector3d dj = D.row(j);
    if (dj.squaredNorm() == 0.0) continue;
    double col = 0;
    for (auto q = outer[j]; q < outer[j + 1]; ++q) col += (lambda * kv[q] + kappa_here * sv[q]) * D.row(inner[q]).dot(dj);
    e += col;
  }
  if (kappa > 0 && rotated)
    for (int i = 0; i < num_vertices(); ++i)
      for (SparseMatrix::InnerIterator it(L_, i); it; ++it) {
        const Eigen::Index j = it.row();
        if (j == i) continue;
        const Eigen::RowVector3d e_ij = rest_.row(i) - rest_.row(j);
        const Eigen::RowVector3d a = D.row(i) - D.row(j) - ((rotations->R[static_cast<size_t>(i)] - Eigen::Matrix3d::Identity()) * e_ij.transpose()).transpose();
        e += 0.5 * kappa * it.value() * a.squaredNorm();
      }
  for (int i = 0; i < num_vertices(); ++i)
    e += (magnitude.size() == 1 ? magnitude(0) : magnitude(i)) * mass_(i) * D.row(i).squaredNorm();
  return e;
}

double data_energy(const FieldSolver& solver, const std::vector<FieldData>& data, const RowMatrix3d& D) {
  double e = 0;
  const Eigen::VectorXd& m = solver.vertex_areas();
  for (const FieldData& d : data) {
    if (d.correspondences) {
      const Correspondences& c = *d.correspondences;
      for (int i = 0; i < solver.num_vertices(); ++i) {
        if (c.weight(i) <= 0) continue;
        e += m(i) * c.weight(i) * (d.base->row(i) + d.coefficient * D.row(i) - c.target.row(i)).squaredNorm();
      }
    }
    if (d.scan_to_model)
      for (const BaryConstraint& c : d.scan_to_model->constraints) {
        Eigen::Vector3d xb = Eigen::Vector3d::Zero();
        for (int j = 0; j < 3; ++j) xb += c.b[j] * (d.base->row(c.v[j]) + d.coefficient * D.row(c.v[j])).transpose();
        e += c.weight * (xb - c.target).squaredNorm();
      }
    for (const PointConstraint& p : d.points)
      e += p.weight * (d.base->row(p.vertex).transpose() + d.coefficient * D.row(p.vertex).transpose() - p.position).squaredNorm();
  }
  return e;
}

}  // namespace superpose::solver
