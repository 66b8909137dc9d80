// Conversions between the capture log and COLMAP, nerfstudio and image-folder datasets.
#pragma once

#include <filesystem>
#include <string>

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
  void Check() const;                 // throws InputError naming the option
};

struct ExportOptions {
  std::string to;                     // "colmap" or "nerfstudio"
  bool link_images = false;           // hard-link images instead of copying (falls back to a copy)
  bool force = false;                 // replace an existing output folder
  void Check() const;
};

// Reads the source completely, then writes the log through CaptureLogWriter: on any error
// nothing appears at `out_log`. Frames are ordered by image name (colmap, images) or file order
// (nerfstudio); poses are converted so that export -> import gives them back bit for bit.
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
// "PINHOLE 640 480 500,500,320,240" -> Camera; throws InputError naming `where`.
Camera ParseCameraSpec(const std::string& spec, const std::string& where);

}  // namespace mavis
