#include "datasets/colmap.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string_view>
#include <unordered_map>
#include <unordered_set>

#include <fmt/format.h>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace fs = std::filesystem;

const ColmapCamera* ColmapModel::FindCamera(std::uint32_t id) const {
  for (const ColmapCamera& c : cameras) {
    if (c.id == id) return &c;
  }
  return nullptr;
}

void ColmapModel::Check(const std::string& where) const {
  std::unordered_set<std::uint32_t> camera_ids;
  for (const ColmapCamera& c : cameras) {
    MAVIS_CHECK_INPUT(camera_ids.insert(c.id).second, "{}: camera id {} appears twice", where, c.id);
    c.camera.Check(fmt::format("{}: camera {}", where, c.id));
  }
  std::unordered_set<std::uint64_t> point_ids;
  for (const ColmapPoint3D& p : points) {
    MAVIS_CHECK_INPUT(point_ids.insert(p.id).second, "{}: point3D id {} appears twice", where, p.id);
    MAVIS_CHECK_INPUT(p.xyz.allFinite(), "{}: point3D {} position is not finite", where, p.id);
  }
  std::unordered_map<std::uint32_t, std::size_t> num_points2d;
  for (const ColmapImage& im : images) {
    const std::string at = fmt::format("{}: image {} '{}'", where, im.id, im.name);
    MAVIS_CHECK_INPUT(num_points2d.emplace(im.id, im.points2d.size()).second, "{}: image id appears twice", at);
    MAVIS_CHECK_INPUT(camera_ids.count(im.camera_id), "{}: camera {} does not exist", at, im.camera_id);
    MAVIS_CHECK_INPUT(im.cam_from_world.IsFinite(), "{}: pose is not finite", at);
    MAVIS_CHECK_INPUT(im.cam_from_world.rotation.norm() > 1e-6, "{}: quaternion is zero", at);
    MAVIS_CHECK_INPUT(!im.name.empty() && im.name.find_first_of(std::string("\n\r\0", 3)) == std::string::npos,
                      "{}: NAME must be non-empty and on one line", at);
    MAVIS_CHECK_INPUT(im.points2d.size() == im.point3d_ids.size(), "{}: {} 2D points but {} POINT3D_IDs", at,
                      im.points2d.size(), im.point3d_ids.size());
    for (std::size_t k = 0; k < im.point3d_ids.size(); ++k) {
      const std::int64_t id = im.point3d_ids[k];
      MAVIS_CHECK_INPUT(id == -1 || (id >= 0 && point_ids.count(static_cast<std::uint64_t>(id))),
                        "{}: 2D point {} refers to point3D {}, which does not exist", at, k, id);
    }
  }
  for (const ColmapPoint3D& p : points) {
    for (const ColmapTrackElement& t : p.track) {
      auto it = num_points2d.find(t.image_id);
      MAVIS_CHECK_INPUT(it != num_points2d.end(), "{}: point3D {} track refers to image {}, which does not exist",
                        where, p.id, t.image_id);
      MAVIS_CHECK_INPUT(t.point2d_idx < it->second, "{}: point3D {} track refers to 2D point {} of image {}, which has {}",
                        where, p.id, t.point2d_idx, t.image_id, it->second);
    }
  }
}

namespace {

// ---- text reading ------------------------------------------------------------------------

struct Line {
  int number = 0;
  std::string_view raw;                  // without '\r'
  std::vector<std::string_view> tokens;  // split on blanks
};

std::vector<Line> SplitLines(const std::string& text) {
  std::vector<Line> lines;
  std::size_t pos = 0;
  int number = 0;
  while (pos < text.size()) {
    std::size_t eol = text.find('\n', pos);
    if (eol == std::string::npos) eol = text.size();
    Line line{++number, std::string_view(text).substr(pos, eol - pos), {}};
    pos = eol + 1;
    if (!line.raw.empty() && line.raw.back() == '\r') line.raw.remove_suffix(1);
    std::size_t i = 0;
    while (i < line.raw.size()) {
      while (i < line.raw.size() && (line.raw[i] == ' ' || line.raw[i] == '\t')) ++i;
      std::size_t end = i;
      while (end < line.raw.size() && line.raw[end] != ' ' && line.raw[end] != '\t') ++end;
      if (end > i) line.tokens.push_back(line.raw.substr(i, end - i));
      i = end;
    }
    lines.push_back(std::move(line));
  }
  return lines;
}

bool IsSkipped(const Line& line) { return line.tokens.empty() || line.tokens[0][0] == '#'; }

// Parses tokens of one file and notes whether every number is COLMAP's 6-digit spelling.
class TextParser {
 public:
  explicit TextParser(bool* all_short) : all_short_(all_short) {}

