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

TEST(Fs, ResolveInsideFollowsSymlinks) {
  const fs::path root = fs::path(testing::TempDir()) / "fs_symlinks";
  fs::remove_all(root);
  fs::create_directories(root / "data" / "frames");
  fs::create_directories(root / "outside");
  WriteFileAtomic(root / "data" / "frames" / "a.png", "inside");
  WriteFileAtomic(root / "outside" / "secret.png", "outside");
  const fs::path data = root / "data";
  // Links that stay inside the folder are fine, relative or absolute.
  fs::create_symlink("a.png", data / "frames" / "b.png");
  fs::create_symlink(data / "frames", data / "shots");
  EXPECT_EQ(ResolveInside(data, "frames/b.png", "test"), data / "frames" / "b.png");
  EXPECT_EQ(ResolveInside(data, "shots/a.png", "test"), data / "shots" / "a.png");
  // So is a dataset folder that is itself reached through a link.
  fs::create_symlink(data, root / "data_link");
  EXPECT_EQ(ResolveInside(root / "data_link", "frames/b.png", "test"), root / "data_link" / "frames" / "b.png");
  // A link to a file or a folder outside is refused, even though the text has no "..".
  fs::create_symlink("/etc/passwd", data / "frames" / "passwd.png");
  fs::create_symlink(root / "outside", data / "elsewhere");
  try {
    ResolveInside(data, "frames/passwd.png", "frames.csv:2: field 'image'");
    ADD_FAILURE() << "a symlink to /etc/passwd was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("frames.csv:2: field 'image': path 'frames/passwd.png' escapes the dataset "
                                         "folder"),
              std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("resolves to /etc/passwd"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ResolveInside(data, "elsewhere/secret.png", "test"), InputError);
  // Relative roots, the empty one (a bare "transforms.json" has parent "") being the current folder.
  const fs::path cwd = fs::current_path();
  fs::current_path(data);
  EXPECT_EQ(ResolveInside("", "frames/b.png", "test"), fs::path("frames/b.png"));
  EXPECT_EQ(ResolveInside("frames", "a.png", "test"), fs::path("frames/a.png"));
  EXPECT_EQ(ResolveInside("nope", "a.png", "test"), fs::path("nope/a.png"));
  EXPECT_THROW(ResolveInside("", "frames/passwd.png", "test"), InputError);
  fs::current_path(cwd);
  EXPECT_THROW(ResolveInside(data, "elsewhere/not_yet_written.png", "test"), InputError);
  fs::remove_all(root);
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

TEST(Hash, Base64Rfc4648Vectors) {
  EXPECT_EQ(Base64(""), "");
  EXPECT_EQ(Base64("f"), "Zg==");
  EXPECT_EQ(Base64("fo"), "Zm8=");
  EXPECT_EQ(Base64("foo"), "Zm9v");
  EXPECT_EQ(Base64("foobar"), "Zm9vYmFy");
  EXPECT_EQ(Base64(std::string("\xff\x00\xfe", 3)), "/wD+");
  for (const std::string& bytes : {std::string(), std::string("f"), std::string("fo"), std::string("foobar"),
                                  std::string("\xff\x00\xfe\x01", 4)})
    EXPECT_EQ(Base64Decode(Base64(bytes)), bytes);
  EXPECT_THROW(Base64Decode("abc"), InputError);
  EXPECT_THROW(Base64Decode("ab!d"), InputError);
}

}  // namespace
}  // namespace mavis
