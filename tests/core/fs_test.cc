#include "core/fs.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/hash.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

TEST(Fs, ResolveInsideRejectsEscapes) {
  EXPECT_EQ(ResolveInside("/data", "frames/a.png", "test"), fs::path("/data/frames/a.png"));
  EXPECT_EQ(ResolveInside("/data", "frames/../b.png", "test"), fs::path("/data/b.png"));
  EXPECT_THROW(ResolveInside("/data", "../etc/passwd", "test"), InputError);
  EXPECT_THROW(ResolveInside("/data", "frames/../../x", "test"), InputError);
  EXPECT_THROW(ResolveInside("/data", "/etc/passwd", "test"), InputError);
}

TEST(Fs, StagingDirCommitsOrVanishes) {
  const fs::path target = fs::temp_directory_path() / "mavis_staging_target";
  fs::remove_all(target);
  {
    StagingDir staging(target);
    WriteFileAtomic(staging.path() / "a.txt", "hello");
  }
  EXPECT_FALSE(fs::exists(target));
  {
    StagingDir staging(target);
    WriteFileAtomic(staging.path() / "a.txt", "hello");
    staging.Commit();
  }
  EXPECT_EQ(ReadTextFile(target / "a.txt"), "hello");
}

TEST(Hash, Sha256KnownVector) {
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

}  // namespace
}  // namespace mavis
