#include "support/run_cli.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <array>
#include <cstdio>
#include <map>
#include <sstream>
#include <string>

using namespace superpose;

namespace {
using test::CmdResult;
CmdResult run(const std::string& args) { return test::run_superpose(args); }
}  // namespace

TEST(Cli, HelpVersionAndUsageErrors) {
  const CmdResult h = run("--help");
  EXPECT_EQ(h.code, 0);
  EXPECT_NE(h.out.find("exit codes"), std::string::npos);
  EXPECT_EQ(run("--version").code, 0);
  EXPECT_EQ(run("frobnicate").code, 2);
  EXPECT_EQ(run("info").code, 2);
  EXPECT_EQ(run("info a b").code, 2);
  EXPECT_EQ(run("info /nonexistent/session.json").code, 4);
  // A bad option value is refused before any work, naming the option.
  const std::string demo = std::string(SUPERPOSE_DATASETS) + "/ict-demo/session.json -o /tmp/superpose-cli-never-written";
  for (const char* bad : {"-1", "abc", "nan"}) {
    const CmdResult r = run("fit " + demo + " --symmetry " + bad);
    EXPECT_EQ(r.code, 2) << bad;
    EXPECT_NE(r.out.find("--symmetry"), std::string::npos) << r.out;
  }
  for (const char* bad : {"0", "-2", "abc", "1.5"}) {
    const CmdResult r = run("fit " + demo + " --corrective-sweeps " + bad);
    EXPECT_EQ(r.code, 2) << bad;
    EXPECT_NE(r.out.find("--corrective-sweeps"), std::string::npos) << r.out;
  }
  for (const char* bad : {"0", "-1", "abc", "nan", "inf", "ful"}) {
    const CmdResult r = run("fit " + demo + " --scan-spacing " + bad);
    EXPECT_EQ(r.code, 2) << bad;
    EXPECT_NE(r.out.find("--scan-spacing"), std::string::npos) << r.out;
  }
  // Joint refinement happens in the sweeps after the first: one sweep cannot hold it.
  const CmdResult j = run("fit " + demo + " --joint-refinement --corrective-sweeps 1");
  EXPECT_EQ(j.code, 2);
  EXPECT_NE(j.out.find("--joint-refinement"), std::string::npos) << j.out;
}

// info --json: one JSON object on stdout, the same findings as the text report.
TEST(Cli, InfoAsJsonAgreesWithTheTextReport) {
  const std::string session = std::string(SUPERPOSE_DATASETS) + "/ict-demo/session.json";
  const CmdResult t = run("info " + session);
  const CmdResult r = run("info --json " + session);
  ASSERT_EQ(r.code, 0) << r.out;
  nlohmann::json j;
  ASSERT_NO_THROW(j = nlohmann::json::parse(r.out)) << r.out.substr(0, 300);
  EXPECT_EQ(j["session"]["units"], "mm");
  EXPECT_EQ(j["session"]["rule"], "product");
  EXPECT_EQ(j["template"]["vertices"], 8060);
  EXPECT_TRUE(j["template"]["topology"]["manifold"].get<bool>());
  ASSERT_EQ(j["captures"].size(), 36u);
  for (const auto& c : j["captures"]) {
    EXPECT_FALSE(c["activations"].empty()) << c["name"];
    EXPECT_NEAR(c["marker_scale_to_neutral"].get<double>(), 1.0, 0.05) << c["name"];
  }
  for (const auto& s : j["shapes"]) EXPECT_EQ(s["captures"], "own") << s["name"];
  EXPECT_TRUE(j["looks_wrong"].empty());
  EXPECT_NE(t.out.find("nothing looks wrong"), std::string::npos);
  // Each corrective's capture count as the text report prints it ("  NAME   N captures").
  std::map<std::string, int> text_support;
  std::istringstream lines(t.out.substr(t.out.find("correctives (")));
  std::string line;
  std::getline(lines, line);
  while (std::getline(lines, line) && !line.empty()) {
    std::istringstream w(line);
    std::string name;
    int n = -1;
    w >> name >> n;
    text_support[name] = n;
  }
  ASSERT_EQ(j["correctives"].size(), text_support.size());
  for (const auto& c : j["correctives"]) {
    const std::string name = c["name"];
    EXPECT_EQ(c["captures"].get<int>(), text_support[name]) << name;
    EXPECT_GE(c["captures"].get<int>(), 1) << name;
    EXPECT_GE(c["members"].size(), 2u) << name;
  }
}

TEST(Cli, InfoOnTheBundledDemo) {
  const CmdResult r = run(std::string("info ") + SUPERPOSE_DATASETS + "/ict-demo/session.json");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("captures (36)"), std::string::npos);
  EXPECT_NE(r.out.find("AU43_L"), std::string::npos);
  EXPECT_NE(r.out.find("own capture"), std::string::npos);
}
