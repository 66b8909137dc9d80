#include "datasets/tum.h"

#include <charconv>
#include <cmath>
#include <unordered_map>

#include <fmt/format.h>

#include "core/error.h"
#include "core/fs.h"
#include "datasets/exact_pose.h"

namespace mavis {

std::vector<TimedPose> ParseTum(const std::string& text, const std::string& where) {
  std::vector<TimedPose> poses;
  std::unordered_map<double, int> line_of_time;  // poses are looked up by time: each must be unique
  std::size_t pos = 0;
  int line_no = 0;
  while (pos < text.size()) {
    std::size_t eol = text.find('\n', pos);
    if (eol == std::string::npos) eol = text.size();
    std::string_view line(text.data() + pos, eol - pos);
    pos = eol + 1;
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    std::size_t first = line.find_first_not_of(" \t");
    if (first == std::string_view::npos || line[first] == '#') continue;

    double v[8];
    int n = 0;
    std::size_t i = first;
    while (i < line.size()) {
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == ',')) ++i;
      if (i >= line.size()) break;
      std::size_t end = i;
      while (end < line.size() && line[end] != ' ' && line[end] != '\t' && line[end] != ',') ++end;
      const std::string_view token = line.substr(i, end - i);
      if (n >= 8) ThrowInput("{}:{}: expected 8 fields (timestamp tx ty tz qx qy qz qw), got more", where, line_no);
      double value = 0;
      auto r = std::from_chars(token.data(), token.data() + token.size(), value);
      if (r.ec != std::errc() || r.ptr != token.data() + token.size()) {
        ThrowInput("{}:{}: field {} '{}' is not a number", where, line_no, n + 1, token);
      }
      v[n++] = value;
      i = end;
    }
    MAVIS_CHECK_INPUT(n == 8, "{}:{}: expected 8 fields (timestamp tx ty tz qx qy qz qw), got {}", where, line_no, n);
    static const char* kNames[8] = {"timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"};
    for (int k = 0; k < 8; ++k) {
      MAVIS_CHECK_INPUT(std::isfinite(v[k]), "{}:{}: field {} is {}, must be finite", where, line_no, kNames[k], v[k]);
    }
    const Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    MAVIS_CHECK_INPUT(q.norm() > 1e-6, "{}:{}: quaternion ({}, {}, {}, {}) has norm {}, cannot be normalised", where,
                      line_no, v[4], v[5], v[6], v[7], q.norm());
    const auto [first_use, unique] = line_of_time.emplace(v[0], line_no);
    MAVIS_CHECK_INPUT(unique, "{}:{}: timestamp {} repeats the timestamp of line {}; each pose needs its own time",
                      where, line_no, v[0], first_use->second);
    TimedPose p{v[0], {}};
    p.pose.translation = Eigen::Vector3d(v[1], v[2], v[3]);
    // Keep an already-unit quaternion bit for bit so write(read(x)) == x.
    p.pose.rotation = KeepUnit(q);
    poses.push_back(p);
  }
  return poses;
}

std::vector<TimedPose> ReadTum(const std::filesystem::path& path) { return ParseTum(ReadTextFile(path), path.string()); }

std::string FormatTum(const std::vector<TimedPose>& poses) {
  std::string out = "# timestamp tx ty tz qx qy qz qw\n";
  for (const TimedPose& p : poses) {
    const Eigen::Quaterniond& q = p.pose.rotation;
    const Eigen::Vector3d& t = p.pose.translation;
    fmt::format_to(std::back_inserter(out), "{} {} {} {} {} {} {} {}\n", p.timestamp, t.x(), t.y(), t.z(), q.x(),
                   q.y(), q.z(), q.w());
  }
  return out;
}

void WriteTum(const std::filesystem::path& path, const std::vector<TimedPose>& poses) {
  for (std::size_t i = 0; i < poses.size(); ++i) {
    MAVIS_CHECK_INPUT(poses[i].pose.IsFinite() && std::isfinite(poses[i].timestamp),
                      "{}: pose {} (t={}) is not finite", path.string(), i, poses[i].timestamp);
  }
  WriteFileAtomic(path, FormatTum(poses));
}

}  // namespace mavis
