#include "acdc/image.hpp"

#include <algorithm>
#include <cmath>

namespace acdc {

float ImageF::sample(float x, float y) const {
  if (!(x == x)) x = 0.0f;  // NaN: any pixel will do, but never an undefined cast
  if (!(y == y)) y = 0.0f;
  x = std::min(std::max(x, 0.0f), static_cast<float>(width - 1));
  y = std::min(std::max(y, 0.0f), static_cast<float>(height - 1));
  const int x0 = std::min(static_cast<int>(x), width - 2 < 0 ? 0 : width - 2);
  const int y0 = std::min(static_cast<int>(y), height - 2 < 0 ? 0 : height - 2);
  const int x1 = std::min(x0 + 1, width - 1), y1 = std::min(y0 + 1, height - 1);
  const float ax = x - x0, ay = y - y0;
  const float* r0 = &data[static_cast<std::size_t>(y0) * width];
  const float* r1 = &data[static_cast<std::size_t>(y1) * width];
  const float top = r0[x0] + ax * (r0[x1] - r0[x0]);
  const float bot = r1[x0] + ax * (r1[x1] - r1[x0]);
  return top + ay * (bot - top);
}

void sample_grid(const ImageF& im, float x0, float y0, int w, int h, float* dst) {
  const float fx = std::floor(x0), fy = std::floor(y0);
  if (fx >= 0.0f && fy >= 0.0f && fx + w < im.width && fy + h < im.height) {
    const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
    const float ax = x0 - fx, ay = y0 - fy;
    const float w00 = (1 - ax) * (1 - ay), w01 = ax * (1 - ay), w10 = (1 - ax) * ay, w11 = ax * ay;
    for (int j = 0; j < h; ++j) {
      const float* r0 = &im.data[static_cast<std::size_t>(iy + j) * im.width + ix];
      const float* r1 = r0 + im.width;
      float* o = dst + j * w;
      for (int i = 0; i < w; ++i) o[i] = w00 * r0[i] + w01 * r0[i + 1] + w10 * r1[i] + w11 * r1[i + 1];
    }
    return;
  }
  for (int j = 0; j < h; ++j)
    for (int i = 0; i < w; ++i) dst[j * w + i] = im.sample(x0 + i, y0 + j);
}

namespace {

inline int reflect101(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) i = i < 0 ? -i : 2 * n - 2 - i;
  return i;
}

// One pyrDown step: horizontal 5-tap + decimate into scratch, then vertical.
void pyr_down(const ImageF& src, ImageF& dst, std::vector<float>& scratch) {
  const int w = src.width, h = src.height;
  const int dw = (w + 1) / 2, dh = (h + 1) / 2;
  dst.resize(dw, dh);
  scratch.assign(static_cast<std::size_t>(dw) * h, 0.0f);
  for (int y = 0; y < h; ++y) {
    const float* s = &src.data[static_cast<std::size_t>(y) * w];
    float* o = &scratch[static_cast<std::size_t>(y) * dw];
    for (int x = 0; x < dw; ++x) {
      const int c = 2 * x;
      if (c >= 2 && c + 2 < w) {
        o[x] = (s[c - 2] + s[c + 2]) + 4.0f * (s[c - 1] + s[c + 1]) + 6.0f * s[c];
      } else {
        o[x] = s[reflect101(c - 2, w)] + s[reflect101(c + 2, w)] +
               4.0f * (s[reflect101(c - 1, w)] + s[reflect101(c + 1, w)]) + 6.0f * s[c];
      }
    }
  }
  for (int y = 0; y < dh; ++y) {
    const int c = 2 * y;
    const float* r[5];
    for (int k = 0; k < 5; ++k)
      r[k] = &scratch[static_cast<std::size_t>(reflect101(c - 2 + k, h)) * dw];
    float* o = &dst.data[static_cast<std::size_t>(y) * dw];
    for (int x = 0; x < dw; ++x)
      o[x] = ((r[0][x] + r[4][x]) + 4.0f * (r[1][x] + r[3][x]) + 6.0f * r[2][x]) *
             (1.0f / 256.0f);
  }
}

}  // namespace

void ImagePyramid::build(const ImageU8View& image, int levels) {
  levels = std::max(1, levels);
  levels_.resize(static_cast<std::size_t>(levels));
  ImageF& l0 = levels_[0];
  l0.resize(image.width, image.height);
  for (int y = 0; y < image.height; ++y) {
    const std::uint8_t* s = image.data + y * image.stride;
    float* o = &l0.data[static_cast<std::size_t>(y) * image.width];
    for (int x = 0; x < image.width; ++x) o[x] = static_cast<float>(s[x]);
  }
  for (int i = 1; i < levels; ++i) {
    if (levels_[i - 1].width < 2 || levels_[i - 1].height < 2) {
      levels_.resize(static_cast<std::size_t>(i));
      break;
    }
    pyr_down(levels_[i - 1], levels_[i], scratch_);
  }
}

}  // namespace acdc
