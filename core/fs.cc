#include "core/fs.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>

#include "core/error.h"

namespace mavis {
namespace fs = std::filesystem;

std::string ReadTextFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  MAVIS_CHECK_INPUT(in.good(), "{}: cannot open file", path.string());
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

fs::path TemporarySibling(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  static const unsigned salt = std::random_device{}();
  return path.parent_path() / fmt::format(".{}.tmp-{}-{:x}-{}", path.filename().string(), getpid(), salt, counter++);
}

void WriteFileAtomic(const fs::path& path, std::string_view content) {
  if (!path.parent_path().empty()) fs::create_directories(path.parent_path());
  const fs::path temp = TemporarySibling(path);
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    MAVIS_CHECK_INPUT(out.good(), "{}: cannot write file", path.string());
    out.write(content.data(), static_cast<std::streamsize>(content.size()));
    out.flush();
    if (!out.good()) {
      out.close();
      fs::remove(temp);
      ThrowInput("{}: write failed (disk full?)", path.string());
    }
  }
  fs::rename(temp, path);
}

fs::path ResolveInside(const fs::path& root, const std::string& relative, const std::string& where) {
  const fs::path rel(relative);
  MAVIS_CHECK_INPUT(!relative.empty(), "{}: empty path", where);
  MAVIS_CHECK_INPUT(!rel.is_absolute(), "{}: path '{}' must be relative to {}", where, relative, root.string());
  const fs::path normal = rel.lexically_normal();
  MAVIS_CHECK_INPUT(!normal.empty() && *normal.begin() != "..", "{}: path '{}' escapes the dataset folder {}", where,
                    relative, root.string());
  // The text stays inside; the real paths must too, or a symbolic link (to a file or a folder
  // on the way) would lead out. Both are made absolute first: weakly_canonical keeps a relative
  // path relative when none of it exists, and an empty root (the parent of a bare
  // "transforms.json") is the current folder.
  const fs::path base = fs::absolute(root.empty() ? fs::path(".") : root);
  std::error_code ec;
  const fs::path real_root = fs::weakly_canonical(base, ec);
  const fs::path real_path = ec ? fs::path() : fs::weakly_canonical(base / normal, ec);
  MAVIS_CHECK_INPUT(!ec, "{}: cannot resolve path '{}' in {}: {}", where, relative, root.string(), ec.message());
  const fs::path inside = real_path.lexically_relative(real_root);
  MAVIS_CHECK_INPUT(!inside.empty() && *inside.begin() != "..",
                    "{}: path '{}' escapes the dataset folder {} through a symbolic link (it resolves to {})", where,
                    relative, root.string(), real_path.string());
  return root / normal;
}

StagingDir::StagingDir(fs::path final_path) : final_(std::move(final_path)), temp_(TemporarySibling(final_)) {
  if (!final_.parent_path().empty()) fs::create_directories(final_.parent_path());
  fs::create_directories(temp_);
}

StagingDir::~StagingDir() {
  if (!committed_) {
    std::error_code ec;
    fs::remove_all(temp_, ec);
  }
}

void StagingDir::Commit() {
  std::error_code ec;
  if (fs::exists(final_)) {
    // Move the old folder aside first: rename() cannot replace a non-empty folder.
    const fs::path old = TemporarySibling(final_);
    fs::rename(final_, old);
    fs::rename(temp_, final_);
    fs::remove_all(old, ec);
  } else {
    fs::rename(temp_, final_);
  }
  committed_ = true;
}

}  // namespace mavis
