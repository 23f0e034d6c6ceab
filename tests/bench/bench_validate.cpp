// Validation benchmark: validates the ground-truth rig of a dataset (gt/) against its captures,
// renders and writes the report, and compares the residuals with the scan noise; with --score it also
// validates a degraded rig (shapes at 80 %, no correctives) and compares the ranking of its captures
// with ../shared/tools/score.py.
// usage: bench_validate DATASET_DIR [--threads N] [--noise MM] [--score SCORE_PY] [--keep DIR]
#include "bench_util.hpp"
#include "gt_rig.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/solver/validate.hpp"
#include "validate_report.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <numeric>
#include <ctime>

using namespace superpose;

namespace {

std::vector<double> ranks(const std::vector<double>& v) {
  std::vector<int> idx(v.size());
  std::iota(idx.begin(), idx.end(), 0);
  std::sort(idx.begin(), idx.end(), [&](int a, int b) { return v[static_cast<size_t>(a)] < v[static_cast<size_t>(b)]; });
  std::vector<double> r(v.size());
  for (size_t i = 0; i < idx.size();) {
    size_t j = i;
    while (j + 1 < idx.size() && v[static_cast<size_t>(idx[j + 1])] == v[static_cast<size_t>(idx[i])]) ++j;
    for (size_t k = i; k <= j; ++k) r[static_cast<size_t>(idx[k])] = 0.5 * static_cast<double>(i + j);
    i = j + 1;
  }
  return r;
}

double spearman(const std::vector<double>& a, const std::vector<double>& b) {
  const auto ra = ranks(a), rb = ranks(b);
  const double n = static_cast<double>(a.size());
  const double ma = std::accumulate(ra.begin(), ra.end(), 0.0) / n, mb = std::accumulate(rb.begin(), rb.end(), 0.0) / n;
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < ra.size(); ++i) {
    sab += (ra[i] - ma) * (rb[i] - mb);
    saa += (ra[i] - ma) * (ra[i] - ma);
    sbb += (rb[i] - mb) * (rb[i] - mb);
  }
  return sab / std::sqrt(saa * sbb);
}

// score.py needs Debian's numpy and scipy: prefer /usr/bin/python3 over whatever python3 is first on PATH.
std::string python() { return std::filesystem::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3"; }

std::string run(const std::string& cmd) {
  std::string out;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return out;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  pclose(p);
  return out;
}

// CPU seconds of the whole process (all threads): contention-independent, unlike wall time.
double cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

}  // namespace

