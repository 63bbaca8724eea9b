#include "acdc/rasterise.hpp"

#include <cmath>

namespace acdc {

template <typename T>
RasteriseStats rasterise_points(const T* points, std::size_t n, std::size_t stride,
                                int height, int width, float* out) {
  RasteriseStats stats;
  for (std::size_t i = 0; i < n; ++i) {
    const T* p = points + i * stride;
    const double u = static_cast<double>(p[0]);
    const double v = static_cast<double>(p[1]);
    const double z = static_cast<double>(p[2]);
    // A z that rounds to 0 in float32 (e.g. 1e-300) would write "no landmark": invalid.
    if (!std::isfinite(u) || !std::isfinite(v) || !std::isfinite(z) || z <= 0.0 ||
        static_cast<float>(z) <= 0.0f) {
      ++stats.invalid;
      continue;
    }
    const double cf = std::floor(u + 0.5);
    const double rf = std::floor(v + 0.5);
    if (cf < 0.0 || rf < 0.0 || cf >= width || rf >= height) {
      ++stats.outside;
      continue;
    }
    float& cell = out[static_cast<std::size_t>(rf) * static_cast<std::size_t>(width) +
                      static_cast<std::size_t>(cf)];
    const float zf = static_cast<float>(z);
    if (cell == 0.0f) {
      cell = zf;
      ++stats.written;
    } else if (zf < cell) {
      cell = zf;
      ++stats.occluded;
    } else {
      ++stats.occluded;
    }
  }
  return stats;
}

template RasteriseStats rasterise_points<float>(const float*, std::size_t, std::size_t, int,
                                                int, float*);
template RasteriseStats rasterise_points<double>(const double*, std::size_t, std::size_t, int,
                                                 int, float*);

}  // namespace acdc
