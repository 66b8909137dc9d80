// `mavis site generate`: writes a synthetic building (mesh.ply, site.json, materials/).
#include <map>
#include <memory>

#include <fmt/format.h>

#include "apps/command.h"
#include "core/image.h"
#include "datasets/site_generator.h"

namespace mavis {
namespace {

void Setup(CLI::App& app) {
  auto* site = app.add_subcommand("site", "Synthetic buildings (presets paper, tunnel, small, random)");
  site->require_subcommand(1);
  auto* gen = site->add_subcommand("generate", "Write a preset site: DIR/mesh.ply, DIR/site.json, DIR/materials/");
  auto opts = std::make_shared<SiteOptions>();
  auto out = std::make_shared<std::string>();
  gen->add_option("--preset", opts->preset, "paper | tunnel | small | random")->capture_default_str();
  gen->add_option("--seed", opts->seed, "Layout seed (jitter, openings, clutter; random: the whole layout)")->capture_default_str();
  gen->add_option("--out", *out, "Output folder (replaced atomically)")->required()->check(OutputDir());
  gen->add_flag("--texture-poor-walls", opts->texture_poor_walls, "Plain white walls (hard for reconstruction)");
  gen->add_option("--texture-size", opts->texture_size, "Texture tile side in pixels (power of two)")
      ->capture_default_str();
  gen->callback([opts, out] {
    const Site site = GenerateSite(*opts);
    WriteSite(*out, site);
    std::map<std::string, int> by_class;
    for (const SiteInstance& inst : site.instances) ++by_class[LabelName(inst.label)];
    fmt::print("site {} seed {}: {} faces, {} materials, instances: {} column, {} wall, {} ground, {} roof -> {}\n",
               site.preset, site.seed, site.mesh.faces.size(), site.materials.size(), by_class["column"],
               by_class["wall"], by_class["ground"], by_class["roof"], *out);
  });

  auto* plan = site->add_subcommand("plan", "Draw a top-down plan of a site folder as PNG");
  auto dir = std::make_shared<std::string>();
  auto png = std::make_shared<std::string>();
  auto scale = std::make_shared<double>(10.0);
  auto cut = std::make_shared<double>(1.5);
  plan->add_option("--site", *dir, "Site folder")->required();
  plan->add_option("--out", *png, "Output image (.png)")->required()->check(OutputFile());
  plan->add_option("--px-per-metre", *scale, "Scale")->capture_default_str();
  plan->add_option("--cut", *cut, "Section height above the floor, metres")->capture_default_str();
  plan->callback([dir, png, scale, cut] {
    RequireExisting(*dir, "--site");
    WriteImage(*png, RenderPlan(ReadSite(*dir), *scale, *cut));
  });
}
MAVIS_COMMAND(20, Setup);

}  // namespace
}  // namespace mavis
