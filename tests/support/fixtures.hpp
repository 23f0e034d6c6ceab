// Synthetic geometry built in code for the tests: surfaces with known shape, resampled, noisy, holed.
#pragma once
#include "superpose/mesh/mesh.hpp"
#include "superpose/mesh/rigid.hpp"

#include <functional>
#include <random>
#include <string>

namespace superpose::test {

// A regular nx by ny grid in the z = 0 plane with the given spacing, two triangles a cell.
Mesh make_grid(int nx, int ny, double spacing);

// An icosphere of the given radius (subdivisions 0..5).
Mesh make_sphere(double radius, int subdivisions);

// A head-like open surface: the upper part of a bumpy ellipsoid (a cap), sampled on a
// latitude/longitude grid of `rings` by `segments`, optionally jittered in parameter space (so two
// calls with different `jitter_seed` give different topologies of the same surface).
// Units mm, about 90 mm half-width. Rigid in all six degrees of freedom (no symmetry).
Eigen::Vector3d head_surface_point(double theta, double phi);
Mesh make_head(int rings, int segments, unsigned jitter_seed = 0, double jitter = 0.0);

// Adds Gaussian noise of sigma (mm) per axis to every vertex; recomputes normals.
void add_noise(Mesh& m, double sigma, unsigned seed);

// A scanner's ragged border: extra Gaussian noise of sigma (mm) per axis on every vertex of a
// border ring (hole rims and the outer border), sigma / 2 on the next ring; recomputes normals.
void roughen_border(Mesh& m, double sigma, unsigned seed);

// Removes every face with a vertex within `radius` of `centre` (a hole); drops unused vertices.
void cut_hole(Mesh& m, const Eigen::Vector3d& centre, double radius);

// Removes faces whose vertices satisfy pred; drops unused vertices.
void remove_faces_where(Mesh& m, const std::function<bool(const Eigen::Vector3d&)>& pred);

// Applies a displacement field to the vertices; recomputes normals.
void displace(Mesh& m, const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& field);

// A random rigid transform with rotation up to max_deg about a random axis and translation up
// to max_mm per axis.
RigidTransform random_rigid(std::mt19937& rng, double max_deg, double max_mm);

// Randomly permutes the vertex order (faces re-indexed).
void permute_vertices(Mesh& m, unsigned seed);

// Smooth bump of height h (mm) along direction dir centred at c with radius r: the profile
// h * (1 - (d/r)^2)^2 for d < r.
Eigen::Vector3d bump(const Eigen::Vector3d& p, const Eigen::Vector3d& c, double r, const Eigen::Vector3d& dir);

std::string temp_dir(const std::string& tag);

// RMS over the vertices of `neutral` within `radius` (in x, y) of `centre` of delta - truth(v).
double delta_rms_within(const Mesh& neutral, const RowMatrix3d& delta, const Eigen::Vector2d& centre, double radius,
                        const std::function<Eigen::Vector3d(int)>& truth);

}  // namespace superpose::test
