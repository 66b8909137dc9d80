// rig.json: written and read back, and refused with the file and key named when malformed.
#include <filesystem>

#include <gtest/gtest.h>

#include "capture/rig.h"
#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

TEST(Rig, RoundTripsAndNamesWhatIsMissing) {
  const fs::path dir = fs::temp_directory_path() / "mavis_rig_test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  EXPECT_FALSE(ReadRig(dir).has_value());  // a log without rig.json

  const SensorRig rig{BodyFromForwardCamera(12.0), BodyFromLidar(90.0)};
  WriteFileAtomic(dir / "rig.json", RigToJson(rig).dump(2));
  const std::optional<SensorRig> back = ReadRig(dir);
  ASSERT_TRUE(back.has_value());
  EXPECT_TRUE(back->body_from_cam.rotation.isApprox(rig.body_from_cam.rotation, 1e-12));
  EXPECT_TRUE(back->body_from_lidar.translation.isApprox(rig.body_from_lidar.translation, 1e-12));

  nlohmann::json broken = RigToJson(rig);
  broken["body_from_lidar"].erase("tz");
  WriteFileAtomic(dir / "rig.json", broken.dump());
  try {
    ReadRig(dir);
    FAIL() << "a pose without tz must be refused";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("rig.json: body_from_lidar has no number 'tz'"), std::string::npos) << e.what();
  }
  WriteFileAtomic(dir / "rig.json", "{not json");
  EXPECT_THROW(ReadRig(dir), InputError);
}

}  // namespace
}  // namespace mavis
