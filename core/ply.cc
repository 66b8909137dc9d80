#include "core/ply.h"

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>

#include "core/error.h"
#include "core/fs.h"

namespace mavis {
namespace {

struct TypeName {
  const char* name;
  PlyType type;
};
constexpr TypeName kTypeNames[] = {
    {"char", PlyType::kInt8},     {"uchar", PlyType::kUInt8},    {"short", PlyType::kInt16},
    {"ushort", PlyType::kUInt16}, {"int", PlyType::kInt32},      {"uint", PlyType::kUInt32},
    {"float", PlyType::kFloat32}, {"double", PlyType::kFloat64}, {"int8", PlyType::kInt8},
    {"uint8", PlyType::kUInt8},   {"int16", PlyType::kInt16},    {"uint16", PlyType::kUInt16},
    {"int32", PlyType::kInt32},   {"uint32", PlyType::kUInt32},  {"float32", PlyType::kFloat32},
    {"float64", PlyType::kFloat64}};

PlyType ParseType(const std::string& name, const std::string& where) {
  for (const auto& t : kTypeNames) {
    if (name == t.name) return t.type;
  }
  ThrowInput("{}: unknown PLY property type '{}'", where, name);
}

void Encode(double value, PlyType type, unsigned char* p) {
  auto put = [p](auto v) { std::memcpy(p, &v, sizeof(v)); };
  switch (type) {
    case PlyType::kInt8: put(static_cast<std::int8_t>(value)); break;
    case PlyType::kUInt8: put(static_cast<std::uint8_t>(value)); break;
    case PlyType::kInt16: put(static_cast<std::int16_t>(value)); break;
    case PlyType::kUInt16: put(static_cast<std::uint16_t>(value)); break;
    case PlyType::kInt32: put(static_cast<std::int32_t>(value)); break;
    case PlyType::kUInt32: put(static_cast<std::uint32_t>(value)); break;
    case PlyType::kFloat32: put(static_cast<float>(value)); break;
    case PlyType::kFloat64: put(value); break;
  }
}

// Whether an integer type holds `value` exactly (float types hold any parsed value).
bool Fits(double value, PlyType type) {
  switch (type) {
    case PlyType::kInt8: return IsWholeIn<std::int8_t>(value);
    case PlyType::kUInt8: return IsWholeIn<std::uint8_t>(value);
    case PlyType::kInt16: return IsWholeIn<std::int16_t>(value);
    case PlyType::kUInt16: return IsWholeIn<std::uint16_t>(value);
    case PlyType::kInt32: return IsWholeIn<std::int32_t>(value);
    case PlyType::kUInt32: return IsWholeIn<std::uint32_t>(value);
    case PlyType::kFloat32:
    case PlyType::kFloat64: return true;
  }
  return false;
}

// Reads the body from an in-memory buffer; every read is bounds-checked.
class BodyReader {
 public:
  BodyReader(const std::string& buffer, std::size_t pos, std::string file, PlyData::Format format)
      : buf_(buffer), pos_(pos), file_(std::move(file)), format_(format) {}

  std::size_t Remaining() const { return buf_.size() - pos_; }

  // Copies one binary value into `out` in little-endian order.
  void Binary(PlyType type, unsigned char* out, const PlyElement& element, std::size_t row) {
    const int size = std::min(8, PlyTypeSize(type));  // bounds `out`, a scratch of 8 bytes
    if (Remaining() < static_cast<std::size_t>(size)) Truncated(element, row);
    const char* src = buf_.data() + pos_;
    if (format_ == PlyData::Format::kBinaryBigEndian) {
      for (int i = 0; i < size; ++i) out[i] = static_cast<unsigned char>(src[size - 1 - i]);
    } else {
      std::memcpy(out, src, size);
    }
    pos_ += size;
  }

