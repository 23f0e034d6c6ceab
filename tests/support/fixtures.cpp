#include "support/fixtures.hpp"

#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/topology.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <numeric>
#include <string>
#include <system_error>
#include <vector>

namespace superpose::test {

Mesh make_grid(int nx, int ny, double spacing) {
  Mesh m;
  m.V.resize(nx * ny, 3);
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) m.V.row(j * nx + i) << i * spacing, j * spacing, 0.0;
  m.F.resize(2 * (nx - 1) * (ny - 1), 3);
  int f = 0;
  for (int j = 0; j + 1 < ny; ++j)
    for (int i = 0; i + 1 < nx; ++i) {
      const int a = j * nx + i, b = a + 1, c = a + nx, d = c + 1;
      m.F.row(f++) << a, b, d;
      m.F.row(f++) << a, d, c;
    }
  compute_normals(m);
  return m;
}

Mesh make_sphere(double radius, int subdivisions) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Eigen::Vector3d> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<std::array<int, 3>> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                                       {11, 10, 2}, {10, 7, 6}, {7, 1, 8},   {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                                       {3, 8, 9},  {4, 9, 5},  {2, 4, 11},  {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int s = 0; s < subdivisions; ++s) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[static_cast<size_t>(a)] + v[static_cast<size_t>(b)]).normalized());
      const int id = static_cast<int>(v.size()) - 1;
      mid[key] = id;
      return id;
    };
    std::vector<std::array<int, 3>> nf;
    for (const auto& tri : f) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]), c = midpoint(tri[2], tri[0]);
      nf.push_back({tri[0], a, c});
      nf.push_back({tri[1], b, a});
      nf.push_back({tri[2], c, b});
      nf.push_back({a, b, c});
    }
    f.swap(nf);
  }
  Mesh m;
  m.V.resize(static_cast<Eigen::Index>(v.size()), 3);
  for (size_t i = 0; i < v.size(); ++i) m.V.row(static_cast<Eigen::Index>(i)) = radius * v[i].transpose();
  m.F.resize(static_cast<Eigen::Index>(f.size()), 3);
  for (size_t i = 0; i < f.size(); ++i) m.F.row(static_cast<Eigen::Index>(i)) << f[i][0], f[i][1], f[i][2];
  compute_normals(m);
  return m;
}

Eigen::Vector3d head_surface_point(double theta, double phi) {
  // theta in [0, pi*0.62] from the crown, phi in [0, 2 pi). An asymmetric bumpy ellipsoid.
  const double r = 1.0 + 0.06 * std::sin(3 * theta) * std::cos(2 * phi + 0.3) + 0.04 * std::cos(5 * phi) * std::sin(2 * theta) +
                   0.03 * std::sin(phi + 1.0);
  return Eigen::Vector3d(80.0 * r * std::sin(theta) * std::cos(phi), 95.0 * r * std::sin(theta) * std::sin(phi),
                         110.0 * r * std::cos(theta));
}

Mesh make_head(int rings, int segments, unsigned jitter_seed, double jitter) {
  std::mt19937 rng(jitter_seed);
  std::uniform_real_distribution<double> u(-jitter, jitter);
  const double theta_max = M_PI * 0.62;
  Mesh m;
  const int nv = 1 + rings * segments;
  m.V.resize(nv, 3);
  m.V.row(0) = head_surface_point(0, 0).transpose();
  for (int i = 0; i < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      double th = theta_max * (i + 1) / rings, ph = 2 * M_PI * j / segments;
      if (i + 1 < rings) {
        th += u(rng) * theta_max / rings;
        ph += u(rng) * 2 * M_PI / segments;
      }
      m.V.row(1 + i * segments + j) = head_surface_point(th, ph).transpose();
    }
  std::vector<std::array<int, 3>> f;
  for (int j = 0; j < segments; ++j) f.push_back({0, 1 + j, 1 + (j + 1) % segments});
  for (int i = 0; i + 1 < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const int a = 1 + i * segments + j, b = 1 + i * segments + (j + 1) % segments;
      const int c = a + segments, d = b + segments;
      f.push_back({a, c, d});
      f.push_back({a, d, b});
    }
  m.F.resize(static_cast<Eigen::Index>(f.size()), 3);
  for (size_t i = 0; i < f.size(); ++i) m.F.row(static_cast<Eigen::Index>(i)) << f[i][0], f[i][1], f[i][2];
  // Outward normals: the crown normal must point up (+z).
  compute_normals(m);
  if (m.N(0, 2) < 0) {
    for (Eigen::Index i = 0; i < m.F.rows(); ++i) std::swap(m.F(i, 1), m.F(i, 2));
    compute_normals(m);
  }
  return m;
}

void roughen_border(Mesh& m, double sigma, unsigned seed) {
  const std::vector<int> ring = rings_from_border(m.num_vertices(), m.F, 2);
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  for (int v = 0; v < m.num_vertices(); ++v) {
    const double s = ring[static_cast<size_t>(v)] == 0 ? sigma : ring[static_cast<size_t>(v)] == 1 ? 0.5 * sigma : 0.0;
    for (int k = 0; k < 3; ++k) m.V(v, k) += s * g(rng);
  }
  compute_normals(m);
}

