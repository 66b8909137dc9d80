#include "pipeline/code_identity.h"

#include <algorithm>
#include <filesystem>
#include <vector>

#include <gtest/gtest.h>

#include "core/fs.h"
#include "core/hash.h"
#include "pipeline/batch.h"
#include "pipeline/stage.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

// cmake/code_identity.cmake's hash of one unit's own files, restated: sorted "path sha256" lines.
std::string OwnHash(const fs::path& source, const std::string& unit) {
  std::vector<std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(source / unit)) {
    if (e.is_regular_file()) files.push_back(fs::relative(e.path(), source).generic_string());
  }
  std::sort(files.begin(), files.end());
  std::string listing;
  for (const auto& f : files) listing += f + " " + Sha256Hex(ReadTextFile(source / f)) + "\n";
  return Sha256Hex(listing);
}

TEST(CodeIdentity, TheBuiltTableHashesTheSourcesTheBinaryWasBuiltFrom) {
  // core includes no other unit, so its closure hash is its own files' alone.
  const CodeUnit& core = CodeUnits().at("core");
  EXPECT_EQ(core.reaches, "core");
  EXPECT_EQ(core.hash, Sha256Hex("core " + OwnHash(MAVIS_SOURCE_DIR, "core") + "\n"))
      << "build/pipeline/code_units.cc is out of date with core/";
}

TEST(CodeIdentity, UnitsReachWhatTheyIncludeAndStagesDifferByCode) {
  const std::string& reaches = CodeUnits().at("quality").reaches;
  EXPECT_NE(reaches.find("core"), std::string::npos);
  EXPECT_EQ(reaches.find("recon"), std::string::npos);
  EXPECT_EQ(CodeUnits().at("pipeline/stages").reaches, "pipeline/stages");  // its own files only
  RegisterBuiltinStages();
  std::vector<std::string> codes;
  for (const char* name : {"site", "segment", "triage", "refine", "splat", "report"}) {
    codes.push_back(FindStageType(name).code);  // each of these calls a unit of its own
  }
  std::sort(codes.begin(), codes.end());
  EXPECT_EQ(std::unique(codes.begin(), codes.end()), codes.end());
  EXPECT_EQ(FindStageType("survey").code, FindStageType("capture").code);  // both run capture/
  EXPECT_THROW(CodeIdentity({"no/such/unit"}), std::logic_error);
}

}  // namespace
}  // namespace mavis
