#include "superpose/solver/fit_neutral.hpp"

#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/mesh/topology.hpp"
#include "superpose/solver/align.hpp"

#include <cmath>
#include <memory>

namespace superpose::solver {

NeutralFitResult fit_neutral(const Mesh& template_mesh, const TemplateMarkers& template_markers, const Scan& neutral,
                             const NeutralFitOptions& o) {
  NeutralFitResult res;
  // 1. Similarity from the named correspondences (landmarks and physical markers).
  std::vector<Eigen::Vector3d> src, dst;
  std::vector<PointConstraint> landmarks;
  for (const auto& [name, v] : template_markers) {
    const auto it = neutral.markers.find(name);
    if (it == neutral.markers.end()) continue;
    src.push_back(template_mesh.V.row(v).transpose());
    dst.push_back(it->second);
    landmarks.push_back({v, it->second, 0.0});
  }
  res.similarity = umeyama(src, dst, std::vector<double>(src.size(), 1.0), o.similarity_scale,
                           "neutral scan markers matched to template markers");
  double lm2 = 0;
  for (size_t i = 0; i < src.size(); ++i) lm2 += (res.similarity.apply(src[i]) - dst[i]).squaredNorm();
  res.landmark_rms_mm = std::sqrt(lm2 / static_cast<double>(src.size()));

  const RowMatrix3d X0 = res.similarity.apply(template_mesh.V);
  const FieldSolver solver(X0, template_mesh.F, o.membrane);
  Mesh scan = neutral.mesh;
  if (!scan.has_normals()) compute_normals(scan);
  MeshSurface surface(scan.V, scan.F);
  const std::vector<bool> template_border = boundary_vertices(template_mesh.num_vertices(), template_mesh.F);
  const BorderCurvatureFill border_fill(template_mesh.F, template_border, template_mesh.num_vertices());  // model_chord_lift's curvature
  // Scan points pull by their area times the scan's trust there (rough border rings weigh less).
  const ScanBorder border = check_scan_border(scan, o.correspondences);
  border.mark(surface);
  const Eigen::VectorXd scan_areas = vertex_areas(scan.V, scan.F).cwiseProduct(border.weight);
  res.scan_border_rings = border.rough_rings;
  const double area = solver.vertex_areas().sum();

  RowMatrix3d D = RowMatrix3d::Zero(X0.rows(), 3);
  const Eigen::VectorXd mu = Eigen::VectorXd::Constant(1, o.magnitude);
  const size_t stages = std::min({o.smoothness_schedule_mm.size(), o.landmark_schedule.size(), o.max_distance_schedule_mm.size()});
  Correspondences corr;
  FieldSolver::Workspace workspace;
  workspace.reuse_tolerance = o.factor_reuse_tolerance;
  std::unique_ptr<MeshSurface> model;
  ClosestPointCache scan_hints(kScanSearchSlackMm), model_hints(kModelSearchSlackMm);  // most searches need no tree descent
  res.stop = "schedule complete";
  // The facing search (off by default here) near the template's openings only, as in the fields.
  const std::vector<bool> facing_region = o.correspondences.facing_search
                                              ? near_openings(X0, template_mesh.F, o.correspondences.facing_reach_mm)
                                              : std::vector<bool>();
  for (size_t s = 0; s < stages; ++s) {
    CorrespondenceOptions co = o.correspondences;
    co.max_distance_mm = o.max_distance_schedule_mm[s];
    for (auto& l : landmarks) l.weight = o.landmark_schedule[s] * area / static_cast<double>(landmarks.size());
    for (int it = 0; it < o.iterations_per_stage; ++it) {
      check_interrupt();
      const RowMatrix3d X = X0 + D;
      const RowMatrix3d NX = vertex_normals(X, template_mesh.F);
      const Eigen::VectorXd kx = co.chord_lift > 0 || co.model_chord_lift > 0 ? mean_curvature(X, NX, template_mesh.F, template_border) : Eigen::VectorXd();
      corr = find_correspondences(X, NX, surface, {}, co, o.threads, &scan_hints, nullptr, &kx);
      if (corr.num_valid < 10) throw SolverError("neutral fit: the template found no scan surface within " +
                                                 std::to_string(co.max_distance_mm) + " mm (are the landmarks right?)");
      ScanToModel s2m;
      if (o.scan_to_model) {
        if (!model) model = std::make_unique<MeshSurface>(X, template_mesh.F);
        else model->update_positions(X);
        const Eigen::VectorXd km = co.model_chord_lift > 0 ? border_fill.apply(kx) : Eigen::VectorXd();
        s2m = find_scan_to_model(*model, scan.V, scan.N, scan_areas, {}, co, o.threads, &model_hints, &facing_region, &km);
      }
      std::vector<FieldData> data(1);
      data[0].base = &X0;
      data[0].correspondences = &corr;
      if (o.scan_to_model) data[0].scan_to_model = &s2m;
      data[0].points = landmarks;
      const RowMatrix3d Dn = solver.solve(data, o.smoothness_schedule_mm[s], mu, workspace);
      const double change = (Dn - D).rowwise().norm().maxCoeff();
      D = Dn;
      FitIteration fi;
      fi.stage = static_cast<int>(s);
      fi.iteration = it;
      fi.rms_mm = corr.weighted_rms;
      fi.valid = corr.num_valid;
      fi.data = data_energy(solver, data, D);
      fi.regulariser = solver.regulariser(D, o.smoothness_schedule_mm[s], mu);
      fi.max_change_mm = change;
      res.history.push_back(fi);
      ++res.iterations;
      if (change < o.convergence_mm) break;
    }
  }
  res.neutral = template_mesh;
  res.neutral.V = X0 + D;
  compute_normals(res.neutral);
  // Final figures against the scan.
  CorrespondenceOptions co = o.correspondences;
  co.max_distance_mm = o.max_distance_schedule_mm[stages - 1];
  corr = find_correspondences(res.neutral.V, res.neutral.N, surface, {}, co, o.threads);
  res.rms_mm = corr.weighted_rms;
  res.coverage = static_cast<double>(corr.num_valid) / static_cast<double>(res.neutral.num_vertices());
  return res;
}

}  // namespace superpose::solver
