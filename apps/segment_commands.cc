// `mavis segment`: ground, roof, walls and columns of a prior map (flight/perception).
#include <filesystem>
#include <iostream>
#include <memory>

#include "apps/command.h"
#include "flight/perception/segment.h"

namespace mavis {
namespace {

struct SegmentCommand {
  std::string map, out, truth;
  SegmentOptions options;
};

void Setup(CLI::App& app) {
  auto* cmd = app.add_subcommand("segment", "Segment a prior map into ground, roof, walls and columns");
  auto c = std::make_shared<SegmentCommand>();
  cmd->add_option("--map", c->map, "Map point cloud (.ply/.pcd, x y z)")->required();
  cmd->add_option("--out", c->out, "Output folder: segments.ply, instances.json (and metrics.json)")
      ->required()
      ->check(OutputDir());
  cmd->add_option("--truth", c->truth, "Labelled cloud (label, instance) to score against; writes metrics.json");
  SegmentOptions& o = c->options;
  cmd->add_option("--cloth-resolution", o.csf.cloth_resolution, "CSF particle spacing, m")->capture_default_str();
  cmd->add_option("--rigidness", o.csf.rigidness, "CSF rigidness (1..3)")->check(InRange(1, 3))->capture_default_str();
  cmd->add_option("--class-threshold", o.csf.class_threshold, "CSF class threshold, m")->capture_default_str();
  cmd->add_option("--voxel", o.voxel_size, "Working resolution, m")->capture_default_str();
  cmd->add_option("--plane-distance", o.plane_distance, "Wall plane inlier distance, m")->capture_default_str();
  cmd->add_option("--cluster-tolerance", o.cluster_tolerance, "Euclidean clustering distance, m")->capture_default_str();
  cmd->callback([c] {
    RequireExisting(c->map, "--map");
    if (!c->truth.empty()) RequireExisting(c->truth, "--truth");
    const std::filesystem::path truth = c->truth;
    const nlohmann::json result =
        RunSegment(c->options, c->map, c->truth.empty() ? nullptr : &truth, c->out);
    std::cout << result.dump(1) << "\n";
  });
}

MAVIS_COMMAND(30, Setup);

}  // namespace
}  // namespace mavis