  void Begin(const fs::path& file, const Line& line) {
    file_ = &file;
    line_ = &line;
    next_ = 0;
  }
  bool Done() const { return next_ >= line_->tokens.size(); }
  std::size_t Left() const { return line_->tokens.size() - next_; }

  std::string_view Token(const char* field) {
    MAVIS_CHECK_INPUT(!Done(), "{}:{}: missing field {}", file_->string(), line_->number, field);
    return line_->tokens[next_++];
  }
  template <typename T>
  T Int(const char* field) {
    const std::string_view t = Token(field);
    T v{};
    auto r = std::from_chars(t.data(), t.data() + t.size(), v);
    MAVIS_CHECK_INPUT(r.ec == std::errc() && r.ptr == t.data() + t.size(), "{}:{}: field {} '{}' is not a valid integer",
                      file_->string(), line_->number, field, t);
    return v;
  }
  double Double(const char* field) {
    const std::string_view t = Token(field);
    double v = 0;
    auto r = std::from_chars(t.data(), t.data() + t.size(), v);
    MAVIS_CHECK_INPUT(r.ec == std::errc() && r.ptr == t.data() + t.size(), "{}:{}: field {} '{}' is not a number",
                      file_->string(), line_->number, field, t);
    MAVIS_CHECK_INPUT(std::isfinite(v), "{}:{}: field {} is {}, must be finite", file_->string(), line_->number, field,
                      v);
    if (*all_short_) {
      char buf[40];
      std::snprintf(buf, sizeof(buf), "%.6g", v);
      *all_short_ = t == buf;
    }
    return v;
  }
  // The rest of the line, as written (image names may contain blanks).
  std::string Rest(const char* field) {
    MAVIS_CHECK_INPUT(!Done(), "{}:{}: missing field {}", file_->string(), line_->number, field);
    const std::string_view& first = line_->tokens[next_];
    const std::string_view& last = line_->tokens.back();
    next_ = line_->tokens.size();
    return std::string(first.data(), last.data() + last.size() - first.data());
  }
  void End(const char* what) {
    MAVIS_CHECK_INPUT(Done(), "{}:{}: unexpected extra field '{}' after {}", file_->string(), line_->number,
                      line_->tokens[next_], what);
  }

