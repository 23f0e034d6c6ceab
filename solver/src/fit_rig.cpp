#include "superpose/solver/fit_rig.hpp"
#include "robust_stats.hpp"
#include "superpose/solver/consistency.hpp"
#include "superpose/solver/validate.hpp"

#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/kdtree.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/mesh/topology.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>

namespace superpose::solver {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Context {
  const Mesh neutral;
  const RigFitOptions& o;
  const FieldSolver solver;
  std::vector<CaptureData>& captures;
  std::vector<std::unique_ptr<MeshSurface>> surfaces;  // aligned scans, neutral frame
  std::vector<Eigen::VectorXd> weights;                // muscle weights per capture
  Rig& rig;
  ActivationPlan plan;
  std::mutex progress_mutex;
  const FitProgress& progress;

  Context(const Mesh& n, const RigFitOptions& opt, std::vector<CaptureData>& caps, Rig& r, const FitProgress& p,
          std::vector<std::unique_ptr<MeshSurface>> s)
      : neutral(n), o(opt), solver(n.V, n.F, opt.field_membrane), captures(caps), surfaces(std::move(s)), rig(r), progress(p),
        edge_mm(n.F.rows() ? mean_edge_length(n.V, n.F) : 1.0) {}
  const double edge_mm;

  // Rings of vertices that cover `mm` on this mesh (at least `min_rings`).
  int rings_for(double mm, int min_rings) const {
    return std::max(min_rings, static_cast<int>(std::ceil(mm / std::max(edge_mm, 1e-9))));
  }

  void say(const std::string& s) {
    if (!progress) return;
    std::lock_guard<std::mutex> lock(progress_mutex);
    progress(s);
  }

  // Aligned scan points for the scan-to-model direction (every scan_to_model_stride-th), per capture.
  struct ScanPoints {
    RowMatrix3d P, N;
    Eigen::VectorXd area;
    std::vector<int> nearest_vertex;  // the neutral's vertex nearest to each point (local supports)
    int stride = 1;                    // each point stands for this many scan vertices
  };
  std::vector<ScanPoints> points;
  // Skin motion along the surface from shape images (RigFitOptions::flow_weight).
  std::unique_ptr<FlowPrior> flow_prior;
  std::vector<FlowTargets> flow_all;         // per capture: every prediction of the flow
  std::vector<char> flow_face;               // per vertex: may take flow targets (RigFitOptions::flow_face_only; empty: all)
  std::vector<FlowTargets> flow;             // ... and those that stand out of its noise (empty: off)
  // Which template skin the scans reach (RigFitOptions::ignore_unobserved): beyond a field's scans
  // the stiff levels' wide search would pair a vertex with some other part of a scan (ict-dev:
  // AU01_L moved a patch at the back of the head by 9 mm, 10 mm from any skin its scan reaches).
  std::vector<char> seen_neutral;            // per vertex: within reach of the neutral scan (empty: off)
  std::vector<std::vector<char>> seen_by;    // per capture, per vertex: within reach of its scan
  std::vector<bool> outer_border;            // the template's longest border loop
  const std::vector<bool> template_border{boundary_vertices(neutral.num_vertices(), neutral.F)};  // every border (mean_curvature)
  const Eigen::VectorXd neutral_curvature{mean_curvature(neutral.V, vertex_normals(neutral.V, neutral.F), neutral.F, template_border)};  // CorrespondenceOptions::chord_lift
  const Eigen::VectorXd neutral_curvature_in_border{curvature_into_border(neutral_curvature, neutral.F, template_border)};  // ... model_chord_lift
  std::vector<bool> facing_region;           // template vertices near its openings (CorrespondenceOptions::facing_reach_mm)
  struct SkinMask {
    std::vector<bool> observed;  // gets data (empty: every vertex)
    std::vector<bool> outside;   // held at zero: beyond the scans at the outer border, or `still` (empty: none)
  };
  // Where a field fitted to `caps` may take data: everywhere but the skin beyond the reach of the
  // neutral scan and of those captures that is connected to the template's outer border (its
  // longest border loop) through such skin: the back of the head and the neck past the scans'
  // trimmed borders. That skin gets no data and a magnitude prior that holds it at zero. Holes
  // enclosed by seen skin keep their data (a capture may see them once the skin has moved), and so
  // do the eye and mouth openings' insides: leaving them out too measured worse (ict-dev captures
  // mean 0.391 against 0.388, novel 0.388 against 0.381). Skin marked `still` (FieldProblem::still)
  // is held the same way.
  // Whether one of `caps`' scans reaches vertex v (seen_by; false when it was not computed).
  bool seen_by_any(const std::vector<size_t>& caps, size_t v) const {
    for (size_t c : caps)
      if (c < seen_by.size() && seen_by[c][v] != 0) return true;
    return false;
  }
  SkinMask skin_mask(const std::vector<size_t>& caps, const std::vector<bool>& still) const {
    SkinMask m;
    if (!seen_neutral.empty()) {
      const size_t nv = seen_neutral.size();
      std::vector<bool> unseen(nv);
      for (size_t v = 0; v < nv; ++v) {
        unseen[v] = seen_neutral[v] == 0 && !seen_by_any(caps, v);
      }
      m.outside = flood_fill(outer_border, unseen, neutral.F);
    }
    if (!still.empty()) {
      if (m.outside.empty()) m.outside.assign(still.size(), false);
      for (size_t v = 0; v < still.size(); ++v) m.outside[v] = m.outside[v] || still[v];
    }
    if (m.outside.empty()) return m;
    m.observed.resize(m.outside.size());
    for (size_t v = 0; v < m.outside.size(); ++v) m.observed[v] = !m.outside[v];
    return m;
  }
  void build_points(size_t c) {
    Mesh m = captures[c].scan.mesh;
    transform_mesh(m, captures[c].pose);
    compute_normals(m);
    const Eigen::VectorXd a = vertex_areas(m.V, m.F);
    const Eigen::VectorXd& trust = surfaces[c]->vertex_weights();  // the scan's rough border rings weigh less
    const int stride = scan_to_model_stride(o, m.num_vertices(), neutral.num_vertices());
    std::vector<int> keep;
    for (int i = 0; i < m.num_vertices(); i += stride) keep.push_back(i);
    ScanPoints sp;
    sp.P.resize(static_cast<Eigen::Index>(keep.size()), 3);
    sp.N.resize(static_cast<Eigen::Index>(keep.size()), 3);
    sp.area.resize(static_cast<Eigen::Index>(keep.size()));
    for (size_t j = 0; j < keep.size(); ++j) {
      sp.P.row(static_cast<Eigen::Index>(j)) = m.V.row(keep[j]);
      sp.N.row(static_cast<Eigen::Index>(j)) = m.N.row(keep[j]);
      sp.area(static_cast<Eigen::Index>(j)) = a(keep[j]) * stride * (trust.size() ? trust(keep[j]) : 1.0);
    }
    sp.stride = stride;
    std::vector<double> d2;
    neutral_tree.nearest_all(sp.P, sp.nearest_vertex, d2, 1);
    points[c] = std::move(sp);
  }
  const KdTree neutral_tree{neutral.V};
  void build_surface(size_t c) {
    surfaces[c] = aligned_surface(captures[c], borders[c]);
    if (o.scan_to_model) build_points(c);
  }
  // The capture's scan posed into the neutral frame, its rough border rings marked (ScanBorder::mark).
  static std::unique_ptr<MeshSurface> aligned_surface(const CaptureData& cd, const ScanBorder& border) {
    Mesh m = cd.scan.mesh;
    transform_mesh(m, cd.pose);
    auto s = std::make_unique<MeshSurface>(m.V, m.F);
    border.mark(*s);
    return s;
  }
  // Per capture: its scan's border check (check_scan_border), made once; the pose refinement's
  // rebuilt surfaces are marked from it.
  std::vector<ScanBorder> borders;

