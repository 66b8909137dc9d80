// Builds the synthetic buildings (presets paper, tunnel, small, random) the simulator flies in.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "datasets/site.h"

namespace mavis {

struct SiteOptions {
  // "paper" (80 x 50 x 7 m hall, 27 columns), "tunnel" (100 m twin-cell utility tunnel),
  // "small" (16 x 12 x 4 m bay, 4 columns: tests and the demo), "random" (a hall of another
  // layout on every seed: perception development and its benchmark). See docs/sites.md.
  std::string preset = "small";
  // Varies layout details (jitter, openings, clutter placement), never counts or dimensions,
  // except for `random`, whose seed picks the whole layout.
  int seed = 1;
  // Every wall gets near-featureless white paint (hard for reconstruction, as in the field).
  bool texture_poor_walls = false;
  // Texture tile side in pixels (power of two, 64..4096); 1024 gives ~2 mm/px on walls and columns.
  int texture_size = 1024;
  // Large planes are split into quads no longer than this (metres), so no triangle spans the site.
  double max_face_size = 8.0;

  void Check() const;  // throws InputError naming the field
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(SiteOptions, preset, seed, texture_poor_walls, texture_size,
                                                max_face_size)

std::vector<std::string> SitePresets();

// Instance ids: ground 1, roof 2, columns 100 + n (n = the painted number "C-n", 1-based),
// walls 200 + n. Clutter faces carry instance -1.
inline constexpr int kGroundInstance = 1;
inline constexpr int kRoofInstance = 2;
inline constexpr int kFirstColumnInstance = 101;
inline constexpr int kFirstWallInstance = 201;

Site GenerateSite(const SiteOptions& options);

// A top-down plan (BGR) at `px_per_metre`: everything below `cut_height` above the floor,
// coloured by label (ground grey, wall blue, column green, other orange), column numbers
// written beside them. For docs and eyeballing a layout.
cv::Mat RenderPlan(const Site& site, double px_per_metre = 10.0, double cut_height = 1.5);

}  // namespace mavis
