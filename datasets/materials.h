// Procedural surface textures for the synthetic sites: tileable, seeded, recognisable to a
// photogrammetrist (formwork concrete, numbered columns, brick, painted walls, floor markings).
#pragma once

#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

#include "datasets/site.h"

namespace mavis {

enum class MaterialKind {
  kConcrete,     // cast-in-place wall concrete: formwork panel joints, tie holes, pores, stains, cracks
  kColumn,       // column concrete with its painted number ("C-12") in a white field
  kBrick,        // running-bond brick with mortar joints
  kPaintedWall,  // painted blockwork with signs (exit, fire extinguisher, warning, zone)
  kWhiteWall,    // texture-poor white paint (hard for reconstruction, as in the field)
  kFloor,        // power-floated floor slab with parking lines, arrows, tyre marks, oil stains
  kRoof,         // soffit concrete with plywood formwork panels
  kMetal,        // galvanised steel (pipes, trays, scaffolding)
  kCardboard,    // boxes and pallets
  kMachine,      // yellow machine paint with dirt
};

// World size of one texture tile (metres), chosen for ~2 mm/px at 1024 px on the surfaces a
// camera inspects at 2 m (its own GSD is ~3-4 mm/px at 640 px).
double MetresPerTexture(MaterialKind kind);

// Where the painted number sits in a kColumn tile, in texture repeats (u right, v down): the
// generator centres each column face on kColumnLabelU so every face shows the number.
inline constexpr double kColumnLabelU = 0.25;
inline constexpr double kColumnLabelV = 0.30;

// A square BGR texture of `size` px (power of two, >= 64) that tiles seamlessly; `text` is
// painted on kColumn (and ignored otherwise). Same arguments give the same pixels.
Material MakeMaterial(MaterialKind kind, const std::string& name, int size, std::uint64_t seed,
                      const std::string& text = "");

// Zero-mean, unit-variance noise of `size` x `size` (CV_32F) that wraps around at the edges;
// `feature_px` is the blob size (Gaussian sigma in pixels).
cv::Mat TileableNoise(int size, double feature_px, cv::RNG& rng);

}  // namespace mavis
