// The report stage: one HTML page over every stage of a batch (metrics, plots, renders), and
// the interactive Gaussian Splatting viewer it embeds per modelled instance (also `mavis view`).
#pragma once

#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "pipeline/stage.h"

namespace mavis {

// Inputs: every stage of the batch (input name = stage id). Writes index.html, copies the
// figures it shows (triage plots, splat test renders) beside it and writes a viewer page per
// splat stage (viewer/<instance>/, sharing the script in viewer/assets/); relative links only.
nlohmann::json RunReportStage(const StageContext& ctx);

// The folder holding the viewer's script, web/dist/viewer.js (Spark on three.js, bundled from
// npm, web/README.md): $MAVIS_WEB_DIR/dist when set, else web/dist beside the running
// executable or one folder up (the build folder inside the source tree). Throws InputError
// saying where it looked when none has viewer.js.
std::filesystem::path ViewerAssetsDir();

// Copies viewer.js (and its licence notes) from ViewerAssetsDir() into `dir`.
void CopyViewerAssets(const std::filesystem::path& dir);

struct ViewerOptions {
  std::string title = "model";  // shown in the page title and status line
  // A view set as refine writes it (views/<instance>.json: camera, train and test poses). The
  // camera starts at its first training view and its views can be picked and drawn as frusta.
  // Empty: no views; the camera frames the model.
  std::filesystem::path views;
  std::string assets = "assets";  // relative URL of the folder CopyViewerAssets filled
  // Throws InputError naming the field: an empty title, or assets not a relative path.
  void Check() const;
};

// The view set of the splat stage result `model` lies in (its manifest.json names the refine
// result, WORK/<refine stage>/<key>/views/<instance>.json); empty when `model` is not in one or
// that file is gone.
std::filesystem::path ViewSetOfModel(const std::filesystem::path& model);

// Writes `dir`/index.html and `dir`/model.js, the Gaussians of the Inria PLY `model` as .splat
// bytes (position, scale, RGBA of the degree-0 colour and opacity, rotation; 32 bytes each,
// Gaussians with opacity below 1/255 left out), base64 in a script, so the page works from
// file://. Throws InputError naming the model or view set when it cannot be read.
void WriteViewerPage(const std::filesystem::path& model, const std::filesystem::path& dir, const ViewerOptions& options);

}  // namespace mavis