  double Ascii(PlyType type, const PlyElement& element, std::size_t row, const std::string& property) {
    while (pos_ < buf_.size() && std::isspace(static_cast<unsigned char>(buf_[pos_]))) ++pos_;
    if (pos_ >= buf_.size()) Truncated(element, row);
    const char* begin = buf_.data() + pos_;
    const char* end = buf_.data() + buf_.size();
    double value = 0;
    std::from_chars_result r{};
    if (type == PlyType::kFloat32 || type == PlyType::kFloat64) {
      r = std::from_chars(begin, end, value);
    } else {
      long long integer = 0;
      r = std::from_chars(begin, end, integer);
      value = static_cast<double>(integer);
    }
    if (r.ec != std::errc()) {
      const char* stop = begin;
      while (stop < end && !std::isspace(static_cast<unsigned char>(*stop))) ++stop;
      ThrowInput("{}: element '{}' row {} property '{}': cannot parse '{}' as {}", file_, element.name, row, property,
                 std::string(begin, std::min<std::size_t>(stop - begin, 40)), PlyTypeName(type));
    }
    // Text "300" in a uchar column would wrap to 44 when stored.
    if (!Fits(value, type)) {
      ThrowInput("{}: element '{}' row {} property '{}': value {} does not fit its type {}", file_, element.name, row,
                 property, value, PlyTypeName(type));
    }
    pos_ = static_cast<std::size_t>(r.ptr - buf_.data());
    return value;
  }

  [[noreturn]] void Truncated(const PlyElement& element, std::size_t row) const {
    ThrowInput("{}: element '{}' announces {} rows but the file ends in row {} (truncated or a lying header)", file_,
               element.name, element.count, row);
  }

