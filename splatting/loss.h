// Photometric losses of 3DGS training: L1, SSIM (11 x 11 Gaussian window, sigma 1.5), PSNR.
#pragma once

#include <vector>

namespace mavis {

// Scratch planes reused across calls so the training loop does not allocate.
template <typename T>
struct SsimWorkspace {
  std::vector<T> mu_x, mu_y, e_xx, e_yy, e_xy, tmp, product, da, db, dc;
};

// Mean SSIM over all pixels and planes of planar images (planes x height x width), with zero
// padding at the borders as the reference's conv2d. When dssim_dx is set, writes dSSIM/dx.
// With `mask` (height x width, nonzero = inside) the SSIM map is averaged inside it only
// (evaluation; the gradient ignores the mask).
template <typename T>
T Ssim(const T* x, const T* y, int width, int height, int planes, SsimWorkspace<T>* ws, T* dssim_dx = nullptr,
       const unsigned char* mask = nullptr);

// (1 - lambda) * L1 + lambda * (1 - SSIM), and its gradient with respect to `rendered`.
template <typename T>
T PhotometricLoss(const T* rendered, const T* target, int width, int height, T lambda_dssim, SsimWorkspace<T>* ws,
                  T* dl_drendered);

// Peak signal-to-noise ratio of images in [0, 1]; `mask` (height x width, nonzero = inside) is
// optional. Returns +inf for identical images.
double Psnr(const float* a, const float* b, int width, int height, int planes, const unsigned char* mask = nullptr);

}  // namespace mavis
