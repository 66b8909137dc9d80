// The capture log: camera frames with poses, IMU and LiDAR of one flight (docs/formats.md).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/camera.h"
#include "core/rigid3.h"

namespace mavis {

inline constexpr int kCaptureLogVersion = 1;

struct CaptureFrame {
  int id = 0;
  double timestamp = 0.0;       // seconds, the middle of the exposure
  std::string image;            // path relative to the log folder, e.g. "frames/000012.png"
  double exposure = 0.0;        // seconds the shutter was open
  double blur_px = std::numeric_limits<double>::quiet_NaN();  // true blur length, simulator only
  int instance = -1;            // instance the frame was taken for, -1 when none
  Rigid3d world_from_cam;       // poses.tum: the estimate the pipeline uses
  std::optional<Rigid3d> world_from_cam_gt;  // poses_gt.tum, when known
};

struct ImuSample {
  double timestamp = 0.0;
  Eigen::Vector3d accel = Eigen::Vector3d::Zero();  // m/s², body frame, specific force
  Eigen::Vector3d gyro = Eigen::Vector3d::Zero();   // rad/s, body frame
};

// A point of the sparse structure (e.g. COLMAP's points3D), in the world frame.
struct SparsePoint {
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  std::array<std::uint8_t, 3> rgb{};
  double error = -1.0;  // mean reprojection error in pixels, -1 when unknown
};

struct CaptureLog {
  Camera camera;
  double frame_rate = 10.0;      // Hz
  double exposure = 0.01;        // nominal exposure time in seconds
  std::string source;            // who wrote it: "simulator", "import:colmap", ...
  std::vector<CaptureFrame> frames;
  std::vector<ImuSample> imu;
  std::vector<std::string> lidar;  // lidar/ frame files, relative paths, time-ordered
  std::vector<SparsePoint> sparse_points;  // sparse.ply, optional (imported models carry one)
  // capture.json "import": how `mavis import` made the log (source format, frame order, the
  // camera before undistortion, frames left out, pose perturbation); empty for other logs.
  nlohmann::json provenance = nlohmann::json::object();
};

// Reads and validates a log folder; throws InputError naming the file, line and field
// (missing keys, NaN poses, image paths escaping the folder, symbolic links included, frames
// without poses, two frames matching one pose, a timestamp repeated in a TUM file).
CaptureLog ReadCaptureLog(const std::filesystem::path& dir);

// The camera object of capture.json: {"model", "width", "height", "params"}; reading throws
// InputError naming `where` and the key.
nlohmann::json CameraToJson(const Camera& camera);
Camera CameraFromJson(const nlohmann::json& json, const std::string& where);

// sparse.ply: vertex x y z (double), red green blue (uchar), error (double); colour and error
// are optional on read. Atomic write.
std::vector<SparsePoint> ReadSparsePoints(const std::filesystem::path& path);
void WriteSparsePoints(const std::filesystem::path& path, const std::vector<SparsePoint>& points);

// Absolute path of a frame's image.
std::filesystem::path FrameImagePath(const std::filesystem::path& dir, const CaptureFrame& frame);

// Writes a log into a staging folder that becomes `dir` only on Finish(): a crash or a
// throw midway leaves nothing at `dir`.
class CaptureLogWriter {
 public:
  explicit CaptureLogWriter(std::filesystem::path dir);
  ~CaptureLogWriter();

  // Folder to write extra files into (lidar/, ground-truth images); relative paths match the final log.
  const std::filesystem::path& staging_dir() const;
  // Writes `image` as frames/<id>.png (or frame.image when set) and records the frame. An empty
  // `image` means the file is already in staging_dir() at frame.image (e.g. copied by an import).
  // Throws InputError on a repeated id or timestamp (poses are matched to frames by time).
  void AddFrame(CaptureFrame frame, const cv::Mat& image);
  void Finish(CaptureLog metadata);  // metadata.frames is ignored: the added frames are used

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mavis
