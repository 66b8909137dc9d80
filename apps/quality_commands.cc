// `mavis niqe`, `mavis niqe fit`, `mavis niqe synth` and `mavis triage` (docs/quality.md).
#include <atomic>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "apps/command.h"
#include "core/error.h"
#include "core/image.h"
#include "core/parallel.h"
#include "quality/niqe.h"
#include "quality/synthetic.h"
#include "quality/triage.h"

namespace mavis {
namespace {

struct NiqeCommandOptions {
  std::string model;
  std::vector<std::string> paths;
  bool strict = false;
};

struct NiqeFitCommandOptions {
  std::string out;
  std::vector<std::string> paths;
  NiqeFitOptions fit;
};

struct NiqeSynthOptions {
  std::string out;
  int count = 40;
  int width = 640, height = 480;
  std::uint64_t seed = 1;
};

std::vector<std::filesystem::path> ToPaths(const std::vector<std::string>& v) { return {v.begin(), v.end()}; }

// Scores every image, in input order. An image that cannot be scored (unreadable, corrupt,
// smaller than a block) gets one warning line on stderr and no row; the CSV of the others is
// still printed and the exit code is 0, so `mavis niqe dir/ > scores.csv` survives one bad
// frame. With --strict, or when no image at all could be scored, it is an error instead: one
// line, exit code 2, no CSV.
void RunNiqe(const NiqeCommandOptions& o) {
  const NiqeModel model = o.model.empty() ? DefaultNiqeModel() : LoadNiqeModel(o.model);
  const std::vector<std::filesystem::path> files = CollectImages(ToPaths(o.paths));
  std::vector<double> score(files.size());
  std::vector<std::string> error(files.size());
  ParallelFor(files.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      try {
        score[i] = NiqeScore(ReadImageChecked(files[i]), model, files[i].string());
      } catch (const InputError& e) {
        error[i] = e.what();
      }
    }
  });
  std::size_t failed = 0, first_failed = files.size();
  for (std::size_t i = 0; i < files.size(); ++i) {
    if (error[i].empty()) continue;
    if (failed++ == 0) first_failed = i;
  }
  if (failed > 0 && (o.strict || failed == files.size())) {
    if (files.size() == 1) throw InputError(error[first_failed]);
    if (o.strict) ThrowInput("niqe --strict: {} ({} of {} images could not be scored)", error[first_failed], failed, files.size());
    ThrowInput("niqe: none of the {} images could be scored; the first: {}", files.size(), error[first_failed]);
  }
  std::string out = "path,niqe\n";
  for (std::size_t i = 0; i < files.size(); ++i) {
    if (error[i].empty()) {
      out += fmt::format("{},{:.6f}\n", files[i].string(), score[i]);
    } else {
      std::fprintf(stderr, "mavis: warning: %s; no row\n", OneLine(error[i]).c_str());
    }
  }
  std::fputs(out.c_str(), stdout);
  std::fflush(stdout);
}

