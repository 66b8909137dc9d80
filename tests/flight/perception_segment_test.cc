#include <cmath>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/error.h"
#include "datasets/point_cloud.h"
#include "flight/perception/segment.h"
#include "tests/flight/perception_scene.h"

namespace mavis {
namespace {

namespace fs = std::filesystem;

TEST(Segment, HallMatchesTruth) {
  const LabelledCloud hall = test::MakeHall(1);
  const Segmentation s = Segment(SegmentOptions{}, hall.points);
  const nlohmann::json m = SegmentMetrics(s.label, s.instance, hall.label, hall.instance);
  std::cout << m.dump(1) << "\n" << s.timings.dump() << "\n";
  EXPECT_GE(m["ground"]["f1"].get<double>(), 0.99);
  EXPECT_GE(m["roof"]["f1"].get<double>(), 0.99);
  EXPECT_EQ(m["column"]["f1"].get<double>(), 1.0);
  EXPECT_EQ(m["wall"]["f1"].get<double>(), 1.0);
  EXPECT_GE(m["wall_extraction_ratio"].get<double>(), 0.95);
  int conf[5][5] = {};
  for (std::size_t i = 0; i < s.label.size(); ++i) conf[hall.label[i]][s.label[i]]++;
  for (int a = 0; a < 5; ++a) { for (int b = 0; b < 5; ++b) std::cout << conf[a][b] << " "; std::cout << "\n"; }
  for (const SiteInstance& in : s.instances) {
    if (in.label != Label::kColumn && in.label != Label::kWall) continue;
    std::cout << InstanceToJson(in).dump() << "\n";
  }
}

TEST(Segment, EmptyCloud) {
  const Segmentation s = Segment(SegmentOptions{}, {});
  EXPECT_TRUE(s.label.empty());
  EXPECT_TRUE(s.instances.empty());
}

}  // namespace
}  // namespace mavis
