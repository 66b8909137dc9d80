// mavis view: an interactive Gaussian Splatting viewer page of a model, a self-contained folder.
#include <filesystem>
#include <iostream>

#include "apps/command.h"
#include "pipeline/report.h"

namespace mavis {
namespace {

struct ViewArgs {
  std::string model, out, views;
  ViewerOptions options;
};

void Setup(CLI::App& app) {
  auto a = std::make_shared<ViewArgs>();
  auto* view = app.add_subcommand(
      "view", "Write an interactive 3D Gaussian Splatting viewer of a model: OUT/index.html, model.js, assets/ "
              "(works from file://, no network)");
  view->add_option("MODEL", a->model, "Model PLY (Inria 3DGS layout), e.g. WORK/splat/3/<key>/model.ply")->required();
  view->add_option("--out", a->out, "Output folder")->required()->check(OutputDir());
  view->add_option("--views", a->views,
                   "View set (refine's views/ID.json) to start at and show as cameras (default: the one of the "
                   "splat result MODEL is in, if any)");
  view->add_option("--title", a->options.title, "Page title (default: the model's file name)");
  view->callback([a, view] {
    RequireExisting(a->model, "MODEL");
    if (!a->views.empty()) RequireExisting(a->views, "--views");
    const std::filesystem::path model = a->model, out = a->out;
    a->options.views = a->views.empty() ? ViewSetOfModel(model) : std::filesystem::path(a->views);
    if (view->count("--title") == 0) a->options.title = model.filename().string();
    RemoveIfCreatedGuard guard(out);
    CopyViewerAssets(out / a->options.assets);
    WriteViewerPage(model, out, a->options);
    guard.Keep();
    const std::string views = a->options.views.string();
    std::cout << "wrote " << (out / "index.html").string()
              << (views.empty() ? "" : " (camera at the first training view of " + views + ")") << "\n";
  });
}

MAVIS_COMMAND(70, Setup);

}  // namespace
}  // namespace mavis
