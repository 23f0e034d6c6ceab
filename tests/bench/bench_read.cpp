// Reading benchmark: reads the template and every scan of a session serially with io::read_mesh.
// usage: bench_read DATASET_DIR [--repeat N]
// Prints per-file size, vertices, time, MB/s and vertices/s (best of N reads, files already in the page
// cache), the totals with and without normal computation, and peak memory. Scans over their share
// of the vertex budget (io::LoadOptions::scan_spacing, auto) are also reduced to it, once each: the
// time of that, the vertices left and how far the scan's own vertices lie from the reduced surface
// (RMS, the dataset's units; the noise of one sample and the chords' sagitta).
#include "bench_util.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/closest_point.hpp"
#include "superpose/mesh/decimate.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <thread>

using namespace superpose;

static int run(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: bench_read DATASET_DIR [--repeat N]\n");
    return 2;
  }
  const std::string ds = argv[1];
  int repeat = 3;
  for (int i = 2; i + 1 < argc; ++i)
    if (!std::strcmp(argv[i], "--repeat")) repeat = std::max(1, std::atoi(argv[i + 1]));
  const Session s = io::read_session(ds + "/session.json");
  struct File {
    std::string name, path;
  };
  std::vector<File> files{{"template", s.template_mesh_path}, {"neutral", s.neutral.mesh_path}};
  for (const auto& r : s.scans) files.push_back({r.name, r.mesh_path});
  // Warm the page cache so that the figures are the parser's, not the disk's.
  for (const auto& f : files) (void)io::read_file(f.path);

  // Each scan's share of the vertex budget, as load_session's auto reading gives it.
  const double share = io::LoadOptions().scan_vertex_budget / static_cast<double>(files.size() - 1);
  std::printf("reading resolution (auto): every sample up to %.0f vertices a scan (a budget of %.3g over %zu scans)\n\n", share,
              io::LoadOptions().scan_vertex_budget, files.size() - 1);
  std::printf("%-40s %8s %8s %8s %9s %8s %9s %10s %8s %7s\n", "file", "MB", "verts", "faces", "time_ms", "MB/s", "Mverts/s", "reduce_ms",
              "verts", "off");
  double total_mb = 0, total_s = 0, total_raw_s = 0, ply_mb = 0, ply_s = 0, reduce_s = 0, off_sum = 0;
  int off_count = 0;
  long long total_v = 0, reduced_v = 0, reduced_from = 0;
  io::ReadMeshOptions raw;
  raw.compute_normals = false;
  for (const auto& f : files) {
    const double mb = static_cast<double>(std::filesystem::file_size(f.path)) / 1e6;
    double best = 1e30, best_raw = 1e30;
    Mesh m;
    for (int k = 0; k < repeat; ++k) {
      bench::Timer t;
      m = io::read_mesh(f.path);
      best = std::min(best, t.seconds());
      t.reset();
      const Mesh r = io::read_mesh(f.path, raw);
      best_raw = std::min(best_raw, t.seconds());
    }
    double reduce = 0, off = 0;
    int after = m.num_vertices();
    bench::Timer t;
    DecimateReport report;
    const Mesh reduced = f.name == "template" ? Mesh() : reduce_scan(m, 0.0, share, &report);
    if (report.vertices_after != report.vertices_before) {
      reduce = t.seconds();
      after = reduced.num_vertices();
      const std::vector<SurfaceHit> hits = MeshSurface(reduced.V, reduced.F).closest_all(m.V);
      for (const SurfaceHit& h : hits) off += h.squared_distance;
      off = std::sqrt(off / static_cast<double>(hits.size()));
      off_sum += off;
      ++off_count;
      reduce_s += reduce;
      reduced_v += after;
      reduced_from += m.num_vertices();
    }
    std::printf("%-40s %8.2f %8d %8d %9.2f %8.0f %9.2f %10.1f %8d %7.3f\n", f.name.c_str(), mb, m.num_vertices(), m.num_faces(), 1e3 * best,
                mb / best, static_cast<double>(m.num_vertices()) / best / 1e6, 1e3 * reduce, after, off);
    total_mb += mb;
    total_s += best;
    total_raw_s += best_raw;
    total_v += m.num_vertices();
    if (f.path.size() > 4 && f.path.compare(f.path.size() - 4, 4, ".ply") == 0) {
      ply_mb += mb;
      ply_s += best_raw;
    }
  }
  std::printf("\ntotal: %zu files, %.1f MB, %lld vertices\n", files.size(), total_mb, total_v);
  std::printf("read_mesh (with normals):    %.3f s  %.0f MB/s  %.1f Mverts/s\n", total_s, total_mb / total_s,
              static_cast<double>(total_v) / total_s / 1e6);
  std::printf("read_mesh (parse only):      %.3f s  %.0f MB/s  %.1f Mverts/s\n", total_raw_s, total_mb / total_raw_s,
              static_cast<double>(total_v) / total_raw_s / 1e6);
  if (ply_s > 0) std::printf("binary PLY scans (parse only): %.1f MB in %.3f s = %.0f MB/s\n", ply_mb, ply_s, ply_mb / ply_s);
  if (reduced_from > 0)
    std::printf("reduced to the budget: %lld -> %lld vertices in %.3f s (one thread) = %.2f Mverts/s; the scans' vertices lie "
                "%.3f from the reduced surfaces (RMS, mean over the scans)\n",
                reduced_from, reduced_v, reduce_s, static_cast<double>(reduced_from) / reduce_s / 1e6, off_sum / off_count);
  else
    std::printf("reduced to the budget: no scan holds more than its share\n");
  std::printf("peak memory: %.0f MB\nmachine: %s, %u threads available\n", bench::peak_rss_mb(), bench::machine_line().c_str(),
              std::thread::hardware_concurrency());
  return 0;
}

int main(int argc, char** argv) {
  return superpose::bench::guarded("bench_read", [&] { return run(argc, argv); });
}
