// Conversions between the capture log and COLMAP, nerfstudio and image-folder datasets.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

#include <opencv2/core.hpp>

#include "datasets/capture_log.h"
#include "datasets/colmap.h"
#include "datasets/nerfstudio.h"

namespace mavis {

struct ImportOptions {
  std::string from;                   // "colmap", "nerfstudio" or "images"
  std::filesystem::path in;           // the dataset folder
  std::filesystem::path images;       // colmap: image folder; default IN/images, else IN
  std::filesystem::path poses;        // images: TUM file of world_from_cam; default IN/poses.tum
  std::string camera;                 // images: "MODEL W H P1,P2,..."; default IN/camera.json
  double frame_rate = 10.0;           // Hz; frames without timestamps get index / frame_rate
  bool link_images = false;           // hard-link images into the log instead of copying
  bool force = false;                 // replace an existing output folder
  bool strict = false;                // a frame whose image is absent is an error (default: warn, list, skip)
  // A camera with lens distortion is undistorted once, into the log: same focal length, cropped
  // to the pixels every source pixel covers, PINHOLE intrinsics; capture.json's "import" keeps
  // the source camera. false: images copied as they are, the distortion stays in the camera.
  bool undistort = true;
  // Refine benchmarks: poses.tum is the source's poses each moved by perturb_m metres (or
  // perturb_radius_fraction of the camera positions' RMS radius) and turned by perturb_deg about
  // seeded random directions; the source poses become poses_gt.tum. 0 = poses as given.
  double perturb_m = 0.0;
  double perturb_radius_fraction = 0.0;
  double perturb_deg = 0.0;
  std::uint64_t seed = 1;
  void Check() const;                 // throws InputError naming the option
};

struct ExportOptions {
  std::string to;                     // "colmap" or "nerfstudio"
  bool link_images = false;           // hard-link images instead of copying (falls back to a copy)
  bool force = false;                 // replace an existing output folder
  void Check() const;
};

// Reads the source completely, then writes the log through CaptureLogWriter: on any error
// nothing appears at `out_log`. Frames are ordered by image file name, digit runs compared as
// numbers (frame2 before frame10); that is the order triage compares neighbours in. Every image
// is decoded and checked (corrupt files, sizes other than the camera's are errors); EXIF
// orientation is applied, grayscale and 16-bit images become 8-bit BGR, and an image that had
// to change (orientation, depth, undistortion) is written as PNG, others are copied as they are.
// Without distortion or perturbation, export -> import gives the poses back bit for bit.
void ImportCaptureLog(const ImportOptions& options, const std::filesystem::path& out_log);

// COLMAP: OUT/sparse/0/{cameras,images,points3D}.txt and OUT/images/; nerfstudio:
// OUT/transforms.json, OUT/images/ and, with sparse points, OUT/sparse_pc.ply. Atomic.
void ExportCaptureLog(const std::filesystem::path& log_dir, const std::filesystem::path& out_dir,
                      const ExportOptions& options);

// The model parts of an export, for stages that write COLMAP or nerfstudio next to their own
// outputs. Image names are frame.image without its leading "frames/". Image id = frame id + 1.
ColmapModel ColmapModelFromLog(const CaptureLog& log);
NerfstudioDataset NerfstudioFromLog(const CaptureLog& log, const std::string& image_prefix = "images/");
// COLMAP's cam_from_world of a log pose and back. The rotation is conjugated exactly and the
// translation rounded to 1e-9 m (RoundedTranslation), so log -> COLMAP -> log is bit-exact.
Rigid3d ColmapCamFromWorld(const Rigid3d& world_from_cam);
Rigid3d WorldFromColmapCam(const Rigid3d& cam_from_world);
// Undistortion into a pinhole camera of the same focal length, cropped to the pixels the whole
// source image covers. Throws InputError when less than half the width or height would remain.
struct Undistortion {
  Camera source, target;  // target: PINHOLE
  cv::Mat map_x, map_y;   // target pixel -> source pixel (cv::remap)
};
Undistortion MakeUndistortion(const Camera& source);
cv::Mat Undistort(const Undistortion& undistortion, const cv::Mat& image);
// a < b with digit runs compared as numbers: "img2.jpg" < "img10.jpg".
bool NaturalLess(const std::string& a, const std::string& b);
// "PINHOLE 640 480 500,500,320,240" -> Camera; throws InputError naming `where`.
Camera ParseCameraSpec(const std::string& spec, const std::string& where);

}  // namespace mavis
