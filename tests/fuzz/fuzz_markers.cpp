// libFuzzer target: scan markers ({"markers": {name: [x, y, z]}}) and template markers ({name: index}).
#include "fuzz_common.hpp"
#include "superpose/io/markers_io.hpp"

#include <cstdlib>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  superpose::fuzz::expect_clean("fuzz.markers.json", [&] {
    const superpose::MarkerSet m = superpose::io::parse_markers(text, "fuzz.markers.json");
    for (const auto& [name, p] : m)
      if (name.empty() || !p.allFinite()) {
        std::fprintf(stderr, "fuzz: marker set with an empty name or a non-finite position\n");
        std::abort();
      }
  });
  for (const int nv : {-1, 8060}) {
    superpose::fuzz::expect_clean("fuzz.markers.json", [&] {
      const superpose::TemplateMarkers t = superpose::io::parse_template_markers(text, "fuzz.markers.json", nv);
      for (const auto& [name, idx] : t)
        if (name.empty() || idx < 0 || (nv >= 0 && idx >= nv)) {
          std::fprintf(stderr, "fuzz: template marker %s with index %d accepted\n", name.c_str(), idx);
          std::abort();
        }
    });
  }
  return 0;
}
