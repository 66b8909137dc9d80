// File helpers: whole-file reads, atomic writes (temporary name, then rename), safe paths.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

namespace mavis {

std::string ReadTextFile(const std::filesystem::path& path);

// Writes to a temporary sibling and renames it over `path`, so readers never see half a file.
void WriteFileAtomic(const std::filesystem::path& path, std::string_view content);

// `root` / `relative` (lexically normalised); throws InputError when `relative` is absolute,
// climbs out with "..", or its real path (symbolic links followed, weakly_canonical) is not
// inside the real path of `root`: a dataset cannot make us read or write outside its folder.
// Every path a dataset names goes through here.
std::filesystem::path ResolveInside(const std::filesystem::path& root, const std::string& relative,
                                    const std::string& where);

// A unique temporary sibling of `path` (same folder, so rename() is atomic).
std::filesystem::path TemporarySibling(const std::filesystem::path& path);

// A folder written under a temporary name and renamed onto `final_path` by Commit(); removed
// when destroyed uncommitted. The way every multi-file output becomes visible all at once.
class StagingDir {
 public:
  explicit StagingDir(std::filesystem::path final_path);
  ~StagingDir();
  StagingDir(const StagingDir&) = delete;
  StagingDir& operator=(const StagingDir&) = delete;

  const std::filesystem::path& path() const { return temp_; }
  // Replaces `final_path` (if it exists) with the staged folder.
  void Commit();

 private:
  std::filesystem::path final_, temp_;
  bool committed_ = false;
};

}  // namespace mavis