 private:
  const std::string& buf_;
  std::size_t pos_;
  std::string file_;
  PlyData::Format format_;
};

}  // namespace

int PlyTypeSize(PlyType type) {
  switch (type) {
    case PlyType::kInt8:
    case PlyType::kUInt8: return 1;
    case PlyType::kInt16:
    case PlyType::kUInt16: return 2;
    case PlyType::kInt32:
    case PlyType::kUInt32:
    case PlyType::kFloat32: return 4;
    case PlyType::kFloat64: return 8;
  }
  return 1;
}

std::string PlyTypeName(PlyType type) {
  for (const auto& t : kTypeNames) {
    if (t.type == type) return t.name;
  }
  return "?";
}

double PlyDecode(const unsigned char* p, PlyType type) {
  auto get = [p](auto v) {
    std::memcpy(&v, p, sizeof(v));
    return static_cast<double>(v);
  };
  switch (type) {
    case PlyType::kInt8: return get(std::int8_t{});
    case PlyType::kUInt8: return get(std::uint8_t{});
    case PlyType::kInt16: return get(std::int16_t{});
    case PlyType::kUInt16: return get(std::uint16_t{});
    case PlyType::kInt32: return get(std::int32_t{});
    case PlyType::kUInt32: return get(std::uint32_t{});
    case PlyType::kFloat32: return get(float{});
    case PlyType::kFloat64: return get(double{});
  }
  return 0;
}

const PlyProperty* PlyElement::Find(const std::string& property) const {
  for (const auto& p : properties) {
    if (p.name == property) return &p;
  }
  return nullptr;
}

const PlyProperty& PlyElement::Require(const std::string& property) const {
  const PlyProperty* p = Find(property);
  MAVIS_CHECK_INPUT(p != nullptr, "PLY element '{}' has no property '{}'", name, property);
  return *p;
}

void PlyElement::ThrowWholeValue(const PlyProperty& property, std::size_t row, double value, long long min,
                                 long long max, const std::string& file) const {
  // A float is shown as written (2.7, not 2.700000047683716).
  const std::string shown =
      property.type == PlyType::kFloat32 ? fmt::format("{}", static_cast<float>(value)) : fmt::format("{}", value);
  ThrowInput("{}: element '{}' row {} property '{}' ({}): value {} must be a whole number in {}..{}", file, name, row,
             property.name, PlyTypeName(property.type), shown, min, max);
}

void PlyElement::Put(PlyProperty property, std::size_t rows) {
  if (properties.empty()) count = rows;
  MAVIS_CHECK_INPUT(rows == count, "PLY element '{}': property '{}' has {} rows, the element has {}", name,
                    property.name, rows, count);
  for (auto& p : properties) {
    if (p.name == property.name) {
      p = std::move(property);
      return;
    }
  }
  properties.push_back(std::move(property));
}

const PlyElement* PlyData::Find(const std::string& element) const {
  for (const auto& e : elements) {
    if (e.name == element) return &e;
  }
  return nullptr;
}

PlyElement* PlyData::Find(const std::string& element) {
  for (auto& e : elements) {
    if (e.name == element) return &e;
  }
  return nullptr;
}

const PlyElement& PlyData::Require(const std::string& element) const {
  const PlyElement* e = Find(element);
  MAVIS_CHECK_INPUT(e != nullptr, "PLY file has no element '{}'", element);
  return *e;
}

PlyElement& PlyData::Add(const std::string& element) {
  elements.push_back(PlyElement{element, 0, {}});
  return elements.back();
}

PlyData ReadPly(const std::filesystem::path& path) {
  const std::string file = path.string();
  const std::string buffer = ReadTextFile(path);
  PlyData data;
  // Header: lines up to "end_header".
  std::size_t pos = 0;
  auto next_line = [&]() -> std::string {
    MAVIS_CHECK_INPUT(pos < buffer.size(), "{}: PLY header ends without 'end_header'", file);
    const std::size_t end = buffer.find('\n', pos);
    MAVIS_CHECK_INPUT(end != std::string::npos, "{}: PLY header ends without 'end_header'", file);
    std::string line = buffer.substr(pos, end - pos);
    pos = end + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    return line;
  };
  MAVIS_CHECK_INPUT(buffer.compare(0, 3, "ply") == 0, "{}: not a PLY file (no 'ply' magic)", file);
  next_line();
  bool have_format = false;
  for (int line_no = 2;; ++line_no) {
    const std::string line = next_line();
    std::istringstream ss(line);
    std::string word;
    ss >> word;
    const std::string where = fmt::format("{} header line {}", file, line_no);
    if (word == "end_header") break;
    if (word.empty() || word == "obj_info") continue;
    if (word == "comment") {
      data.comments.push_back(line.size() > 8 ? line.substr(8) : "");
    } else if (word == "format") {
      std::string format, version;
      ss >> format >> version;
      if (format == "ascii") data.format = PlyData::Format::kAscii;
      else if (format == "binary_little_endian") data.format = PlyData::Format::kBinaryLittleEndian;
      else if (format == "binary_big_endian") data.format = PlyData::Format::kBinaryBigEndian;
      else ThrowInput("{}: unknown PLY format '{}'", where, format);
      have_format = true;
    } else if (word == "element") {
      std::string name;
      long long count = -1;
      ss >> name >> count;
      MAVIS_CHECK_INPUT(!name.empty() && count >= 0 && !ss.fail(), "{}: malformed element line '{}'", where, line);
      data.Add(name).count = static_cast<std::size_t>(count);
    } else if (word == "property") {
      MAVIS_CHECK_INPUT(!data.elements.empty(), "{}: property before any element", where);
      PlyProperty p;
      std::string type;
      ss >> type;
      if (type == "list") {
        std::string count_type, value_type;
        ss >> count_type >> value_type >> p.name;
        p.is_list = true;
        p.count_type = ParseType(count_type, where);
        p.type = ParseType(value_type, where);
        p.offsets.push_back(0);
      } else {
        ss >> p.name;
        p.type = ParseType(type, where);
      }
      MAVIS_CHECK_INPUT(!p.name.empty(), "{}: property without a name", where);
      data.elements.back().properties.push_back(std::move(p));
    } else {
      ThrowInput("{}: unexpected PLY header keyword '{}'", where, word);
    }
  }
  MAVIS_CHECK_INPUT(have_format, "{}: PLY header has no format line", file);

  BodyReader reader(buffer, pos, file, data.format);
  const bool ascii = data.format == PlyData::Format::kAscii;
  for (PlyElement& element : data.elements) {
    std::size_t row_size = 0;
    for (const auto& p : element.properties) {
      row_size += p.is_list ? PlyTypeSize(p.count_type) : PlyTypeSize(p.type);
    }
    // Check the announced count against the bytes left before allocating anything for it
    // (a row of nothing counts as a byte, so rows without properties cannot loop forever).
    const std::size_t min_row = ascii ? 2 * std::max<std::size_t>(1, element.properties.size())
                                      : std::max<std::size_t>(1, row_size);
    if (min_row > 0 && element.count > reader.Remaining() / min_row + (ascii ? 1 : 0)) {
      reader.Truncated(element, std::min(element.count, reader.Remaining() / min_row));
    }
    for (auto& p : element.properties) {
      if (!p.is_list) p.bytes.reserve(element.count * PlyTypeSize(p.type));
      else p.offsets.reserve(element.count + 1);
    }
    unsigned char scratch[8];
    for (std::size_t row = 0; row < element.count; ++row) {
      for (auto& p : element.properties) {
        std::size_t values = 1;
        if (p.is_list) {
          double n = 0;
          if (ascii) {
            n = reader.Ascii(p.count_type, element, row, p.name);
          } else {
            reader.Binary(p.count_type, scratch, element, row);
            n = PlyDecode(scratch, p.count_type);
          }
          MAVIS_CHECK_INPUT(n >= 0 && n < 1e6, "{}: element '{}' row {}: bad list length {}", file, element.name, row,
                            n);
          values = static_cast<std::size_t>(n);
          p.offsets.push_back(static_cast<std::uint32_t>(p.offsets.back() + values));
        }
        const int size = PlyTypeSize(p.type);
        for (std::size_t k = 0; k < values; ++k) {
          if (ascii) {
            Encode(reader.Ascii(p.type, element, row, p.name), p.type, scratch);
          } else {
            reader.Binary(p.type, scratch, element, row);
          }
          p.bytes.insert(p.bytes.end(), scratch, scratch + size);
        }
      }
    }
  }
  return data;
}

void WritePly(const std::filesystem::path& path, const PlyData& data) {
  const bool ascii = data.format == PlyData::Format::kAscii;
  std::string out = "ply\n";
  out += ascii ? "format ascii 1.0\n" : "format binary_little_endian 1.0\n";
  for (const auto& c : data.comments) out += "comment " + c + "\n";
  for (const auto& e : data.elements) {
    out += fmt::format("element {} {}\n", e.name, e.count);
    for (const auto& p : e.properties) {
      if (p.is_list) out += fmt::format("property list {} {} {}\n", PlyTypeName(p.count_type), PlyTypeName(p.type), p.name);
      else out += fmt::format("property {} {}\n", PlyTypeName(p.type), p.name);
      MAVIS_CHECK_INPUT(p.is_list ? p.offsets.size() == e.count + 1 : p.NumValues() == e.count,
                        "{}: element '{}' property '{}' does not have {} rows", path.string(), e.name, p.name, e.count);
    }
  }
  out += "end_header\n";
  for (const auto& e : data.elements) {
    for (std::size_t row = 0; row < e.count; ++row) {
      bool first = true;
      for (const auto& p : e.properties) {
        const int size = PlyTypeSize(p.type);
        std::size_t begin = row, end = row + 1;
        if (p.is_list) {
          begin = p.offsets[row];
          end = p.offsets[row + 1];
          if (ascii) {
            out += fmt::format("{}{}", first ? "" : " ", end - begin);
          } else {
            unsigned char scratch[8];
            Encode(static_cast<double>(end - begin), p.count_type, scratch);
            out.append(reinterpret_cast<const char*>(scratch), PlyTypeSize(p.count_type));
          }
          first = false;
        }
        for (std::size_t k = begin; k < end; ++k) {
          if (ascii) {
            const double v = PlyDecode(p.bytes.data() + k * size, p.type);
            // Shortest text that reads back to the same value.
            if (p.type == PlyType::kFloat32) out += fmt::format("{}{}", first ? "" : " ", static_cast<float>(v));
            else out += fmt::format("{}{}", first ? "" : " ", v);
          } else {
            out.append(reinterpret_cast<const char*>(p.bytes.data() + k * size), size);
          }
          first = false;
        }
      }
      if (ascii) out += '\n';
    }
  }
  WriteFileAtomic(path, out);
}

}  // namespace mavis