void Setup(CLI::App& app) {
  auto* niqe = app.add_subcommand("niqe", "NIQE of images (CSV path,niqe on stdout); `niqe fit` fits a model");
  auto no = std::make_shared<NiqeCommandOptions>();
  niqe->add_option("--model", no->model, "NIQE model (OpenCV YAML with mu 1x36, cov 36x36); default: built-in")
      ->check(CLI::ExistingFile);
  niqe->add_option("paths", no->paths, "Images or folders (walked recursively, sorted)");
  niqe->add_flag("--strict", no->strict, "Any image that cannot be scored is an error (exit code 2, no CSV)");
  niqe->callback([niqe, no] {
    if (!niqe->get_subcommands().empty()) return;  // `niqe fit` / `niqe synth` ran instead
    MAVIS_CHECK_INPUT(!no->paths.empty(), "niqe: give at least one image or folder");
    RunNiqe(*no);
  });

  auto* fit = niqe->add_subcommand("fit", "Fit a pristine NIQE model from sharp images");
  auto fo = std::make_shared<NiqeFitCommandOptions>();
  fit->add_option("--out", fo->out, "Model file to write (.yml)")->required()->check(OutputFile());
  fit->add_option("--sharpness-fraction", fo->fit.sharpness_fraction,
                  "Keep blocks whose mean sigma exceeds this x the image's largest (default 0.75)");
  fit->add_option("paths", fo->paths, "Sharp images or folders")->required();
  fit->callback([fo] {
    const std::vector<std::filesystem::path> files = CollectImages(ToPaths(fo->paths));
    MAVIS_CHECK_INPUT(!files.empty(), "niqe fit: no images found");
    NiqeModel model = FitNiqeModel(files, fo->fit);
    model.source = fmt::format("fitted by `mavis niqe fit` from {} images", files.size());
    SaveNiqeModel(fo->out, model);
    spdlog::info("niqe fit: model from {} images written to {}", files.size(), fo->out);
  });

  auto* synth = niqe->add_subcommand("synth", "Write deterministic sharp textured images (for fitting and tests)");
  auto so = std::make_shared<NiqeSynthOptions>();
  synth->add_option("--out", so->out, "Folder to write NNNN.png into")->required()->check(OutputDir());
  synth->add_option("--count", so->count, "Number of images (default 40)")->check(AtLeast(1));
  synth->add_option("--width", so->width, "Width in px (default 640)")->check(InRange(96, 8192));
  synth->add_option("--height", so->height, "Height in px (default 480)")->check(InRange(96, 8192));
  synth->add_option("--seed", so->seed, "Seed of image 0; image i uses seed + i (default 1)")->check(AtLeast(0));
  synth->callback([so] {
    std::filesystem::create_directories(so->out);
    ParallelFor(so->count, [&](std::size_t begin, std::size_t end) {
      for (std::size_t i = begin; i < end; ++i) {
        WriteImage(std::filesystem::path(so->out) / fmt::format("{:04d}.png", i),
                   SyntheticTexture(so->width, so->height, so->seed + i));
      }
    });
    spdlog::info("niqe synth: {} images in {}", so->count, so->out);
  });
  // After fit and synth: CLI11 hands a footer on to subcommands made after it.
  niqe->footer(
      "An image that cannot be scored (unreadable, corrupt, smaller than a 96 px block) gets one line\n"
      "`mavis: warning: PATH: REASON; no row` on stderr and no row; the other rows are still printed\n"
      "and the exit code is 0. It is an error (one line on stderr, no CSV, exit code 2) with --strict,\n"
      "or when no image could be scored at all.\n");

  auto* triage = app.add_subcommand("triage", "Score a capture log's frames and decide keep/drop");
  auto to = std::make_shared<TriageOptions>();
  auto log_dir = std::make_shared<std::string>();
  auto out_dir = std::make_shared<std::string>();
  triage->add_option("--log", *log_dir, "Capture log folder")->required();
  triage->add_option("--out", *out_dir, "Output folder (default LOG/triage)")->check(OutputDir());
  triage->add_option("--policy", to->policy, "niqe | relative | combined (default combined)")
      ->check(CLI::IsMember({"niqe", "relative", "combined"}));
  triage->add_option("--model", to->model, "NIQE model file (default: built-in)")->check(CLI::ExistingFile);
  triage->add_option("--analysis-width", to->analysis_width, "Width frames are resized to for NIQE, 0 = as stored (default 640)");
  triage->add_option("--s-dis", to->s_dis, "Normalised-NIQE threshold S_dis (default 0.7)");
  triage->add_option("--relative-threshold", to->relative_threshold,
                     "Drop below this relative sharpness (neighbours, perpendicular direction and flight median normalised), any direction (default 0.87)");
  triage->add_option("--isotropy-veto", to->isotropy_veto,
                     "Never drop for blur a frame whose own directional detail is at least this isotropic (default 0.9)");
  triage->add_option("--window", to->window, "Neighbouring frames on each side for the reference (default 7)");
  triage->add_option("--reference-quantile", to->reference_quantile, "Quantile of the neighbours used as reference (default 0.5)");
  triage->add_option("--niqe-outlier-ratio", to->niqe_outlier_ratio,
                     "combined: also drop when NIQE > this x flight median and niqe_norm > S_dis (default 2)");
  triage->add_option("--fine-sigma", to->fine_sigma, "Gaussian before fine-scale gradients, px (default 0.7)");
  triage->add_option("--tiles-x", to->tiles_x, "Sharpness grid columns (default 4)");
  triage->add_option("--tiles-y", to->tiles_y, "Sharpness grid rows (default 3)");
  triage->add_option("--blur-threshold-px", to->blur_threshold_px,
                     "Ground truth for metrics: blur_px above this should be dropped (default 3)");
  triage->add_option("--blur-band-px", to->blur_band_px,
                     "Metrics: frames within this of the blur threshold are ambiguous, reported apart (default 0.5)");
  auto instances = std::make_shared<std::string>();
  triage->add_option("--instances", *instances, "Score only the frames taken for these instance ids, comma-separated");
  triage->callback([to, log_dir, out_dir, instances] {
    RequireExisting(*log_dir, "--log");
    if (!instances->empty()) to->instances = ParseIds(*instances, "--instances");
    const std::filesystem::path out =
        out_dir->empty() ? std::filesystem::path(*log_dir) / "triage" : std::filesystem::path(*out_dir);
    const nlohmann::json m = RunTriage(*to, *log_dir, out);
    std::printf("%s\n", m.dump(2).c_str());
  });
}

MAVIS_COMMAND(50, Setup);

}  // namespace
}  // namespace mavis
