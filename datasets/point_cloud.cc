#include "datasets/point_cloud.h"

#include <algorithm>
#include <charconv>
#include <cstring>
#include <limits>
#include <sstream>

#include <fmt/format.h>

#include "core/error.h"
#include "core/fs.h"
#include "core/ply.h"

namespace mavis {
namespace fs = std::filesystem;

void LabelledCloud::Check(const std::string& where) const {
  MAVIS_CHECK_INPUT(label.empty() || label.size() == points.size(), "{}: {} labels for {} points", where, label.size(),
                    points.size());
  MAVIS_CHECK_INPUT(instance.empty() || instance.size() == points.size(), "{}: {} instance ids for {} points", where,
                    instance.size(), points.size());
}

namespace {

std::string Extension(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

// ---- PLY -------------------------------------------------------------------------------

LabelledCloud ReadPlyCloud(const fs::path& path) {
  const PlyData ply = ReadPly(path);
  const PlyElement* vertex = ply.Find("vertex");
  MAVIS_CHECK_INPUT(vertex, "{}: PLY has no 'vertex' element", path.string());
  const std::vector<float> x = vertex->Get<float>("x"), y = vertex->Get<float>("y"), z = vertex->Get<float>("z");
  LabelledCloud cloud;
  cloud.points.resize(vertex->count);
  for (std::size_t i = 0; i < vertex->count; ++i) cloud.points[i] = {x[i], y[i], z[i]};
  if (vertex->Has("label")) cloud.label = vertex->GetWhole<std::uint8_t>("label", path.string());
  if (vertex->Has("instance")) cloud.instance = vertex->GetWhole<std::int32_t>("instance", path.string());
  return cloud;
}

void WritePlyCloud(const fs::path& path, const LabelledCloud& cloud, bool binary) {
  PlyData ply;
  ply.format = binary ? PlyData::Format::kBinaryLittleEndian : PlyData::Format::kAscii;
  PlyElement& vertex = ply.Add("vertex");
  std::vector<float> coord(cloud.size());
  for (int axis = 0; axis < 3; ++axis) {
    for (std::size_t i = 0; i < cloud.size(); ++i) coord[i] = cloud.points[i][axis];
    vertex.Set<float>(std::string(1, "xyz"[axis]), coord);
  }
  vertex.count = cloud.size();
  if (cloud.has_labels()) vertex.Set<std::uint8_t>("label", cloud.label);
  if (cloud.has_instances()) vertex.Set<std::int32_t>("instance", cloud.instance);
  WritePly(path, ply);
}

// ---- PCD -------------------------------------------------------------------------------

struct PcdField {
  std::string name;
  int size = 4;
  char type = 'F';  // I signed, U unsigned, F float
  int count = 1;
  std::size_t offset = 0;  // within a point (binary) or token index (ascii)
};

double DecodePcd(const unsigned char* p, const PcdField& f) {
  auto get = [p](auto v) {
    std::memcpy(&v, p, sizeof(v));
    return static_cast<double>(v);
  };
  switch (f.type) {
    case 'F': return f.size == 4 ? get(float{}) : get(double{});
    case 'I':
      switch (f.size) {
        case 1: return get(std::int8_t{});
        case 2: return get(std::int16_t{});
        case 4: return get(std::int32_t{});
        default: return get(std::int64_t{});
      }
    default:
      switch (f.size) {
        case 1: return get(std::uint8_t{});
        case 2: return get(std::uint16_t{});
        case 4: return get(std::uint32_t{});
        default: return get(std::uint64_t{});
      }
  }
}

// label and instance are whole numbers whatever the field type (DESIGN.md: uint8 and int32).
template <typename T>
T WholePcdValue(double v, const std::string& file, std::size_t point, const PcdField& f) {
  MAVIS_CHECK_INPUT(IsWholeIn<T>(v), "{}: point {} field '{}' ({}{}): value {} must be a whole number in {}..{}", file,
                    point, f.name, f.type, 8 * f.size, v, +std::numeric_limits<T>::min(),
                    +std::numeric_limits<T>::max());
  return static_cast<T>(v);
}

// LZF decompression as PCL's binary_compressed uses it; hand-written because no installed
// library exposes liblzf. Returns false on corrupt input instead of reading out of bounds.
bool LzfDecompress(const unsigned char* in, std::size_t in_size, unsigned char* out, std::size_t out_size) {
  std::size_t i = 0, o = 0;
  while (i < in_size) {
    const unsigned ctrl = in[i++];
    if (ctrl < 32) {  // literal run of ctrl + 1 bytes
      const std::size_t len = ctrl + 1;
      if (i + len > in_size || o + len > out_size) return false;
      std::memcpy(out + o, in + i, len);
      i += len;
      o += len;
    } else {  // back reference
      std::size_t len = ctrl >> 5;
      if (len == 7) {
        if (i >= in_size) return false;
        len += in[i++];
      }
      if (i >= in_size) return false;
      const std::size_t back = ((ctrl & 0x1f) << 8) + in[i++] + 1;
      len += 2;
      if (back > o || o + len > out_size) return false;
      for (std::size_t k = 0; k < len; ++k, ++o) out[o] = out[o - back];
    }
  }
  return o == out_size;
}

LabelledCloud ReadPcdCloud(const fs::path& path) {
  const std::string file = path.string();
  const std::string buf = ReadTextFile(path);
  std::vector<PcdField> fields;
  long long width = -1, height = 1, points = -1;
  std::string data;
  std::size_t pos = 0;
  int line_no = 0;
  while (data.empty()) {
    MAVIS_CHECK_INPUT(pos < buf.size(), "{}: PCD header ends without a DATA line", file);
    std::size_t eol = buf.find('\n', pos);
    if (eol == std::string::npos) eol = buf.size();
    std::string line = buf.substr(pos, eol - pos);
    pos = std::min(eol + 1, buf.size());
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ss(line);
    std::string key;
    ss >> key;
    const std::string where = fmt::format("{}:{}", file, line_no);
    std::vector<std::string> words;
    for (std::string w; ss >> w;) words.push_back(w);
    auto ints = [&]() {
      std::vector<long long> v;
      for (const auto& w : words) {
        long long n = 0;
        auto r = std::from_chars(w.data(), w.data() + w.size(), n);
        MAVIS_CHECK_INPUT(r.ec == std::errc() && r.ptr == w.data() + w.size(), "{}: {} value '{}' is not an integer",
                          where, key, w);
        v.push_back(n);
      }
      return v;
    };
    auto check_arity = [&](std::size_t n) {
      MAVIS_CHECK_INPUT(words.size() == n, "{}: {} has {} entries, FIELDS has {}", where, key, words.size(), n);
    };
    if (key == "VERSION" || key == "VIEWPOINT") {
      continue;
    } else if (key == "FIELDS") {
      MAVIS_CHECK_INPUT(!words.empty(), "{}: FIELDS is empty", where);
      for (const auto& w : words) fields.push_back({w});
    } else if (key == "SIZE") {
      check_arity(fields.size());
      const auto v = ints();
      for (std::size_t k = 0; k < v.size(); ++k) {
        MAVIS_CHECK_INPUT(v[k] == 1 || v[k] == 2 || v[k] == 4 || v[k] == 8, "{}: SIZE {} of field '{}' must be 1, 2, 4 or 8",
                          where, v[k], fields[k].name);
        fields[k].size = static_cast<int>(v[k]);
      }
    } else if (key == "TYPE") {
      check_arity(fields.size());
      for (std::size_t k = 0; k < words.size(); ++k) {
        MAVIS_CHECK_INPUT(words[k] == "I" || words[k] == "U" || words[k] == "F", "{}: TYPE '{}' of field '{}' must be I, U or F",
                          where, words[k], fields[k].name);
        fields[k].type = words[k][0];
      }
    } else if (key == "COUNT") {
      check_arity(fields.size());
      const auto v = ints();
      for (std::size_t k = 0; k < v.size(); ++k) {
        MAVIS_CHECK_INPUT(v[k] >= 1 && v[k] < 1 << 20, "{}: COUNT {} of field '{}' is out of range", where, v[k],
                          fields[k].name);
        fields[k].count = static_cast<int>(v[k]);
      }
    } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
      MAVIS_CHECK_INPUT(words.size() == 1, "{}: {} needs one value", where, key);
      const long long n = ints()[0];
      MAVIS_CHECK_INPUT(n >= 0, "{}: {} {} must not be negative", where, key, n);
      (key == "WIDTH" ? width : key == "HEIGHT" ? height : points) = n;
    } else if (key == "DATA") {
      MAVIS_CHECK_INPUT(words.size() == 1 && (words[0] == "ascii" || words[0] == "binary" || words[0] == "binary_compressed"),
                        "{}: DATA must be ascii, binary or binary_compressed", where);
      data = words[0];
    } else {
      ThrowInput("{}: unknown PCD header keyword '{}'", where, key);
    }
  }
  MAVIS_CHECK_INPUT(!fields.empty(), "{}: PCD header has no FIELDS", file);
  MAVIS_CHECK_INPUT(width < 0 || height == 0 || width <= std::numeric_limits<long long>::max() / height,
                    "{}: WIDTH {} x HEIGHT {} is too large", file, width, height);
  if (points < 0) points = width * height;
  MAVIS_CHECK_INPUT(points >= 0, "{}: PCD header has neither POINTS nor WIDTH", file);
  MAVIS_CHECK_INPUT(width < 0 || points == width * height, "{}: POINTS {} != WIDTH {} x HEIGHT {}", file, points, width,
                    height);

  // Offsets; x, y, z are required, label and instance optional.
  std::size_t point_bytes = 0, point_tokens = 0;
  for (auto& f : fields) {
    f.offset = data == "ascii" ? point_tokens : point_bytes;
    point_bytes += static_cast<std::size_t>(f.size) * f.count;
    point_tokens += f.count;
  }
  auto find = [&](const char* name, bool required) -> const PcdField* {
    for (const auto& f : fields) {
      if (f.name == name) {
        MAVIS_CHECK_INPUT(f.count == 1, "{}: field '{}' must have COUNT 1, has {}", file, name, f.count);
        return &f;
      }
    }
    MAVIS_CHECK_INPUT(!required, "{}: PCD has no field '{}'", file, name);
    return nullptr;
  };
  const PcdField* xyz[3] = {find("x", true), find("y", true), find("z", true)};
  const PcdField* label = find("label", false);
  const PcdField* instance = find("instance", false);

  const std::size_t n = static_cast<std::size_t>(points);
  LabelledCloud cloud;
  // Checked before allocating, so a header that lies about the count cannot exhaust memory.
  const std::size_t remaining = buf.size() - pos;
  if (data == "ascii") {
    MAVIS_CHECK_INPUT(n <= remaining / (2 * point_tokens) + 1, "{}: truncated: header says {} points, data holds fewer",
                      file, n);
  } else if (data == "binary") {
    MAVIS_CHECK_INPUT(n <= remaining / point_bytes, "{}: truncated: header says {} points ({} bytes), data has {} bytes",
                      file, n, n * point_bytes, remaining);
  } else {
    // LZF expands a byte to at most 88 (a 3-byte back reference copies up to 264 bytes).
    MAVIS_CHECK_INPUT(n <= 88 * remaining / point_bytes, "{}: truncated: header says {} points, {} compressed bytes cannot hold them",
                      file, n, remaining);
  }
  cloud.points.resize(n);
  if (label) cloud.label.resize(n);
  if (instance) cloud.instance.resize(n);

  auto store = [&](std::size_t i, const PcdField* f, double v) {
    if (f == xyz[0]) cloud.points[i].x() = static_cast<float>(v);
    else if (f == xyz[1]) cloud.points[i].y() = static_cast<float>(v);
    else if (f == xyz[2]) cloud.points[i].z() = static_cast<float>(v);
    else if (f == label) cloud.label[i] = WholePcdValue<std::uint8_t>(v, file, i, *f);
    else cloud.instance[i] = WholePcdValue<std::int32_t>(v, file, i, *f);
  };
  const PcdField* wanted[5] = {xyz[0], xyz[1], xyz[2], label, instance};

  if (data == "ascii") {
    std::vector<double> values(point_tokens);
    const char* p = buf.data() + pos;
    const char* end = buf.data() + buf.size();
    for (std::size_t i = 0; i < n; ++i) {
      for (std::size_t k = 0; k < point_tokens; ++k) {
        while (p < end && std::isspace(static_cast<unsigned char>(*p))) ++p;
        MAVIS_CHECK_INPUT(p < end, "{}: truncated: point {} of {} is incomplete", file, i, n);
        auto r = std::from_chars(p, end, values[k]);
        if (r.ec == std::errc::invalid_argument) {
          // from_chars takes "nan"/"inf" but PCL also writes "-nan"; anything else is an error.
          if (end - p < 4 || std::string_view(p, 4) != "-nan") {
            const char* stop = p;
            while (stop < end && stop - p < 32 && !std::isspace(static_cast<unsigned char>(*stop))) ++stop;
            ThrowInput("{}: point {}: '{}' is not a number", file, i, std::string_view(p, stop - p));
          }
          values[k] = std::numeric_limits<double>::quiet_NaN();
          r.ptr = p + 4;
        }
        p = r.ptr;
      }
      for (const PcdField* f : wanted) {
        if (f) store(i, f, values[f->offset]);
      }
    }
  } else {
    std::string bytes;
    const unsigned char* base = nullptr;
    if (data == "binary") {
      base = reinterpret_cast<const unsigned char*>(buf.data() + pos);
    } else {
      MAVIS_CHECK_INPUT(remaining >= 8, "{}: truncated binary_compressed header", file);
      std::uint32_t compressed = 0, uncompressed = 0;
      std::memcpy(&compressed, buf.data() + pos, 4);
      std::memcpy(&uncompressed, buf.data() + pos + 4, 4);
      MAVIS_CHECK_INPUT(compressed <= remaining - 8, "{}: truncated: compressed block of {} bytes, file has {}", file,
                        compressed, remaining - 8);
      MAVIS_CHECK_INPUT(uncompressed == n * point_bytes, "{}: compressed data holds {} bytes, {} points need {}", file,
                        uncompressed, n, n * point_bytes);
      bytes.resize(uncompressed);
      MAVIS_CHECK_INPUT(LzfDecompress(reinterpret_cast<const unsigned char*>(buf.data() + pos + 8), compressed,
                                      reinterpret_cast<unsigned char*>(bytes.data()), uncompressed),
                        "{}: corrupt binary_compressed data", file);
      base = reinterpret_cast<const unsigned char*>(bytes.data());
    }
    for (const PcdField* f : wanted) {
      if (!f) continue;
      for (std::size_t i = 0; i < n; ++i) {
        // binary is point-major; binary_compressed stores each field's values back to back.
        const std::size_t at = data == "binary" ? i * point_bytes + f->offset : n * f->offset + i * f->size;
        store(i, f, DecodePcd(base + at, *f));
      }
    }
  }
  return cloud;
}

void WritePcdCloud(const fs::path& path, const LabelledCloud& cloud, bool binary) {
  const std::size_t n = cloud.size();
  std::string fields = "x y z", size = "4 4 4", type = "F F F", count = "1 1 1";
  if (cloud.has_labels()) fields += " label", size += " 4", type += " U", count += " 1";
  if (cloud.has_instances()) fields += " instance", size += " 4", type += " I", count += " 1";
  std::string out = fmt::format(
      "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {}\n"
      "HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {}\nDATA {}\n",
      fields, size, type, count, n, n, binary ? "binary" : "ascii");
  if (binary) {
    const std::size_t stride = 12 + (cloud.has_labels() ? 4 : 0) + (cloud.has_instances() ? 4 : 0);
    std::size_t at = out.size();
    out.resize(at + n * stride);
    for (std::size_t i = 0; i < n; ++i, at += stride) {
      std::memcpy(&out[at], cloud.points[i].data(), 12);
      std::size_t k = at + 12;
      if (cloud.has_labels()) {
        const std::uint32_t l = cloud.label[i];
        std::memcpy(&out[k], &l, 4);
        k += 4;
      }
      if (cloud.has_instances()) std::memcpy(&out[k], &cloud.instance[i], 4);
    }
  } else {
    auto it = std::back_inserter(out);
    for (std::size_t i = 0; i < n; ++i) {
      const Eigen::Vector3f& p = cloud.points[i];
      fmt::format_to(it, "{} {} {}", p.x(), p.y(), p.z());
      if (cloud.has_labels()) fmt::format_to(it, " {}", cloud.label[i]);
      if (cloud.has_instances()) fmt::format_to(it, " {}", cloud.instance[i]);
      out += '\n';
    }
  }
  WriteFileAtomic(path, out);
}

}  // namespace

void CheckCloudExtension(const fs::path& path) {
  const std::string ext = Extension(path);
  MAVIS_CHECK_INPUT(ext == ".ply" || ext == ".pcd", "{}: unknown point cloud extension '{}' (use .ply or .pcd)",
                    path.string(), ext);
}

LabelledCloud ReadCloud(const fs::path& path) {
  CheckCloudExtension(path);
  LabelledCloud cloud = Extension(path) == ".ply" ? ReadPlyCloud(path) : ReadPcdCloud(path);
  cloud.Check(path.string());
  return cloud;
}

void WriteCloud(const fs::path& path, const LabelledCloud& cloud, const CloudWriteOptions& options) {
  cloud.Check(path.string());
  CheckCloudExtension(path);
  if (Extension(path) == ".ply") WritePlyCloud(path, cloud, options.binary);
  else WritePcdCloud(path, cloud, options.binary);
}

}  // namespace mavis