void add_noise(Mesh& m, double sigma, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, sigma);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    for (int k = 0; k < 3; ++k) m.V(i, k) += n(rng);
  compute_normals(m);
}

void remove_faces_where(Mesh& m, const std::function<bool(const Eigen::Vector3d&)>& pred) {
  std::vector<Eigen::Vector3i> keep;
  for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
    bool drop = false;
    for (int k = 0; k < 3; ++k) drop = drop || pred(m.V.row(m.F(f, k)).transpose());
    if (!drop) keep.push_back(m.F.row(f).transpose());
  }
  std::vector<int> remap(static_cast<size_t>(m.V.rows()), -1);
  int nv = 0;
  for (const auto& f : keep)
    for (int k = 0; k < 3; ++k)
      if (remap[static_cast<size_t>(f(k))] < 0) remap[static_cast<size_t>(f(k))] = nv++;
  RowMatrix3d V(nv, 3);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (remap[static_cast<size_t>(i)] >= 0) V.row(remap[static_cast<size_t>(i)]) = m.V.row(i);
  RowMatrix3i F(static_cast<Eigen::Index>(keep.size()), 3);
  for (size_t i = 0; i < keep.size(); ++i)
    for (int k = 0; k < 3; ++k) F(static_cast<Eigen::Index>(i), k) = remap[static_cast<size_t>(keep[i](k))];
  m.V = V;
  m.F = F;
  m.UV.resize(0, 2);
  m.FUV.resize(0, 3);
  compute_normals(m);
}

void cut_hole(Mesh& m, const Eigen::Vector3d& centre, double radius) {
  remove_faces_where(m, [&](const Eigen::Vector3d& p) { return (p - centre).norm() < radius; });
}

void displace(Mesh& m, const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& field) {
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) m.V.row(i) += field(m.V.row(i).transpose()).transpose();
  compute_normals(m);
}

RigidTransform random_rigid(std::mt19937& rng, double max_deg, double max_mm) {
  std::normal_distribution<double> n(0, 1);
  std::uniform_real_distribution<double> u(-1, 1);
  Eigen::Vector3d axis(n(rng), n(rng), n(rng));
  axis.normalize();
  RigidTransform T;
  T.rotation = Eigen::AngleAxisd(u(rng) * max_deg * M_PI / 180.0, axis).toRotationMatrix();
  T.translation = Eigen::Vector3d(u(rng), u(rng), u(rng)) * max_mm;
  return T;
}

void permute_vertices(Mesh& m, unsigned seed) {
  std::vector<int> perm(static_cast<size_t>(m.V.rows()));
  std::iota(perm.begin(), perm.end(), 0);
  std::mt19937 rng(seed);
  std::shuffle(perm.begin(), perm.end(), rng);  // perm[old] = new
  RowMatrix3d V(m.V.rows(), 3);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) V.row(perm[static_cast<size_t>(i)]) = m.V.row(i);
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) m.F(f, k) = perm[static_cast<size_t>(m.F(f, k))];
  m.V = V;
  compute_normals(m);
}

Eigen::Vector3d bump(const Eigen::Vector3d& p, const Eigen::Vector3d& c, double r, const Eigen::Vector3d& dir) {
  const double d = (p - c).norm() / r;
  if (d >= 1) return Eigen::Vector3d::Zero();
  const double t = 1 - d * d;
  return t * t * dir;
}

namespace {

// The directories temp_dir() made in this process. They are removed when the process exits if
// every test passed, so a test run does not leave its rigs and sessions behind in /tmp (a
// validate test alone writes 85 MB); a failed run keeps them for inspection and says where, and
// SUPERPOSE_KEEP_TEST_DIRS=1 keeps them always.
struct TempDirs {
  std::vector<std::filesystem::path> made;
  ~TempDirs() {
    if (made.empty()) return;
    const char* keep = std::getenv("SUPERPOSE_KEEP_TEST_DIRS");
    const bool failed = ::testing::UnitTest::GetInstance()->Failed();
    if (failed || (keep != nullptr && std::string(keep) != "0")) {
      if (failed) std::fprintf(stderr, "test directories kept for inspection: %s ...\n", made.front().string().c_str());
      return;
    }
    for (const auto& p : made) {
      std::error_code ec;
      std::filesystem::remove_all(p, ec);  // best effort: a test's own leftovers must not fail the run
    }
  }
};

TempDirs& temp_dirs() {
  static TempDirs dirs;
  return dirs;
}

}  // namespace

std::string temp_dir(const std::string& tag) {
  static int counter = 0;
  const auto p = std::filesystem::temp_directory_path() /
                 ("superpose-test-" + tag + "-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  temp_dirs().made.push_back(p);
  return p.string();
}

double delta_rms_within(const Mesh& neutral, const RowMatrix3d& delta, const Eigen::Vector2d& centre, double radius,
                        const std::function<Eigen::Vector3d(int)>& truth) {
  double s2 = 0;
  int n = 0;
  for (int v = 0; v < neutral.num_vertices(); ++v) {
    if ((neutral.V.row(v).head<2>().transpose() - centre).norm() > radius) continue;
    s2 += (delta.row(v).transpose() - truth(v)).squaredNorm();
    ++n;
  }
  return n ? std::sqrt(s2 / n) : 0.0;
}

}  // namespace superpose::test
