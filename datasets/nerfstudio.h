// nerfstudio transforms.json: frames with camera-to-world matrices in OpenGL axes and intrinsics.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "core/camera.h"
#include "core/rigid3.h"

namespace mavis {

struct NerfstudioFrame {
  std::string file_path;     // relative to the folder of transforms.json, as written
  Rigid3d world_from_cam;    // camera axes OpenCV (x right, y down, z forward)
  Camera camera;             // the shared intrinsics, or the frame's own when it has them
  nlohmann::ordered_json json = nlohmann::ordered_json::object();  // the frame as read: other keys survive a rewrite
};

struct NerfstudioDataset {
  std::vector<NerfstudioFrame> frames;
  // The top level as read; keys we do not model (applied_transform, ply_file_path, ...) are
  // written back where they were ("frames" is replaced by `frames`).
  nlohmann::ordered_json json = nlohmann::ordered_json::object();
  bool trailing_newline = true;  // nerfstudio's Python writer ends without one
};

// transform_matrix (camera-to-world, OpenGL/Blender camera axes: x right, y up, z backward)
// from a pose with OpenCV camera axes, and back. The conversion flips the camera's y and z axes.
Eigen::Matrix4d TransformMatrixFromPose(const Rigid3d& world_from_cam);
// Throws InputError (prefixed with `where`) unless the matrix is finite and rigid. The
// quaternion is rounded to 1e-12 (RoundedRotation), so reading what we wrote is exact.
Rigid3d PoseFromTransformMatrix(const Eigen::Matrix4d& transform_matrix, const std::string& where);

// `path` is transforms.json or its folder. Intrinsics (fl_x fl_y cx cy w h, k1 k2 k3 k4 p1 p2,
// camera_model OPENCV|PINHOLE, default OPENCV) come from the frame or else the top level.
// Throws InputError naming the key and frame index; file paths must stay inside the folder.
NerfstudioDataset ReadNerfstudio(const std::filesystem::path& path);

// Intrinsics equal in every frame go to the top level, the others into each frame. Values
// that did not change keep their original JSON (so rewriting what was read gives its bytes;
// a transform_matrix counts as unchanged within 1e-9). Throws InputError for a camera
// nerfstudio cannot express (rational k4..k6). Atomic.
void WriteNerfstudio(const std::filesystem::path& path, const NerfstudioDataset& dataset);
std::string FormatNerfstudio(const NerfstudioDataset& dataset);

}  // namespace mavis
