// Fit benchmark: align + neutral + muscles + correctives on a dataset, with the time split and
// peak memory, and the errors against gt/ (vertex RMS of the neutral and of every delta).
// usage: bench_fit DATASET_DIR [--out RIG_DIR] [--stage neutral|refine|muscles|all] [--set key=value ...]
//   refine: the neutral fit and its refinement from the captures, no field iterations
//   gt/ may be ict-dev's or ict-demo's lighter one (vertex lists, no face region or capture surfaces)
//   keys: diag (per-vertex error files in /tmp), neutral_final_mm, muscle_mm, corrective_mm, initial_mm, sweeps, resweep_stiff(0/1), far_markers(0/1), pose(0/1), single_pose(0/1), joint(0/1), sensitivity=EPS and sensitivity_runs=N (refit the correctives against the muscles perturbed by EPS relative; prints how far they move), sensitivity_whole=EPS (the rig stage again from the neutral perturbed so)
#include "bench_util.hpp"

#include <array>
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/closest_point.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/solver/align.hpp"
#include "superpose/solver/fit_neutral.hpp"
#include "superpose/solver/fit_rig.hpp"

#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <map>
#include <random>
#include <set>

using namespace superpose;

static int run(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: bench_fit DATASET_DIR [--out DIR] [--stage neutral|refine|muscles|all] [--set k=v]...\n");
    return 2;
  }
  const std::string ds = argv[1];
  std::string out, stage = "all";
  std::map<std::string, double> set;
  for (int i = 2; i < argc; i += 2) {
    const bool known = !std::strcmp(argv[i], "--out") || !std::strcmp(argv[i], "--stage") || !std::strcmp(argv[i], "--set");
    if (!known || i + 1 >= argc) {
      std::fprintf(stderr, "bench_fit: %s: expected --out DIR, --stage neutral|refine|muscles|all or --set key=value\n", argv[i]);
      return 2;
    }
    if (!std::strcmp(argv[i], "--out")) out = argv[i + 1];
    else if (!std::strcmp(argv[i], "--stage")) stage = argv[i + 1];
    else {
      const std::string kv = argv[i + 1];
      char* end = nullptr;
      const size_t eq = kv.find('=');
      const std::string value = eq == std::string::npos ? "" : kv.substr(eq + 1);
      const double x = std::strtod(value.c_str(), &end);
      if (eq == std::string::npos || eq == 0 || value.empty() || *end != '\0') {
        std::fprintf(stderr, "bench_fit: --set %s: expected key=number\n", kv.c_str());
        return 2;
      }
      set[kv.substr(0, eq)] = x;
    }
  }
  if (stage != "neutral" && stage != "refine" && stage != "muscles" && stage != "all") {
    std::fprintf(stderr, "bench_fit: --stage %s: expected neutral, refine, muscles or all\n", stage.c_str());
    return 2;
  }
  std::set<std::string> read_keys;  // the --set keys the run asked for (unknown ones are an error at the end)
  auto get = [&](const std::string& k, double def) {
    read_keys.insert(k);
    return set.count(k) ? set[k] : def;
  };
  auto unknown_keys = [&] {
    std::string bad;
    for (const auto& [k, v] : set)
      if (!read_keys.count(k)) bad += (bad.empty() ? "" : ", ") + k;
    if (!bad.empty()) std::fprintf(stderr, "bench_fit: unknown --set keys (nothing read them): %s\n", bad.c_str());
    return bad.empty() ? 0 : 2;
  };
  bench::Timer total, t;
  const Session s = io::read_session(ds + "/session.json");
  io::SessionData d = io::load_session(s);
  const double t_read = t.seconds();
  t.reset();
  // The unavoidable work: one k-d tree per scan and 20 nearest-neighbour passes of the template
  // (placed on each scan by its markers, so the queries are where the fit makes them).
  if (get("unavoidable", 1) != 0) {
    std::vector<double> sinks(d.scans.size(), 0.0);
    parallel_for(static_cast<int>(d.scans.size()), 0, [&](int i) {
      const Scan& sc = d.scans[static_cast<size_t>(i)];
      const KdTree tree(sc.mesh.V);
      std::vector<Eigen::Vector3d> a, b;
      for (const auto& [name, vi] : d.template_markers) {
        const auto it = sc.markers.find(name);
        if (it == sc.markers.end()) continue;
        a.push_back(d.template_mesh.V.row(vi).transpose());
        b.push_back(it->second);
      }
      const RowMatrix3d Q = solver::umeyama(a, b, std::vector<double>(a.size(), 1.0), true).apply(d.template_mesh.V);
      std::vector<int> idx;
      std::vector<double> d2;
      for (int pass = 0; pass < 20; ++pass) {
        tree.nearest_all(Q, idx, d2, 1);
        sinks[static_cast<size_t>(i)] += d2[0];
      }
    });
    double sink = 0;
    for (double x : sinks) sink += x;
    std::printf("unavoidable work (read + trees + 20 NN passes): %.2f s (sink %g)\n", t_read + t.seconds(), sink);
  }
  const double t_unavoidable = t_read + t.seconds();
  t.reset();
  solver::AlignOptions ao;
  ao.icp.window_noise_factor = get("align_wnf", ao.icp.window_noise_factor);
  const auto al = solver::align_scans(d.scans, d.neutral, ao);
  const double t_align = t.seconds();
  t.reset();
  solver::NeutralFitOptions no;
  if (set.count("neutral_final_mm")) {
    const double f = get("neutral_final_mm", 1.0);
    for (auto& x : no.smoothness_schedule_mm) x = std::max(x * f / no.smoothness_schedule_mm.back(), 0.0);
  }
  no.correspondences.reject_border = get("border", 1) != 0;
  no.correspondences.max_normal_angle_deg = get("angle", no.correspondences.max_normal_angle_deg);
  if (set.count("maxd")) for (auto& x : no.max_distance_schedule_mm) x = std::max(x, get("maxd", 3));
  no.correspondences.point_to_point = get("p2p", no.correspondences.point_to_point);
  no.correspondences.min_robust_scale_mm = get("min_robust", no.correspondences.min_robust_scale_mm);
  no.correspondences.chord_lift = get("chord_neutral", get("chord", no.correspondences.chord_lift));
  no.correspondences.model_chord_lift = get("mchord_neutral", get("mchord", no.correspondences.model_chord_lift));
  no.correspondences.reciprocal_ratio = get("recip", no.correspondences.reciprocal_ratio);
  no.correspondences.reciprocal_gap_mm = get("recip_gap", no.correspondences.reciprocal_gap_mm);
  no.correspondences.facing_search = get("nfacing", no.correspondences.facing_search ? 1 : 0) != 0;
  no.scan_to_model = get("s2m", 1) != 0;
  no.membrane = get("neutral_membrane", no.membrane);
  no.iterations_per_stage = static_cast<int>(get("neutral_iters", no.iterations_per_stage));
  no.factor_reuse_tolerance = get("neutral_reuse", no.factor_reuse_tolerance);
  const auto nf = solver::fit_neutral(d.template_mesh, d.template_markers, d.neutral, no);
  const double t_neutral = t.seconds();
  // gt/ as ict-dev has it; a lighter one (ict-demo's: vertex lists in template topology, no face
  // region, no capture surfaces) is read too, with the template's faces and the whole mesh as region.
  io::ReadMeshOptions vertex_lists;
  vertex_lists.allow_empty = true;
  auto read_gt = [&](const std::string& path) {
    Mesh m = io::read_obj(path, vertex_lists);
    if (m.num_vertices() != d.template_mesh.num_vertices())
      throw std::runtime_error(path + ": " + std::to_string(m.num_vertices()) + " vertices, expected the template's " +
                               std::to_string(d.template_mesh.num_vertices()));
    if (m.F.rows() == 0) m.F = d.template_mesh.F;
    return m;
  };
  const Mesh gN = read_gt(ds + "/gt/neutral.obj");
  const bool have_region = std::filesystem::exists(ds + "/gt/face_region.json");
  const bool have_surfaces = std::filesystem::is_directory(ds + "/gt/surfaces");
  std::vector<int> region;
  if (have_region) region = bench::read_face_region(ds + "/gt/face_region.json");
  else for (int v = 0; v < gN.num_vertices(); ++v) region.push_back(v);
  if (!have_region || !have_surfaces)
    std::printf("gt/ without%s%s: errors over the whole template%s\n", have_region ? "" : " face_region.json",
                have_surfaces ? "" : " surfaces/", have_surfaces ? "" : ", no per-capture or pose errors");
  const bool diag = get("diag", 0) != 0;  // per-vertex errors into /tmp/neutral_diag*.txt, /tmp/capdiag_*.txt
  auto vrms = [&](const RowMatrix3d& E) {
    double s2 = 0;
    for (int v : region) s2 += E.row(v).squaredNorm();
    return std::sqrt(s2 / static_cast<double>(region.size()));
  };
  // Symmetric surface RMS over the face region (as score.py measures, vertices only).
  auto surf_rms = [&](const RowMatrix3d& A, const RowMatrix3d& B) {
    const MeshSurface sa(A, gN.F), sb(B, gN.F);
    double s2 = 0;
    for (int v : region) {
      s2 += sb.closest(A.row(v).transpose()).squared_distance;
      s2 += sa.closest(B.row(v).transpose()).squared_distance;
    }
    return std::sqrt(s2 / (2.0 * static_cast<double>(region.size())));
  };
  std::printf("neutral surface rms vs gt %.4f mm\n", surf_rms(nf.neutral.V, gN.V));
  {
    const MeshSurface scan_surf(d.neutral.mesh.V, d.neutral.mesh.F), gs(gN.V, gN.F);
    solver::CorrespondenceOptions co;
    co.max_distance_mm = 3.0;
    co.reject_border = get("border", 1) != 0;
    const auto cc = solver::find_correspondences(nf.neutral.V, nf.neutral.N, scan_surf, {}, co, 0);
    double s2v = 0, s2i = 0;
    int nvld = 0, ninv = 0;
    for (int v : region) {
      const double e = gs.closest(nf.neutral.V.row(v).transpose()).squared_distance;
      if (cc.weight(v) > 0) { s2v += e; ++nvld; } else { s2i += e; ++ninv; }
    }
    if (FILE* f = diag ? std::fopen("/tmp/neutral_diag.txt", "w") : nullptr) {
      for (int v = 0; v < nf.neutral.num_vertices(); ++v)
        std::fprintf(f, "%d %g %g\n", v, std::sqrt(gs.closest(nf.neutral.V.row(v).transpose()).squared_distance), cc.weight(v));
      std::fclose(f);
    }
    std::printf("face region: %d with data (surf rms %.4f), %d without (surf rms %.4f)\n", nvld, std::sqrt(s2v / std::max(1, nvld)),
                ninv, std::sqrt(s2i / std::max(1, ninv)));
  }
  std::printf("neutral: %d iterations, scan rms %.4f, coverage %.3f, vertex rms vs gt %.4f mm, landmark rms %.3f\n", nf.iterations,
              nf.rms_mm, nf.coverage, vrms(nf.neutral.V - gN.V), nf.landmark_rms_mm);
  for (const auto& h : nf.history)
    std::printf("  stage %d it %d rms %.4f valid %d data %.4g reg %.4g change %.4f\n", h.stage, h.iteration, h.rms_mm, h.valid, h.data,
                h.regulariser, h.max_change_mm);
  if (!out.empty()) {
    io::make_directories(out);
    io::write_obj(out + "/neutral.obj", nf.neutral);
  }
  if (stage == "neutral") return 0;
  std::vector<solver::CaptureData> caps = solver::make_captures(d.scans, al);
  if (get("gt_pose", 0) != 0)  // diagnostic: the true poses instead of the alignment's
    for (auto& c : caps) c.pose = bench::read_gt_rigid(ds + "/gt/rigid/" + c.name + ".json");
  solver::RigFitOptions ro;
  ro.template_markers = d.template_markers;
  ro.muscle_smoothness_mm = get("muscle_mm", ro.muscle_smoothness_mm);
  ro.corrective_smoothness_mm = get("corrective_mm", ro.corrective_smoothness_mm);
  ro.initial_smoothness_mm = get("initial_mm", ro.initial_smoothness_mm);
  ro.smoothness_anneal = get("anneal", ro.smoothness_anneal);
  ro.iterations_per_level = static_cast<int>(get("per_level", ro.iterations_per_level));
  ro.stiff_point_to_point = get("stiff_p2p", ro.stiff_point_to_point);
  ro.stiff_robust_scale_mm = get("stiff_robust", ro.stiff_robust_scale_mm);
  ro.level_convergence_mm = get("level_conv", ro.level_convergence_mm);
  ro.corrective_bulge_term = get("bulge", ro.corrective_bulge_term ? 1 : 0) != 0;
  ro.corrective_model_in_holes = get("holes_model", ro.corrective_model_in_holes ? 1 : 0) != 0;
  ro.anderson_depth = static_cast<int>(get("aa", ro.anderson_depth));
  ro.factor_reuse_tolerance = get("reuse_tol", ro.factor_reuse_tolerance);
  ro.stiff_robust_fraction = get("robust_frac", ro.stiff_robust_fraction);
  ro.anderson_max_coefficient = get("aa_max", ro.anderson_max_coefficient);
  ro.correspondences.point_to_point = get("rig_p2p", ro.correspondences.point_to_point);
  ro.correspondences.min_robust_scale_mm = get("min_robust", ro.correspondences.min_robust_scale_mm);
  ro.correspondences.reciprocal_ratio = get("rig_recip", ro.correspondences.reciprocal_ratio);
  ro.correspondences.reciprocal_gap_mm = get("rig_recip_gap", ro.correspondences.reciprocal_gap_mm);
  ro.correspondences.facing_search = get("facing", ro.correspondences.facing_search ? 1 : 0) != 0;
  ro.correspondences.facing_reach_mm = get("facing_reach", ro.correspondences.facing_reach_mm);
  ro.neutral_hole_consensus = get("hole_consensus", ro.neutral_hole_consensus ? 1 : 0) != 0;
  ro.neutral_consensus_min_share = get("consensus_min", ro.neutral_consensus_min_share);
  ro.neutral_consensus_seen_share = get("consensus_seen", ro.neutral_consensus_seen_share);
  ro.stiff_fluid_membrane = get("fluid", ro.stiff_fluid_membrane);
  ro.corrective_stiff_phase = get("corr_stiff", ro.corrective_stiff_phase ? 1 : 0) != 0;
  ro.initial_max_distance_mm = get("initial_maxd", ro.initial_max_distance_mm);
  ro.corrective_sweeps = static_cast<int>(get("sweeps", ro.corrective_sweeps));
  ro.corrective_attenuation_weight = get("attn", ro.corrective_attenuation_weight);
  ro.corrective_attenuation_follows_fit = get("attn_follow", ro.corrective_attenuation_follows_fit ? 1 : 0) != 0;
  ro.repose_far_from_markers = get("far_markers", ro.repose_far_from_markers ? 1 : 0) != 0;
  ro.corrective_resweep_stiff = get("resweep_stiff", ro.corrective_resweep_stiff ? 1 : 0) != 0;
  ro.refine_combination_poses = get("pose", 1) != 0;
  ro.repose_max_static_fraction = get("repose_static", ro.repose_max_static_fraction);
  ro.refine_single_poses = get("single_pose", 0) != 0;
  ro.joint_refinement = get("joint", 0) != 0;
  ro.scan_to_model = get("rs2m", 1) != 0;
  ro.scan_to_model_stride = static_cast<int>(get("stride", ro.scan_to_model_stride));
  ro.final_max_distance_mm = get("final_maxd", ro.final_max_distance_mm);
  ro.max_iterations = static_cast<int>(get("iters", ro.max_iterations));
  ro.refine_neutral = get("refine_neutral", 1) != 0;
  ro.neutral_smoothness_mm = get("neutral_refine_mm", ro.neutral_smoothness_mm);
  ro.neutral_smoothness_per_noise = get("neutral_per_noise", ro.neutral_smoothness_per_noise);
  ro.neutral_membrane = get("refine_membrane", ro.neutral_membrane);
  if (set.count("nwin_hole")) ro.neutral_window_schedule_mm[0] = get("nwin_hole", 0.3);
  if (set.count("nwin")) for (size_t i = 1; i < ro.neutral_window_schedule_mm.size(); ++i) ro.neutral_window_schedule_mm[i] = get("nwin", 0.2);
  ro.field_membrane = get("field_membrane", ro.field_membrane);
  ro.refit_stray_motion = get("stray_refit", ro.refit_stray_motion ? 1 : 0) != 0;
  ro.correspondences.chord_lift = get("chord_rig", get("chord", ro.correspondences.chord_lift));
  ro.correspondences.model_chord_lift = get("mchord_rig", get("mchord", ro.correspondences.model_chord_lift));
  ro.ignore_unobserved = get("unobs", 1) != 0;
  ro.outside_magnitude = get("out_mu", ro.outside_magnitude);
  ro.rotation_aware_membrane = get("rot", ro.rotation_aware_membrane ? 1 : 0) != 0;
  ro.muscle_magnitude = get("muscle_mu", ro.muscle_magnitude);
  ro.lid_anchor_reach_mm = get("lid_mm", ro.lid_anchor_reach_mm);
  ro.lid_anchor_magnitude = get("lid_mu", ro.lid_anchor_magnitude);
  ro.flow_weight = get("flow", ro.flow_weight);
  ro.capture_landmark_weight = get("lm_weight", ro.capture_landmark_weight);
  ro.flow_final_share = get("flow_final", ro.flow_final_share);
  ro.flow_significance = get("flow_sig", ro.flow_significance);
  ro.flow_min_motion_mm = get("flow_min", ro.flow_min_motion_mm);
  ro.flow_correctives = get("flow_corr", ro.flow_correctives ? 1 : 0) != 0;
  ro.flow.feature_scale_mm = get("flow_scale", ro.flow.feature_scale_mm);
  ro.flow.max_consistency_mm = get("flow_fb", ro.flow.max_consistency_mm);
  ro.symmetry_weight = get("symmetry", ro.symmetry_weight);
  ro.symmetry_seen_share = get("symmetry_seen", ro.symmetry_seen_share);
  ro.corrective_magnitude_outside = get("corr_mu_out", ro.corrective_magnitude_outside);
  ro.corrective_continue_unseen = get("corr_unseen", ro.corrective_continue_unseen ? 1 : 0) != 0;
  ro.overlap_scale_mm = get("overlap_mm", ro.overlap_scale_mm);
  ro.corrective_flow_share = get("cflow_share", ro.corrective_flow_share);
  ro.corrective_flow_floor_mm = get("cflow_floor", ro.corrective_flow_floor_mm);
  ro.overlap_members = static_cast<int>(get("overlap_members", ro.overlap_members));
  if (stage == "muscles") ro.corrective_sweeps = 0;
  if (stage == "refine") ro.max_iterations = 0;
  Session s2 = d.session;
  if (set.count("only")) {  // fit a single capture's muscle (index into scans) for quick experiments
    const size_t k = static_cast<size_t>(get("only", 0));
    std::vector<solver::CaptureData> one;
    one.push_back(caps[k]);
    caps.swap(one);
  }
  if (stage == "muscles") s2.correctives.clear();
  // Sensitivity (robustness): the captures as the alignment left them, for a second corrective fit
  // against the fitted muscles with every delta coordinate scaled by (1 + eps u), u uniform in
  // [-1, 1] from a fixed seed (eps 1e-13: what an OBJ round trip does to them).
  const double sensitivity = get("sensitivity", -1.0);
  // ... and of the whole rig stage: fit_rig again from the neutral fit with every coordinate
  // scaled by (1 + eps u), the muscles' and the correctives' moves printed.
  const double sensitivity_whole = get("sensitivity_whole", -1.0);
  std::vector<solver::CaptureData> caps_aligned;
  if (sensitivity >= 0 || sensitivity_whole >= 0) caps_aligned = caps;
  t.reset();
  const auto fr = solver::fit_rig(nf.neutral, d.neutral, s2, caps, ro, [&t](const std::string& m) {
    std::fprintf(stderr, "%7.2f s %s\n", t.seconds(), m.c_str());
  });
  const double t_rig = t.seconds();
  if (sensitivity_whole >= 0) {
    Mesh n2 = nf.neutral;
    std::mt19937 rng(54321u);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (Eigen::Index i = 0; i < n2.V.size(); ++i) n2.V.data()[i] *= 1.0 + sensitivity_whole * u(rng);
    std::vector<solver::CaptureData> caps_run = caps_aligned;
    bench::Timer tw;
    const auto f2 = solver::fit_rig(n2, d.neutral, s2, caps_run, ro);
    // Along the shape's own normals (what a surface error sees) and the whole move (sliding too).
    auto moves = [&](const char* what, const RowMatrix3d& a, const RowMatrix3d& b, double& worst, double& s2sum) {
      const RowMatrix3d diff = a - b;
      const RowMatrix3d N = vertex_normals(fr.rig.neutral.V + b, fr.rig.neutral.F);
      double along2 = 0, nmax = 0;
      for (Eigen::Index v = 0; v < diff.rows(); ++v) {
        const double dn = std::abs(diff.row(v).dot(N.row(v)));
        along2 += dn * dn;
        nmax = std::max(nmax, dn);
      }
      const double mx = diff.rowwise().norm().maxCoeff(), rms = std::sqrt(diff.squaredNorm() / static_cast<double>(diff.rows()));
      worst = std::max(worst, mx);
      s2sum += rms * rms;
      std::printf("  sensitivity_whole %-40s max %.3e rms %.3e mm; along the normals max %.3e rms %.3e mm\n", what, mx, rms, nmax,
                  std::sqrt(along2 / static_cast<double>(diff.rows())));
    };
    double wm = 0, sm = 0, wc = 0, sc = 0;
    for (size_t k = 0; k < fr.rig.shapes.size(); ++k) moves(fr.rig.shapes[k].name.c_str(), f2.rig.shapes[k].delta, fr.rig.shapes[k].delta, wm, sm);
    for (size_t k = 0; k < fr.rig.correctives.size(); ++k)
      moves(fr.rig.correctives[k].name().c_str(), f2.rig.correctives[k].delta, fr.rig.correctives[k].delta, wc, sc);
    if (!out.empty()) {  // for score.py: the spread rounding alone gives
      io::make_directories(out + "-perturbed");
      io::write_rig_files(out + "-perturbed", f2.rig);
    }
    std::printf("sensitivity_whole eps %.1e: muscles move up to %.3e mm (rms over them %.3e), correctives up to %.3e (rms %.3e); %.2f s\n",
                sensitivity_whole, wm, std::sqrt(sm / std::max<size_t>(1, fr.rig.shapes.size())), wc,
                std::sqrt(sc / std::max<size_t>(1, fr.rig.correctives.size())), tw.seconds());
  }
  if (sensitivity >= 0) {
    const int runs = std::max(1, static_cast<int>(get("sensitivity_runs", 1)));
    std::vector<double> worsts, rmss;
    for (int run = 0; run < runs; ++run) {
      Rig kept = fr.rig;
      std::mt19937 rng(12345u + static_cast<unsigned>(run));
      std::uniform_real_distribution<double> u(-1.0, 1.0);
      for (auto& sh : kept.shapes)
        for (Eigen::Index i = 0; i < sh.delta.size(); ++i) sh.delta.data()[i] *= 1.0 + sensitivity * u(rng);
      std::vector<solver::CaptureData> caps_run = caps_aligned;
      bench::Timer tc;
      const auto fc = solver::fit_correctives(kept, d.neutral, s2, caps_run, ro);
      double worst = 0, s2sum = 0;
      for (size_t k = 0; k < fr.rig.correctives.size(); ++k) {
        const RowMatrix3d diff = fc.rig.correctives[k].delta - fr.rig.correctives[k].delta;
        const double mx = diff.rowwise().norm().maxCoeff(), rms = std::sqrt(diff.squaredNorm() / static_cast<double>(diff.rows()));
        worst = std::max(worst, mx);
        s2sum += rms * rms;
        const Mesh g = read_gt(ds + "/gt/correctives/" + fr.rig.correctives[k].name() + ".obj");
        std::printf("  sensitivity run %d %-40s max %.3e rms %.3e mm  it %d/%d %s/%s  err vs gt %.4f -> %.4f\n", run,
                    fr.rig.correctives[k].name().c_str(), mx, rms, fr.correctives[k].iterations, fc.correctives[k].iterations,
                    fr.correctives[k].stop.c_str(), fc.correctives[k].stop.c_str(), vrms(fr.rig.correctives[k].delta - (g.V - gN.V)),
                    vrms(fc.rig.correctives[k].delta - (g.V - gN.V)));
      }
      worsts.push_back(worst);
      rmss.push_back(std::sqrt(s2sum / static_cast<double>(std::max<size_t>(1, fr.rig.correctives.size()))));
      std::printf("sensitivity eps %.1e run %d: correctives move up to %.3e mm, rms over them %.3e mm (fit_correctives %.2f s)\n",
                  sensitivity, run, worsts.back(), rmss.back(), tc.seconds());
    }
    std::sort(worsts.begin(), worsts.end());
    double rm = 0;
    for (double x : rmss) rm += x / static_cast<double>(runs);
    std::printf("sensitivity eps %.1e over %d runs: worst move median %.3e, largest %.3e mm; rms %.3e mm\n", sensitivity, runs,
                worsts[worsts.size() / 2], worsts.back(), rm);
  }
  if (!out.empty()) io::write_obj(out + "/neutral_refined.obj", fr.rig.neutral);
  if (diag) {
    const MeshSurface gs(gN.V, gN.F);
    if (FILE* f = std::fopen("/tmp/neutral_diag_refined.txt", "w")) {
      for (int v = 0; v < fr.rig.neutral.num_vertices(); ++v)
        std::fprintf(f, "%d %g 1\n", v, std::sqrt(gs.closest(fr.rig.neutral.V.row(v).transpose()).squared_distance));
      std::fclose(f);
    }
  }
  std::printf("refined neutral surface rms vs gt %.4f mm (history", surf_rms(fr.rig.neutral.V, gN.V));
  for (double h : fr.neutral_history_mm) std::printf(" %.4f", h);
  std::printf(")\n");
  double sum = 0;
  for (const auto& sh : fr.rig.shapes) {
    const Mesh g = read_gt(ds + "/gt/shapes/" + sh.name + ".obj");
    const double e = vrms(sh.delta - (g.V - gN.V));
    sum += e;
    const auto& rep = fr.muscles[static_cast<size_t>(fr.rig.shape_index(sh.name))];
    std::printf("  shape %-8s delta err %.4f  it %d (stiff %d) %s rms %.4f\n", sh.name.c_str(), e, rep.iterations, rep.stiff_iterations,
                rep.stop.c_str(), rep.data_rms_mm);
  }
  std::printf("mean shape delta err %.4f\n", sum / static_cast<double>(fr.rig.shapes.size()));
  // How many field iterations ran in the stiff phase (annealed smoothing) against the final one.
  const auto count_stiff = [](const char* label, const std::vector<solver::FieldReport>& reps) {
    int all = 0, stiff = 0;
    for (const auto& r : reps) {
      all += r.iterations;
      stiff += r.stiff_iterations;
    }
    std::printf("%s: %d field iterations, %d of them stiff\n", label, all, stiff);
  };
  count_stiff("muscles", fr.muscles);
  count_stiff("correctives", fr.correctives);
  count_stiff("superseded fits", fr.superseded);
  {
    double tc = 0, ts = 0, tl = 0, ta = 0, tf = 0;
    int iters = 0, nfact = 0;
    long long nback = 0;
    for (const auto* reps : {&fr.muscles, &fr.correctives, &fr.superseded})
      for (const auto& r : *reps) {
        tc += r.seconds_closest;
        ts += r.seconds_scan_to_model;
        tl += r.seconds_solve;
        ta += r.seconds_assemble;
        tf += r.seconds_factorise;
        iters += r.iterations;
        nfact += r.factorisations;
        nback += r.back_substitutions;
      }
    std::printf("field fits: %d iterations, %d factorisations, %lld back-substitutions; thread-seconds: closest points %.2f, scan-to-model %.2f, assemble+solve %.2f "
                "(assemble %.2f, factorise and back-substitute %.2f)\n", iters, nfact, nback, tc, ts, tl, ta, tf);
  }
  for (size_t k = 0; k < fr.rig.correctives.size(); ++k) {
    const auto& c = fr.rig.correctives[k];
    const Mesh g = read_gt(ds + "/gt/correctives/" + c.name() + ".obj");
    std::printf("  corrective %-40s err %.4f gt %.4f  it %d %s, last moves", c.name().c_str(), vrms(c.delta - (g.V - gN.V)), vrms(g.V - gN.V),
                fr.correctives[k].iterations, fr.correctives[k].stop.c_str());
    const auto& ch = fr.correctives[k].change_history;
    for (size_t i = ch.size() > 4 ? ch.size() - 4 : 0; i < ch.size(); ++i) std::printf(" %.4f", ch[i]);
    std::printf(" mm\n");
  }
  for (size_t ci = 0; have_surfaces && ci < caps.size(); ++ci) {
    const auto& cd = caps[ci];
    const Mesh gsurf = io::read_obj(ds + "/gt/surfaces/" + cd.name + ".obj");
    const RowMatrix3d X = evaluate(fr.rig, cd.activations);
    Mesh aligned = cd.scan.mesh;
    transform_mesh(aligned, cd.pose);
    const MeshSurface scan_surf(aligned.V, aligned.F), gs(gsurf.V, gsurf.F);
    solver::CorrespondenceOptions co;
    co.max_distance_mm = 3.0;
    const auto cc = solver::find_correspondences(X, vertex_normals(X, gN.F), scan_surf, {}, co, 0);
    double s2v = 0, s2i = 0;
    int nvld = 0, ninv = 0;
    std::vector<double> ev(static_cast<size_t>(X.rows()), 0.0);
    for (int v = 0; v < X.rows(); ++v) ev[static_cast<size_t>(v)] = std::sqrt(gs.closest(X.row(v).transpose()).squared_distance);
    for (int v : region) {
      const double e = ev[static_cast<size_t>(v)] * ev[static_cast<size_t>(v)];
      if (cc.weight(v) > 0) { s2v += e; ++nvld; } else { s2i += e; ++ninv; }
    }
    std::printf("  capture %-40s rig->gt: with data %d rms %.4f, without %d rms %.4f, all %.4f\n", cd.name.c_str(), nvld,
                std::sqrt(s2v / std::max(1, nvld)), ninv, std::sqrt(s2i / std::max(1, ninv)), std::sqrt((s2v + s2i) / std::max(1, nvld + ninv)));
    if (FILE* f = diag ? std::fopen(("/tmp/capdiag_" + cd.name + ".txt").c_str(), "w") : nullptr) {
      for (int v = 0; v < X.rows(); ++v) std::fprintf(f, "%d %g %g\n", v, ev[static_cast<size_t>(v)], cc.weight(v));
      std::fclose(f);
    }
  }
  for (const auto& c : fr.captures) std::printf("  capture %-40s pure %.4f corrected %.4f pose %.4f\n", c.name.c_str(), c.pure_sum_rms_mm, c.corrected_rms_mm, c.pose_change_mm);
  // Pose error against gt/rigid over the face region (mean displacement), from the alignment and
  // after the fit's pose refinement (combination captures are re-posed against their muscles).
  if (have_surfaces && !set.count("only")) {
    std::vector<double> before, after;
    for (size_t ci = 0; ci < caps.size(); ++ci) {
      const RigidTransform gt = bench::read_gt_rigid(ds + "/gt/rigid/" + caps[ci].name + ".json");
      const Mesh surf = io::read_obj(ds + "/gt/surfaces/" + caps[ci].name + ".obj");
      RowMatrix3d P(static_cast<Eigen::Index>(region.size()), 3);
      for (size_t k = 0; k < region.size(); ++k) P.row(static_cast<Eigen::Index>(k)) = surf.V.row(region[k]);
      const RowMatrix3d Q = gt.inverse().apply(P);
      before.push_back(transform_difference(al[ci].scan_to_neutral, gt, Q).mean);
      after.push_back(transform_difference(caps[ci].pose, gt, Q).mean);
      if (std::abs(after.back() - before.back()) > 1e-9)
        std::printf("  pose %-40s alignment %.4f -> fit %.4f mm\n", caps[ci].name.c_str(), before.back(), after.back());
    }
    auto summary = [](std::vector<double> v) {
      std::sort(v.begin(), v.end());
      const double x = 0.9 * static_cast<double>(v.size() - 1);
      const size_t i = static_cast<size_t>(x);
      const double p90 = i + 1 < v.size() ? v[i] + (x - static_cast<double>(i)) * (v[i + 1] - v[i]) : v.back();
      return std::array<double, 3>{v[v.size() / 2], p90, v.back()};
    };
    const auto b = summary(before), a = summary(after);
    std::printf("pose error vs gt/rigid (mean over the face): alignment median %.4f p90 %.4f worst %.4f; "
                "after the fit median %.4f p90 %.4f worst %.4f mm\n", b[0], b[1], b[2], a[0], a[1], a[2]);
  }
  std::printf("time: read %.2f, align %.2f, neutral %.2f, rig %.2f, total %.2f s; unavoidable %.2f s; ratio (align+neutral+rig)/unavoidable %.2f\n",
              t_read, t_align, t_neutral, t_rig, total.seconds(), t_unavoidable, (t_read + t_align + t_neutral + t_rig) / t_unavoidable);
  std::printf("peak memory %.0f MB\n", bench::peak_rss_mb());
  if (!out.empty()) {
    io::make_directories(out);
    io::write_rig_files(out, fr.rig);
  }
  return unknown_keys();
}

int main(int argc, char** argv) {
  return superpose::bench::guarded("bench_fit", [&] { return run(argc, argv); });
}