  // The model of capture c with every field, or without corrective `skip_corrective`/muscle `skip_muscle`.
  RowMatrix3d model(size_t c, int skip_muscle = -1, int skip_corrective = -1) const {
    RowMatrix3d X = neutral.V;
    const Eigen::VectorXd& w = weights[c];
    for (size_t k = 0; k < rig.shapes.size(); ++k)
      if (static_cast<int>(k) != skip_muscle && w(static_cast<Eigen::Index>(k)) != 0.0) X += w(static_cast<Eigen::Index>(k)) * rig.shapes[k].delta;
    const Eigen::VectorXd a = plan.activations(w);
    for (size_t k = 0; k < rig.correctives.size(); ++k)
      if (static_cast<int>(k) != skip_corrective && a(static_cast<Eigen::Index>(k)) != 0.0) X += a(static_cast<Eigen::Index>(k)) * rig.correctives[k].delta;
    return X;
  }
};

struct FieldProblem {
  std::string name;
  std::vector<size_t> captures;
  std::vector<double> coefficients;
  std::vector<RowMatrix3d> bases;
  Eigen::VectorXd magnitude;
  double final_smoothness = 3.0;
  double initial_smoothness = 12.0;
  double initial_max_distance = 20.0;
  // Where the field may be non-zero (sorted vertex ids; empty: everywhere) and whether it grows
  // from where the field moves (muscles: local actions are solved on the part of the face they move).
  std::vector<int> support;
  bool adaptive_support = false;
  // An extra soft target for the field itself (base zero, coefficient 1), e.g. the symmetry prior.
  const Correspondences* prior = nullptr;
  // With it the prior is RigFitOptions::corrective_attenuation_weight's, and its target follows the
  // field: at every iteration it is re-estimated from the field as it stands (its normal part, beta)
  // against this base, the weights held (so the system's matrix does not change).
  const AttenuationBase* attenuation = nullptr;
  const RowMatrix3d* attenuation_normals = nullptr;
  // The membrane term relative to the locally rotated neutral (FieldSolver::rotated_membrane_rhs).
  bool rotation_aware = false;
  // The captures' flow targets pull the field (RigFitOptions::flow_weight).
  bool use_flow = false;
  // ... only those near the base, within RigFitOptions::corrective_flow_share of the base's own
  // motion (flow_within_motion; a share of 0 or less: all).
  bool flow_within_base = false;
  // Skin held still: no data, and the outside_magnitude prior (RigFitOptions::refit_stray_motion;
  // empty: none).
  std::vector<bool> still;
  // Filled with the skin the captures had data on in the last iteration (when not null).
  std::vector<bool>* observed_out = nullptr;
};

// The skin some capture's data reach this iteration: vertices with a positive data weight.
std::vector<bool> skin_with_data(const std::vector<Correspondences>& corr, int nv) {
  std::vector<bool> seen(static_cast<size_t>(nv), false);
  for (const Correspondences& c : corr)
    for (int v = 0; v < nv; ++v)
      if (c.weight(v) > 0) seen[static_cast<size_t>(v)] = true;
  return seen;
}

std::vector<int> mask_to_ids(const std::vector<bool>& m) {
  std::vector<int> ids;
  for (size_t i = 0; i < m.size(); ++i)
    if (m[i]) ids.push_back(static_cast<int>(i));
  return ids;
}

// Non-rigid ICP for one field with the others fixed, its searches on the threads `pool` gives it
// at each iteration (the result does not depend on them).
FieldReport fit_field(const Context& ctx, const FieldProblem& p, RowMatrix3d& D, const ThreadShare& pool) {
  const Context::SkinMask skin = ctx.skin_mask(p.captures, p.still);
  Eigen::VectorXd magnitude = p.magnitude;
  if (!skin.outside.empty()) {
    const Eigen::Index n = static_cast<Eigen::Index>(skin.outside.size());
    if (magnitude.size() == 1) magnitude = Eigen::VectorXd::Constant(n, magnitude(0));
    for (Eigen::Index v = 0; v < n; ++v)
      if (skin.outside[static_cast<size_t>(v)]) magnitude(v) = std::max(magnitude(v), ctx.o.outside_magnitude);
  }
  const RigFitOptions& o = ctx.o;
  FieldReport rep;
  rep.name = p.name;
  for (size_t c : p.captures) rep.captures.push_back(ctx.captures[c].name);
  rep.stop = "max_iterations";
  std::vector<Correspondences> corr(p.captures.size());
  std::vector<ScanToModel> s2m(p.captures.size());
  // The faces each search landed on last iteration: they bound the next search.
  std::vector<ClosestPointCache> scan_hints(p.captures.size(), ClosestPointCache(kScanSearchSlackMm)),
      model_hints(p.captures.size(), ClosestPointCache(kModelSearchSlackMm));
  FieldSolver::Workspace workspace;
  workspace.reuse_tolerance = o.factor_reuse_tolerance;
  std::vector<std::unique_ptr<MeshSurface>> model_surface(p.captures.size());
  const int nv = ctx.neutral.num_vertices();
  const RowMatrix3d zero_base = p.prior ? RowMatrix3d(RowMatrix3d::Zero(nv, 3)) : RowMatrix3d();
  Correspondences live_prior;  // FieldProblem::attenuation: the prior with its target re-estimated
  if (p.prior && p.attenuation) live_prior = *p.prior;
  std::vector<int> support = p.support;
  std::vector<bool> in_support;
  if (!support.empty()) {
    in_support.assign(static_cast<size_t>(nv), false);
    for (int v : support) in_support[static_cast<size_t>(v)] = true;
  }
  // Stiff phase: the smoothing length anneals, up to `iterations_per_level` iterations per level
  // (fewer once the field settles), while the correspondence distance stays wide (large motions
  // must find their surface first); then the distance tightens.
  std::vector<double> steps;  // smoothing length of every iteration
  std::vector<int> level_end;  // per iteration: the first iteration of the next level
  const double anneal = std::clamp(o.smoothness_anneal, 0.1, 0.95);
  int stiff_levels = 0;
  for (;; ++stiff_levels) {
    const double smooth = p.initial_smoothness * std::pow(anneal, stiff_levels);
    if (smooth <= p.final_smoothness * 1.0001) break;
    const int n = std::max(1, o.iterations_per_level);
    for (int k = 0; k < n; ++k) steps.push_back(smooth);
    level_end.resize(steps.size(), static_cast<int>(steps.size()));
  }
  const int stiff = static_cast<int>(steps.size());
  // The final phase: what max_iterations leaves after one iteration per stiff level, at least
  // min_iterations (a long stiff schedule must not leave the final smoothing a single step).
  for (int k = 0; k < std::max(o.max_iterations - stiff_levels, o.min_iterations); ++k) steps.push_back(p.final_smoothness);
  if (o.max_iterations <= 0) steps.clear();  // no field iterations at all (the neutral refinement alone)
  level_end.resize(steps.size(), static_cast<int>(steps.size()));
  const int max_iterations = static_cast<int>(steps.size());
  int done_iterations = 0;
  std::vector<Eigen::VectorXd> aa_g, aa_f;  // Anderson history: steps G(D) and residuals G(D) - D
  double aa_level = -1.0;
  for (int it = 0; it < max_iterations; ++it) {
    check_interrupt();
    const int threads = pool.now();
    const double smooth = steps[static_cast<size_t>(it)];
    CorrespondenceOptions co = o.correspondences;
    if (smooth > p.final_smoothness * 1.0001) {
      co.point_to_point = std::max(co.point_to_point, o.stiff_point_to_point);
      co.min_robust_scale_mm = std::max({co.min_robust_scale_mm, o.stiff_robust_scale_mm, o.stiff_robust_fraction * smooth});
    }
    co.max_distance_mm = it <= stiff ? p.initial_max_distance
                                     : std::max(o.final_max_distance_mm, p.initial_max_distance * std::pow(0.5, it - stiff));
    std::vector<FieldData> data(p.captures.size());
    double wr2 = 0, wsum = 0;
    // The vertices that get data: the support's, where some scan can see the skin.
    std::vector<bool> active = in_support;
    if (!skin.observed.empty()) {
      if (active.empty()) active = skin.observed;
      else
        for (int v = 0; v < nv; ++v) active[static_cast<size_t>(v)] = active[static_cast<size_t>(v)] && skin.observed[static_cast<size_t>(v)];
    }
    for (size_t j = 0; j < p.captures.size(); ++j) {
      const RowMatrix3d X = p.bases[j] + p.coefficients[j] * D;
      auto t0 = std::chrono::steady_clock::now();
      if (o.scan_to_model || co.reciprocal_ratio > 0) {
        if (!model_surface[j]) model_surface[j] = std::make_unique<MeshSurface>(X, ctx.neutral.F);
        else model_surface[j]->update_positions(X);
      }
      // The model's surface, when kept, has just computed these normals (the same function of X).
      RowMatrix3d own_normals;
      if (!model_surface[j]) own_normals = vertex_normals(X, ctx.neutral.F);
      const RowMatrix3d& NX = model_surface[j] ? model_surface[j]->vertex_normals() : own_normals;
      corr[j] = find_correspondences(X, NX, *ctx.surfaces[p.captures[j]], active, co, threads, &scan_hints[j],
                                     model_surface[j].get(), &ctx.neutral_curvature);
      rep.seconds_closest += seconds_since(t0);
      data[j].coefficient = p.coefficients[j];
      data[j].base = &p.bases[j];
      data[j].correspondences = &corr[j];
      if (p.use_flow && o.flow_weight > 0 && !ctx.flow.empty()) {
        const FlowTargets& ft = ctx.flow[p.captures[j]];
        const double w = o.flow_weight * (it < stiff ? 1.0 : o.flow_final_share);
        const Eigen::VectorXd& area = ctx.solver.vertex_areas();
        if (w > 0)
          for (size_t q = 0; q < ft.size(); ++q) {
            const int v = ft.vertex[q];
            if (!active.empty() && !active[static_cast<size_t>(v)]) continue;
            if (p.flow_within_base && o.corrective_flow_share > 0 &&
                !flow_within_motion(ft.position[q], p.bases[j].row(v).transpose(), ctx.neutral.V.row(v).transpose(), o.corrective_flow_share,
                                    o.corrective_flow_floor_mm))
              continue;
            data[j].points.push_back({v, ft.position[q], w * area(v) * ft.confidence[q]});
          }
      }
      if (o.capture_landmark_weight > 0 && !o.template_markers.empty() && it < stiff) {  // RigFitOptions::capture_landmark_weight
        const CaptureData& cd = ctx.captures[p.captures[j]];
        const Eigen::VectorXd& area = ctx.solver.vertex_areas();
        for (const auto& [name, x] : cd.scan.markers) {
          if (is_physical_marker(name)) continue;
          const auto named = o.template_markers.find(name);
          if (named == o.template_markers.end() || named->second < 0 || named->second >= nv) continue;
          const int v = named->second;
          if (!active.empty() && !active[static_cast<size_t>(v)]) continue;
          data[j].points.push_back({v, cd.pose.apply(x), o.capture_landmark_weight * area(v)});
        }
      }
      if (o.scan_to_model) {
        const auto& sp = ctx.points[p.captures[j]];
        t0 = std::chrono::steady_clock::now();
        // With a local support only the scan points near it can pull (the rest would pull
        // vertices whose field is held at zero).
        std::vector<bool> usable;
        if (!active.empty()) {
          usable.resize(sp.nearest_vertex.size());
          for (size_t q = 0; q < usable.size(); ++q) usable[q] = active[static_cast<size_t>(sp.nearest_vertex[q])];
        }
        s2m[j] = find_scan_to_model(*model_surface[j], sp.P, sp.N, sp.area, usable, co, threads, &model_hints[j], &ctx.facing_region,
                                    &ctx.neutral_curvature_in_border);
        if (!skin.observed.empty()) {  // nor may a scan point pull such skin through the triangle it lands on
          auto& cs = s2m[j].constraints;
          cs.erase(std::remove_if(cs.begin(), cs.end(),
                                  [&](const BaryConstraint& c) {
                                    return !skin.observed[static_cast<size_t>(c.v[0])] || !skin.observed[static_cast<size_t>(c.v[1])] ||
                                           !skin.observed[static_cast<size_t>(c.v[2])];
                                  }),
                   cs.end());
          s2m[j].num_valid = static_cast<int>(cs.size());
        }
        data[j].scan_to_model = &s2m[j];
        rep.seconds_scan_to_model += seconds_since(t0);
      }
      wr2 += corr[j].weighted_rms * corr[j].weighted_rms * corr[j].num_valid;
      wsum += corr[j].num_valid;
    }
    // The skin with data this iteration (RigFitOptions::corrective_model_in_holes; attenuation_estimate
    // ignores it when that option is off).
    std::vector<bool> observed;
    if (p.observed_out || (p.attenuation && o.corrective_model_in_holes)) {
      observed = skin_with_data(corr, nv);
      if (p.observed_out) *p.observed_out = observed;
    }
    if (p.prior) {
      FieldData prior;
      prior.base = &zero_base;
      prior.correspondences = p.prior;
      if (p.attenuation) {
        AttenuationEstimate e = attenuation_estimate(*p.attenuation, D, *p.attenuation_normals, o, observed);
        rep.prior_beta = e.beta;
        rep.prior_gamma = e.gamma;
        rep.prior_r2 = e.r2;
        if (e.r2 > 0) live_prior.target = std::move(e.target);  // else the last target stands
        prior.correspondences = &live_prior;
      }
      data.push_back(std::move(prior));
    }
    const auto t_solve = std::chrono::steady_clock::now();
    const double assemble0 = workspace.seconds_assemble, factorise0 = workspace.seconds_factorise;
    // The rotation-aware membrane's local step: rotations from the field as it stands.
    FieldSolver::Rotations rotations;
    RowMatrix3d rotation_rhs;
    if (p.rotation_aware) rotation_rhs = ctx.solver.rotated_membrane_rhs(D, smooth, &rotations);
    const RowMatrix3d* regulariser_rhs = p.rotation_aware ? &rotation_rhs : nullptr;
    // While stiff, the membrane regularises the step over the skin the captures see this
    // iteration (RigFitOptions::stiff_fluid_membrane); skin without data keeps the elastic one.
    RowMatrix3d fluid_rhs;
    if (o.stiff_fluid_membrane > 0 && it < stiff) {
      if (observed.empty()) observed = skin_with_data(corr, nv);
      const std::vector<double> share(observed.begin(), observed.end());
      fluid_rhs = std::min(o.stiff_fluid_membrane, 1.0) * ctx.solver.membrane_times(D, smooth, share);
      if (regulariser_rhs) fluid_rhs += *regulariser_rhs;
      regulariser_rhs = &fluid_rhs;
    }
    const RowMatrix3d Dn = ctx.solver.solve(data, smooth, magnitude, workspace, support, regulariser_rhs);
    rep.seconds_solve += seconds_since(t_solve);
    rep.seconds_assemble += workspace.seconds_assemble - assemble0;
    rep.seconds_factorise += workspace.seconds_factorise - factorise0;
    const double change = D.rows() ? (Dn - D).rowwise().norm().maxCoeff() : 0.0;
    // A level has settled when 95 % of the moving vertices moved less than level_convergence_mm
    // (the largest change alone follows the noise of a few border vertices).
    bool change_small_for_level = false;
    double change95 = 0.0;
    {
      std::vector<double> moved;
      for (int v = 0; v < nv; ++v)
        if (Dn.row(v).squaredNorm() > 0 || D.row(v).squaredNorm() > 0) moved.push_back((Dn.row(v) - D.row(v)).norm());
      if (!moved.empty()) {
        auto q = moved.begin() + static_cast<std::ptrdiff_t>(0.95 * static_cast<double>(moved.size() - 1));
        std::nth_element(moved.begin(), q, moved.end());
        change95 = *q;
        change_small_for_level = it < stiff && change95 < o.level_convergence_mm;
      }
    }
    // Within a stiff level the support is held (so the level's factorisation can be reused); it
    // grows after the level's last iteration, the first one, and every iteration after the stiff phase.
    const bool may_grow = it == 0 || it >= stiff || it + 1 == level_end[static_cast<size_t>(it)] || change_small_for_level;
    if (p.adaptive_support && o.local_support && may_grow) {
      // The support grows from where the field moves, with a margin of about twice the current
      // smoothing length (the field decays over it); it never shrinks within one fit.
      const double threshold = support.empty() ? o.support_threshold_mm : 2.0 * o.support_threshold_mm;
      std::vector<bool> moving(static_cast<size_t>(nv), false);
      for (int v = 0; v < nv; ++v) moving[static_cast<size_t>(v)] = Dn.row(v).norm() > threshold;
      // ... and from where the scan still disagrees with the model by well over its noise (a
      // motion the field has not taken up yet, e.g. while robust weights still discount it).
      for (size_t j = 0; j < corr.size(); ++j) {
        const double far = std::max(4.0 * corr[j].robust_sigma, 0.5);
        for (int v = 0; v < nv; ++v)
          if (corr[j].weight(v) > 0 && std::abs(corr[j].residual(v)) > far) moving[static_cast<size_t>(v)] = true;
      }
      std::vector<bool> grown = dilate(moving, ctx.neutral.F, ctx.rings_for(2.0 * smooth, 2));
      if (!in_support.empty())
        for (int v = 0; v < nv; ++v) grown[static_cast<size_t>(v)] = grown[static_cast<size_t>(v)] || in_support[static_cast<size_t>(v)];
      in_support = grown;
      support = mask_to_ids(in_support);
      if (static_cast<int>(support.size()) >= nv || support.empty()) {  // everywhere, or not yet known
        support.clear();
        in_support.clear();
      }
    }
    rep.iterations = ++done_iterations;
    if (it < stiff) rep.stiff_iterations = rep.iterations;
    rep.data_rms_mm = wsum > 0 ? std::sqrt(wr2 / wsum) : 0.0;
    rep.regulariser = ctx.solver.regulariser(Dn, smooth, magnitude, p.rotation_aware ? &rotations : nullptr);
    rep.cost_history.push_back(data_energy(ctx.solver, data, Dn) + rep.regulariser);
    rep.change_history.push_back(change);
    rep.change95_history.push_back(change95);
    // Anderson acceleration of the stiff phase's fixed-point iteration D <- G(D) (one ICP step):
    // sliding skin converges linearly and slowly; a combination of the last few steps that
    // minimises the fixed-point residual extrapolates along it. Reset at every new level.
    if (o.anderson_depth > 0 && it < stiff) {
      if (aa_level != smooth) {
        aa_g.clear();
        aa_f.clear();
        aa_level = smooth;
      }
      const Eigen::Map<const Eigen::VectorXd> g(Dn.data(), Dn.size());
      const Eigen::Map<const Eigen::VectorXd> x(D.data(), D.size());
      aa_g.push_back(g);
      aa_f.push_back(g - x);
      if (static_cast<int>(aa_g.size()) > o.anderson_depth + 1) {
        aa_g.erase(aa_g.begin());
        aa_f.erase(aa_f.begin());
      }
      const int m = static_cast<int>(aa_g.size()) - 1;
      if (m > 0) {
        Eigen::MatrixXd dF(g.size(), m), dG(g.size(), m);
        for (int k = 0; k < m; ++k) {
          dF.col(k) = aa_f[static_cast<size_t>(k + 1)] - aa_f[static_cast<size_t>(k)];
          dG.col(k) = aa_g[static_cast<size_t>(k + 1)] - aa_g[static_cast<size_t>(k)];
        }
        Eigen::MatrixXd N = dF.transpose() * dF;
        // A stronger Tikhonov share (1e-4, 1e-3 of the trace) does not make the fits less sensitive to
        // rounding (benchmarks.md, Fit, session 35): on two copies they moved more.
        N.diagonal().array() += 1e-10 * std::max(N.trace(), 1e-30);
        const Eigen::VectorXd gamma = N.ldlt().solve(dF.transpose() * aa_f.back());
        if (gamma.allFinite() && gamma.cwiseAbs().maxCoeff() < o.anderson_max_coefficient) {
          Eigen::VectorXd xa = g - dG * gamma;
          RowMatrix3d Da = Eigen::Map<RowMatrix3d>(xa.data(), Dn.rows(), 3);
          if (!in_support.empty())
            for (int v = 0; v < nv; ++v)
              if (!in_support[static_cast<size_t>(v)]) Da.row(v).setZero();
          D = Da;
        } else {
          D = Dn;
          aa_g.assign(1, g);
          aa_f.assign(1, aa_f.back());
        }
      } else {
        D = Dn;
      }
    } else {
      D = Dn;
    }
    if (it + 1 >= o.min_iterations && it >= stiff && smooth <= p.final_smoothness * 1.0001 && change < o.convergence_mm) {
      rep.stop = "converged";
      break;
    }
    // A settled stiff level hands over to the next one.
    if (change_small_for_level) it = level_end[static_cast<size_t>(it)] - 1;
  }
  rep.factorisations = workspace.solves_factorised;
  rep.back_substitutions = workspace.back_substitutions;
  return rep;
}

// Per-vertex overlap of a corrective's members in [0, 1]: 1 where `need` of its members move
// (need <= 0 or >= the member count: all of them).
Eigen::VectorXd overlap(const Rig& rig, const Corrective& c, double scale, int need = 0) {
  const Eigen::Index nv = rig.neutral.V.rows();
  const int nm = static_cast<int>(c.member_indices.size());
  if (nm == 0) return Eigen::VectorXd::Ones(nv);
  if (need <= 0 || need > nm) need = nm;
  Eigen::VectorXd o(nv);
  std::vector<double> mags(static_cast<size_t>(nm));
  for (Eigen::Index i = 0; i < nv; ++i) {
    for (int j = 0; j < nm; ++j)
      mags[static_cast<size_t>(j)] =
          std::min(1.0, rig.shapes[static_cast<size_t>(c.member_indices[static_cast<size_t>(j)])].delta.row(i).norm() / scale);
    // The need-th largest member motion.
    std::nth_element(mags.begin(), mags.begin() + (need - 1), mags.end(), std::greater<double>());
    o(i) = mags[static_cast<size_t>(need - 1)];
  }
  return o;
}

using detail::median_of;
using detail::tukey_weight;

// The face's mirror: where every vertex's reflection across the mid-sagittal plane lands on the
// neutral. The plane starts from the neutral scan's left/right marker pairs (names ending in _L
// and _R) and is refined on the fitted neutral itself (the reflected face fitted back onto it).
struct MirrorMap {
  Eigen::Matrix3d reflection = Eigen::Matrix3d::Identity();  // of a displacement
  std::vector<SurfaceHit> image;                              // per vertex; invalid: none
  int pairs = 0;
  double median_mm = 0.0;  // median distance of a reflected vertex from the face
  bool empty() const { return image.empty(); }
  // The mirror image of a field: (M D)(v) = R D(image of v), zero where there is no image.
  RowMatrix3d apply(const RowMatrix3d& D, const RowMatrix3i& F) const {
    RowMatrix3d out = RowMatrix3d::Zero(D.rows(), 3);
    for (Eigen::Index v = 0; v < D.rows(); ++v) {
      const SurfaceHit& h = image[static_cast<size_t>(v)];
      if (!h.valid()) continue;
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      for (int k = 0; k < 3; ++k) d += h.barycentric(k) * D.row(F(h.face, k)).transpose();
      out.row(v) = (reflection * d).transpose();
    }
    return out;
  }
  // The same for a scalar per vertex (interpolated at the image, not reflected).
  Eigen::VectorXd apply_scalar(const Eigen::VectorXd& f, const RowMatrix3i& F) const {
    Eigen::VectorXd out = Eigen::VectorXd::Zero(f.size());
    for (Eigen::Index v = 0; v < f.size(); ++v) {
      const SurfaceHit& h = image[static_cast<size_t>(v)];
      if (!h.valid()) continue;
      for (int k = 0; k < 3; ++k) out(v) += h.barycentric(k) * f(F(h.face, k));
    }
    return out;
  }
};

// The right-hand partner of a left-hand name ("AU12_L" -> "AU12_R", "eye_outer_L" ->
// "eye_outer_R"); empty for any other name. Shapes and markers share the suffix convention.
std::string right_partner(const std::string& name) {
  if (name.size() < 3 || name.compare(name.size() - 2, 2, "_L") != 0) return {};
  return name.substr(0, name.size() - 2) + "_R";
}

MirrorMap mirror_map(const Mesh& neutral, const MarkerSet& markers, double max_mm, int threads) {
  MirrorMap m;
  Eigen::Vector3d n = Eigen::Vector3d::Zero(), c = Eigen::Vector3d::Zero();
  for (const auto& [name, left] : markers) {
    const std::string partner = right_partner(name);
    if (partner.empty()) continue;
    const auto right = markers.find(partner);
    if (right == markers.end()) continue;
    n += left - right->second;
    c += 0.5 * (left + right->second);
    ++m.pairs;
  }
  if (m.pairs < 2 || n.norm() <= 0) return m;
  n.normalize();
  c /= m.pairs;
  const MeshSurface surface(neutral.V, neutral.F);
  const int nv = neutral.num_vertices();
  auto reflect = [&](const Eigen::Vector3d& x) -> Eigen::Vector3d { return x - 2.0 * (x - c).dot(n) * n; };
  std::vector<SurfaceHit> hits(static_cast<size_t>(nv));
  for (int round = 0; round < 6; ++round) {
    parallel_for(nv, threads, [&](int v) { hits[static_cast<size_t>(v)] = surface.closest(reflect(neutral.V.row(v).transpose()), max_mm); });
    if (round == 5) break;
    // The plane through the midpoints of each vertex and its image, normal to their differences.
    Eigen::Vector3d nn = Eigen::Vector3d::Zero(), cc = Eigen::Vector3d::Zero();
    int count = 0;
    for (int v = 0; v < nv; ++v) {
      const SurfaceHit& h = hits[static_cast<size_t>(v)];
      if (!h.valid()) continue;
      const Eigen::Vector3d x = neutral.V.row(v).transpose(), d = x - h.point;
      nn += d.dot(n) >= 0 ? d : Eigen::Vector3d(-d);
      cc += 0.5 * (x + h.point);
      ++count;
    }
    if (count < 3 || nn.norm() <= 0) break;
    n = nn.normalized();
    c = cc / count;
  }
  m.reflection = Eigen::Matrix3d::Identity() - 2.0 * n * n.transpose();
  m.image = std::move(hits);
  std::vector<double> d;
  for (const SurfaceHit& h : m.image)
    if (h.valid()) d.push_back(std::sqrt(h.squared_distance));
  if (!d.empty()) {
    std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
    m.median_mm = d[d.size() / 2];
  }
  return m;
}

// Refines the fitted neutral with every capture (see RigFitOptions::refine_neutral).
Mesh refine_neutral(const Mesh& neutral, const MeshSurface& neutral_surface, const std::vector<CaptureData>& captures,
                    const std::vector<std::unique_ptr<MeshSurface>>& surfaces, const RigFitOptions& o, double smoothness_mm,
                    std::vector<double>& history) {
  const FieldSolver solver(neutral.V, neutral.F, o.neutral_membrane);
  const std::vector<bool> template_border = boundary_vertices(neutral.num_vertices(), neutral.F);
  const int nv = neutral.num_vertices();
  const VertexAdjacency adj = vertex_adjacency(nv, neutral.F);
  const Eigen::VectorXd mu = Eigen::VectorXd::Constant(1, 1e-6);
  RowMatrix3d D = RowMatrix3d::Zero(nv, 3);
  CorrespondenceOptions co = o.correspondences;
  co.max_distance_mm = o.final_max_distance_mm;
  std::vector<size_t> used;
  for (size_t c = 0; c < captures.size(); ++c)
    if (captures[c].use) used.push_back(c);
  // The reciprocity test only with the consensus over the holes (RigFitOptions::neutral_hole_consensus):
  // alone it measured worse (ict-dev 0.177 -> 0.180 mm), and without it the consensus is much worse.
  const int consensus_min =
      o.neutral_hole_consensus ? std::max(3, static_cast<int>(std::ceil(o.neutral_consensus_min_share * static_cast<double>(used.size())))) : 0;
  const double consensus_share = o.neutral_consensus_seen_share;
  if (!o.neutral_hole_consensus) co.reciprocal_ratio = 0.0;
  for (double window : o.neutral_window_schedule_mm) {
    check_interrupt();
    const RowMatrix3d X = neutral.V + D;
    const RowMatrix3d NX = vertex_normals(X, neutral.F);
    std::vector<Correspondences> corr(used.size() + 1);
    std::vector<Eigen::VectorXd> means(used.size());
    std::unique_ptr<MeshSurface> model;
    if (co.reciprocal_ratio > 0) model = std::make_unique<MeshSurface>(X, neutral.F);
    const Eigen::VectorXd kx = co.chord_lift > 0 ? mean_curvature(X, NX, neutral.F, template_border) : Eigen::VectorXd();
    corr[0] = find_correspondences(X, NX, neutral_surface, {}, co, o.threads, nullptr, model.get(), &kx);
    parallel_for(static_cast<int>(used.size()), o.threads, [&](int j) {
      Correspondences c = find_correspondences(X, NX, *surfaces[used[static_cast<size_t>(j)]], {}, co, 1, nullptr, model.get(), &kx);
      // Coherent residual over a few rings: motion of the skin, not noise.
      Eigen::VectorXd s = c.residual, cnt = (c.weight.array() > 0).cast<double>().matrix();
      for (int ring = 0; ring < o.neutral_neighbourhood_rings; ++ring) {
        Eigen::VectorXd s2 = s, c2 = cnt;
        for (int v = 0; v < nv; ++v)
          for (int k = adj.offsets[static_cast<size_t>(v)]; k < adj.offsets[static_cast<size_t>(v) + 1]; ++k) {
            const int u = adj.neighbours[static_cast<size_t>(k)];
            s2(v) += s(u);
            c2(v) += cnt(u);
          }
        s = s2;
        cnt = c2;
      }
      // Where the neutral scan has data it is the reference and a capture must agree with it
      // closely; over the neutral's holes the window anneals so the captures' consensus wins.
      means[static_cast<size_t>(j)].resize(nv);
      for (int v = 0; v < nv; ++v) {
        if (c.weight(v) <= 0) continue;
        const double mean = cnt(v) > 0 ? s(v) / cnt(v) : c.residual(v);
        means[static_cast<size_t>(j)](v) = mean;
        if (consensus_min > 0 && corr[0].weight(v) <= 0) continue;  // judged below
        const double win = corr[0].weight(v) > 0 ? o.neutral_window_schedule_mm.back() : window;
        c.weight(v) *= tukey_weight(mean, win);
      }
      corr[static_cast<size_t>(j) + 1] = std::move(c);
    });
    if (consensus_min > 0) {
      // Over the neutral scan's holes: the captures that agree with each other (the largest group
      // whose neighbourhood means lie within one window), at least consensus_min of them.
      parallel_for(nv, o.threads, [&](int v) {
        if (corr[0].weight(v) > 0) return;
        std::vector<std::pair<double, size_t>> m;
        for (size_t j = 0; j < used.size(); ++j)
          if (corr[j + 1].weight(v) > 0) m.push_back({means[j](v), j});
        std::sort(m.begin(), m.end());
        size_t best = 0, bi = 0, bk = 0;
        for (size_t i = 0, k = 0; i < m.size(); ++i) {
          while (m[i].first - m[k].first > window) ++k;
          if (i - k + 1 > best) {
            best = i - k + 1;
            bi = k;
            bk = i;
          }
        }
        const bool agreed = best >= static_cast<size_t>(consensus_min) && static_cast<double>(best) >= consensus_share * static_cast<double>(m.size());
        const double centre = agreed ? m[(bi + bk) / 2].first : 0.0;  // the group's middle member
        for (const auto& [mean, j] : m) {
          const double w = agreed ? tukey_weight(mean - centre, window) : tukey_weight(mean, window);
          corr[j + 1].weight(v) *= w;
        }
      });
    }
    std::vector<FieldData> data(corr.size());
    for (size_t j = 0; j < corr.size(); ++j) {
      data[j].base = &neutral.V;
      data[j].correspondences = &corr[j];
    }
    D = solver.solve(data, smoothness_mm, mu);
    history.push_back(corr[0].weighted_rms);
  }
  Mesh out = neutral;
  out.V = neutral.V + D;
  compute_normals(out);
  return out;
}

// The scan points of capture c against the model X: each point's pairing with the model surface
// (ScanToModel::robust_sigma is the scan's noise about the fit).
ScanToModel final_scan_to_model(const Context& ctx, size_t c, const RowMatrix3d& X, const CorrespondenceOptions& co) {
  const auto& sp = ctx.points[c];
  return find_scan_to_model(MeshSurface(X, ctx.neutral.F), sp.P, sp.N, sp.area, {}, co, 1, nullptr, &ctx.facing_region, &ctx.neutral_curvature_in_border);
}

std::string fmt_mm(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", x);
  return b;
}

// The template's markers on `neutral` (RigFitOptions::template_markers), or without them the
// vertices nearest the neutral scan's markers: what places the face regions.
TemplateMarkers face_markers(const Mesh& neutral, const RigFitOptions& o, const MarkerSet& neutral_markers) {
  TemplateMarkers markers = o.template_markers;
  if (markers.empty()) {
    const KdTree tree(neutral.V);
    for (const auto& [name, x] : neutral_markers) markers[name] = tree.nearest(x);
  }
  return markers;
}

// Per vertex of `neutral`, the distance (mm) to the nearest eye opening: the vertices of the
// template's openings within 20 mm of an eye_* marker. Empty when there is no eye marker or no
// such opening.
std::vector<double> eye_opening_distances(const Mesh& neutral, const TemplateMarkers& markers) {
  std::vector<Eigen::Vector3d> eyes;
  for (const auto& [name, v] : markers)
    if (name.rfind("eye_", 0) == 0 && v >= 0 && v < neutral.num_vertices()) eyes.push_back(neutral.V.row(v).transpose());
  if (eyes.empty()) return {};
  return distance_to_openings(neutral.V, neutral.F, [&](int v) {
    return std::any_of(eyes.begin(), eyes.end(), [&](const Eigen::Vector3d& e) { return (neutral.V.row(v).transpose() - e).norm() < 20.0; });
  });
}

// RigFitOptions::refit_stray_motion: the muscles (of `muscles`, fitted from their single-action
// captures `single`) whose fit moves skin apart from its action get that skin, and two rings
// around it, held still (`still`, per shape: no data there, their captures' flow targets included).
// Returns those muscles (to be fitted again) and records them.
std::vector<int> hold_stray_motion(Context& ctx, const Rig& rig, const MarkerSet& neutral_markers, const std::vector<int>& muscles,
                                   const std::vector<std::vector<size_t>>& single, double noise_mm, std::vector<std::vector<bool>>& still,
                                   std::vector<StrayMotionRefit>& record) {
  // The stray check places the face by face_markers.
  const RowMatrix3d& V = rig.neutral.V;
  std::vector<int> refit;
  for (const StrayMotionFlag& flag : check_stray_motion(rig, face_markers(rig.neutral, ctx.o, neutral_markers), noise_mm)) {
    int k = -1;
    for (int m : muscles)
      if (rig.shapes[static_cast<size_t>(m)].name == flag.shape) k = m;
    if (k < 0) continue;
    std::vector<bool> patch(static_cast<size_t>(V.rows()), false);
    for (int v : flag.all_patches) patch[static_cast<size_t>(v)] = true;
    patch = dilate(patch, rig.neutral.F, 2);
    std::vector<bool>& held_k = still[static_cast<size_t>(k)];
    size_t dropped = 0;  // the flow targets the newly held skin no longer takes
    if (!ctx.flow.empty())
      for (size_t c : single[static_cast<size_t>(k)])
        for (int v : ctx.flow[c].vertex)
          dropped += patch[static_cast<size_t>(v)] && (held_k.empty() || !held_k[static_cast<size_t>(v)]) ? 1 : 0;
    const int held = static_cast<int>(std::count(patch.begin(), patch.end(), true));
    if (held_k.empty()) held_k = std::move(patch);
    else
      for (size_t v = 0; v < held_k.size(); ++v) held_k[v] = held_k[v] || patch[v];
    refit.push_back(k);
    auto r = std::find_if(record.begin(), record.end(), [&](const StrayMotionRefit& x) { return x.shape == flag.shape; });
    if (r == record.end()) {
      record.push_back({flag.shape, flag.motion_mm, flag.where, 0, 0, 0});
      r = record.end() - 1;
    }
    r->held_vertices = static_cast<int>(std::count(held_k.begin(), held_k.end(), true));
    r->dropped_flow_targets += static_cast<int>(dropped);
    ++r->rounds;
    ctx.say("[muscles] " + flag.shape + " moved skin " + fmt_mm(flag.motion_mm) + " mm apart from its action (" + flag.where +
            "): fitted again with " + std::to_string(held) + " vertices there held still" +
            (dropped == 0 ? std::string() : " and without the " + std::to_string(dropped) + " flow target" + (dropped == 1 ? "" : "s") + " there"));
  }
  return refit;
}

}  // namespace

