// Shared pieces of the libFuzzer targets (docs/fuzzing.md).
//
// A target feeds the bytes to one parser. mavis::InputError is the expected answer to bad
// input; any other exception escaping the parser is a bug (bad input must be InputError), so
// it aborts with the exception's type and message and libFuzzer saves the input as a crash.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <typeinfo>
#include <vector>

#include "core/error.h"

namespace mavis::fuzz {

// Runs `parse`; InputError is fine, anything else aborts.
template <typename Fn>
int Run(Fn&& parse) {
  try {
    parse();
  } catch (const InputError& e) {
    // expected for malformed input; MAVIS_FUZZ_VERBOSE=1 prints it (to check seeds)
    static const bool verbose = std::getenv("MAVIS_FUZZ_VERBOSE") != nullptr;
    if (verbose) std::fprintf(stderr, "InputError: %s\n", e.what());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "\n*** non-InputError exception escaped the parser: %s: %s\n", typeid(e).name(), e.what());
    std::abort();
  } catch (...) {
    std::fprintf(stderr, "\n*** unknown exception escaped the parser\n");
    std::abort();
  }
  static const bool verbose = std::getenv("MAVIS_FUZZ_VERBOSE") != nullptr;
  if (verbose) std::fprintf(stderr, "parsed\n");
  return 0;
}

// A private folder for this process on tmpfs when there is one, removed at exit.
inline const std::filesystem::path& ScratchDir() {
  static const std::filesystem::path dir = [] {
    std::filesystem::path base = std::filesystem::is_directory("/dev/shm") ? std::filesystem::path("/dev/shm")
                                                                            : std::filesystem::temp_directory_path();
    if (const char* env = std::getenv("MAVIS_FUZZ_TMP")) base = env;
    std::filesystem::path d = base / ("mavis-fuzz-" + std::to_string(getpid()));
    std::filesystem::create_directories(d);
    static struct Cleanup {
      std::filesystem::path path;
      ~Cleanup() {
        std::error_code ec;
        std::filesystem::remove_all(path, ec);
      }
    } cleanup{d};
    return d;
  }();
  return dir;
}

inline void WriteFile(const std::filesystem::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out.good()) {
    std::fprintf(stderr, "fuzz harness: cannot write %s\n", path.c_str());
    std::abort();
  }
}

// Writes `bytes` to `name` in ScratchDir() and returns its path.
inline std::filesystem::path ScratchFile(const std::string& name, std::string_view bytes) {
  const std::filesystem::path path = ScratchDir() / name;
  WriteFile(path, bytes);
  return path;
}

// Several files in one input: parts separated by kSeparator (in the dictionaries). Returns at
// most `max_parts`; the last part takes the rest.
inline constexpr std::string_view kSeparator = "\n%%%%\n";
inline std::vector<std::string_view> SplitParts(const std::uint8_t* data, std::size_t size, std::size_t max_parts) {
  std::string_view in(reinterpret_cast<const char*>(data), size);
  std::vector<std::string_view> parts;
  while (parts.size() + 1 < max_parts) {
    const std::size_t at = in.find(kSeparator);
    if (at == std::string_view::npos) break;
    parts.push_back(in.substr(0, at));
    in.remove_prefix(at + kSeparator.size());
  }
  parts.push_back(in);
  return parts;
}

// Writes part i to files[i] inside `dir`; files without a part are removed, so no state
// survives from the previous input.
inline void WriteParts(const std::filesystem::path& dir, const std::vector<std::string>& files,
                       const std::vector<std::string_view>& parts) {
  for (std::size_t i = 0; i < files.size(); ++i) {
    const std::filesystem::path path = dir / files[i];
    if (i < parts.size()) {
      WriteFile(path, parts[i]);
    } else {
      std::error_code ec;
      std::filesystem::remove(path, ec);
    }
  }
}

// The fuzz entry of a parser of several files in one folder: writes the input's parts to
// `files` in the scratch folder `folder` (made once) and runs `read(folder path)`.
template <typename Read>
int RunOnFiles(const std::string& folder, const std::vector<std::string>& files, const std::uint8_t* data,
               std::size_t size, Read read) {
  static const std::filesystem::path dir = [&] {
    const std::filesystem::path d = ScratchDir() / folder;
    std::filesystem::create_directories(d);
    return d;
  }();
  WriteParts(dir, files, SplitParts(data, size, files.size()));
  return Run([&] { read(dir); });
}

inline std::string_view AsText(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace mavis::fuzz
