// pybind11 bindings of acdc_edge._native. Every input is validated here, at the boundary:
// a bad shape, dtype or size raises a Python exception, never a crash.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstring>
#include <string>

#include "acdc/rasterise.hpp"

namespace py = pybind11;

namespace {

constexpr int kMaxSide = 16384;

void check_size(int height, int width) {
  if (height <= 0 || width <= 0 || height > kMaxSide || width > kMaxSide) {
    throw py::value_error("image size must be 1.." + std::to_string(kMaxSide) +
                          " on each side, got height=" + std::to_string(height) +
                          " width=" + std::to_string(width));
  }
}

template <typename T>
py::tuple rasterise_impl(py::array_t<T, py::array::c_style | py::array::forcecast> pts,
                         int height, int width) {
  if (pts.ndim() != 2 || pts.shape(1) != 3) {
    std::string shape = "(";
    for (py::ssize_t i = 0; i < pts.ndim(); ++i) shape += std::to_string(pts.shape(i)) + ",";
    throw py::value_error("points must be an (N, 3) array of (u, v, z), got shape " + shape +
                          ")");
  }
  check_size(height, width);
  py::array_t<float> out({static_cast<py::ssize_t>(height), static_cast<py::ssize_t>(width)});
  float* dst = out.mutable_data();
  std::memset(dst, 0, sizeof(float) * static_cast<std::size_t>(height) * width);
  acdc::RasteriseStats s;
  {
    py::gil_scoped_release release;
    s = acdc::rasterise_points<T>(pts.data(), static_cast<std::size_t>(pts.shape(0)), 3, height,
                                  width, dst);
  }
  py::dict stats;
  stats["written"] = s.written;
  stats["outside"] = s.outside;
  stats["invalid"] = s.invalid;
  stats["occluded"] = s.occluded;
  return py::make_tuple(out, stats);
}

}  // namespace

PYBIND11_MODULE(_native, m) {
  m.doc() = "acdc-edge native core: landmark rasteriser and landmark tracker";
  m.def(
      "rasterise_points",
      [](py::array pts, int height, int width) -> py::tuple {
        if (pts.dtype().is(py::dtype::of<float>())) {
          return rasterise_impl<float>(pts, height, width);
        }
        return rasterise_impl<double>(pts, height, width);
      },
      py::arg("points"), py::arg("height"), py::arg("width"),
      "Rasterise (N, 3) rows of (u, v, z metres) into an HxW float32 sparse depth image.\n"
      "Nearest pixel (column = floor(u + 0.5)); the nearest z wins; z <= 0, non-finite and\n"
      "out-of-image points are dropped and counted. Returns (image, stats dict).");
}