AttenuationBase attenuation_base(const Rig& rig, int corrective, const RowMatrix3d& normals, const RigFitOptions& o) {
  if (corrective < 0 || static_cast<size_t>(corrective) >= rig.correctives.size())
    throw InvalidInputError("corrective_attenuation: no corrective " + std::to_string(corrective));
  const Corrective& cr = rig.correctives[static_cast<size_t>(corrective)];
  const int nv = rig.neutral.num_vertices();
  if (normals.rows() != nv || cr.delta.rows() != nv)
    throw InvalidInputError("corrective_attenuation: " + std::to_string(normals.rows()) + " normals and " +
                            std::to_string(cr.delta.rows()) + " delta rows for " + std::to_string(nv) + " vertices");
  const std::set<int> members(cr.member_indices.begin(), cr.member_indices.end());
  AttenuationBase b;
  b.base = RowMatrix3d::Zero(nv, 3);
  for (int m : cr.member_indices) b.base += rig.shapes[static_cast<size_t>(m)].delta;
  for (size_t q = 0; q < rig.correctives.size(); ++q) {
    const auto& mq = rig.correctives[q].member_indices;
    if (static_cast<int>(q) != corrective && mq.size() < members.size() &&
        std::all_of(mq.begin(), mq.end(), [&](int m) { return members.count(m) > 0; }))
      b.base += rig.correctives[q].delta;
  }
  b.overlap = overlap(rig, cr, o.overlap_scale_mm, o.overlap_members);
  b.base_normal = (b.base.array() * normals.array()).rowwise().sum();
  return b;
}

