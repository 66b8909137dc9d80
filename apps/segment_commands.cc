// `mavis segment`: ground, roof, walls and columns of a prior map (flight/perception).
#include <algorithm>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "apps/command.h"
#include "core/error.h"
#include "core/fs.h"
#include "flight/perception/segment.h"
#include "pipeline/options.h"

namespace mavis {
namespace {

// Flags for the options changed most often; each is `--set KEY=VALUE` under another name.
struct OptionFlag {
  const char* flag;
  const char* key;
  const char* help;
};
constexpr OptionFlag kOptionFlags[] = {
    {"--cloth-resolution", "csf.cloth_resolution", "CSF particle spacing, m"},
    {"--rigidness", "csf.rigidness", "CSF rigidness (1..3)"},
    {"--class-threshold", "csf.class_threshold", "CSF class threshold, m"},
    {"--voxel", "voxel_size", "Working resolution, m"},
    {"--plane-distance", "plane_distance", "Wall plane inlier distance, m"},
    {"--cluster-tolerance", "cluster_tolerance", "Euclidean clustering distance, m"},
    {"--roof-band", "roof_band", "What hangs this far below the roof is roof (beams), m"},
};

struct SegmentCommand {
  std::string map, out, truth, options_file;
  std::map<std::string, std::string> flags;  // flag -> value as given
  std::vector<std::string> sets;
};

// Defaults, then the --options file, then the flags, then --set in order; Check() last.
SegmentOptions ResolveOptions(const SegmentCommand& c) {
  const nlohmann::json known = SegmentOptions{};
  nlohmann::json patch = nlohmann::json::object();
  std::string where = "segment";
  if (!c.options_file.empty()) {
    RequireExisting(c.options_file, "--options");
    where = c.options_file + ": segment";
    patch = nlohmann::json::parse(ReadTextFile(c.options_file), nullptr, /*allow_exceptions=*/false);
    MAVIS_CHECK_INPUT(!patch.is_discarded(), "--options {}: not valid JSON", c.options_file);
    MAVIS_CHECK_INPUT(patch.is_object(), "--options {}: must be a JSON object of segment options, e.g. "
                      "{{\"roof_band\": 0.3, \"csf\": {{\"cloth_resolution\": 0.25}}}}", c.options_file);
    CheckKnownKeys(patch, known, where);
  }
  for (const OptionFlag& f : kOptionFlags) {
    if (const auto it = c.flags.find(f.flag); it != c.flags.end() && !it->second.empty()) {
      SetOption(patch, known, std::string(f.key) + "=" + it->second, f.flag);
    }
  }
  for (const std::string& s : c.sets) SetOption(patch, known, s, "--set");
  return ParseOptions<SegmentOptions>(&patch, where);
}

void Setup(CLI::App& app) {
  auto* cmd = app.add_subcommand("segment", "Segment a prior map into ground, roof, walls and columns");
  auto c = std::make_shared<SegmentCommand>();
  cmd->add_option("--map", c->map, "Map point cloud (.ply/.pcd, x y z)")->required();
  cmd->add_option("--out", c->out, "Output folder: segments.ply, instances.json (and metrics.json)")
      ->required()
      ->check(OutputDir());
  cmd->add_option("--truth", c->truth, "Labelled cloud (label, instance) to score against; writes metrics.json");
  cmd->add_option("--options", c->options_file,
                  "JSON object of segment options (the batch config's segment keys, docs/perception.md)");
  cmd->add_option("--set", c->sets, "One option as KEY=VALUE, nested keys with dots: csf.cloth_resolution=0.25 "
                                    "(repeatable; after --options and the flags below)");
  const nlohmann::json defaults = SegmentOptions{};
  for (const OptionFlag& f : kOptionFlags) {
    std::string pointer = std::string("/") + f.key;
    std::replace(pointer.begin(), pointer.end(), '.', '/');
    const nlohmann::json& value = defaults.at(nlohmann::json::json_pointer(pointer));
    CLI::Option* option = cmd->add_option(f.flag, c->flags[f.flag], std::string(f.help) + " (--set " + f.key + ")")
                              ->default_str(value.dump())
                              ->type_name(value.is_number_integer() ? "INT" : "FLOAT");
    if (std::string_view(f.flag) == "--rigidness") option->check(InRange(1, 3));
  }
  cmd->callback([c] {
    const SegmentOptions options = ResolveOptions(*c);
    RequireExisting(c->map, "--map");
    if (!c->truth.empty()) RequireExisting(c->truth, "--truth");
    const std::filesystem::path truth = c->truth;
    nlohmann::json result = RunSegment(options, c->map, c->truth.empty() ? nullptr : &truth, c->out);
    result["options"] = options;
    std::cout << result.dump(1) << "\n";
  });
}

MAVIS_COMMAND(30, Setup);

}  // namespace
}  // namespace mavis
