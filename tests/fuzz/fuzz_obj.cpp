// libFuzzer target: the OBJ reader from memory (v, vt, vn, f with every index form, negative indices).
#include "fuzz_common.hpp"
#include "superpose/io/mesh_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  superpose::fuzz::expect_clean("fuzz.obj", [&] {
    superpose::io::ReadMeshOptions opt;
    opt.allow_empty = size > 0 && (data[size - 1] & 1);
    superpose::fuzz::check_mesh(superpose::io::parse_obj(bytes, "fuzz.obj", opt));
  });
  return 0;
}
