// Shared helpers of the benchmark programs: wall time, peak memory, ground-truth readers.
#pragma once
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/rigid.hpp"

#include <chrono>
#include <cstdio>
#include <exception>
#include <string>
#include <sys/resource.h>
#include <vector>

namespace superpose::bench {

inline double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

class Timer {
 public:
  Timer() : t0_(std::chrono::steady_clock::now()) {}
  double seconds() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }
  void reset() { t0_ = std::chrono::steady_clock::now(); }

 private:
  std::chrono::steady_clock::time_point t0_;
};

inline RigidTransform read_gt_rigid(const std::string& path) {
  const auto j = io::read_json(path);
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = j.at("scan_to_neutral_scan")[static_cast<size_t>(r)][static_cast<size_t>(c)].get<double>();
  return RigidTransform::from_matrix(M);
}

inline std::vector<int> read_face_region(const std::string& path) {
  return io::read_json(path).at("face_region_vertices").get<std::vector<int>>();
}

// Runs a benchmark's body: a bad dataset or argument is an error message naming it and exit code
// 1, never an abort.
template <class Body>
int guarded(const char* program, Body&& body) {
  try {
    return body();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: error: %s\n", program, e.what());
    return 1;
  }
}

inline std::string machine_line() {
  std::string cpu = "unknown cpu";
  if (FILE* f = std::fopen("/proc/cpuinfo", "r")) {
    char line[512];
    while (std::fgets(line, sizeof line, f))
      if (std::string(line).rfind("model name", 0) == 0) {
        cpu = std::string(line).substr(std::string(line).find(':') + 2);
        if (!cpu.empty() && cpu.back() == '\n') cpu.pop_back();
        break;
      }
    std::fclose(f);
  }
  return cpu;
}

}  // namespace superpose::bench