static int run(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: bench_validate DATASET_DIR [--threads N] [--noise MM] [--score SCORE_PY] [--keep DIR]\n");
    return 2;
  }
  const std::string ds = argv[1];
  int threads = 0;
  double noise = 0.15;
  std::string score_py, keep;
  for (int i = 2; i + 1 < argc; ++i) {
    if (!std::strcmp(argv[i], "--threads")) threads = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--noise")) noise = std::atof(argv[i + 1]);
    if (!std::strcmp(argv[i], "--score")) score_py = argv[i + 1];
    if (!std::strcmp(argv[i], "--keep")) keep = argv[i + 1];
  }
  bench::Timer total;
  const Session s = io::read_session(ds + "/session.json");
  bench::Timer tr;
  const io::SessionData d = io::load_session(s);
  const double t_read = tr.seconds();
  const Rig rig = bench::read_gt_rig(ds, s);

  bench::Timer ta;
  solver::AlignOptions ao;
  ao.threads = threads;
  const auto alignment = solver::align_scans(d.scans, d.neutral, ao);
  const double t_align = ta.seconds();

  solver::ValidateOptions vo;
  vo.threads = threads;
  bench::Timer tv;
  double c0 = cpu_seconds();
  const auto res = solver::validate(rig, d.scans, d.neutral, d.template_markers, vo, alignment);
  const double t_validate = tv.seconds(), c_validate = cpu_seconds() - c0;
  // The rig->scan direction alone (the scan->rig queries are the larger share).
  solver::ValidateOptions one_way = vo;
  one_way.scan_to_rig = false;
  c0 = cpu_seconds();
  solver::validate(rig, d.scans, d.neutral, d.template_markers, one_way, alignment);
  const double c_one_way = cpu_seconds() - c0;

  const std::string out = keep.empty() ? (std::filesystem::temp_directory_path() / "superpose-bench-validate").string() : keep;
  std::filesystem::remove_all(out);
  io::make_directories(out);
  app::ReportSettings st;
  st.session_path = ds + "/session.json";
  st.rig_path = ds + "/gt (ground truth)";
  st.threads = threads;
  bench::Timer trep;
  c0 = cpu_seconds();
  app::write_validation_report(out, d, rig, res, st);
  const double t_report = trep.seconds(), c_report = cpu_seconds() - c0;

  std::printf("%-44s %7s %7s %7s %8s %7s %6s\n", "capture", "rms", "p95", "max", "pure_rms", "s2r_rms", "cover");
  std::vector<double> rms, s2r;
  for (const auto& c : res.captures) {
    std::printf("%-44s %7.3f %7.3f %7.3f %8.3f %7.3f %5.1f%%\n", c.name.c_str(), c.rig_to_scan.rms_mm, c.rig_to_scan.p95_mm,
                c.rig_to_scan.max_mm, c.rig_to_scan_pure.rms_mm, c.scan_to_rig.rms_mm, 100 * c.coverage);
    rms.push_back(c.rig_to_scan.rms_mm);
    s2r.push_back(c.scan_to_rig.rms_mm);
  }
  std::vector<double> sorted = rms;
  std::sort(sorted.begin(), sorted.end());
  std::printf("\nrig->scan RMS over captures: min %.3f  median %.3f  mean %.3f  max %.3f mm  (noise %.3f mm/axis: "
              "min/noise %.2f, mean/noise %.2f)\n",
              sorted.front(), sorted[sorted.size() / 2], res.summary.mean_rms_mm, sorted.back(), noise,
              sorted.front() / noise, res.summary.mean_rms_mm / noise);
  std::sort(s2r.begin(), s2r.end());
  std::printf("scan->rig RMS over captures: min %.3f  median %.3f  max %.3f mm;  mean coverage %.1f %%;  unseen by every capture "
              "%.1f %%;  pure-sum mean rig->scan RMS %.3f mm\n",
              s2r.front(), s2r[s2r.size() / 2], s2r.back(), 100 * res.summary.mean_coverage, 100 * res.summary.unseen_share,
              res.summary.mean_rms_pure_mm);
  const auto html = std::filesystem::file_size(out + "/report.html");
  std::printf("cpu: validate %.2f s (rig->scan only %.2f s), renders+report %.2f s: validate+report %.2f cpu-s, "
              "%.2f s on 2 uncontended cores\n",
              c_validate, c_one_way, c_report, c_validate + c_report, 0.5 * (c_validate + c_report));
  std::printf("time: read %.2f s, align %.2f s, validate %.2f s, renders+report %.2f s (validate+report %.2f s), total %.2f s\n",
              t_read, t_align, t_validate, t_report, t_validate + t_report, total.seconds());
  std::printf("report.html %.1f MB in %s;  threads %d;  peak memory %.0f MB\nmachine: %s\n",
              static_cast<double>(html) / 1e6, out.c_str(), resolve_threads(threads), bench::peak_rss_mb(),
              bench::machine_line().c_str());

  if (!score_py.empty()) {
    // A degraded rig: every shape at 80 %, no correctives. score.py and validate should rank its
    // captures alike.
    Rig degraded = rig;
    for (auto& sh : degraded.shapes) sh.delta *= 0.8;
    degraded.correctives.clear();
    const std::string rig_dir = out + "-degraded-rig";
    std::filesystem::remove_all(rig_dir);
    io::make_directories(rig_dir);
    io::write_rig_files(rig_dir, degraded);
    const auto rd = solver::validate(degraded, d.scans, d.neutral, d.template_markers, vo, alignment);
    const auto j = nlohmann::json::parse(run(python() + " " + score_py + " " + ds + " " + rig_dir + " --json"));
    std::vector<double> ours, theirs;
    std::printf("\ndegraded rig (shapes x0.8, no correctives):\n%-44s %9s %9s\n", "capture", "validate", "score.py");
    for (size_t i = 0; i < rd.captures.size(); ++i) {
      const auto& sj = j.at("captures")[i];
      ours.push_back(rd.captures[i].rig_to_scan.rms_mm);
      theirs.push_back(sj.at("rms").get<double>());
      std::printf("%-44s %9.3f %9.3f\n", rd.captures[i].name.c_str(), ours.back(), theirs.back());
    }
    const auto worst_ours = std::max_element(ours.begin(), ours.end()) - ours.begin();
    const auto worst_theirs = std::max_element(theirs.begin(), theirs.end()) - theirs.begin();
    std::printf("ranking agreement: Spearman %.3f over %zu captures; worst capture: validate %s, score.py %s\n",
                spearman(ours, theirs), ours.size(), rd.captures[static_cast<size_t>(worst_ours)].name.c_str(),
                rd.captures[static_cast<size_t>(worst_theirs)].name.c_str());
    // And the ground-truth rig itself (score.py ~0 everywhere: only the noise ranks it).
    const std::string gt_dir = out + "-gt-rig";
    std::filesystem::remove_all(gt_dir);
    io::make_directories(gt_dir);
    io::write_rig_files(gt_dir, rig);
    const auto jg = nlohmann::json::parse(run(python() + " " + score_py + " " + ds + " " + gt_dir + " --json"));
    std::printf("score.py on the ground-truth rig: mean capture RMS %.4f mm (validate: %.3f mm, the scan noise)\n",
                jg.at("summary").at("mean_capture_rms").get<double>(), res.summary.mean_rms_mm);
  }
  return 0;
}

int main(int argc, char** argv) {
  return superpose::bench::guarded("bench_validate", [&] { return run(argc, argv); });
}