 private:
  bool* all_short_;
  const fs::path* file_ = nullptr;
  const Line* line_ = nullptr;
  std::size_t next_ = 0;
};

std::vector<Line> LinesOf(const fs::path& path, std::string* storage) {
  *storage = ReadTextFile(path);
  return SplitLines(*storage);
}

void ReadCamerasText(const fs::path& path, TextParser& p, ColmapModel* model) {
  std::string text;
  for (const Line& line : LinesOf(path, &text)) {
    if (IsSkipped(line)) continue;
    p.Begin(path, line);
    ColmapCamera c;
    c.id = p.Int<std::uint32_t>("CAMERA_ID");
    const std::string model_name(p.Token("MODEL"));
    try {
      c.camera.model = CameraModelFromName(model_name);
    } catch (const InputError& e) {
      ThrowInput("{}:{}: MODEL: {}", path.string(), line.number, e.what());
    }
    c.camera.width = p.Int<int>("WIDTH");
    c.camera.height = p.Int<int>("HEIGHT");
    const int n = CameraModelNumParams(c.camera.model);
    MAVIS_CHECK_INPUT(p.Left() == static_cast<std::size_t>(n), "{}:{}: model {} takes {} PARAMS, line has {}",
                      path.string(), line.number, model_name, n, p.Left());
    for (int k = 0; k < n; ++k) c.camera.params.push_back(p.Double("PARAMS"));
    c.camera.Check(fmt::format("{}:{}", path.string(), line.number));
    model->cameras.push_back(std::move(c));
  }
}

void ReadImagesText(const fs::path& path, TextParser& p, ColmapModel* model) {
  std::string text;
  const std::vector<Line> lines = LinesOf(path, &text);
  for (std::size_t i = 0; i < lines.size(); ++i) {
    if (IsSkipped(lines[i])) continue;
    p.Begin(path, lines[i]);
    ColmapImage im;
    im.id = p.Int<std::uint32_t>("IMAGE_ID");
    double q[4], t[3];
    for (double& v : q) v = p.Double("Q");
    for (double& v : t) v = p.Double("T");
    im.cam_from_world.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
    im.cam_from_world.translation = Eigen::Vector3d(t[0], t[1], t[2]);
    MAVIS_CHECK_INPUT(im.cam_from_world.rotation.norm() > 1e-6, "{}:{}: quaternion QW QX QY QZ is zero", path.string(),
                      lines[i].number);
    im.camera_id = p.Int<std::uint32_t>("CAMERA_ID");
    im.name = p.Rest("NAME");
    // The next line holds the 2D points, even when empty (an image without observations).
    MAVIS_CHECK_INPUT(i + 1 < lines.size(), "{}:{}: image {} has no POINTS2D line (file truncated?)", path.string(),
                      lines[i].number, im.id);
    const Line& pts = lines[++i];
    p.Begin(path, pts);
    MAVIS_CHECK_INPUT(pts.tokens.size() % 3 == 0, "{}:{}: POINTS2D has {} values, not a multiple of 3 (X Y POINT3D_ID)",
                      path.string(), pts.number, pts.tokens.size());
    while (!p.Done()) {
      const double x = p.Double("X");
      const double y = p.Double("Y");
      im.points2d.emplace_back(x, y);
      im.point3d_ids.push_back(p.Int<std::int64_t>("POINT3D_ID"));
    }
    if (!pts.tokens.empty() && pts.raw.back() == ' ') model->text_style.points2d_trailing_space = true;
    model->images.push_back(std::move(im));
  }
}

void ReadPoints3DText(const fs::path& path, TextParser& p, ColmapModel* model) {
  std::string text;
  for (const Line& line : LinesOf(path, &text)) {
    if (IsSkipped(line)) continue;
    p.Begin(path, line);
    ColmapPoint3D pt;
    pt.id = p.Int<std::uint64_t>("POINT3D_ID");
    pt.xyz.x() = p.Double("X");
    pt.xyz.y() = p.Double("Y");
    pt.xyz.z() = p.Double("Z");
    for (int c = 0; c < 3; ++c) {
      const int v = p.Int<int>("RGB");
      MAVIS_CHECK_INPUT(v >= 0 && v <= 255, "{}:{}: colour {} is outside 0..255", path.string(), line.number, v);
      pt.rgb[c] = static_cast<std::uint8_t>(v);
    }
    pt.error = p.Double("ERROR");
    MAVIS_CHECK_INPUT(p.Left() % 2 == 0, "{}:{}: TRACK has {} values, not pairs of IMAGE_ID POINT2D_IDX",
                      path.string(), line.number, p.Left());
    while (!p.Done()) {
      ColmapTrackElement e;
      e.image_id = p.Int<std::uint32_t>("IMAGE_ID");
      e.point2d_idx = p.Int<std::uint32_t>("POINT2D_IDX");
      pt.track.push_back(e);
    }
    if (pt.track.empty() && line.raw.back() == ' ') model->text_style.empty_track_trailing_space = true;
    model->points.push_back(std::move(pt));
  }
}

// ---- binary reading ----------------------------------------------------------------------

class ByteReader {
 public:
  explicit ByteReader(const fs::path& path) : file_(path.string()), buf_(ReadTextFile(path)) {}

  // Names the record being read in errors, e.g. "image record 3".
  void Begin(const char* kind, std::uint64_t index) { context_ = fmt::format("{} record {}", kind, index); }

