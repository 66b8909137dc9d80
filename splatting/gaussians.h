// A 3D Gaussian Splatting model stored as structure-of-arrays, with the Inria PLY layout.
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

namespace mavis {

inline constexpr int kMaxShDegree = 3;
inline constexpr int kShRest = 15;  // coefficients per channel beyond DC at degree 3

// One flat array per parameter group, so Adam and gradient buffers are plain loops. T is float
// for training; double serves the finite-difference reference path in tests.
template <typename T>
struct GaussiansT {
  std::vector<T> means;       // 3N: x y z in world
  std::vector<T> log_scales;  // 3N: log of the standard deviations along the local axes
  std::vector<T> rotations;   // 4N: quaternion w x y z (normalised when used)
  std::vector<T> opacities;   // N: logit of the opacity
  std::vector<T> sh_dc;       // 3N: degree-0 coefficient per channel (r g b)
  std::vector<T> sh_rest;     // 45N: channel-major as in the Inria PLY: [c * 15 + k] for coefficient k + 1

  std::size_t size() const { return opacities.size(); }
  void Resize(std::size_t n);
  void SetZero();
  // Appends Gaussian `i` of `other`.
  void Append(const GaussiansT& other, std::size_t i);
  // Keeps the Gaussians with keep[i] != 0, in order.
  void Filter(const std::vector<char>& keep);
  template <typename U>
  GaussiansT<U> Cast() const;

  // Calls fn(vector&, values_per_gaussian) for every group, in a fixed order.
  template <typename Fn>
  void ForEachGroup(Fn&& fn) {
    fn(means, 3);
    fn(log_scales, 3);
    fn(rotations, 4);
    fn(opacities, 1);
    fn(sh_dc, 3);
    fn(sh_rest, 45);
  }
  template <typename Fn>
  void ForEachGroup(Fn&& fn) const {
    fn(means, 3);
    fn(log_scales, 3);
    fn(rotations, 4);
    fn(opacities, 1);
    fn(sh_dc, 3);
    fn(sh_rest, 45);
  }
};

using Gaussians = GaussiansT<float>;

// Inria 3DGS PLY: binary little endian float32 x y z nx ny nz f_dc_0..2 f_rest_0..44 opacity
// scale_0..2 rot_0..3. Reading accepts fewer f_rest (lower SH degree, rest set to zero) and throws
// InputError on missing properties or non-finite values, naming the file, row and property.
Gaussians ReadGaussiansPly(const std::filesystem::path& path);
void WriteGaussiansPly(const std::filesystem::path& path, const Gaussians& model);

// Throws InputError naming `where`, the Gaussian and the group when a value is not finite.
template <typename T>
void CheckFinite(const GaussiansT<T>& model, const std::string& where);

}  // namespace mavis
