// The `small` site planned for the mission tests (mission_fly_test.cc, mission_estimate_test.cc).
#pragma once

#include <filesystem>

namespace mavis {

// Plans the `small` site (mesh-sampled prior map) into `root`/plan; returns the site folder.
std::filesystem::path PlanSmallSite(const std::filesystem::path& root);

}  // namespace mavis
