// Landmark rasteriser: (u, v, z) points -> HxW sparse depth image.
#pragma once
#include <cstddef>
#include <cstdint>

namespace acdc {

struct RasteriseStats {
  std::int64_t written = 0;     // pixels that hold a depth after rasterising
  std::int64_t outside = 0;     // points whose nearest pixel is outside the image
  std::int64_t invalid = 0;     // points with z <= 0 (in float32) or a non-finite u, v or z
  std::int64_t occluded = 0;    // points that lost the z-buffer to a nearer point
};

// Writes each point to its nearest pixel (pixel centres at integer coordinates, as in
// OpenCV: column = floor(u + 0.5)). Where several points fall on one pixel the nearest
// (smallest z) wins; on an exact tie the first point is kept. `out` (height*width,
// row-major) must be zero on entry; zero means "no landmark".
// `points` holds n rows of (u, v, z) with a row stride of `stride` elements.
template <typename T>
RasteriseStats rasterise_points(const T* points, std::size_t n, std::size_t stride,
                                int height, int width, float* out);

}  // namespace acdc
