// Broken sessions and meshes fed to `superpose info`: each must fail with a documented exit code and a message
// that names the file or field and the problem, never with a crash.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <sys/wait.h>

TEST(BrokenInputs, MissingSessionIsAnIoError) {
  const std::string cmd = std::string(SUPERPOSE_BINARY) + " info /nonexistent/session.json 2>/dev/null";
  const int st = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(st));
  EXPECT_EQ(WEXITSTATUS(st), 4);
}
