#include "superpose/mesh/session.hpp"

namespace superpose {

std::string to_string(Units u) {
  switch (u) {
    case Units::mm: return "mm";
    case Units::cm: return "cm";
    case Units::m: return "m";
  }
  return "mm";
}

double millimetres_per_unit(Units u) {
  switch (u) {
    case Units::mm: return 1.0;
    case Units::cm: return 10.0;
    case Units::m: return 1000.0;
  }
  return 1.0;
}

int Session::shape_index(const std::string& n) const {
  for (size_t i = 0; i < shapes.size(); ++i)
    if (shapes[i].name == n) return static_cast<int>(i);
  return -1;
}

}  // namespace superpose