AttenuationEstimate attenuation_estimate(const AttenuationBase& b, const RowMatrix3d& delta, const RowMatrix3d& normals,
                                         const RigFitOptions& o, const std::vector<bool>& observed) {
  const Eigen::Index nv = delta.rows();
  if (normals.rows() != nv || b.base.rows() != nv || b.base_normal.size() != nv || b.overlap.size() != nv)
    throw InvalidInputError("attenuation_estimate: a delta of " + std::to_string(nv) + " rows against " + std::to_string(normals.rows()) +
                            " normals and a base of " + std::to_string(b.base.rows()) + " vertices");
  if (!observed.empty() && static_cast<Eigen::Index>(observed.size()) != nv)
    throw InvalidInputError("attenuation_estimate: an observed mask of " + std::to_string(observed.size()) + " vertices for " +
                            std::to_string(nv));
  const Eigen::VectorXd& bn = b.base_normal;
  const Eigen::VectorXd& ov = b.overlap;
  const Eigen::VectorXd dn = (delta.array() * normals.array()).rowwise().sum();
  // The bunching term's shape: the base's motion where the members overlap, along the normal.
  Eigen::VectorXd bulge = Eigen::VectorXd::Zero(nv);
  if (o.corrective_bulge_term)
    for (Eigen::Index v = 0; v < nv; ++v) bulge(v) = ov(v) * b.base.row(v).norm();
  const bool holes = o.corrective_model_in_holes && !observed.empty();
  const auto fitted_at = [&](Eigen::Index v) { return ov(v) >= 1.0 && (!holes || observed[static_cast<size_t>(v)]); };
  // Least squares dn ~ -beta bn + gamma bulge over the overlap (2x2 normal equations).
  double bb = 0, bd = 0, dd = 0, gg = 0, bg = 0, gd = 0;
  for (Eigen::Index v = 0; v < nv; ++v)
    if (fitted_at(v)) {
      bb += bn(v) * bn(v);
      bd += bn(v) * dn(v);
      dd += dn(v) * dn(v);
      gg += bulge(v) * bulge(v);
      bg += bn(v) * bulge(v);
      gd += bulge(v) * dn(v);
    }
  AttenuationEstimate e;
  e.target = RowMatrix3d::Zero(nv, 3);
  e.weight = Eigen::VectorXd::Zero(nv);
  if (!(bb > 0) || !(dd > 0)) return e;
  // Where the two shapes are nearly one (|correlation| over 0.9: members moving along the normals)
  // the normal parts cannot tell a bunching from a share taken back, and the pair's least squares
  // would trade them against each other, beta's motion along the skin with them; the share alone
  // is kept then.
  const double det = bb * gg - bg * bg;
  if (o.corrective_bulge_term && gg > 0 && bg * bg < 0.81 * bb * gg) {
    // [bb -bg; -bg gg] [beta; gamma] = [-bd; gd]
    e.beta = std::clamp((-bd * gg + bg * gd) / det, -1.0, 1.0);
    e.gamma = std::clamp((gd + bg * e.beta) / gg, -1.0, 1.0);
  } else {
    e.beta = std::clamp(-bd / bb, -1.0, 1.0);
  }
  double rr = 0;
  for (Eigen::Index v = 0; v < nv; ++v)
    if (fitted_at(v)) {
      const double r = dn(v) + e.beta * bn(v) - e.gamma * bulge(v);
      rr += r * r;
    }
  e.r2 = std::clamp(1.0 - rr / dd, 0.0, 1.0);
  for (Eigen::Index v = 0; v < nv; ++v) {
    if (!(ov(v) > 0.05)) continue;
    const Eigen::RowVector3d n = normals.row(v);
    const double normal = holes && !observed[static_cast<size_t>(v)] ? -e.beta * bn(v) + e.gamma * bulge(v) : dn(v);
    e.target.row(v) = normal * n - e.beta * (b.base.row(v) - bn(v) * n);
    e.weight(v) = o.corrective_attenuation_weight * e.r2 * ov(v);
  }
  return e;
}

