#include "superpose/io/rig_io.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

using namespace superpose;

TEST(RigIo, WriteReadRoundTrip) {
  Rig r;
  r.neutral = test::make_grid(4, 4, 1.0);
  r.neutral.V.array() += 1000.25;
  Shape s{"AU01_L", "Inner Brow Raiser Left", RowMatrix3d::Constant(16, 3, 0.125)};
  Shape t{"AU01_R", "Inner Brow Raiser Right", RowMatrix3d::Constant(16, 3, -0.5)};
  r.shapes = {s, t};
  Corrective c;
  c.members = {"AU01_L", "AU01_R"};
  c.member_indices = {0, 1};
  c.delta = RowMatrix3d::Constant(16, 3, 0.03125);
  r.correctives = {c};
  r.rule = Rule::hierarchical;
  const std::string d = test::temp_dir("rigio");
  io::write_rig_files(d, r);
  const Rig q = io::read_rig(d);
  EXPECT_EQ(q.rule, Rule::hierarchical);
  ASSERT_EQ(q.shapes.size(), 2u);
  ASSERT_EQ(q.correctives.size(), 1u);
  const Activations a{{"AU01_L", 0.3}, {"AU01_R", 0.9}};
  EXPECT_LT((evaluate(q, a) - evaluate(r, a)).cwiseAbs().maxCoeff(), 1e-9);
}
