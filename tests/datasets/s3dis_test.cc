#include "datasets/s3dis.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include <gtest/gtest.h>

#include "core/error.h"
#include "datasets/point_cloud.h"
#include "tests/datasets/formats_test_data.h"
#include "tests/datasets/s3dis_room.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::string ErrorOf(const fs::path& room) {
  try {
    ReadS3disRoom(room);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

const S3disObject& Find(const S3disRoom& room, const std::string& file) {
  const auto it = std::find_if(room.objects.begin(), room.objects.end(), [&](const S3disObject& o) { return o.file == file; });
  EXPECT_NE(it, room.objects.end()) << file;
  return *it;
}

TEST(S3dis, RoomHasTheLabelsAndInstancesOfItsFiles) {
  std::map<std::string, int> counts;
  const fs::path dir = test::WriteS3disRoom(test::FreshDir("s3dis_room"), &counts);
  const S3disRoom room = ReadS3disRoom(dir);
  const LabelledCloud& cloud = room.cloud;
  std::size_t total = 0;
  for (const auto& [file, n] : counts) total += n;
  ASSERT_EQ(cloud.size(), total);
  ASSERT_EQ(cloud.label.size(), total);
  ASSERT_EQ(cloud.instance.size(), total);
  ASSERT_EQ(room.objects.size(), counts.size());

  // file -> label, instance: floor ground 1; ceiling and beam roof 2; walls 201.. by index
  // (wall_10 after wall_3); the column 101; door, board, table and the unknown lamp other.
  const std::map<std::string, std::pair<int, int>> expected = {
      {"floor_1.txt", {1, 1}},   {"ceiling_1.txt", {2, 2}}, {"beam_1.txt", {2, 2}},
      {"wall_1.txt", {3, 201}},  {"wall_2.txt", {3, 202}},  {"wall_3.txt", {3, 203}},
      {"wall_10.txt", {3, 204}}, {"column_1.txt", {4, 101}}, {"door_1.txt", {0, -1}},
      {"board_1.txt", {0, -1}},  {"table_1.txt", {0, -1}},  {"lamp_1.txt", {0, -1}}};
  for (const auto& [file, li] : expected) {
    const S3disObject& o = Find(room, file);
    EXPECT_EQ(o.count, static_cast<std::size_t>(counts.at(file))) << file;
    EXPECT_EQ(o.label, li.first) << file;
    EXPECT_EQ(o.instance, li.second) << file;
    for (std::size_t i = o.first; i < o.first + o.count; ++i) {
      ASSERT_EQ(cloud.label[i], li.first) << file << " point " << i - o.first;
      ASSERT_EQ(cloud.instance[i], li.second) << file << " point " << i - o.first;
    }
  }
  EXPECT_EQ(room.unknown_classes, std::vector<std::string>{"lamp"});
  // The floor's first point is its file's first line (0 0 0); the column's lie on its outline.
  EXPECT_EQ(cloud.points[Find(room, "floor_1.txt").first], Eigen::Vector3f::Zero());
  const S3disObject& column = Find(room, "column_1.txt");
  for (std::size_t i = column.first; i < column.first + column.count; ++i) {
    const Eigen::Vector3f& p = cloud.points[i];
    EXPECT_TRUE(p.x() > 2.79f && p.x() < 3.21f && p.y() > 0.99f && p.y() < 1.41f) << p.transpose();
  }

  // Written and read back, it is the labelled cloud segment --map and --truth take.
  const fs::path ply = dir.parent_path() / "office_1.ply";
  WriteCloud(ply, cloud);
  const LabelledCloud back = ReadCloud(ply);
  EXPECT_EQ(back.points, cloud.points);
  EXPECT_EQ(back.label, cloud.label);
  EXPECT_EQ(back.instance, cloud.instance);
}

TEST(S3dis, MalformedLineNamesFileLineAndText) {
  std::map<std::string, int> counts;
  const fs::path dir = test::WriteS3disRoom(test::FreshDir("s3dis_bad_line"), &counts);
  std::ofstream(dir / "Annotations" / "chair_2.txt") << "1 2 3 4 5 6\n\n1.5 2.5 3,5 4 5 6\n";
  const std::string error = ErrorOf(dir);
  EXPECT_NE(error.find("chair_2.txt:3: expected six finite numbers 'x y z r g b', got '1.5 2.5 3,5 4 5 6'"),
            std::string::npos)
      << error;

  std::vector<Eigen::Vector3f> points;
  for (const char* line : {"1 2 3 4 5", "1 2 3 4 5 6 7", "1 2 nan 4 5 6", "1 2 1e99 4 5 6", "x 2 3 4 5 6", "1 2 3 4 5 6x"}) {
    points.clear();
    EXPECT_THROW(ParseS3disPoints(line, "f.txt", &points), InputError) << line;
  }
  points.clear();
  ParseS3disPoints("  -1.5\t2 3 4 5 6\r\n\n \r\n7 8 9 10 11 12", "f.txt", &points);
  ASSERT_EQ(points.size(), 2u);
  EXPECT_EQ(points[0], Eigen::Vector3f(-1.5f, 2.f, 3.f));
  EXPECT_EQ(points[1], Eigen::Vector3f(7.f, 8.f, 9.f));
  // A long line is quoted cut, not whole.
  const std::string long_line(5000, 'a');
  try {
    ParseS3disPoints(long_line, "f.txt", &points);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_LT(std::string(e.what()).size(), 200u) << e.what();
  }
}

TEST(S3dis, FoldersThatAreNotRoomsAreRefusedClearly) {
  std::map<std::string, int> counts;
  const fs::path root = test::FreshDir("s3dis_folders");
  const fs::path room = test::WriteS3disRoom(root, &counts);
  EXPECT_NE(ErrorOf(root / "Area_1").find("an S3DIS area, not a room; pass one of its rooms, e.g. "), std::string::npos)
      << ErrorOf(root / "Area_1");
  EXPECT_NE(ErrorOf(root).find("not an S3DIS room folder (no Annotations/"), std::string::npos) << ErrorOf(root);
  EXPECT_NE(ErrorOf(root / "nothing").find("not a folder"), std::string::npos);

  const fs::path empty = root / "Area_2" / "office_2";
  fs::create_directories(empty / "Annotations");
  EXPECT_NE(ErrorOf(empty).find("no annotation files"), std::string::npos) << ErrorOf(empty);
  std::ofstream(empty / "Annotations" / "wall_1.txt") << "\n";
  std::ofstream(empty / "Annotations" / "floor_1.txt");
  EXPECT_NE(ErrorOf(empty).find("the room has no points"), std::string::npos) << ErrorOf(empty);

  std::ofstream(room / "Annotations" / "wall.txt") << "1 2 3 4 5 6\n";
  EXPECT_NE(ErrorOf(room).find("wall.txt: an annotation file name must be <class>_<k>.txt"), std::string::npos)
      << ErrorOf(room);
  fs::remove(room / "Annotations" / "wall.txt");
  fs::create_symlink("/etc/passwd", room / "Annotations" / "clutter_9.txt");
  EXPECT_NE(ErrorOf(room).find("escapes the dataset folder"), std::string::npos) << ErrorOf(room);
  fs::remove(room / "Annotations" / "clutter_9.txt");
  // Other files (an editor's backup, a hidden file) are left out.
  std::ofstream(room / "Annotations" / "notes.md") << "x";
  std::ofstream(room / "Annotations" / ".DS_Store") << "x";
  EXPECT_EQ(ErrorOf(room), "");
}

TEST(S3dis, ManyColumnsPushTheWallIdsUp) {
  const fs::path room = test::FreshDir("s3dis_columns") / "hall_1";
  fs::create_directories(room / "Annotations");
  for (int k = 1; k <= 120; ++k) std::ofstream(room / "Annotations" / ("column_" + std::to_string(k) + ".txt")) << k << " 0 0 1 1 1\n";
  std::ofstream(room / "Annotations" / "wall_1.txt") << "0 0 0 1 1 1\n";
  const S3disRoom r = ReadS3disRoom(room);
  std::set<int> ids(r.cloud.instance.begin(), r.cloud.instance.end());
  EXPECT_EQ(ids.size(), 121u);
  EXPECT_EQ(Find(r, "column_120.txt").instance, 220);
  EXPECT_EQ(Find(r, "wall_1.txt").instance, 221);
}

}  // namespace
}  // namespace mavis
