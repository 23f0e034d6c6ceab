// libFuzzer target: the PLY reader (ascii, binary little and big endian) from memory.
#include "fuzz_common.hpp"
#include "superpose/io/mesh_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  superpose::fuzz::expect_clean("fuzz.ply", [&] {
    superpose::io::ReadMeshOptions opt;
    opt.allow_empty = size > 0 && (data[0] & 1);  // both paths: empty meshes refused and allowed
    superpose::fuzz::check_mesh(superpose::io::parse_ply(bytes, "fuzz.ply", opt));
  });
  return 0;
}
