#include "superpose/io/markers_io.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/errors.hpp"

#include <climits>
#include <cmath>

namespace superpose::io {

MarkerSet parse_markers(const std::string& text, const std::string& name) {
  const nlohmann::json j = parse_json(text, name);
  if (!j.is_object() || !j.contains("markers"))
    throw IoError(name + ": expected {\"markers\": {name: [x, y, z], ...}}, got " +
                  (j.is_object() ? std::string("an object without \"markers\"") : "a JSON " + std::string(j.type_name())));
  if (!j["markers"].is_object())
    throw IoError(name + ": markers: expected an object of name: [x, y, z], got a JSON " + std::string(j["markers"].type_name()));
  MarkerSet m;
  for (const auto& [k, v] : j["markers"].items()) {
    if (k.empty()) throw IoError(name + ": markers: empty marker name");
    if (!v.is_array() || v.size() != 3)
      throw IoError(name + ": markers." + k + ": expected [x, y, z], got " + v.dump().substr(0, 60));
    Eigen::Vector3d p;
    for (int i = 0; i < 3; ++i) {
      if (!v[static_cast<size_t>(i)].is_number())
        throw IoError(name + ": markers." + k + ": expected three numbers, got " + v.dump().substr(0, 60));
      p(i) = v[static_cast<size_t>(i)].get<double>();
      if (!std::isfinite(p(i))) throw IoError(name + ": markers." + k + ": non-finite coordinate");
    }
    m[k] = p;
  }
  return m;
}

MarkerSet read_markers(const std::string& path) { return parse_markers(read_file(path), path); }

void write_markers(const std::string& path, const MarkerSet& markers) {
  nlohmann::json j;
  j["markers"] = nlohmann::json::object();
  for (const auto& [k, p] : markers) j["markers"][k] = {p.x(), p.y(), p.z()};
  write_json(path, j);
}

TemplateMarkers parse_template_markers(const std::string& text, const std::string& name, int num_vertices) {
  const nlohmann::json j = parse_json(text, name);
  if (!j.is_object()) throw IoError(name + ": expected an object of name: vertex_index, got a JSON " + std::string(j.type_name()));
  TemplateMarkers m;
  for (const auto& [k, v] : j.items()) {
    if (k.empty()) throw IoError(name + ": empty marker name");
    if (!v.is_number_integer() || (!v.is_number_unsigned() && v.get<long long>() < 0))
      throw IoError(name + ": " + k + ": expected a non-negative vertex index, got " + v.dump().substr(0, 60));
    if (v.is_number_unsigned() && v.get<unsigned long long>() > static_cast<unsigned long long>(INT_MAX))
      throw IoError(name + ": " + k + ": vertex index " + v.dump() + " out of range" +
                    (num_vertices >= 0 ? " (the template has " + std::to_string(num_vertices) + " vertices)" : std::string()));
    const long long idx = v.get<long long>();
    if (num_vertices >= 0 && idx >= num_vertices)
      throw IoError(name + ": " + k + ": vertex index " + std::to_string(idx) + " out of range (the template has " +
                    std::to_string(num_vertices) + " vertices)");
    m[k] = static_cast<int>(idx);
  }
  return m;
}

TemplateMarkers read_template_markers(const std::string& path, int num_vertices) {
  return parse_template_markers(read_file(path), path, num_vertices);
}

}  // namespace superpose::io
