#include "splatting/gaussians.h"

#include <cmath>
#include <cstring>
#include <string>

#include <fmt/format.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/ply.h"

namespace mavis {

template <typename T>
void GaussiansT<T>::Resize(std::size_t n) {
  ForEachGroup([n](std::vector<T>& v, int k) { v.resize(n * k); });
}

template <typename T>
void GaussiansT<T>::SetZero() {
  ForEachGroup([](std::vector<T>& v, int) { std::fill(v.begin(), v.end(), T(0)); });
}

template <typename T>
void GaussiansT<T>::Append(const GaussiansT& other, std::size_t i) {
  // Copies first: `other` may be this model, and insert() of its own range may reallocate.
  auto append = [i](std::vector<T>& dst, const std::vector<T>& src, int k) {
    T row[45] = {};
    std::copy(src.begin() + i * k, src.begin() + (i + 1) * k, row);
    dst.insert(dst.end(), row, row + k);
  };
  append(means, other.means, 3);
  append(log_scales, other.log_scales, 3);
  append(rotations, other.rotations, 4);
  append(opacities, other.opacities, 1);
  append(sh_dc, other.sh_dc, 3);
  append(sh_rest, other.sh_rest, 45);
}

template <typename T>
void GaussiansT<T>::Filter(const std::vector<char>& keep) {
  const std::size_t n = size();
  ForEachGroup([&](std::vector<T>& v, int k) {
    std::size_t out = 0;
    for (std::size_t i = 0; i < n; ++i) {
      if (!keep[i]) continue;
      if (out != i) std::memmove(v.data() + out * k, v.data() + i * k, sizeof(T) * k);
      ++out;
    }
    v.resize(out * k);
  });
}

template <typename T>
template <typename U>
GaussiansT<U> GaussiansT<T>::Cast() const {
  GaussiansT<U> out;
  auto cast = [](const std::vector<T>& v) { return std::vector<U>(v.begin(), v.end()); };
  out.means = cast(means);
  out.log_scales = cast(log_scales);
  out.rotations = cast(rotations);
  out.opacities = cast(opacities);
  out.sh_dc = cast(sh_dc);
  out.sh_rest = cast(sh_rest);
  return out;
}

template <typename T>
void CheckFinite(const GaussiansT<T>& model, const std::string& where) {
  const char* names[] = {"means", "log_scales", "rotations", "opacities", "sh_dc", "sh_rest"};
  int group = 0;
  model.ForEachGroup([&](const std::vector<T>& v, int k) {
    for (std::size_t j = 0; j < v.size(); ++j) {
      if (!std::isfinite(v[j])) ThrowInput("{}: Gaussian {} has a non-finite {} value ({})", where, j / k, names[group], v[j]);
    }
    ++group;
  });
}

template struct GaussiansT<float>;
template struct GaussiansT<double>;
template GaussiansT<double> GaussiansT<float>::Cast<double>() const;
template GaussiansT<float> GaussiansT<double>::Cast<float>() const;
template void CheckFinite(const GaussiansT<float>&, const std::string&);
template void CheckFinite(const GaussiansT<double>&, const std::string&);

namespace {
constexpr int kPlyFloats = 3 + 3 + 3 + 45 + 1 + 3 + 4;  // 62 per vertex
}

void WriteGaussiansPly(const std::filesystem::path& path, const Gaussians& model) {
  const std::size_t n = model.size();
  std::string header = fmt::format("ply\nformat binary_little_endian 1.0\nelement vertex {}\n", n);
  for (const char* p : {"x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"}) header += fmt::format("property float {}\n", p);
  for (int i = 0; i < 45; ++i) header += fmt::format("property float f_rest_{}\n", i);
  header += "property float opacity\n";
  for (int i = 0; i < 3; ++i) header += fmt::format("property float scale_{}\n", i);
  for (int i = 0; i < 4; ++i) header += fmt::format("property float rot_{}\n", i);
  header += "end_header\n";
  std::string out = header;
  out.resize(header.size() + n * kPlyFloats * sizeof(float));
  // A direct writer: one memcpy per row instead of a generic per-property encoder.
  std::vector<float> row(kPlyFloats);
  for (std::size_t i = 0; i < n; ++i) {
    float* r = row.data();
    std::memcpy(r, &model.means[3 * i], 3 * sizeof(float));
    r[3] = r[4] = r[5] = 0.0f;
    std::memcpy(r + 6, &model.sh_dc[3 * i], 3 * sizeof(float));
    std::memcpy(r + 9, &model.sh_rest[45 * i], 45 * sizeof(float));
    r[54] = model.opacities[i];
    std::memcpy(r + 55, &model.log_scales[3 * i], 3 * sizeof(float));
    std::memcpy(r + 58, &model.rotations[4 * i], 4 * sizeof(float));
    std::memcpy(out.data() + header.size() + i * kPlyFloats * sizeof(float), r, kPlyFloats * sizeof(float));
  }
  WriteFileAtomic(path, out);
}

Gaussians ReadGaussiansPly(const std::filesystem::path& path) {
  const PlyData ply = ReadPly(path);
  const PlyElement* vertex = ply.Find("vertex");
  MAVIS_CHECK_INPUT(vertex != nullptr, "{}: no 'vertex' element, not a Gaussian model", path.string());
  const std::size_t n = vertex->count;
  Gaussians model;
  model.Resize(n);
  auto column = [&](const std::string& name, std::vector<float>& dst, int stride, int offset) {
    const std::vector<float> values = vertex->Get<float>(name);
    for (std::size_t i = 0; i < n; ++i) {
      if (!std::isfinite(values[i])) ThrowInput("{}: vertex {} property '{}' is {}", path.string(), i, name, values[i]);
      dst[i * stride + offset] = values[i];
    }
  };
  for (int k = 0; k < 3; ++k) column(std::string(1, "xyz"[k]), model.means, 3, k);
  for (int k = 0; k < 3; ++k) column(fmt::format("f_dc_{}", k), model.sh_dc, 3, k);
  // Lower-degree models carry 3 * ((d + 1)^2 - 1) rest coefficients, channel-major.
  int rest = 0;
  while (vertex->Has(fmt::format("f_rest_{}", rest))) ++rest;
  MAVIS_CHECK_INPUT(rest == 0 || rest == 9 || rest == 24 || rest == 45,
                    "{}: {} f_rest properties; expected 0, 9, 24 or 45", path.string(), rest);
  const int per_channel = rest / 3;
  for (int c = 0; c < 3; ++c) {
    for (int k = 0; k < per_channel; ++k) column(fmt::format("f_rest_{}", c * per_channel + k), model.sh_rest, 45, c * kShRest + k);
  }
  column("opacity", model.opacities, 1, 0);
  for (int k = 0; k < 3; ++k) column(fmt::format("scale_{}", k), model.log_scales, 3, k);
  for (int k = 0; k < 4; ++k) column(fmt::format("rot_{}", k), model.rotations, 4, k);
  for (std::size_t i = 0; i < n; ++i) {
    const float* q = &model.rotations[4 * i];
    MAVIS_CHECK_INPUT(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] > 0.0f,
                      "{}: vertex {} has a zero rotation quaternion", path.string(), i);
  }
  return model;
}

}  // namespace mavis
