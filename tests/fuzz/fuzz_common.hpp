// Shared by the libFuzzer targets: the errors a reader may throw on bad input are the documented ones
// (IoError, InvalidInputError); anything else escaping a reader, a crash, a sanitizer report or a
// mesh that breaks its invariants is a finding.
#pragma once
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/mesh.hpp"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

namespace superpose::fuzz {

// A mesh a reader returned must be usable: finite vertices, face indices in range, UVs consistent.
inline void check_mesh(const Mesh& m) {
  auto die = [](const char* what) {
    std::fprintf(stderr, "fuzz: reader returned a broken mesh: %s\n", what);
    std::abort();
  };
  if (!m.V.allFinite()) die("non-finite vertex");
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      if (m.F(f, k) < 0 || m.F(f, k) >= m.V.rows()) die("face index out of range");
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    if (m.F(f, 0) == m.F(f, 1) || m.F(f, 1) == m.F(f, 2) || m.F(f, 0) == m.F(f, 2)) die("a face with a repeated vertex");
  if (m.FUV.rows() != 0) {
    if (m.FUV.rows() != m.F.rows()) die("FUV rows differ from F rows");
    for (Eigen::Index f = 0; f < m.FUV.rows(); ++f)
      for (int k = 0; k < 3; ++k)
        if (m.FUV(f, k) < 0 || m.FUV(f, k) >= m.UV.rows()) die("texture index out of range");
  }
  if (m.N.rows() != 0 && m.N.rows() != m.V.rows()) die("normals do not match the vertices");
}

// Runs fn; documented errors are fine (their message must name the input), anything else propagates.
template <class Fn>
void expect_clean(const char* name, Fn&& fn) {
  try {
    fn();
  } catch (const IoError& e) {
    if (std::string(e.what()).find(name) == std::string::npos) {
      std::fprintf(stderr, "fuzz: error does not name the input: %s\n", e.what());
      std::abort();
    }
  } catch (const InvalidInputError& e) {
    if (std::string(e.what()).find(name) == std::string::npos) {
      std::fprintf(stderr, "fuzz: error does not name the input: %s\n", e.what());
      std::abort();
    }
  }
}

}  // namespace superpose::fuzz