AttenuationEstimate corrective_attenuation(const Rig& rig, int corrective, const RowMatrix3d& normals, const RigFitOptions& o) {
  const AttenuationBase b = attenuation_base(rig, corrective, normals, o);
  return attenuation_estimate(b, rig.correctives[static_cast<size_t>(corrective)].delta, normals, o);
}

int scan_to_model_stride(const RigFitOptions& o, int scan_vertices, int model_vertices) {
  if (o.scan_to_model_stride > 0) return o.scan_to_model_stride;
  const double per_vertex = static_cast<double>(scan_vertices) / std::max(1, model_vertices);
  return std::max(1, static_cast<int>(std::floor(per_vertex / std::max(1.0, o.scan_points_per_vertex))));
}

std::vector<CaptureData> make_captures(std::vector<Scan>&& scans, const std::vector<AlignmentResult>& alignment) {
  if (scans.size() != alignment.size()) throw InvalidInputError("make_captures: one alignment per scan expected");
  std::vector<CaptureData> caps;
  caps.reserve(scans.size());
  for (size_t i = 0; i < scans.size(); ++i) {
    CaptureData c;
    c.name = scans[i].name;
    c.activations = scans[i].activations;
    c.scan = std::move(scans[i]);
    c.pose = alignment[i].scan_to_neutral;
    c.static_fraction = alignment[i].inlier_fraction;
    c.marker_shift_mm = alignment[i].marker_shift_mm;
    c.noise_mm = alignment[i].noise_mm;
    caps.push_back(std::move(c));
  }
  scans.clear();
  return caps;
}

std::vector<CaptureData> make_captures(const std::vector<Scan>& scans, const std::vector<AlignmentResult>& alignment) {
  return make_captures(std::vector<Scan>(scans), alignment);
}

