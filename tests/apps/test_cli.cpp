#include "support/run_cli.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cstdio>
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

TEST(Cli, InfoOnTheBundledDemo) {
  const CmdResult r = run(std::string("info ") + SUPERPOSE_DATASETS + "/ict-demo/session.json");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("captures (36)"), std::string::npos);
  EXPECT_NE(r.out.find("AU43_L"), std::string::npos);
  EXPECT_NE(r.out.find("own capture"), std::string::npos);
}
