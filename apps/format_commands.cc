// `mavis import` and `mavis export`: capture logs from and to COLMAP, nerfstudio and image folders;
// `mavis import-cloud`: labelled clouds from annotated real scans (S3DIS).
#include <cstdint>
#include <iostream>
#include <map>
#include <memory>

#include <nlohmann/json.hpp>

#include "apps/command.h"
#include "core/error.h"
#include "datasets/import_export.h"
#include "datasets/s3dis.h"
#include "datasets/site.h"

namespace mavis {
namespace {

struct ImportCommand {
  ImportOptions options;
  std::string in, out, images, poses, perturb;
};

struct ExportCommand {
  ExportOptions options;
  std::string log, out;
};

struct ImportCloudCommand {
  std::string s3dis, out;
  bool ascii = false;
};

// What the import made, on stdout: per-label point counts and which files became which instance.
nlohmann::json S3disSummary(const S3disRoom& room) {
  std::map<std::string, std::size_t> points;
  std::map<std::int32_t, nlohmann::json> instances;
  for (const S3disObject& o : room.objects) {
    points[LabelName(static_cast<Label>(o.label))] += o.count;
    if (o.instance < 0) continue;
    nlohmann::json& i = instances[o.instance];
    i["id"] = o.instance;
    i["class"] = LabelName(static_cast<Label>(o.label));
    i["files"].push_back(o.file);
    i["points"] = i.value("points", std::size_t{0}) + o.count;
  }
  nlohmann::json list = nlohmann::json::array();
  for (auto& [id, i] : instances) list.push_back(std::move(i));
  return {{"points", room.cloud.size()}, {"label_points", points}, {"files", room.objects.size()},
          {"unknown_classes", room.unknown_classes}, {"instances", list}};
}

void Setup(CLI::App& app) {
  auto* imp = app.add_subcommand("import", "Make a capture log from a COLMAP model, a nerfstudio folder or images + TUM poses");
  auto in = std::make_shared<ImportCommand>();
  imp->add_option("--from", in->options.from, "Source format")->required()->check(CLI::IsMember({"colmap", "nerfstudio", "images"}));
  imp->add_option("--in", in->in, "Dataset folder")->required();
  imp->add_option("--out", in->out, "Capture log folder to create")->required()->check(OutputDir());
  imp->add_option("--images", in->images, "colmap: image folder (default IN/images, else IN)");
  imp->add_option("--poses", in->poses, "images: TUM file of world_from_cam poses, one per image in name order (default IN/poses.tum)");
  imp->add_option("--camera", in->options.camera, "images: intrinsics \"MODEL W H P1,P2,...\" (default IN/camera.json)");
  imp->add_option("--frame-rate", in->options.frame_rate, "Hz; timestamps for sources without them")->capture_default_str();
  imp->add_flag("--link", in->options.link_images, "Hard-link images instead of copying them");
  imp->add_flag("--force", in->options.force, "Replace OUT if it exists");
  imp->add_flag("--strict", in->options.strict, "A frame whose image is absent is an error (default: warn and leave it out)");
  imp->add_flag("!--no-undistort", in->options.undistort,
                "Keep the lens distortion in the camera (default: undistort the images once, PINHOLE, cropped)");
  imp->add_option("--perturb", in->perturb,
                  "Refine benchmarks: move each pose by METRES (or P% of the camera positions' radius) and turn it by "
                  "DEGREES, e.g. 2%,1; the given poses become poses_gt.tum");
  imp->add_option("--seed", in->options.seed, "Seed of --perturb")->capture_default_str();
  imp->callback([in] {
    in->options.in = in->in;
    in->options.images = in->images;
    in->options.poses = in->poses;
    if (!in->perturb.empty()) {
      std::string text = in->perturb;
      const std::size_t percent = text.find('%');
      if (percent != std::string::npos) text.erase(percent, 1);
      const auto [amount, degrees] = ParseMetresDegrees(text, "import: --perturb");
      MAVIS_CHECK_INPUT(percent == std::string::npos || percent < in->perturb.find(','),
                        "import: --perturb: '%' belongs to the translation, e.g. 2%,1; got '{}'", in->perturb);
      (percent != std::string::npos ? in->options.perturb_radius_fraction : in->options.perturb_m) =
          percent != std::string::npos ? amount / 100.0 : amount;
      in->options.perturb_deg = degrees;
    }
    ImportCaptureLog(in->options, in->out);
  });

  auto* exp = app.add_subcommand("export", "Write a capture log as a COLMAP model or a nerfstudio folder");
  auto ex = std::make_shared<ExportCommand>();
  exp->add_option("--to", ex->options.to, "Target format")->required()->check(CLI::IsMember({"colmap", "nerfstudio"}));
  exp->add_option("--log", ex->log, "Capture log folder")->required();
  exp->add_option("--out", ex->out, "Folder to create")->required()->check(OutputDir());
  exp->add_flag("--link", ex->options.link_images, "Hard-link images instead of copying them");
  exp->add_flag("--force", ex->options.force, "Replace OUT if it exists");
  exp->callback([ex] {
    RequireExisting(ex->log, "--log");
    ExportCaptureLog(ex->log, ex->out, ex->options);
  });

  auto* cloud = app.add_subcommand(
      "import-cloud", "Make a labelled cloud (x y z label instance, for segment --map and --truth) from an S3DIS room");
  auto ic = std::make_shared<ImportCloudCommand>();
  cloud->add_option("--s3dis", ic->s3dis, "S3DIS room folder (Area_N/<room>, holding Annotations/<class>_<k>.txt)")
      ->required();
  cloud->add_option("--out", ic->out, "Cloud to write (.ply or .pcd)")->required()->check(OutputFile());
  cloud->add_flag("--ascii", ic->ascii, "Write ascii instead of binary");
  cloud->callback([ic] {
    CheckCloudExtension(ic->out);
    const S3disRoom room = ReadS3disRoom(ic->s3dis);
    WriteCloud(ic->out, room.cloud, {.binary = !ic->ascii});
    std::cout << S3disSummary(room).dump(1) << "\n";
  });
}

MAVIS_COMMAND(10, Setup);

}  // namespace
}  // namespace mavis