namespace {
// fit_rig, and with `kept` fit_correctives: its neutral and muscle shapes stand, the correctives are fitted.
RigFitResult fit_rig_impl(const Mesh& neutral_fit, const Scan& neutral_scan, const Session& session, std::vector<CaptureData>& captures,
                          const RigFitOptions& o, const FitProgress& progress, const Rig* kept) {
  const bool fit_muscles = kept == nullptr;
  RigFitResult result;
  Rig& rig = result.rig;
  const MarkerSet& neutral_markers = neutral_scan.markers;
  const size_t nc = captures.size();
  std::vector<std::unique_ptr<MeshSurface>> surfaces(nc);
  std::vector<ScanBorder> borders(nc);
  parallel_for(static_cast<int>(nc), o.threads, [&](int c) {
    const size_t k = static_cast<size_t>(c);
    borders[k] = check_scan_border(captures[k].scan.mesh, o.correspondences);
    if (borders[k].rough_rings == 0) borders[k].weight.resize(0);  // all ones: nothing to keep
    surfaces[k] = Context::aligned_surface(captures[k], borders[k]);
  });
  Mesh neutral = kept ? kept->neutral : neutral_fit;
  if (fit_muscles && o.refine_neutral && nc > 0) {
    MeshSurface neutral_surface(neutral_scan.mesh.V, neutral_scan.mesh.F);
    check_scan_border(neutral_scan.mesh, o.correspondences).mark(neutral_surface);
    std::vector<double> noise;
    for (const CaptureData& c : captures)
      if (c.use && c.noise_mm > 0 && std::isfinite(c.noise_mm)) noise.push_back(c.noise_mm / std::sqrt(2.0));
    result.alignment_noise_mm = noise.empty() ? 0.0 : median_of(noise);
    result.neutral_smoothness_mm = std::max(o.neutral_smoothness_mm, o.neutral_smoothness_per_noise * result.alignment_noise_mm);
    neutral = refine_neutral(neutral_fit, neutral_surface, captures, surfaces, o, result.neutral_smoothness_mm, result.neutral_history_mm);
    if (progress)
      progress("[neutral] refined with every capture where it did not move (smoothed over " + fmt_mm(result.neutral_smoothness_mm) +
               " mm" + (noise.empty() ? std::string() : " for scans with " + fmt_mm(result.alignment_noise_mm) + " mm noise") + ")");
  }
  rig.neutral = neutral;
  rig.rule = session.rule;
  rig.units = to_string(session.units);
  const int nv = neutral.num_vertices();
  for (const auto& s : session.shapes) rig.shapes.push_back({s.name, s.label, RowMatrix3d::Zero(nv, 3)});
  if (kept)
    for (auto& s : rig.shapes) s.delta = kept->shapes[static_cast<size_t>(kept->shape_index(s.name))].delta;
  for (const auto& m : session.correctives) {
    Corrective c;
    c.members = m;
    for (const auto& x : m) c.member_indices.push_back(rig.shape_index(x));
    c.delta = RowMatrix3d::Zero(nv, 3);
    rig.correctives.push_back(std::move(c));
  }
  Context ctx(neutral, o, captures, rig, progress, std::move(surfaces));
  ctx.borders = std::move(borders);
  ctx.points.resize(nc);
  if (o.scan_to_model)
    parallel_for(static_cast<int>(nc), o.threads, [&](int c) { ctx.build_points(static_cast<size_t>(c)); });
  {
    std::string rough;
    int nrough = 0;
    for (size_t c = 0; c < nc; ++c)
      if (ctx.borders[c].rough_rings > 0 && nrough++ < 4)
        rough += (rough.empty() ? "" : ", ") + captures[c].name + " (" + std::to_string(ctx.borders[c].rough_rings) + ")";
    if (nrough > 0)
      ctx.say("[scans] " + std::to_string(nrough) + " of " + std::to_string(nc) +
              " scans have borders rougher than their inside; rings weighed down by their noise: " + rough + (nrough > 4 ? ", ..." : ""));
  }

  if (o.correspondences.facing_search) ctx.facing_region = near_openings(neutral.V, neutral.F, o.correspondences.facing_reach_mm);
  if (o.ignore_unobserved && nc > 0) {
    // Within reach: within the final correspondence distance of the scan (posed), from the neutral.
    CorrespondenceOptions near = o.correspondences;
    near.max_distance_mm = o.final_max_distance_mm;
    near.reject_border = false;
    const RowMatrix3d NX = vertex_normals(neutral.V, neutral.F);
    auto reach = [&](const MeshSurface& surface, int threads) {
      const Correspondences c = find_correspondences(neutral.V, NX, surface, {}, near, threads);
      std::vector<char> r(static_cast<size_t>(nv), 0);
      for (int v = 0; v < nv; ++v) r[static_cast<size_t>(v)] = c.weight(v) > 0 ? 1 : 0;
      return r;
    };
    ctx.seen_neutral = reach(MeshSurface(neutral_scan.mesh.V, neutral_scan.mesh.F), o.threads);
    ctx.seen_by.resize(nc);
    parallel_for(static_cast<int>(nc), o.threads, [&](int c) { ctx.seen_by[static_cast<size_t>(c)] = reach(*ctx.surfaces[static_cast<size_t>(c)], 1); });
    ctx.outer_border = longest_border_loop(nv, neutral.F);
  }
  // Skin motion along the surface from shape images (RigFitOptions::flow_weight), for every
  // capture at its current pose.
  // `only`: recompute those captures' predictions (empty: all), then select again.
  auto compute_flow = [&](const std::vector<char>& only) {
    if (!ctx.flow_prior || ctx.flow_prior->empty()) return;
    ctx.flow_all.resize(nc);
    parallel_for(static_cast<int>(nc), o.threads, [&](int c) {
      if (!only.empty() && !only[static_cast<size_t>(c)]) return;
      ctx.flow_all[static_cast<size_t>(c)] = FlowTargets();
      if (!captures[static_cast<size_t>(c)].use) return;  // left out of the fit: nor does it count for the noise
      Mesh m = captures[static_cast<size_t>(c)].scan.mesh;
      transform_mesh(m, captures[static_cast<size_t>(c)].pose);
      ctx.flow_all[static_cast<size_t>(c)] = ctx.flow_prior->targets(m.V, m.F);
    });
    ctx.flow = ctx.flow_all;
    if (o.flow_significance > 0 || o.flow_min_motion_mm > 0)
      keep_significant_flow(ctx.flow, neutral.V, o.flow_significance, o.flow_min_motion_mm);
    if (!ctx.flow_face.empty())
      for (FlowTargets& t : ctx.flow) t.keep_if([&](size_t q) { return ctx.flow_face[static_cast<size_t>(t.vertex[q])] != 0; });
  };
  if (o.flow_weight > 0 && nc > 0) {
    std::vector<Eigen::Vector3d> landmarks;
    for (const auto& [name, x] : neutral_markers)
      if (!is_physical_marker(name)) landmarks.push_back(x);
    ctx.flow_prior = std::make_unique<FlowPrior>(neutral, neutral_scan.mesh, landmarks, ctx.seen_neutral, o.flow);
    if (o.flow_face_only) {
      const std::vector<int> region = face_regions_if_placed(neutral, face_markers(neutral, o, neutral_markers));
      if (!region.empty()) {
        ctx.flow_face.assign(static_cast<size_t>(nv), 0);
        for (int v = 0; v < nv; ++v) ctx.flow_face[static_cast<size_t>(v)] = region[static_cast<size_t>(v)] >= 0;
      }
    }
    compute_flow({});
    size_t n = 0, with = 0;
    for (const auto& f : ctx.flow) {
      n += f.size();
      with += f.size() > 0 ? 1 : 0;
    }
    ctx.say(ctx.flow_prior->empty() ? std::string("[flow] off: no skin of the neutral faces a common view")
                                     : "[flow] " + std::to_string(with) + " of " + std::to_string(nc) + " captures with skin motion from shape images (" +
                                           std::to_string(n / std::max<size_t>(with, 1)) + " vertices each; fewer than 4 captures give none)");
  }
  ctx.plan = rig.plan();
  ctx.weights.resize(nc);
  for (size_t c = 0; c < nc; ++c) ctx.weights[c] = rig.weights(captures[c].activations);

  const int ns = static_cast<int>(rig.shapes.size());
  // Which captures inform which muscle.
  std::vector<std::vector<size_t>> single(static_cast<size_t>(ns)), containing(static_cast<size_t>(ns));
  for (size_t c = 0; c < nc; ++c) {
    if (!captures[c].use) continue;
    const Eigen::VectorXd& w = ctx.weights[c];
    int active = 0, last = -1;
    for (int k = 0; k < ns; ++k)
      if (w(k) > 0) {
        ++active;
        last = k;
        containing[static_cast<size_t>(k)].push_back(c);
      }
    if (active == 1) single[static_cast<size_t>(last)].push_back(c);
  }
  result.muscles.resize(static_cast<size_t>(ns));
  const Eigen::VectorXd muscle_mu = Eigen::VectorXd::Constant(1, o.muscle_magnitude);
  std::vector<std::vector<bool>> still(static_cast<size_t>(ns));  // per muscle: skin held still (refit_stray_motion)
  // RigFitOptions::lid_anchor_reach_mm: each vertex's distance to the nearest eye opening (empty:
  // off, or no eye marker or opening to anchor to).
  std::vector<double> eye_opening_mm;
  if (o.lid_anchor_reach_mm > 0 && o.lid_anchor_magnitude > 0)
    eye_opening_mm = eye_opening_distances(neutral, face_markers(neutral, o, neutral_markers));
  // One muscle's problem over `caps`: from the neutral (single-action captures) or from the rest of
  // each capture's model; `stiff` starts with the wide smoothing and correspondence distance.
  auto muscle_problem = [&](int k, const std::vector<size_t>& caps, bool from_neutral, bool stiff) {
    FieldProblem p;
    p.name = rig.shapes[static_cast<size_t>(k)].name;
    for (size_t c : caps) {
      p.captures.push_back(c);
      p.coefficients.push_back(ctx.weights[c](k));
      p.bases.push_back(from_neutral ? neutral.V : ctx.model(c, k));
    }
    p.magnitude = muscle_mu;
    const std::optional<FaceRegion> region = facs_region(p.name);
    if (from_neutral && !eye_opening_mm.empty() && !ctx.seen_by.empty() && region && *region == FaceRegion::brows) {
      Eigen::VectorXd mu = Eigen::VectorXd::Constant(nv, o.muscle_magnitude);
      for (int v = 0; v < nv; ++v) {
        const double d = eye_opening_mm[static_cast<size_t>(v)] / o.lid_anchor_reach_mm;
        if (!(d < 1)) continue;
        if (!ctx.seen_by_any(caps, static_cast<size_t>(v))) mu(v) = std::max(mu(v), o.lid_anchor_magnitude * (1 - d) * (1 - d));
      }
      p.magnitude = mu;
    }
    p.still = still[static_cast<size_t>(k)];
    p.adaptive_support = true;
    p.rotation_aware = o.rotation_aware_membrane;
    p.use_flow = from_neutral;
    p.final_smoothness = o.muscle_smoothness_mm;
    p.initial_smoothness = stiff ? o.initial_smoothness_mm : o.muscle_smoothness_mm;
    p.initial_max_distance = stiff ? o.initial_max_distance_mm : o.final_max_distance_mm * 2;
    return p;
  };
  const ThreadShare all_threads(o.threads, 1);  // a fit alone
  std::mutex superseded_mutex;
  // A field's report, replacing the one of its earlier fit (kept in RigFitResult::superseded).
  auto replace_report = [&](FieldReport& slot, FieldReport report) {
    if (slot.iterations > 0) {
      std::lock_guard<std::mutex> lock(superseded_mutex);
      result.superseded.push_back(std::move(slot));
    }
    slot = std::move(report);
  };
  auto solve_muscle = [&](int k, const FieldProblem& p, bool from_zero, const ThreadShare& threads) {
    RowMatrix3d D = from_zero ? RowMatrix3d(RowMatrix3d::Zero(nv, 3)) : rig.shapes[static_cast<size_t>(k)].delta;
    replace_report(result.muscles[static_cast<size_t>(k)], fit_field(ctx, p, D, threads));
    rig.shapes[static_cast<size_t>(k)].delta = D;
  };

  // 1. Muscles with captures of their own: independent problems, in parallel.
  std::vector<int> independent, coupled;
  for (int k = 0; k < ns; ++k) {
    if (!single[static_cast<size_t>(k)].empty()) independent.push_back(k);
    else if (!containing[static_cast<size_t>(k)].empty()) coupled.push_back(k);
    else result.muscles[static_cast<size_t>(k)] = {rig.shapes[static_cast<size_t>(k)].name, {}, 0, "no capture", 0, 0, {}};
  }
  // Largest motions first (least static skin in their captures): they need the most iterations,
  // and started last they would leave the other threads idle at the end. Each muscle's fit is
  // independent of the order, so the rig is the same.
  std::vector<int> schedule = independent;
  auto motion = [&](int k) {
    double m = 0;
    for (size_t c : single[static_cast<size_t>(k)]) m = std::max(m, 1.0 - captures[c].static_fraction);
    return m;
  };
  std::stable_sort(schedule.begin(), schedule.end(), [&](int a, int b) { return motion(a) > motion(b); });
  std::atomic<int> done{0};
  if (!fit_muscles) {
    for (int k = 0; k < ns; ++k) result.muscles[static_cast<size_t>(k)] = {rig.shapes[static_cast<size_t>(k)].name, {}, 0, "kept", 0, 0, {}};
    ctx.say("[muscles] " + std::to_string(ns) + " kept as given; only the correctives are fitted");
  } else parallel_shared(static_cast<int>(schedule.size()), o.threads, [&](int j, const ThreadShare& share) {
    const int k = schedule[static_cast<size_t>(j)];
    const FieldProblem p = muscle_problem(k, single[static_cast<size_t>(k)], true, true);
    solve_muscle(k, p, true, share);
    ctx.say("[muscles " + std::to_string(++done) + "/" + std::to_string(independent.size() + coupled.size()) + "] " + p.name +
            ": " + result.muscles[static_cast<size_t>(k)].stop + " after " + std::to_string(result.muscles[static_cast<size_t>(k)].iterations) +
            " iterations, " + fmt_mm(result.muscles[static_cast<size_t>(k)].data_rms_mm) + " mm RMS");
  });

  // 1a. Skin moved apart from the action (RigFitOptions::refit_stray_motion), in rounds: a refit
  // may show a patch the first fit's check did not count as apart. The check's noise is the one
  // the validation's check uses: the scans' points about the fit (here the single actions').
  double stray_noise_mm = result.alignment_noise_mm;
  if (fit_muscles && o.refit_stray_motion && o.scan_to_model) {
    CorrespondenceOptions co = o.correspondences;
    co.max_distance_mm = o.final_max_distance_mm;
    std::vector<size_t> caps;
    for (int k : independent) caps.insert(caps.end(), single[static_cast<size_t>(k)].begin(), single[static_cast<size_t>(k)].end());
    std::vector<double> sigma(caps.size(), -1.0);
    parallel_for(static_cast<int>(caps.size()), o.threads, [&](int j) {
      const size_t c = caps[static_cast<size_t>(j)];
      if (ctx.points[c].P.rows() > 0) sigma[static_cast<size_t>(j)] = final_scan_to_model(ctx, c, ctx.model(c), co).robust_sigma;
    });
    sigma.erase(std::remove(sigma.begin(), sigma.end(), -1.0), sigma.end());
    if (!sigma.empty()) stray_noise_mm = median_of(sigma);
  }
  for (int round = 0; round < (fit_muscles && o.refit_stray_motion ? o.stray_refit_rounds : 0); ++round) {
    const std::vector<int> refit =
        hold_stray_motion(ctx, rig, neutral_markers, independent, single, stray_noise_mm, still, result.stray_motion_refits);
    if (refit.empty()) break;
    parallel_shared(static_cast<int>(refit.size()), o.threads, [&](int j, const ThreadShare& share) {
      const int k = refit[static_cast<size_t>(j)];
      solve_muscle(k, muscle_problem(k, single[static_cast<size_t>(k)], true, true), true, share);
    });
  }

  // 1b. Optional left/right symmetry prior for sided pairs (RigFitOptions::symmetry_weight):
  // each side refitted towards its partner's mirror image (both from the independent fits).
  if (fit_muscles && o.symmetry_weight > 0) {
    std::vector<std::pair<int, int>> sided;  // (shape, partner)
    for (int k : independent) {
      const std::string partner = right_partner(rig.shapes[static_cast<size_t>(k)].name);
      if (partner.empty()) continue;
      for (int kk : independent)
        if (rig.shapes[static_cast<size_t>(kk)].name == partner) {
          sided.push_back({k, kk});
          sided.push_back({kk, k});
        }
    }
    const MirrorMap mirror = sided.empty() ? MirrorMap() : mirror_map(neutral, neutral_markers, o.symmetry_max_mirror_mm, o.threads);
    if (!sided.empty() && mirror.empty()) {
      ctx.say("[symmetry] skipped: the neutral scan has fewer than two left/right marker pairs (*_L / *_R) to find the face's mirror plane");
    } else if (!sided.empty()) {
      std::vector<RowMatrix3d> before(rig.shapes.size());
      for (const auto& [k, kk] : sided) before[static_cast<size_t>(k)] = rig.shapes[static_cast<size_t>(k)].delta;
      CorrespondenceOptions co = o.correspondences;
      co.max_distance_mm = o.final_max_distance_mm;
      // Where each shape's own captures see the skin (at its current fit).
      std::vector<Eigen::VectorXd> seen(rig.shapes.size());
      parallel_for(static_cast<int>(sided.size()), o.threads, [&](int j) {
        const int k = sided[static_cast<size_t>(j)].first;
        Eigen::VectorXd m = Eigen::VectorXd::Zero(nv);
        for (size_t c : single[static_cast<size_t>(k)]) {
          const RowMatrix3d X = neutral.V + ctx.weights[c](k) * before[static_cast<size_t>(k)];
          const Correspondences cc = find_correspondences(X, vertex_normals(X, neutral.F), *ctx.surfaces[c], {}, co, 1);
          for (int v = 0; v < nv; ++v)
            if (cc.weight(v) > 0) m(v) = 1.0;
        }
        seen[static_cast<size_t>(k)] = std::move(m);
      });
      parallel_shared(static_cast<int>(sided.size()), o.threads, [&](int j, const ThreadShare& share) {
        const int k = sided[static_cast<size_t>(j)].first, kk = sided[static_cast<size_t>(j)].second;
        // The partner's fit mirrored, trusted only as far as the partner's scans saw it (a
        // partner's own hole fill carries no information across), and mostly where this shape's
        // captures do not see the skin.
        Correspondences prior;
        prior.target = mirror.apply(before[static_cast<size_t>(kk)], neutral.F);
        const Eigen::VectorXd partner_seen = mirror.apply_scalar(seen[static_cast<size_t>(kk)], neutral.F);
        prior.weight = Eigen::VectorXd::Zero(nv);
        prior.residual = Eigen::VectorXd::Zero(nv);
        std::vector<bool> where(static_cast<size_t>(nv), false);
        for (int v = 0; v < nv; ++v) {
          if (!mirror.image[static_cast<size_t>(v)].valid()) continue;
          const double trust = partner_seen(v);  // barycentric share of seen vertices at the image
          prior.weight(v) = o.symmetry_weight * trust * (seen[static_cast<size_t>(k)](v) > 0 ? o.symmetry_seen_share : 1.0);
          where[static_cast<size_t>(v)] = before[static_cast<size_t>(k)].row(v).norm() > 0 || prior.target.row(v).norm() > o.support_threshold_mm;
        }
        FieldProblem p = muscle_problem(k, single[static_cast<size_t>(k)], true, false);
        p.prior = &prior;
        p.support = mask_to_ids(dilate(where, neutral.F, ctx.rings_for(2.0 * o.muscle_smoothness_mm, 2)));
        solve_muscle(k, p, false, share);
      });
      ctx.say("[symmetry] " + std::to_string(sided.size() / 2) + " left/right pairs refitted towards each other's mirror image (" +
              std::to_string(mirror.pairs) + " marker pairs, median mirror distance " + fmt_mm(mirror.median_mm) + " mm)");
    }
  }

  // 2. Muscles seen only in combinations: coupled through those captures; block Gauss-Seidel.
  for (int sweep = 0; sweep < 3 && fit_muscles && !coupled.empty(); ++sweep)
    for (int k : coupled) {
      const FieldProblem p = muscle_problem(k, containing[static_cast<size_t>(k)], false, sweep == 0);
      solve_muscle(k, p, false, all_threads);
      if (sweep == 0) ctx.say("[muscles " + std::to_string(++done) + "/" + std::to_string(independent.size() + coupled.size()) + "] " +
                              p.name + " (from combinations only)");
    }

  std::vector<double> pose_change(nc, 0.0);
  std::vector<double> flow_pose_change(nc, 0.0);  // pose_change when the flow was last computed
  auto reposed = [&]() {
    std::vector<char> m(nc, 0);
    for (size_t c = 0; c < nc; ++c) {
      m[c] = pose_change[c] != flow_pose_change[c] ? 1 : 0;
      flow_pose_change[c] = pose_change[c];
    }
    return m;
  };
  // Combinations whose alignment lies far from their markers' pose: re-posed whatever their
  // static share (RigFitOptions::repose_far_from_markers).
  auto far_from_markers = [&](size_t c) {
    return o.repose_far_from_markers && captures[c].activations.size() > 1 &&
           captures[c].marker_shift_mm > o.pose.icp.flag_max_marker_shift_mm;
  };
  auto refine_poses = [&](bool combos, bool singles) {
    parallel_for(static_cast<int>(nc), o.threads, [&](int ci) {
      const size_t c = static_cast<size_t>(ci);
      if (!captures[c].use) return;
      const bool is_combo = captures[c].activations.size() > 1;
      if ((is_combo && !combos) || (!is_combo && !singles)) return;
      if (captures[c].static_fraction >= o.repose_max_static_fraction && !far_from_markers(c)) return;
      Mesh model = neutral;
      model.V = ctx.model(c);
      compute_normals(model);
      const AlignmentTarget target(model, neutral_markers, o.pose.icp.border_rings);
      const AlignmentResult r = refine_alignment(captures[c].scan, target, captures[c].pose, o.pose);
      if (r.stop == IcpStop::too_few_correspondences) return;
      pose_change[c] += transform_difference(r.scan_to_neutral, captures[c].pose, neutral.V).mean;
      captures[c].pose = r.scan_to_neutral;
      ctx.build_surface(c);
    });
  };
  if (fit_muscles && o.refine_single_poses) {
    refine_poses(false, true);
    ctx.say("[pose] single-action captures re-posed against their fitted shapes; muscles re-solved");
    parallel_shared(static_cast<int>(independent.size()), o.threads, [&](int j, const ThreadShare& share) {
      const int k = independent[static_cast<size_t>(j)];
      solve_muscle(k, muscle_problem(k, single[static_cast<size_t>(k)], true, false), false, share);
    });
  }

  // 3. Correctives, in order of size; the first sweep uses for each corrective the captures in
  //    which it is the largest active corrective (lower orders already in the model); later sweeps
  //    refine every corrective over all captures that activate it, from the last sweep's deltas
  //    (without the stiff phase unless RigFitOptions::corrective_resweep_stiff).
  const int ncorr = static_cast<int>(rig.correctives.size());
  result.correctives.resize(static_cast<size_t>(ncorr));
  if (ncorr > 0 && o.refine_combination_poses) {
    refine_poses(true, false);
    if (o.flow_correctives) compute_flow(reposed());
    std::string far;
    for (size_t c = 0; c < nc; ++c)
      if (captures[c].use && far_from_markers(c)) far += (far.empty() ? "" : ", ") + captures[c].name;
    ctx.say("[pose] combination captures re-posed against the sum of their muscle actions" +
            (far.empty() ? std::string()
                         : " (also " + far + ": aligned more than " + fmt_mm(o.pose.icp.flag_max_marker_shift_mm) + " mm from its markers' pose)"));
  }
  std::vector<Eigen::VectorXd> corr_mu(static_cast<size_t>(ncorr));
  std::vector<std::vector<int>> corr_support(static_cast<size_t>(ncorr));
  std::vector<size_t> order_size(static_cast<size_t>(ncorr));
  for (int k = 0; k < ncorr; ++k) {
    const Eigen::VectorXd ov = overlap(rig, rig.correctives[static_cast<size_t>(k)], o.overlap_scale_mm, o.overlap_members);
    corr_mu[static_cast<size_t>(k)] =
        (o.corrective_magnitude_inside + o.corrective_magnitude_outside * (1.0 - ov.array()).square()).matrix();
    order_size[static_cast<size_t>(k)] = rig.correctives[static_cast<size_t>(k)].members.size();
    std::vector<bool> where(static_cast<size_t>(nv), false);
    for (int v = 0; v < nv; ++v) where[static_cast<size_t>(v)] = ov(v) > 0.05;
    corr_support[static_cast<size_t>(k)] = mask_to_ids(dilate(where, neutral.F, ctx.rings_for(2.0 * o.corrective_smoothness_mm, 2)));
    if (corr_support[static_cast<size_t>(k)].empty()) corr_support[static_cast<size_t>(k)] = {0};
  }
  std::set<size_t> sizes(order_size.begin(), order_size.end());
  const int sweeps = std::max(1, o.corrective_sweeps);
  std::vector<Correspondences> attenuation(static_cast<size_t>(ncorr));  // RigFitOptions::corrective_attenuation_weight
  std::vector<AttenuationBase> attenuation_bases(static_cast<size_t>(ncorr));
  std::vector<std::vector<bool>> corrective_observed(static_cast<size_t>(ncorr));  // last fit's skin with data
  const RowMatrix3d neutral_normals = vertex_normals(neutral.V, neutral.F);
  for (int sweep = 0; sweep < sweeps && ncorr > 0; ++sweep) {
    if (sweep > 0 && o.refine_combination_poses) {
      refine_poses(true, false);
      if (o.flow_correctives) compute_flow(reposed());
    }
    for (size_t size : sizes) {
      std::vector<int> group;
      for (int k = 0; k < ncorr; ++k)
        if (order_size[static_cast<size_t>(k)] == size) group.push_back(k);
      // This order's attenuation priors, from the smaller correctives as this sweep has refitted them.
      if (sweep > 0 && o.corrective_attenuation_weight > 0)
        parallel_for(static_cast<int>(group.size()), o.threads, [&](int gj) {
          const int k = group[static_cast<size_t>(gj)];
          attenuation_bases[static_cast<size_t>(k)] = attenuation_base(rig, k, neutral_normals, o);
          AttenuationEstimate e =
              attenuation_estimate(attenuation_bases[static_cast<size_t>(k)], rig.correctives[static_cast<size_t>(k)].delta, neutral_normals, o,
                                   corrective_observed[static_cast<size_t>(k)]);
          Correspondences& prior = attenuation[static_cast<size_t>(k)];
          prior.target = std::move(e.target);
          prior.weight = std::move(e.weight);
          prior.residual = Eigen::VectorXd::Zero(nv);
        });
      // Within one order the correctives are fitted from the same state (Jacobi), in parallel.
      std::vector<RowMatrix3d> updated(group.size());
      std::vector<FieldReport> reports(group.size());
      parallel_shared(static_cast<int>(group.size()), o.threads, [&](int gj, const ThreadShare& share) {
        const int k = group[static_cast<size_t>(gj)];
        FieldProblem p;
        p.name = rig.correctives[static_cast<size_t>(k)].name();
        p.use_flow = o.flow_correctives;
        p.flow_within_base = true;
        for (size_t c = 0; c < nc; ++c) {
          if (!captures[c].use) continue;
          const Eigen::VectorXd a = ctx.plan.activations(ctx.weights[c]);
          if (a(k) <= 0) continue;
          if (sweep == 0) {
            // Only captures where no larger corrective is active.
            bool larger = false;
            for (int q = 0; q < ncorr; ++q)
              if (q != k && a(q) > 0 && order_size[static_cast<size_t>(q)] > size) larger = true;
            if (larger) continue;
          }
          p.captures.push_back(c);
          p.coefficients.push_back(a(k));
          p.bases.push_back(ctx.model(c, -1, k));
        }
        if (p.captures.empty() && sweep == 0) {
          // No minimal capture: use every capture that activates it.
          for (size_t c = 0; c < nc; ++c) {
            if (!captures[c].use) continue;
            const Eigen::VectorXd a = ctx.plan.activations(ctx.weights[c]);
            if (a(k) <= 0) continue;
            p.captures.push_back(c);
            p.coefficients.push_back(a(k));
            p.bases.push_back(ctx.model(c, -1, k));
          }
        }
        updated[static_cast<size_t>(gj)] = rig.correctives[static_cast<size_t>(k)].delta;
        if (p.captures.empty()) {
          reports[static_cast<size_t>(gj)] = {p.name, {}, 0, "no capture", 0, 0, {}};
          return;
        }
        p.magnitude = corr_mu[static_cast<size_t>(k)];
        if (o.local_support) p.support = corr_support[static_cast<size_t>(k)];
        if (sweep > 0 && o.corrective_attenuation_weight > 0) {
          p.prior = &attenuation[static_cast<size_t>(k)];
          if (o.corrective_attenuation_follows_fit) {
            p.attenuation = &attenuation_bases[static_cast<size_t>(k)];
            p.attenuation_normals = &neutral_normals;
          }
        }
        p.final_smoothness = p.initial_smoothness = o.corrective_smoothness_mm;
        p.initial_max_distance = o.final_max_distance_mm * 2;
        if (o.corrective_stiff_phase && (sweep == 0 || o.corrective_resweep_stiff)) {  // the muscles' schedule (RigFitOptions::corrective_stiff_phase)
          p.initial_smoothness = std::max(o.initial_smoothness_mm, o.corrective_smoothness_mm);
          p.initial_max_distance = o.initial_max_distance_mm;
        }
        if (o.corrective_model_in_holes) p.observed_out = &corrective_observed[static_cast<size_t>(k)];
        reports[static_cast<size_t>(gj)] = fit_field(ctx, p, updated[static_cast<size_t>(gj)], share);
      });
      for (size_t gj = 0; gj < group.size(); ++gj) {
        rig.correctives[static_cast<size_t>(group[gj])].delta = updated[gj];
        replace_report(result.correctives[static_cast<size_t>(group[gj])], std::move(reports[gj]));
      }
      ctx.say("[correctives] sweep " + std::to_string(sweep + 1) + ", order " + std::to_string(size) + ": " +
              std::to_string(group.size()) + " fitted");
    }
    if (fit_muscles && o.joint_refinement && sweep + 1 < sweeps) {
      // Muscles re-solved over every capture that contains them, correctives fixed.
      for (int k = 0; k < ns; ++k) {
        if (containing[static_cast<size_t>(k)].empty()) continue;
        solve_muscle(k, muscle_problem(k, containing[static_cast<size_t>(k)], false, false), false, all_threads);
      }
    }
  }

  // 3b. Correctives on the skin no capture sees (RigFitOptions::corrective_continue_unseen).
  // The final pairs that find that skin are kept: the validation reuses those of every capture
  // whose model the continuation leaves as it was (the single actions', and those whose
  // correctives have no unseen skin), the same pairs it would search for again.
  struct FinalPairs {
    bool valid = false;
    RowMatrix3d model;
    Correspondences model_to_scan;
    ScanToModel scan_to_model;
  };
  std::vector<FinalPairs> final_pairs(nc);
  CorrespondenceOptions co = o.correspondences;  // the final pairs' options, here and in the validation
  co.max_distance_mm = o.final_max_distance_mm;
  if (o.corrective_continue_unseen && ncorr > 0 && nc > 0) {
    std::vector<std::vector<char>> seen_by(nc);
    parallel_for(static_cast<int>(nc), o.threads, [&](int ci) {
      const size_t c = static_cast<size_t>(ci);
      if (!captures[c].use) return;
      std::vector<char>& seen = seen_by[c];
      seen.assign(static_cast<size_t>(nv), 0);
      FinalPairs& f = final_pairs[c];
      f.model = ctx.model(c);
      f.model_to_scan = find_correspondences(f.model, vertex_normals(f.model, neutral.F), *ctx.surfaces[c], {}, co, 1);
      for (int v = 0; v < nv; ++v)
        if (f.model_to_scan.weight(v) > 0) seen[static_cast<size_t>(v)] = 1;
      if (o.scan_to_model && ctx.points[c].P.rows() > 0) {
        f.scan_to_model = final_scan_to_model(ctx, c, f.model, co);
        for (const BaryConstraint& b : f.scan_to_model.constraints)
          for (int j = 0; j < 3; ++j) seen[static_cast<size_t>(b.v[j])] = 1;
      }
      f.valid = true;
    });
    std::vector<bool> unseen(static_cast<size_t>(nv), true);
    int num_seen = 0;
    for (int v = 0; v < nv; ++v) {
      for (size_t c = 0; c < nc && unseen[static_cast<size_t>(v)]; ++c)
        if (!seen_by[c].empty() && seen_by[c][static_cast<size_t>(v)]) unseen[static_cast<size_t>(v)] = false;
      if (!unseen[static_cast<size_t>(v)]) ++num_seen;
    }
    if (num_seen > 0) {
      parallel_for(ncorr, o.threads, [&](int k) {
        RowMatrix3d& delta = rig.correctives[static_cast<size_t>(k)].delta;
        std::vector<bool> fill(static_cast<size_t>(nv), false);  // unseen skin the field lives on
        for (int v = 0; v < nv; ++v) fill[static_cast<size_t>(v)] = unseen[static_cast<size_t>(v)] && delta.row(v).squaredNorm() > 0;
        delta = ctx.solver.continue_field(delta, fill, o.corrective_smoothness_mm);
      });
      result.unseen_vertices = nv - num_seen;
      ctx.say("[correctives] continued into the " + std::to_string(nv - num_seen) + " template vertices no capture sees");
    }
  }

  // 4. Residuals per capture and the interference analysis.
  result.captures.resize(nc);
  std::vector<Correspondences> final_corr(nc);
  std::vector<double> sigmas(nc, 0.0), scan_sigmas(nc, -1.0);
  // Per capture and model vertex: how many scan samples determine the model there (each scan
  // point shared among its closest triangle's vertices by its barycentric weights).
  std::vector<Eigen::VectorXd> samples(nc);
  parallel_for(static_cast<int>(nc), o.threads, [&](int ci) {
    const size_t c = static_cast<size_t>(ci);
    CaptureResidual& r = result.captures[c];
    r.name = captures[c].name;
    r.num_active = static_cast<int>(captures[c].activations.size());
    r.pose_change_mm = pose_change[c];
    r.scan_border_rings = ctx.borders[c].rough_rings;
    const Eigen::VectorXd& m = ctx.solver.vertex_areas();
    auto rms_of = [&](const Correspondences& k) {
      double s2 = 0, sa = 0;
      for (int i = 0; i < nv; ++i)
        if (k.weight(i) > 0) {
          s2 += m(i) * k.residual(i) * k.residual(i);
          sa += m(i);
        }
      return sa > 0 ? std::sqrt(s2 / sa) : 0.0;
    };
    const RowMatrix3d Xc = ctx.model(c);
    FinalPairs& pairs_kept = final_pairs[c];
    const bool reuse = pairs_kept.valid && pairs_kept.model == Xc;  // the same model: the same pairs, to the bit
    if (reuse) final_corr[c] = std::move(pairs_kept.model_to_scan);
    else final_corr[c] = find_correspondences(Xc, vertex_normals(Xc, neutral.F), *ctx.surfaces[c], {}, co, 1);
    r.corrected_rms_mm = rms_of(final_corr[c]);
    r.coverage = static_cast<double>(final_corr[c].num_valid) / nv;
    sigmas[c] = final_corr[c].robust_sigma;
    samples[c] = Eigen::VectorXd::Zero(nv);
    if (o.scan_to_model && ctx.points[c].P.rows() > 0) {
      const ScanToModel s2m = reuse ? std::move(pairs_kept.scan_to_model) : final_scan_to_model(ctx, c, Xc, co);
      scan_sigmas[c] = s2m.robust_sigma;
      const double stride = ctx.points[c].stride;
      for (const BaryConstraint& k : s2m.constraints)
        for (int j = 0; j < 3; ++j) samples[c](k.v[j]) += stride * k.b[j];
    } else {
      for (int i = 0; i < nv; ++i) samples[c](i) = final_corr[c].weight(i) > 0 ? 1.0 : 0.0;
    }
    if (ncorr > 0 && r.num_active > 1) {
      RowMatrix3d Xp = neutral.V;
      for (int k = 0; k < ns; ++k) Xp += ctx.weights[c](k) * rig.shapes[static_cast<size_t>(k)].delta;
      r.pure_sum_rms_mm = rms_of(find_correspondences(Xp, vertex_normals(Xp, neutral.F), *ctx.surfaces[c], {}, co, 1));
    } else {
      r.pure_sum_rms_mm = r.corrected_rms_mm;
    }
  });
  {
    auto upper_median = [](const std::vector<double>& v, double fallback) { return v.empty() ? fallback : median_of(v); };
    result.noise_sigma_mm = upper_median(sigmas, 0.0);
    std::vector<double> measured;  // captures whose scan points were paired (-1: none)
    for (double x : scan_sigmas)
      if (x >= 0) measured.push_back(x);
    result.scan_noise_sigma_mm = upper_median(measured, result.noise_sigma_mm);
  }
  const double threshold = o.suggestion_threshold_sigmas * result.noise_sigma_mm;
  std::set<std::set<std::string>> declared;
  for (const auto& c : rig.correctives) declared.insert(std::set<std::string>(c.members.begin(), c.members.end()));
  std::map<std::set<std::string>, InterferenceSuggestion> best;
  const Eigen::VectorXd& m = ctx.solver.vertex_areas();
  for (size_t c = 0; c < nc; ++c) {
    if (!captures[c].use || captures[c].activations.size() < 2) continue;
    std::vector<int> active;
    for (int k = 0; k < ns; ++k)
      if (ctx.weights[c](k) > 0) active.push_back(k);
    std::vector<std::vector<int>> candidates;
    for (size_t a = 0; a < active.size(); ++a)
      for (size_t b = a + 1; b < active.size(); ++b) candidates.push_back({active[a], active[b]});
    if (active.size() > 2) candidates.push_back(active);
    for (const auto& cand : candidates) {
      std::set<std::string> names;
      std::vector<std::string> ordered;
      for (int k : cand) {
        names.insert(rig.shapes[static_cast<size_t>(k)].name);
        ordered.push_back(rig.shapes[static_cast<size_t>(k)].name);
      }
      if (declared.count(names)) continue;
      Corrective tmp;
      tmp.members = ordered;
      tmp.member_indices = cand;
      const Eigen::VectorXd ov = overlap(rig, tmp, o.overlap_scale_mm, o.overlap_members);
      // The residual over the overlap, against the capture's misfit where only some of the
      // members move: interference is what the overlap adds to the fit's general error.
      double s2 = 0, sa = 0, b2 = 0, ba = 0;
      for (int i = 0; i < nv; ++i) {
        if (final_corr[c].weight(i) <= 0) continue;
        const double r2 = m(i) * final_corr[c].residual(i) * final_corr[c].residual(i);
        if (ov(i) >= 1.0) {
          s2 += r2;
          sa += m(i);
          continue;
        }
        bool any = false;
        for (int k : cand) any = any || rig.shapes[static_cast<size_t>(k)].delta.row(i).norm() > o.overlap_scale_mm;
        if (any) {
          b2 += r2;
          ba += m(i);
        }
      }
      if (sa <= 0) continue;
      const double rms = std::sqrt(s2 / sa);
      const double baseline = ba > 0 ? std::sqrt(b2 / ba) : 0.0;
      if (rms <= threshold || rms <= o.suggestion_excess_ratio * baseline) continue;
      auto& slot = best[names];
      if (rms > slot.rms_mm) {
        slot.members = ordered;
        slot.capture = captures[c].name;
        slot.rms_mm = rms;
        slot.threshold_mm = std::max(threshold, o.suggestion_excess_ratio * baseline);
        slot.text = corrective_name(ordered) + ": " + fmt_mm(rms) + " mm RMS interference in capture " + captures[c].name +
                    ", add it as a corrective";
      }
    }
  }
  for (auto& [k, s] : best) result.suggestions.push_back(s);
  std::sort(result.suggestions.begin(), result.suggestions.end(),
            [](const auto& a, const auto& b) { return a.rms_mm > b.rms_mm; });
  // Declared correctives: is the delta distinguishable from zero? A corrective fitted to noise alone
  // is the noise smoothed by the field's regulariser. With sample density rho (scan points per mm^2,
  // each weighted by the square of the corrective's activation in its capture), scan noise sigma and
  // smoothing length l, the bending regulariser's equivalent kernel (response 1 / (1 + l^4 k^4))
  // averages the noise over an area of 16 l^2, so the null delta's RMS is about
  // sigma / sqrt(rho * 16 l^2); a template coarser than that averages over half a vertex's area
  // instead. Below suggestion_threshold_sigmas of those standard errors the scans do not show the
  // corrective is needed. (Until results version 2026-12-14.10 the delta was compared with 3 sigma
  // of one model vertex's residual: a bar that ignored how many samples the overlap holds and grew
  // with the template's density; see docs/fitting.md.)
  const double sigma_scan = result.scan_noise_sigma_mm;
  const double l = o.corrective_smoothness_mm;
  std::vector<Eigen::VectorXd> activations(nc);  // every corrective's activation in each capture
  for (size_t c = 0; c < nc; ++c) activations[c] = ctx.plan.activations(ctx.weights[c]);
  for (int k = 0; k < ncorr; ++k) {
    const Corrective& cr = rig.correctives[static_cast<size_t>(k)];
    const Eigen::VectorXd ov = overlap(rig, cr, o.overlap_scale_mm, o.overlap_members);
    double s2 = 0, sa = 0, n = 0;
    int nov = 0;
    for (int i = 0; i < nv; ++i)
      if (ov(i) >= 1.0) {
        s2 += m(i) * cr.delta.row(i).squaredNorm();
        sa += m(i);
        ++nov;
      }
    if (!(sa > 0)) continue;
    for (size_t c = 0; c < nc; ++c) {
      if (!captures[c].use) continue;
      const double a = activations[c](k);
      if (a == 0.0) continue;
      for (int i = 0; i < nv; ++i)
        if (ov(i) >= 1.0) n += a * a * samples[c](i);
    }
    if (!(n > 0)) continue;  // no scan sees the overlap: nothing to judge it by
    const double rho = n / sa;
    const double averaged = rho * std::max(16.0 * l * l, 0.5 * sa / nov);
    const double se = sigma_scan / std::sqrt(std::max(averaged, 1.0));
    const double bar = o.suggestion_threshold_sigmas * se;
    const double rms = std::sqrt(s2 / sa);
    if (rms < bar) {
      char sigmas_text[32];
      std::snprintf(sigmas_text, sizeof sigmas_text, "%g", o.suggestion_threshold_sigmas);
      InterferenceSuggestion s;
      s.members = cr.members;
      s.declared = true;
      s.rms_mm = rms;
      s.threshold_mm = bar;
      s.text = cr.name() + ": declared, but its delta (" + fmt_mm(rms) + " mm RMS over the overlap) is within " +
               sigmas_text + " standard errors of zero (" + fmt_mm(bar) + " mm: scan noise " +
               fmt_mm(sigma_scan) + " mm over " + std::to_string(static_cast<long>(std::lround(n))) +
               " scan samples); the scans do not show it is needed, it could be dropped";
      result.suggestions.push_back(s);
    }
  }
  // Refits of different fields may have finished in any order; one field's are in fit order.
  std::stable_sort(result.superseded.begin(), result.superseded.end(),
                   [](const FieldReport& a, const FieldReport& b) { return a.name < b.name; });
  return result;
}
}  // namespace

