#include "superpose/io/session_io.hpp"
#include "superpose/mesh/errors.hpp"

#include <gtest/gtest.h>

using namespace superpose;

TEST(SessionIo, BundledDemoSessionReads) {
  std::vector<std::string> warnings;
  const Session s = io::read_session(std::string(SUPERPOSE_DATASETS) + "/ict-demo/session.json", &warnings);
  EXPECT_EQ(s.shapes.size(), 20u);
  EXPECT_EQ(s.scans.size(), 36u);
  EXPECT_EQ(s.correctives.size(), 16u);
  EXPECT_EQ(s.rule, Rule::product);
}