  template <typename T>
  T Read(const char* what) {
    if (buf_.size() - pos_ < sizeof(T)) Truncated(what);
    T v;
    std::memcpy(&v, buf_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  // A count, checked against the bytes left so a corrupt count cannot exhaust memory.
  std::uint64_t Count(const char* what, std::size_t min_bytes_each) {
    const std::uint64_t n = Read<std::uint64_t>(what);
    MAVIS_CHECK_INPUT(min_bytes_each == 0 || n <= (buf_.size() - pos_) / min_bytes_each,
                      "{}: truncated: {} announces {} {} but only {} bytes are left (at byte {})", file_, context_, n,
                      what, buf_.size() - pos_, pos_);
    return n;
  }
  std::string String(const char* what) {
    const std::size_t end = buf_.find('\0', pos_);
    if (end == std::string::npos) Truncated(what);
    std::string s = buf_.substr(pos_, end - pos_);
    pos_ = end + 1;
    return s;
  }
  void End() {
    MAVIS_CHECK_INPUT(pos_ == buf_.size(), "{}: {} unexpected bytes after the last record", file_, buf_.size() - pos_);
  }
  const std::string& file() const { return file_; }

 private:
  [[noreturn]] void Truncated(const char* what) const {
    ThrowInput("{}: truncated: {} ends inside {} (at byte {} of {})", file_, context_, what, pos_, buf_.size());
  }

  std::string file_;
  std::string buf_;
  std::size_t pos_ = 0;
  std::string context_ = "the header";
};

void ReadCamerasBinary(const fs::path& path, ColmapModel* model) {
  ByteReader r(path);
  const std::uint64_t n = r.Count("cameras", 24);
  for (std::uint64_t i = 0; i < n; ++i) {
    r.Begin("camera", i);
    ColmapCamera c;
    c.id = r.Read<std::uint32_t>("CAMERA_ID");
    const int model_id = r.Read<std::int32_t>("MODEL_ID");
    try {
      c.camera.model = CameraModelFromId(model_id);
    } catch (const InputError& e) {
      ThrowInput("{}: camera record {}: {}", r.file(), i, e.what());
    }
    const std::uint64_t w = r.Read<std::uint64_t>("WIDTH"), h = r.Read<std::uint64_t>("HEIGHT");
    MAVIS_CHECK_INPUT(w > 0 && h > 0 && w < (1u << 20) && h < (1u << 20), "{}: camera record {}: size {}x{} is invalid",
                      r.file(), i, w, h);
    c.camera.width = static_cast<int>(w);
    c.camera.height = static_cast<int>(h);
    for (int k = 0; k < CameraModelNumParams(c.camera.model); ++k) c.camera.params.push_back(r.Read<double>("PARAMS"));
    c.camera.Check(fmt::format("{}: camera record {}", r.file(), i));
    model->cameras.push_back(std::move(c));
  }
  r.End();
}

void ReadImagesBinary(const fs::path& path, ColmapModel* model) {
  ByteReader r(path);
  const std::uint64_t n = r.Count("images", 4 + 56 + 4 + 1 + 8);
  for (std::uint64_t i = 0; i < n; ++i) {
    r.Begin("image", i);
    ColmapImage im;
    im.id = r.Read<std::uint32_t>("IMAGE_ID");
    double v[7];
    for (double& x : v) x = r.Read<double>("the pose");
    im.cam_from_world.rotation = Eigen::Quaterniond(v[0], v[1], v[2], v[3]);
    im.cam_from_world.translation = Eigen::Vector3d(v[4], v[5], v[6]);
    im.camera_id = r.Read<std::uint32_t>("CAMERA_ID");
    im.name = r.String("NAME");
    const std::uint64_t m = r.Count("POINTS2D", 24);
    im.points2d.reserve(m);
    im.point3d_ids.reserve(m);
    for (std::uint64_t k = 0; k < m; ++k) {
      const double x = r.Read<double>("POINTS2D"), y = r.Read<double>("POINTS2D");
      im.points2d.emplace_back(x, y);
      im.point3d_ids.push_back(r.Read<std::int64_t>("POINTS2D"));
    }
    model->images.push_back(std::move(im));
  }
  r.End();
}

void ReadPoints3DBinary(const fs::path& path, ColmapModel* model) {
  ByteReader r(path);
  const std::uint64_t n = r.Count("points", 8 + 24 + 3 + 8 + 8);
  for (std::uint64_t i = 0; i < n; ++i) {
    r.Begin("point", i);
    ColmapPoint3D p;
    p.id = r.Read<std::uint64_t>("POINT3D_ID");
    for (int k = 0; k < 3; ++k) p.xyz[k] = r.Read<double>("XYZ");
    for (int k = 0; k < 3; ++k) p.rgb[k] = r.Read<std::uint8_t>("RGB");
    p.error = r.Read<double>("ERROR");
    const std::uint64_t m = r.Count("TRACK elements", 8);
    p.track.reserve(m);
    for (std::uint64_t k = 0; k < m; ++k) {
      ColmapTrackElement e;
      e.image_id = r.Read<std::uint32_t>("TRACK");
      e.point2d_idx = r.Read<std::uint32_t>("TRACK");
      p.track.push_back(e);
    }
    model->points.push_back(std::move(p));
  }
  r.End();
}

// ---- writing -----------------------------------------------------------------------------

// printf's %.*g, which is what COLMAP's std::ostream with precision(p) produces.
class NumberWriter {
 public:
  explicit NumberWriter(int precision) : precision_(precision) {}
  void operator()(std::string& out, double v) const {
    char buf[40];
    const int n = std::snprintf(buf, sizeof(buf), "%.*g", precision_, v);
    out.append(buf, n);
  }

 private:
  int precision_;
};

template <typename T>
void Put(std::string& out, T v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

}  // namespace

std::string FormatColmapCameras(const ColmapModel& model) {
  const NumberWriter num(model.text_style.precision);
  std::string out = fmt::format(
      "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
      "# Number of cameras: {}\n",
      model.cameras.size());
  for (const ColmapCamera& c : model.cameras) {
    fmt::format_to(std::back_inserter(out), "{} {} {} {}", c.id, CameraModelName(c.camera.model), c.camera.width,
                   c.camera.height);
    for (double p : c.camera.params) {
      out += ' ';
      num(out, p);
    }
    out += '\n';
  }
  return out;
}

std::string FormatColmapImages(const ColmapModel& model) {
  const NumberWriter num(model.text_style.precision);
  std::size_t observations = 0;
  for (const ColmapImage& im : model.images) {
    for (std::int64_t id : im.point3d_ids) observations += id != -1;
  }
  std::string out =
      "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
      "#   POINTS2D[] as (X, Y, POINT3D_ID)\n";
  fmt::format_to(std::back_inserter(out), "# Number of images: {}, mean observations per image: ", model.images.size());
  num(out, model.images.empty() ? 0.0 : static_cast<double>(observations) / model.images.size());
  out += '\n';
  for (const ColmapImage& im : model.images) {
    const Eigen::Quaterniond& q = im.cam_from_world.rotation;
    const Eigen::Vector3d& t = im.cam_from_world.translation;
    out += std::to_string(im.id);
    for (double v : {q.w(), q.x(), q.y(), q.z(), t.x(), t.y(), t.z()}) {
      out += ' ';
      num(out, v);
    }
    fmt::format_to(std::back_inserter(out), " {} {}\n", im.camera_id, im.name);
    for (std::size_t k = 0; k < im.points2d.size(); ++k) {
      if (k) out += ' ';
      num(out, im.points2d[k].x());
      out += ' ';
      num(out, im.points2d[k].y());
      fmt::format_to(std::back_inserter(out), " {}", im.point3d_ids[k]);
    }
    if (!im.points2d.empty() && model.text_style.points2d_trailing_space) out += ' ';
    out += '\n';
  }
  return out;
}

std::string FormatColmapPoints3D(const ColmapModel& model) {
  const NumberWriter num(model.text_style.precision);
  std::size_t track_total = 0;
  for (const ColmapPoint3D& p : model.points) track_total += p.track.size();
  std::string out = fmt::format(
      "# 3D point list with one line of data per point:\n"
      "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
      "# Number of points: {}, mean track length: ",
      model.points.size());
  num(out, model.points.empty() ? 0.0 : static_cast<double>(track_total) / model.points.size());
  out += '\n';
  for (const ColmapPoint3D& p : model.points) {
    out += std::to_string(p.id);
    for (int k = 0; k < 3; ++k) {
      out += ' ';
      num(out, p.xyz[k]);
    }
    fmt::format_to(std::back_inserter(out), " {} {} {} ", p.rgb[0], p.rgb[1], p.rgb[2]);
    num(out, p.error);
    for (const ColmapTrackElement& e : p.track) fmt::format_to(std::back_inserter(out), " {} {}", e.image_id, e.point2d_idx);
    if (p.track.empty() && model.text_style.empty_track_trailing_space) out += ' ';
    out += '\n';
  }
  return out;
}

fs::path FindColmapModel(const fs::path& dir, ColmapFormat* format) {
  MAVIS_CHECK_INPUT(fs::is_directory(dir), "{}: no such folder", dir.string());
  for (const fs::path& candidate : {dir, dir / "sparse" / "0", dir / "sparse"}) {
    for (ColmapFormat f : {ColmapFormat::kText, ColmapFormat::kBinary}) {
      const char* ext = f == ColmapFormat::kText ? ".txt" : ".bin";
      if (fs::is_regular_file(candidate / (std::string("cameras") + ext)) &&
          fs::is_regular_file(candidate / (std::string("images") + ext))) {
        if (format) *format = f;
        return candidate;
      }
    }
  }
  ThrowInput("{}: no COLMAP model (cameras.txt/images.txt or cameras.bin/images.bin) in it, sparse/0 or sparse",
             dir.string());
}

ColmapModel ReadColmapText(const fs::path& dir) {
  ColmapModel model;
  bool all_short = true;
  TextParser parser(&all_short);
  ReadCamerasText(dir / "cameras.txt", parser, &model);
  ReadImagesText(dir / "images.txt", parser, &model);
  if (fs::exists(dir / "points3D.txt")) ReadPoints3DText(dir / "points3D.txt", parser, &model);
  model.text_style.precision = all_short ? 6 : 17;
  model.Check(dir.string());
  return model;
}

ColmapModel ReadColmapBinary(const fs::path& dir) {
  ColmapModel model;
  ReadCamerasBinary(dir / "cameras.bin", &model);
  ReadImagesBinary(dir / "images.bin", &model);
  if (fs::exists(dir / "points3D.bin")) ReadPoints3DBinary(dir / "points3D.bin", &model);
  model.Check(dir.string());
  return model;
}

ColmapModel ReadColmapModel(const fs::path& dir) {
  ColmapFormat format;
  const fs::path found = FindColmapModel(dir, &format);
  return format == ColmapFormat::kText ? ReadColmapText(found) : ReadColmapBinary(found);
}

void WriteColmapModel(const fs::path& dir, const ColmapModel& model, ColmapFormat format) {
  model.Check("COLMAP model to write to " + dir.string());
  fs::create_directories(dir);
  if (format == ColmapFormat::kText) {
    WriteFileAtomic(dir / "cameras.txt", FormatColmapCameras(model));
    WriteFileAtomic(dir / "images.txt", FormatColmapImages(model));
    WriteFileAtomic(dir / "points3D.txt", FormatColmapPoints3D(model));
    return;
  }
  std::string out;
  Put<std::uint64_t>(out, model.cameras.size());
  for (const ColmapCamera& c : model.cameras) {
    Put<std::uint32_t>(out, c.id);
    Put<std::int32_t>(out, static_cast<std::int32_t>(c.camera.model));
    Put<std::uint64_t>(out, c.camera.width);
    Put<std::uint64_t>(out, c.camera.height);
    for (double p : c.camera.params) Put(out, p);
  }
  WriteFileAtomic(dir / "cameras.bin", out);
  out.clear();
  Put<std::uint64_t>(out, model.images.size());
  for (const ColmapImage& im : model.images) {
    Put<std::uint32_t>(out, im.id);
    const Eigen::Quaterniond& q = im.cam_from_world.rotation;
    const Eigen::Vector3d& t = im.cam_from_world.translation;
    for (double v : {q.w(), q.x(), q.y(), q.z(), t.x(), t.y(), t.z()}) Put(out, v);
    Put<std::uint32_t>(out, im.camera_id);
    out.append(im.name.c_str(), im.name.size() + 1);
    Put<std::uint64_t>(out, im.points2d.size());
    for (std::size_t k = 0; k < im.points2d.size(); ++k) {
      Put(out, im.points2d[k].x());
      Put(out, im.points2d[k].y());
      Put<std::int64_t>(out, im.point3d_ids[k]);
    }
  }
  WriteFileAtomic(dir / "images.bin", out);
  out.clear();
  Put<std::uint64_t>(out, model.points.size());
  for (const ColmapPoint3D& p : model.points) {
    Put<std::uint64_t>(out, p.id);
    for (int k = 0; k < 3; ++k) Put(out, p.xyz[k]);
    for (int k = 0; k < 3; ++k) Put(out, p.rgb[k]);
    Put(out, p.error);
    Put<std::uint64_t>(out, p.track.size());
    for (const ColmapTrackElement& e : p.track) {
      Put(out, e.image_id);
      Put(out, e.point2d_idx);
    }
  }
  WriteFileAtomic(dir / "points3D.bin", out);
}

}  // namespace mavis
