#include "superpose/mesh/facs.hpp"

#include <gtest/gtest.h>
#include <set>

using namespace superpose;

TEST(Facs, TableHasTheMainActionUnitsOnce) {
  const auto& t = facs_table();
  EXPECT_GE(t.size(), 44u);
  std::set<int> codes;
  for (const auto& au : t) EXPECT_TRUE(codes.insert(au.code).second) << au.code;
  EXPECT_EQ(codes.count(3), 0u);
  EXPECT_EQ(codes.count(40), 0u);
}

TEST(Facs, LabelsFromNames) {
  EXPECT_EQ(facs_label("AU12_L"), "Lip Corner Puller Left");
  EXPECT_EQ(facs_label("AU01_R"), "Inner Brow Raiser Right");
  EXPECT_EQ(facs_label("AU09"), "Nose Wrinkler");
  EXPECT_EQ(facs_label("AU43_L"), "Eyes Closed Left");
  EXPECT_EQ(facs_label("AU03"), "");
  EXPECT_EQ(facs_label("smile"), "");
  EXPECT_EQ(facs_label("AU12_X"), "");
  EXPECT_EQ(*facs_region("AU04_L"), FaceRegion::brows);
  EXPECT_EQ(*facs_region("AU17"), FaceRegion::chin);
}

TEST(Facs, CanonicalNamesAndCombinations) {
  EXPECT_EQ(canonical_shape_name("au1_l"), "AU01_L");
  EXPECT_EQ(canonical_shape_name("AU12"), "AU12");
  EXPECT_EQ(canonical_shape_name("AU12_"), "");
  EXPECT_EQ(corrective_name({"AU01_L", "AU01_R"}), "AU01_L+AU01_R");
  EXPECT_EQ(split_combination("AU01_L + AU02_L+AU01_R"), (std::vector<std::string>{"AU01_L", "AU02_L", "AU01_R"}));
  const auto s = suggest_shape_names("pucker");
  ASSERT_FALSE(s.empty());
  EXPECT_NE(s[0].find("AU18"), std::string::npos);
}
