// mavis splat train|render|eval: CPU 3D Gaussian Splatting of a capture log, COLMAP or nerfstudio folder.
#include <filesystem>
#include <iostream>
#include <sstream>

#include "apps/command.h"
#include "core/error.h"
#include "core/fs.h"
#include "core/image.h"
#include "splatting/data.h"
#include "splatting/trainer.h"

namespace mavis {
namespace {

struct SplatArgs {
  SplatOptions options;
  SplatDataOptions data;
  std::string data_path, out, points, cache, model, config, test_views;
  bool all_views = false;
};

// --test-views: "a,b" (view names) or "@FILE" (one name per line; blank lines skipped).
std::vector<std::string> ViewNames(const std::string& spec) {
  std::vector<std::string> names;
  std::string text = spec;
  char separator = ',';
  if (!spec.empty() && spec[0] == '@') {
    RequireExisting(spec.substr(1), "--test-views");
    text = ReadTextFile(spec.substr(1)), separator = '\n';
  }
  std::istringstream in(text);
  for (std::string name; std::getline(in, name, separator);) {
    const auto first = name.find_first_not_of(" \t\r"), last = name.find_last_not_of(" \t\r");
    if (first != std::string::npos) names.push_back(name.substr(first, last - first + 1));
  }
  MAVIS_CHECK_INPUT(!names.empty(), "--test-views: no view names in '{}'", spec);
  return names;
}

void AddTestViewsOption(CLI::App* cmd, SplatArgs* a, const std::string& what) {
  cmd->add_option("--test-views", a->test_views,
                  what + " these views: NAME,NAME or @FILE (one name per line); names are the image file stems, as in "
                         "renders/ (replaces --test-every and a view set's split)");
}

void AddDataOptions(CLI::App* cmd, SplatArgs* a) {
  cmd->add_option("--data", a->data_path, "Capture log, refine view set (views/ID.json), COLMAP or nerfstudio folder")->required();
  cmd->add_option("--downscale", a->data.downscale, "Load the images at 1/N of their size")->capture_default_str();
  cmd->add_option("--instance", a->data.instance, "Capture log: only frames and points of this instance (-1: all)")
      ->capture_default_str();
  cmd->add_option("--mask-instance", a->data.mask_instance,
                  "View set of a simulated log: masked PSNR inside this site instance (its gt/ images; -1: masks/ only)")
      ->capture_default_str();
  cmd->add_option("--cache", a->cache, "Folder of decoded images reused across runs (default OUT/cache)")
      ->check(OutputDir());
}

std::filesystem::path CacheDir(const SplatArgs& a, const std::filesystem::path& default_cache) {
  return a.cache.empty() ? default_cache : std::filesystem::path(a.cache);
}

TrainingData Load(SplatArgs& a, const std::filesystem::path& default_cache) {
  a.data.data = a.data_path;
  a.data.points = a.points;
  a.data.cache_dir = CacheDir(a, default_cache);
  return LoadTrainingData(a.data);
}

void Setup(CLI::App& app) {
  auto* splat = app.add_subcommand("splat", "3D Gaussian Splatting on the CPU: train, render, eval");
  splat->require_subcommand(1);

  auto* train = splat->add_subcommand("train", "Train a 3DGS model; writes model.ply, metrics.json, renders/");
  auto ta = std::make_shared<SplatArgs>();
  SplatOptions& o = ta->options;
  AddDataOptions(train, ta.get());
  train->add_option("--out", ta->out, "Output folder")->required()->check(OutputDir());
  train->add_option("--config", ta->config, "JSON file of SplatOptions (flags given here override it)");
  train->add_option("--points", ta->points,
                    "Initial points PLY (x y z [red green blue]); default the data's own (a capture log: its LiDAR "
                    "scans, else sparse.ply), else random");
  train->add_option("--iterations", o.iterations, "Optimisation steps")->capture_default_str();
  train->add_option("--max-gaussians", o.max_gaussians, "Cap on the number of Gaussians (0 = none)")->capture_default_str();
  train->add_option("--sh-degree", o.sh_degree, "Highest spherical-harmonics degree")->capture_default_str();
  train->add_option("--random-init", o.random_init, "Gaussians of a random initialisation (data without points)")
      ->capture_default_str();
  train->add_option("--lidar-points", ta->data.lidar_points,
                    "Capture log without --points: at most this many initial points from its LiDAR scans")
      ->capture_default_str();
  train->add_option("--test-every", o.test_every, "Hold out every N-th view (0: none)")->capture_default_str();
  AddTestViewsOption(train, ta.get(), "Hold out");
  train->add_option("--seed", o.seed, "Random seed")->capture_default_str()->check(AtLeast(0));
  train->add_option("--checkpoint-every", o.checkpoint_every, "Iterations between checkpoints")->capture_default_str();
  train->add_option("--densify-until", o.densify_until, "Last densification iteration")->capture_default_str();
  train->add_option("--background", o.background, "Background colour r g b in [0, 1]")->expected(3);
  train->add_flag("--resume", o.resume, "Continue from OUT/checkpoint.bin");
  train->add_flag("!--no-renders", o.write_renders, "Do not write renders of the test views");
  train->callback([ta, train] {
    const std::filesystem::path out = ta->out;
    // A rejected or failed run leaves no OUT (or OUT/cache, --cache) that it made itself.
    RemoveIfCreatedGuard out_guard(out), cache_guard(CacheDir(*ta, out / "cache"));
    if (!ta->test_views.empty()) ta->options.test_views = ViewNames(ta->test_views);
    if (!ta->config.empty()) {
      RequireExisting(ta->config, "--config");
      SplatOptions from_file;
      try {
        from_file = nlohmann::json::parse(ReadTextFile(ta->config)).get<SplatOptions>();
      } catch (const nlohmann::json::exception& e) {
        ThrowInput("{}: {}", ta->config, e.what());
      }
      // Flags given on the command line win over the file.
      nlohmann::json merged = from_file, flags = ta->options;
      for (const char* key : {"iterations", "max_gaussians", "sh_degree", "random_init", "test_every", "test_views", "seed",
                              "checkpoint_every", "densify_until", "background", "resume", "write_renders"}) {
        const std::string flag = std::string("--") + key;
        std::string dashed = flag;
        for (char& c : dashed) c = c == '_' ? '-' : c;
        // write_renders is the flag --no-renders (asking CLI11 for --write-renders throws).
        const bool given = std::string(key) == "write_renders" ? train->count("--no-renders") > 0 : train->count(dashed) > 0;
        if (given) merged[key] = flags[key];
      }
      ta->options = merged.get<SplatOptions>();
    }
    ta->options.Check();
    const TrainingData data = Load(*ta, out / "cache");
    const nlohmann::json m = TrainSplat(ta->options, data, out);
    cache_guard.Keep(), out_guard.Keep();
    std::cout << fmt::format("trained {} Gaussians in {} iterations ({:.0f} s); held-out PSNR {} SSIM {} on {} views; wrote {}\n",
                             m["gaussians"].get<std::size_t>(), m["iterations"].get<int>(), m["seconds"].get<double>(),
                             m["psnr"].is_null() ? "n/a" : fmt::format("{:.2f}", m["psnr"].get<double>()),
                             m["ssim"].is_null() ? "n/a" : fmt::format("{:.4f}", m["ssim"].get<double>()),
                             m["test_views"].get<std::size_t>(), (out / "model.ply").string());
  });

  auto* render = splat->add_subcommand(
      "render", "Render a model from every view of a dataset into OUT/renders/<view>.png, beside the view's image "
                "(the PNGs splat train writes of its held-out views)");
  auto ra = std::make_shared<SplatArgs>();
  AddDataOptions(render, ra.get());
  render->add_option("--model", ra->model, "Model PLY (Inria 3DGS layout)")->required();
  render->add_option("--out", ra->out, "Output folder")->required()->check(OutputDir());
  render->add_option("--sh-degree", ra->options.sh_degree, "SH degree to evaluate")->capture_default_str();
  render->add_option("--background", ra->options.background, "Background colour r g b in [0, 1]")->expected(3);
  render->callback([ra] {
    RequireExisting(ra->model, "--model");
    ra->options.Check();
    const Gaussians model = ReadGaussiansPly(ra->model);
    const std::filesystem::path out = ra->out;
    RemoveIfCreatedGuard out_guard(out), cache_guard(CacheDir(*ra, out / "cache"));
    ra->data.lidar_points = 0;  // a trained model needs no initial points
    const TrainingData data = Load(*ra, out / "cache");
    std::vector<const TrainingView*> views;
    for (const TrainingView& v : data.views) views.push_back(&v);
    MAVIS_CHECK_INPUT(!views.empty(), "splat render: no views in {}", ra->data_path);
    StagingDir staging(out / "renders");
    const nlohmann::json m = EvaluateSplat(model, views, ra->options.sh_degree, ra->options.background, staging.path());
    staging.Commit();
    cache_guard.Keep(), out_guard.Keep();
    std::cout << fmt::format("rendered {} views into {} (PSNR {:.2f} against their images)\n", views.size(),
                             (out / "renders").string(), m["psnr"].get<double>());
  });

  auto* eval = splat->add_subcommand("eval", "PSNR and SSIM of a model on the held-out views of a dataset");
  auto ea = std::make_shared<SplatArgs>();
  AddDataOptions(eval, ea.get());
  eval->add_option("--model", ea->model, "Model PLY (Inria 3DGS layout)")->required();
  eval->add_option("--out", ea->out, "Also write the metrics to this JSON file")->check(OutputFile());
  eval->add_option("--test-every", ea->options.test_every, "Held-out views: every N-th (a view set: its test views)")
      ->capture_default_str();
  AddTestViewsOption(eval, ea.get(), "Evaluate");
  eval->add_option("--sh-degree", ea->options.sh_degree, "SH degree to evaluate")->capture_default_str();
  eval->add_option("--background", ea->options.background, "Background colour r g b in [0, 1]")->expected(3);
  eval->add_flag("--all", ea->all_views, "Evaluate every view, not only the held-out ones")->excludes("--test-views");
  eval->add_option("--align-steps", ea->options.align_steps,
                   "Also score after aligning each view's pose to the frozen model (Adam steps; 0: off)")
      ->capture_default_str();
  eval->callback([ea] {
    RequireExisting(ea->model, "--model");
    if (!ea->test_views.empty()) ea->options.test_views = ViewNames(ea->test_views);
    ea->options.Check();
    const Gaussians model = ReadGaussiansPly(ea->model);
    const std::filesystem::path default_cache = std::filesystem::temp_directory_path() / "mavis_splat_cache";
    RemoveIfCreatedGuard cache_guard(CacheDir(*ea, default_cache));
    ea->data.lidar_points = 0;  // a trained model needs no initial points
    const TrainingData data = Load(*ea, default_cache);
    std::vector<const TrainingView*> views;
    if (ea->all_views) {
      for (const TrainingView& v : data.views) views.push_back(&v);
    } else {
      for (int i : HeldOutViews(ea->options, data)) views.push_back(&data.views[i]);
    }
    MAVIS_CHECK_INPUT(!views.empty(), "splat eval: no views to evaluate in {}", ea->data_path);
    nlohmann::json m = EvaluateSplat(model, views, ea->options.sh_degree, ea->options.background, {});
    if (ea->options.align_steps > 0) {
      const std::vector<Rigid3d> poses = AlignTestPoses(model, views, ea->options, SceneExtent(data.views));
      m["aligned"] = EvaluateSplat(model, views, ea->options.sh_degree, ea->options.background, {}, &poses);
    }
    m["gaussians"] = model.size();
    m["test_views"] = views.size();
    if (!ea->out.empty()) WriteFileAtomic(ea->out, m.dump(2) + "\n");
    cache_guard.Keep();
    std::cout << m.dump(2) << "\n";
  });
}

MAVIS_COMMAND(70, Setup);

}  // namespace
}  // namespace mavis
