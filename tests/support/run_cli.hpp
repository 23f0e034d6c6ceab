// Runs the superpose binary of this build with arguments; stdout and stderr together.
#pragma once
#include <array>
#include <cstdio>
#include <string>
#include <sys/wait.h>

namespace superpose::test {

struct CmdResult {
  int code;         // exit code; 128 + signal when killed by one
  std::string out;  // stdout and stderr
};

inline CmdResult run_superpose(const std::string& args) {
  const std::string cmd = std::string(SUPERPOSE_BINARY) + " " + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return {-1, "popen failed"};
  std::string out;
  std::array<char, 4096> buf;
  while (fgets(buf.data(), buf.size(), p)) out += buf.data();
  const int st = pclose(p);
  return {WIFSIGNALED(st) ? 128 + WTERMSIG(st) : WEXITSTATUS(st), out};
}

}  // namespace superpose::test
