// Alignment benchmark: aligns every capture of a session and compares with gt/rigid/.
// usage: bench_align DATASET_DIR [--threads N]
// Prints per-capture error (mean displacement over the true face surface), time and peak memory.
#include "bench_util.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/solver/align.hpp"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <filesystem>

using namespace superpose;

static int run(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: bench_align DATASET_DIR [--threads N]\n");
    return 2;
  }
  const std::string ds = argv[1];
  int threads = 0;
  for (int i = 2; i + 1 < argc; ++i)
    if (!std::strcmp(argv[i], "--threads")) threads = std::atoi(argv[i + 1]);
  bench::Timer total;
  const Session s = io::read_session(ds + "/session.json");
  bench::Timer tr;
  const io::SessionData d = io::load_session(s);
  const double t_read = tr.seconds();
  const auto region = bench::read_face_region(ds + "/gt/face_region.json");

  // Per scan on one core (the per-scan figure), then all scans on all cores (the wall figure).
  solver::AlignOptions opt;
  opt.threads = threads;
  if (const char* f = std::getenv("SUPERPOSE_BENCH_WINDOW_NOISE_FACTOR")) opt.icp.window_noise_factor = std::atof(f);  // A/B runs
  bench::Timer tt;
  const solver::AlignmentTarget target(d.neutral.mesh, d.neutral.markers, opt.icp.border_rings);
  const double t_target = tt.seconds();
  std::vector<double> per_scan(d.scans.size());
  std::vector<solver::AlignmentResult> res(d.scans.size());
  bench::Timer tall;
  for (size_t i = 0; i < d.scans.size(); ++i) {
    bench::Timer t1;
    res[i] = solver::align_scan(d.scans[i], target, opt);
    per_scan[i] = t1.seconds();
  }
  const double t_serial = tall.seconds();
  tall.reset();
  const auto par = solver::align_scans(d.scans, d.neutral, opt);
  const double t_parallel = tall.seconds();

  std::printf("%-36s %6s %8s %8s %8s %8s %6s %5s %8s %8s  %s\n", "capture", "verts", "icp_mm", "nose_mm", "mk_mm", "unc_mm", "inl", "it",
              "rms", "time_s", "flags");
  // The error under the nose (within 12 mm of the template's subnasale landmark, where present): the
  // farthest skin from the static cap, which a turn moves most.
  const auto sub = d.template_markers.find("subnasale");
  std::vector<double> err, merr, nerr;
  for (size_t i = 0; i < d.scans.size(); ++i) {
    const auto& sc = d.scans[i];
    const RigidTransform gt = bench::read_gt_rigid(ds + "/gt/rigid/" + sc.name + ".json");
    const Mesh surf = io::read_obj(ds + "/gt/surfaces/" + sc.name + ".obj");
    RowMatrix3d P(static_cast<Eigen::Index>(region.size()), 3);
    for (size_t k = 0; k < region.size(); ++k) P.row(static_cast<Eigen::Index>(k)) = surf.V.row(region[k]);
    // P is in the neutral frame; the scan-frame points are gt^-1 P; compare est(gt^-1 P) with P.
    const RowMatrix3d Q = gt.inverse().apply(P);
    const double e = transform_difference(res[i].scan_to_neutral, gt, Q).mean;
    const double em = transform_difference(res[i].marker_transform, gt, Q).mean;
    double en = 0;
    if (sub != d.template_markers.end()) {
      std::vector<Eigen::Index> near;
      for (Eigen::Index k = 0; k < P.rows(); ++k)
        if ((P.row(k) - surf.V.row(sub->second)).norm() < 12.0) near.push_back(k);
      RowMatrix3d Qn(static_cast<Eigen::Index>(near.size()), 3);
      for (size_t k = 0; k < near.size(); ++k) Qn.row(static_cast<Eigen::Index>(k)) = Q.row(near[k]);
      if (!near.empty()) en = transform_difference(res[i].scan_to_neutral, gt, Qn).mean;
    }
    nerr.push_back(en);
    const double ep = transform_difference(par[i].scan_to_neutral, res[i].scan_to_neutral, Q).max;
    if (ep > 1e-12) std::printf("  (parallel result differs by %.3g mm)\n", ep);
    err.push_back(e);
    merr.push_back(em);
    std::string flags;
    for (const auto& f : res[i].flags) flags += "[" + f + "] ";
    std::printf("%-36s %6d %8.4f %8.4f %8.4f %8.4f %6.2f %5d %8.4f %8.3f  %s\n", sc.name.c_str(), sc.mesh.num_vertices(), e, en, em,
                res[i].uncertainty_mm, res[i].inlier_fraction, res[i].iterations, res[i].rms_mm, per_scan[i], flags.c_str());
  }
  auto pct = [](std::vector<double> v, double p) {
    std::sort(v.begin(), v.end());
    const double x = p * static_cast<double>(v.size() - 1);
    const size_t i = static_cast<size_t>(x);
    return i + 1 < v.size() ? v[i] + (x - static_cast<double>(i)) * (v[i + 1] - v[i]) : v.back();
  };
  std::printf("\nICP     error (mm): median %.4f  p90 %.4f  worst %.4f\n", pct(err, 0.5), pct(err, 0.9), pct(err, 1.0));
  std::printf("nose    error (mm): median %.4f  p90 %.4f  worst %.4f   (ICP, within 12 mm of the subnasale)\n", pct(nerr, 0.5), pct(nerr, 0.9), pct(nerr, 1.0));
  std::printf("markers error (mm): median %.4f  p90 %.4f  worst %.4f\n", pct(merr, 0.5), pct(merr, 0.9), pct(merr, 1.0));
  double mx = 0;
  for (double t : per_scan) mx = std::max(mx, t);
  std::printf("time: read %.2f s, target %.3f s, per scan (1 core) mean %.3f s max %.3f s, serial %.2f s, parallel (%d threads) %.2f s, total %.2f s\n",
              t_read, t_target, t_serial / static_cast<double>(d.scans.size()), mx, t_serial, threads, t_parallel, total.seconds());
  std::printf("peak memory: %.0f MB\nmachine: %s\n", bench::peak_rss_mb(), bench::machine_line().c_str());
  return 0;
}

int main(int argc, char** argv) {
  return superpose::bench::guarded("bench_align", [&] { return run(argc, argv); });
}