RigFitResult fit_rig(const Mesh& neutral, const Scan& neutral_scan, const Session& session, std::vector<CaptureData>& captures,
                     const RigFitOptions& options, const FitProgress& progress) {
  return fit_rig_impl(neutral, neutral_scan, session, captures, options, progress, nullptr);
}

RigFitResult fit_correctives(const Rig& shapes, const Scan& neutral_scan, const Session& session, std::vector<CaptureData>& captures,
                             const RigFitOptions& options, const FitProgress& progress) {
  const Eigen::Index nv = shapes.neutral.V.rows();
  if (nv == 0) throw InvalidInputError("fit_correctives: the rig whose shapes are kept has an empty neutral");
  for (const auto& s : session.shapes) {
    const int k = shapes.shape_index(s.name);
    if (k < 0)
      throw InvalidInputError("fit_correctives: the rig whose shapes are kept has no shape " + s.name +
                              " (every muscle action of the session must be given)");
    if (shapes.shapes[static_cast<size_t>(k)].delta.rows() != nv || shapes.shapes[static_cast<size_t>(k)].delta.cols() != 3)
      throw InvalidInputError("fit_correctives: shape " + s.name + " has " + std::to_string(shapes.shapes[static_cast<size_t>(k)].delta.rows()) +
                              " vertices, its neutral " + std::to_string(nv));
  }
  return fit_rig_impl(shapes.neutral, neutral_scan, session, captures, options, progress, &shapes);
}

}  // namespace superpose::solver
