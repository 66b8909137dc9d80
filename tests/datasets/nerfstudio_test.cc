#include "datasets/nerfstudio.h"

#include <filesystem>
#include <random>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <gtest/gtest.h>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  const fs::path dir = fs::path(testing::TempDir()) / ("nerfstudio_test_" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

std::string ErrorOf(const std::string& json) {
  const fs::path dir = TempDir("error");
  WriteFileAtomic(dir / "transforms.json", json);
  try {
    ReadNerfstudio(dir);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

// What nerfstudio's ns-process-data writes (Python json.dump(indent=4), no final newline).
const char* kPythonWritten = R"json({
    "w": 64,
    "h": 48,
    "fl_x": 50.5,
    "fl_y": 51.0,
    "cx": 32.0,
    "cy": 24.25,
    "k1": -0.01,
    "k2": 0.001,
    "p1": 0.0,
    "p2": -0.0005,
    "camera_model": "OPENCV",
    "frames": [
        {
            "file_path": "images/frame_00001.png",
            "transform_matrix": [
                [
                    1.0,
                    -0.0,
                    0.0,
                    0.0
                ],
                [
                    0.0,
                    1.0,
                    0.0,
                    1.0
                ],
                [
                    0.0,
                    0.0,
                    1.0,
                    1.5
                ],
                [
                    0.0,
                    0.0,
                    0.0,
                    1.0
                ]
            ],
            "colmap_im_id": 1
        },
        {
            "file_path": "images/frame_00002.png",
            "transform_matrix": [
                [
                    0.955336489125606,
                    -0.29552020666133955,
                    0.0,
                    0.1
                ],
                [
                    0.29552020666133955,
                    0.955336489125606,
                    0.0,
                    1.0
                ],
                [
                    0.0,
                    0.0,
                    1.0,
                    1.5
                ],
                [
                    0.0,
                    0.0,
                    0.0,
                    1.0
                ]
            ],
            "colmap_im_id": 2
        }
    ],
    "applied_transform": [
        [
            0.0,
            1.0,
            0.0,
            0.0
        ],
        [
            1.0,
            0.0,
            0.0,
            0.0
        ],
        [
            -0.0,
            -0.0,
            -1.0,
            -0.0
        ]
    ]
})json";

TEST(Nerfstudio, IdentityTransformLooksDownMinusZ) {
  // OpenGL/Blender camera: looks along its -z, y up. In OpenCV axes forward is +z, down is +y.
  const Rigid3d pose = PoseFromTransformMatrix(Eigen::Matrix4d::Identity(), "test");
  EXPECT_TRUE((pose.rotation * Eigen::Vector3d::UnitZ()).isApprox(Eigen::Vector3d(0, 0, -1)));
  EXPECT_TRUE((pose.rotation * Eigen::Vector3d::UnitY()).isApprox(Eigen::Vector3d(0, -1, 0)));
  EXPECT_TRUE((pose.rotation * Eigen::Vector3d::UnitX()).isApprox(Eigen::Vector3d(1, 0, 0)));
}

TEST(Nerfstudio, SyntheticPointProjectsToTheSamePixel) {
  std::mt19937 rng(5);
  std::normal_distribution<double> n;
  const Camera camera = Camera::Pinhole(640, 480, 500, 510, 320.5, 239.5);
  for (int trial = 0; trial < 20; ++trial) {
    const Rigid3d world_from_cam(Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)),
                                 Eigen::Vector3d(n(rng), n(rng), n(rng)));
    const Eigen::Vector3d x_in_cam(0.3 * n(rng), 0.3 * n(rng), 3 + std::abs(n(rng)));
    const Eigen::Vector3d x_in_world = world_from_cam * x_in_cam;
    const Eigen::Vector2d ours = camera.ImgFromCam(world_from_cam.Inverse() * x_in_world);

    // nerfstudio's projection: OpenGL camera space, the image plane at z = -1, image v grows downwards.
    const Eigen::Matrix4d c2w = TransformMatrixFromPose(world_from_cam);
    const Eigen::Vector4d x_gl = c2w.inverse() * x_in_world.homogeneous();
    ASSERT_LT(x_gl.z(), 0);
    const Eigen::Vector2d theirs(camera.fx() * x_gl.x() / -x_gl.z() + camera.cx(),
                                 camera.cy() - camera.fy() * x_gl.y() / -x_gl.z());
    EXPECT_NEAR((ours - theirs).norm(), 0.0, 1e-9);

    const Rigid3d back = PoseFromTransformMatrix(c2w, "test");
    EXPECT_LT((back.ToMatrix() - world_from_cam.ToMatrix()).cwiseAbs().maxCoeff(), 1e-11);
  }
}

TEST(Nerfstudio, PythonWrittenFileRewritesToTheSameBytes) {
  const fs::path dir = TempDir("python");
  WriteFileAtomic(dir / "transforms.json", kPythonWritten);
  const NerfstudioDataset ds = ReadNerfstudio(dir / "transforms.json");
  ASSERT_EQ(ds.frames.size(), 2u);
  EXPECT_EQ(ds.frames[1].file_path, "images/frame_00002.png");
  EXPECT_EQ(ds.frames[0].camera.model, CameraModel::kOpenCV);
  EXPECT_EQ(ds.frames[0].camera.params, (std::vector<double>{50.5, 51.0, 32.0, 24.25, -0.01, 0.001, 0.0, -0.0005}));
  EXPECT_FALSE(ds.trailing_newline);
  EXPECT_EQ(FormatNerfstudio(ds), kPythonWritten);
  // Changing one pose rewrites only that matrix.
  NerfstudioDataset moved = ds;
  moved.frames[0].world_from_cam.translation.x() += 1;
  const std::string text = FormatNerfstudio(moved);
  EXPECT_NE(text, kPythonWritten);
  EXPECT_NE(text.find("\"applied_transform\""), std::string::npos);
  EXPECT_NE(text.find("\"colmap_im_id\": 2"), std::string::npos);
}

