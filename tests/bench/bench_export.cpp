// Export benchmark: time of every export format for a dataset's ground-truth rig, and of building
// the rig inside Blender. usage: bench_export DATASET_DIR [DATASET_DIR ...] [--no-blender]
// (the gt rig: gt/neutral.obj, gt/shapes/, gt/correctives/ with template.obj's faces; benchmarks may read gt/).
#include "bench_util.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/export_blender.hpp"
#include "superpose/io/export_gltf.hpp"
#include "superpose/io/export_maya.hpp"
#include "superpose/io/gltf_read.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/mesh/session.hpp"

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <unistd.h>

using namespace superpose;
namespace fs = std::filesystem;

namespace {

Rig gt_rig(const std::string& ds) {
  io::ReadMeshOptions ro;
  ro.allow_empty = true;
  ro.compute_normals = false;
  Rig r;
  r.neutral = io::read_obj(ds + "/template.obj", ro);
  r.neutral.V = io::read_obj(ds + "/gt/neutral.obj", ro).V;
  const auto s = io::read_json(ds + "/session.json");
  for (const auto& sh : s.at("shapes")) {
    const std::string n = sh.at("name").get<std::string>();
    r.shapes.push_back({n, sh.value("label", n), io::read_obj(ds + "/gt/shapes/" + n + ".obj", ro).V - r.neutral.V});
  }
  for (const auto& c : s.at("correctives")) {
    Corrective x;
    x.members = c.get<std::vector<std::string>>();
    for (const auto& m : x.members) x.member_indices.push_back(r.shape_index(m));
    x.delta = io::read_obj(ds + "/gt/correctives/" + x.name() + ".obj", ro).V - r.neutral.V;
    r.correctives.push_back(std::move(x));
  }
  r.rule = parse_rule(s.value("rule", "product"));
  return r;
}

double file_mb(const std::string& p) { return static_cast<double>(fs::file_size(p)) / (1024.0 * 1024.0); }

}  // namespace

static int run(int argc, char** argv) {
  std::vector<std::string> sets;
  bool blender = true;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--no-blender")) blender = false;
    else sets.push_back(argv[i]);
  }
  if (sets.empty()) {
    std::fprintf(stderr, "usage: bench_export DATASET_DIR [DATASET_DIR ...] [--no-blender]\n");
    return 2;
  }
  blender = blender && io::blender_available();
  const std::string out = (fs::temp_directory_path() / ("superpose-bench-export-" + std::to_string(::getpid()))).string();
  fs::create_directories(out);
  std::printf("machine: %s\n", bench::machine_line().c_str());
  double blender_start = 0;
  if (blender) {
    for (int k = 0; k < 2; ++k) {  // the second, warm start is the figure
      bench::Timer t;
      if (std::system("blender -b --factory-startup --python-expr 'pass' > /dev/null 2>&1") != 0) blender = false;
      blender_start = t.seconds();
    }
    std::printf("blender start-up alone (warm): %.2f s\n", blender_start);
  }
  std::printf("%-10s %6s %4s %4s  %-8s %8s %8s\n", "dataset", "verts", "shp", "cor", "format", "time_s", "size_MB");
  for (const auto& ds : sets) {
    const std::string name = fs::path(ds).filename().string();
    const Rig rig = gt_rig(ds);
    auto row = [&](const char* fmt, double s, const std::string& file) {
      std::printf("%-10s %6d %4zu %4zu  %-8s %8.3f %8.2f\n", name.c_str(), rig.neutral.num_vertices(), rig.shapes.size(),
                  rig.correctives.size(), fmt, s, file.empty() ? 0.0 : file_mb(file));
    };
    bench::Timer t;
    io::write_gltf(out + "/rig.glb", rig);
    row("glb", t.seconds(), out + "/rig.glb");
    t.reset();
    const io::GltfMesh g = io::read_glb(out + "/rig.glb");
    row("glb-read", t.seconds(), "");
    t.reset();
    io::write_maya_script(out + "/rig_maya.py", rig);
    row("maya", t.seconds(), out + "/rig_maya.py");
    t.reset();
    io::write_blender_script(out + "/rig_blender.py", rig);
    row("blender", t.seconds(), out + "/rig_blender.py");
    t.reset();
    io::write_json(out + "/rig.json", io::rig_to_json(rig));
    row("json", t.seconds(), out + "/rig.json");
    t.reset();
    fs::create_directories(out + "/obj");
    io::write_rig_files(out + "/obj", rig);
    row("obj", t.seconds(), "");
    if (blender) {
      t.reset();
      io::write_blend_file(out + "/rig.blend", rig);
      const double s = t.seconds();
      row("blend", s, out + "/rig.blend");
      // The build alone, timed inside Blender.
      const std::string cmd = "blender -b --factory-startup --python-expr \"import runpy, time; t = time.time(); "
                              "runpy.run_path('" + out + "/rig_blender.py', run_name='bench')['build'](); "
                              "print('BUILD_SECONDS', time.time() - t)\" 2>&1";
      double build = -1;
      if (FILE* p = ::popen(cmd.c_str(), "r")) {
        char line[512];
        while (std::fgets(line, sizeof line, p))
          if (!std::strncmp(line, "BUILD_SECONDS ", 14)) build = std::atof(line + 14);
        ::pclose(p);
      }
      std::printf("%-10s Blender: start, build and save .blend %.2f s; build() alone %.2f s (start-up %.2f s)\n", name.c_str(), s,
                  build, blender_start);
    }
    (void)g;
  }
  std::printf("peak memory: %.0f MB\n", bench::peak_rss_mb());
  fs::remove_all(out);
  return 0;
}

int main(int argc, char** argv) {
  return superpose::bench::guarded("bench_export", [&] { return run(argc, argv); });
}
