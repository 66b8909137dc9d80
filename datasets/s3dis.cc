#include "datasets/s3dis.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <system_error>
#include <tuple>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/log.h"
#include "datasets/site.h"
#include "datasets/site_generator.h"

namespace mavis {
namespace fs = std::filesystem;

namespace {

bool IsBlank(char c) { return c == ' ' || c == '\t' || c == '\r'; }

// A line quoted in an error: long lines cut, so a binary file does not fill the terminal.
std::string Quote(std::string_view line) {
  constexpr std::size_t kMax = 80;
  return line.size() <= kMax ? std::string(line) : fmt::format("{}...", line.substr(0, kMax));
}

}  // namespace

std::uint8_t S3disLabel(std::string_view class_name, bool* known) {
  struct Entry {
    std::string_view name;
    Label label;
  };
  static constexpr std::array<Entry, 14> kClasses = {{
      {"ceiling", Label::kRoof},   {"floor", Label::kGround},   {"wall", Label::kWall},
      {"beam", Label::kRoof},      {"column", Label::kColumn},  {"window", Label::kOther},
      {"door", Label::kOther},     {"table", Label::kOther},    {"chair", Label::kOther},
      {"sofa", Label::kOther},     {"bookcase", Label::kOther}, {"board", Label::kOther},
      {"clutter", Label::kOther},  {"stairs", Label::kOther},
  }};
  const auto it = std::find_if(kClasses.begin(), kClasses.end(), [&](const Entry& e) { return e.name == class_name; });
  if (known) *known = it != kClasses.end();
  return static_cast<std::uint8_t>(it != kClasses.end() ? it->label : Label::kOther);
}

void ParseS3disPoints(std::string_view text, const std::string& file, std::vector<Eigen::Vector3f>* points) {
  std::size_t line_no = 0;
  while (!text.empty()) {
    const std::size_t eol = std::min(text.find('\n'), text.size());
    const std::string_view line = text.substr(0, eol);
    text.remove_prefix(std::min(eol + 1, text.size()));
    ++line_no;
    const char* p = line.data();
    const char* const end = p + line.size();
    std::array<float, 6> v{};
    std::size_t k = 0;
    for (; k < v.size(); ++k) {
      while (p < end && IsBlank(*p)) ++p;
      if (p == end) break;
      const auto r = std::from_chars(p, end, v[k]);
      if (r.ec != std::errc() || !std::isfinite(v[k]) || (r.ptr < end && !IsBlank(*r.ptr))) break;
      p = r.ptr;
    }
    while (p < end && IsBlank(*p)) ++p;
    if (k == 0 && p == end) continue;  // blank line
    MAVIS_CHECK_INPUT(k == v.size() && p == end, "{}:{}: expected six finite numbers 'x y z r g b', got '{}'", file,
                      line_no, Quote(line));
    points->emplace_back(v[0], v[1], v[2]);
  }
}

S3disRoom ReadS3disRoom(const fs::path& room_dir) {
  const std::string room = room_dir.string();
  MAVIS_CHECK_INPUT(fs::is_directory(room_dir), "{}: not a folder (expected an S3DIS room, Area_N/<room>)", room);
  const fs::path annotations = room_dir / "Annotations";
  if (!fs::is_directory(annotations)) {
    std::error_code ec;
    for (const auto& entry : fs::directory_iterator(room_dir, ec)) {
      // An area folder holds the rooms: say which argument was meant.
      if (entry.is_directory() && fs::is_directory(entry.path() / "Annotations")) {
        ThrowInput("{}: an S3DIS area, not a room; pass one of its rooms, e.g. {}", room, entry.path().string());
      }
    }
    ThrowInput("{}: not an S3DIS room folder (no Annotations/ with <class>_<k>.txt files in it)", room);
  }

  S3disRoom out;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(annotations, ec)) {
    const std::string name = entry.path().filename().string();
    if (!entry.is_regular_file() || name.starts_with('.')) continue;
    if (entry.path().extension() != ".txt") {
      spdlog::warn("{}: not an annotation file (<class>_<k>.txt), left out", entry.path().string());
      continue;
    }
    const std::string stem = entry.path().stem().string();
    const std::size_t underscore = stem.rfind('_');
    S3disObject object;
    object.file = name;
    const char* digits = stem.data() + (underscore == std::string::npos ? stem.size() : underscore + 1);
    const auto r = std::from_chars(digits, stem.data() + stem.size(), object.index);
    MAVIS_CHECK_INPUT(underscore != std::string::npos && underscore > 0 && r.ec == std::errc() &&
                          r.ptr == stem.data() + stem.size(),
                      "{}: an annotation file name must be <class>_<k>.txt (e.g. wall_3.txt)", entry.path().string());
    object.class_name = stem.substr(0, underscore);
    out.objects.push_back(std::move(object));
  }
  MAVIS_CHECK_INPUT(!ec, "{}: cannot list: {}", annotations.string(), ec.message());
  MAVIS_CHECK_INPUT(!out.objects.empty(), "{}: no annotation files (<class>_<k>.txt)", annotations.string());
  std::sort(out.objects.begin(), out.objects.end(), [](const S3disObject& a, const S3disObject& b) {
    return std::tie(a.class_name, a.index, a.file) < std::tie(b.class_name, b.index, b.file);
  });

  const auto columns = std::count_if(out.objects.begin(), out.objects.end(),
                                     [](const S3disObject& o) { return S3disLabel(o.class_name) == static_cast<std::uint8_t>(Label::kColumn); });
  int next_column = kFirstColumnInstance;
  int next_wall = std::max<int>(kFirstWallInstance, kFirstColumnInstance + static_cast<int>(columns));
  for (S3disObject& o : out.objects) {
    bool known = false;
    o.label = S3disLabel(o.class_name, &known);
    if (!known && std::find(out.unknown_classes.begin(), out.unknown_classes.end(), o.class_name) ==
                      out.unknown_classes.end()) {
      out.unknown_classes.push_back(o.class_name);
    }
    switch (static_cast<Label>(o.label)) {
      case Label::kGround: o.instance = kGroundInstance; break;
      case Label::kRoof: o.instance = kRoofInstance; break;
      case Label::kColumn: o.instance = next_column++; break;
      case Label::kWall: o.instance = next_wall++; break;
      default: o.instance = -1;
    }
  }

  LabelledCloud& cloud = out.cloud;
  Progress progress(fmt::format("S3DIS {}: annotation files", fs::weakly_canonical(room_dir).filename().string()),
                    static_cast<std::int64_t>(out.objects.size()));
  for (S3disObject& o : out.objects) {
    o.first = cloud.points.size();
    // A file symlinked out of the room is refused, as every dataset path is (docs/formats.md).
    const fs::path path = ResolveInside(annotations, o.file, room);
    ParseS3disPoints(ReadTextFile(path), path.string(), &cloud.points);
    o.count = cloud.points.size() - o.first;
    cloud.label.resize(cloud.points.size(), o.label);
    cloud.instance.resize(cloud.points.size(), o.instance);
    progress.Add();
  }
  MAVIS_CHECK_INPUT(cloud.size() > 0, "{}: the room has no points (every annotation file is empty)", room);
  // Only once the room has been read, so a failing import prints its error alone.
  for (const std::string& name : out.unknown_classes) {
    spdlog::warn("{}: unknown S3DIS class '{}', its points are labelled 0 (other)", annotations.string(), name);
  }
  return out;
}

}  // namespace mavis
