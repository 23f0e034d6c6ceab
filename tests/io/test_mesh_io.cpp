#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

using namespace superpose;

TEST(MeshIo, ObjAndPlyRoundTripBitExact) {
  Mesh m = test::make_head(10, 20, 1, 0.3);
  m.V.array() += 1500.123456789;
  const std::string d = test::temp_dir("meshio");
  io::write_obj(d + "/a.obj", m);
  io::write_ply(d + "/a.ply", m);
  const Mesh a = io::read_mesh(d + "/a.obj"), b = io::read_mesh(d + "/a.ply");
  EXPECT_EQ(a.V, m.V);
  EXPECT_EQ(b.V, m.V);
  EXPECT_EQ(a.F, m.F);
  EXPECT_EQ(b.F, m.F);
}
