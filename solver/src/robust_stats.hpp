// Small robust statistics shared by the solver's stages (internal header, not installed).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace superpose::solver::detail {

// The upper median (the middle element for an odd count, the upper of the two middle ones for an
// even count); 0 for an empty set. Takes a copy: nth_element reorders it.
inline double median_of(std::vector<double> v) {
  if (v.empty()) return 0.0;
  auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

// Tukey's biweight (1 - (r/c)^2)^2 inside |r| < c, 0 outside (and for c <= 0).
inline double tukey_weight(double r, double c) {
  if (!(c > 0)) return 0.0;
  const double u = r / c;
  if (std::abs(u) >= 1.0) return 0.0;
  const double t = 1.0 - u * u;
  return t * t;
}

// Tukey's constant for 95 % efficiency under Gaussian noise, in standard deviations.
constexpr double kTukeyEfficientScale = 4.685;

}  // namespace superpose::solver::detail