TEST(Nerfstudio, OwnFilesRoundTripExactlyWithSharedAndPerFrameIntrinsics) {
  std::mt19937 rng(9);
  std::normal_distribution<double> n;
  for (bool per_frame : {false, true}) {
    NerfstudioDataset ds;
    for (int i = 0; i < 5; ++i) {
      NerfstudioFrame f;
      f.file_path = "images/" + std::to_string(i) + ".png";
      f.world_from_cam = Rigid3d(Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)), Eigen::Vector3d(n(rng), n(rng), n(rng)));
      f.camera = Camera::OpenCV(64, 48, 50 + (per_frame ? i : 0), 51, 32, 24, -0.1, 0.01, 0.001, 0.002, per_frame ? 0.0 : 0.003);
      ds.frames.push_back(f);
    }
    const fs::path dir = TempDir("own");
    WriteNerfstudio(dir / "transforms.json", ds);
    const std::string written = ReadTextFile(dir / "transforms.json");
    EXPECT_EQ(written.find("\"fl_x\"") < written.find("\"frames\""), !per_frame) << written.substr(0, 300);
    const NerfstudioDataset back = ReadNerfstudio(dir);
    ASSERT_EQ(back.frames.size(), 5u);
    for (int i = 0; i < 5; ++i) {
      EXPECT_EQ(back.frames[i].camera.params, ds.frames[i].camera.params);
      EXPECT_EQ(back.frames[i].camera.model, ds.frames[i].camera.model);
      EXPECT_LT((back.frames[i].world_from_cam.ToMatrix() - ds.frames[i].world_from_cam.ToMatrix()).cwiseAbs().maxCoeff(), 1e-11);
    }
    EXPECT_EQ(FormatNerfstudio(back), written);
  }
}

TEST(Nerfstudio, PinholeCameraHasNoDistortionKeys) {
  NerfstudioDataset ds;
  NerfstudioFrame f;
  f.file_path = "a.png";
  f.camera = Camera::Pinhole(10, 10, 5, 5, 5, 5);
  ds.frames.push_back(f);
  const std::string text = FormatNerfstudio(ds);
  EXPECT_EQ(text.find("\"k1\""), std::string::npos);
  EXPECT_NE(text.find("\"camera_model\": \"PINHOLE\""), std::string::npos);
  f.camera = Camera{CameraModel::kFullOpenCV, 10, 10, {5, 5, 5, 5, 0, 0, 0, 0, 0, 0.1, 0, 0}};
  ds.frames[0] = f;
  EXPECT_THROW(FormatNerfstudio(ds), InputError);
}

TEST(Nerfstudio, MalformedInputsNameKeyAndFrame) {
  const std::string head = R"({"w": 10, "h": 10, "fl_x": 5, "fl_y": 5, "cx": 5, "cy": 5, "frames": [)";
  const std::string ok = R"({"file_path": "a.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]})";
  auto has = [](const std::string& message, const std::string& part) {
    return message.find(part) != std::string::npos ? testing::AssertionSuccess()
                                                   : testing::AssertionFailure() << message;
  };
  EXPECT_EQ(ErrorOf(head + ok + "]}"), "");
  EXPECT_TRUE(has(ErrorOf(head + ok + R"(, {"file_path": "b.png"}]})"), "transforms.json: frames[1]: missing key 'transform_matrix'"));
  EXPECT_TRUE(has(ErrorOf(R"({"w": 10, "h": 10, "fl_y": 5, "cx": 5, "cy": 5, "frames": [)" + ok + "]}"),
                  "frames[0]: missing key 'fl_x' (neither in the frame nor at the top level)"));
  EXPECT_TRUE(has(ErrorOf(head + R"({"file_path": "../../etc/passwd", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]})"),
                  "frames[0]: file_path: path '../../etc/passwd' escapes the dataset folder"));
  EXPECT_TRUE(has(ErrorOf(head + R"({"file_path": "a.png", "transform_matrix": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]})"),
                  "frames[0]: transform_matrix rotation is not a rotation"));
  EXPECT_TRUE(has(ErrorOf(head + R"({"file_path": "a.png", "transform_matrix": [[1,0,0],[0,1,0],[0,0,1]]}]})"),
                  "frames[0]: key 'transform_matrix' must be 4 rows of 4 numbers"));
  EXPECT_TRUE(has(ErrorOf(head + R"({"file_path": 3, "transform_matrix": []}]})"), "frames[0]: key 'file_path' must be a string"));
  EXPECT_TRUE(has(ErrorOf(R"({"camera_model": "OPENCV_FISHEYE", )" + head.substr(1) + ok + "]}"),
                  "frames[0]: key 'camera_model' = 'OPENCV_FISHEYE' is not supported"));
  EXPECT_TRUE(has(ErrorOf(R"({"k4": 0.1, )" + head.substr(1) + ok + "]}"), "key 'k4' = 0.1"));
  EXPECT_TRUE(has(ErrorOf(R"({"frames": 1})"), "key 'frames' must be an array"));
  EXPECT_TRUE(has(ErrorOf(R"({"w": 10})"), "transforms.json: missing key 'frames'"));
  EXPECT_TRUE(has(ErrorOf(head + ok), "transforms.json: not valid JSON"));
}

}  // namespace
}  // namespace mavis
