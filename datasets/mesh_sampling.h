// Ground-truth point clouds sampled on a site's surfaces, with each point's label and instance.
#pragma once

#include "datasets/point_cloud.h"
#include "datasets/site.h"

namespace mavis {

struct MeshSamplingOptions {
  double density = 400.0;   // expected points per square metre of surface
  int seed = 1;             // same seed, same points
  // SampleSite only: keep points inside the site's inner box (grown by this margin, metres)
  // and skip faces lying on its boundary that face out of it (column caps on the floor,
  // the back of a pilaster), i.e. only what a sensor inside the hall could see.
  double crop_margin = 0.01;

  void Check() const;  // throws InputError naming the field
};

// Uniform by area over every face of `mesh`.
LabelledCloud SampleMesh(const SiteMesh& mesh, const MeshSamplingOptions& options);
// Uniform by area over the surfaces inside the site (see crop_margin).
LabelledCloud SampleSite(const Site& site, const MeshSamplingOptions& options);

}  // namespace mavis
