// libFuzzer target: the session manifest (session.json) parser and validator, without the file checks.
#include "fuzz_common.hpp"
#include "superpose/io/session_io.hpp"

#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  superpose::fuzz::expect_clean("session.json", [&] {
    std::vector<std::string> warnings;
    superpose::io::parse_session(text, "session.json", "/nonexistent-fuzz-folder", &warnings, false);
  });
  return 0;
}
