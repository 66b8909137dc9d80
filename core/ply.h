// PLY files (ascii, binary little and big endian): any elements and properties, lists too.
#pragma once

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

namespace mavis {

enum class PlyType : std::uint8_t { kInt8, kUInt8, kInt16, kUInt16, kInt32, kUInt32, kFloat32, kFloat64 };

int PlyTypeSize(PlyType type);
std::string PlyTypeName(PlyType type);

template <typename T>
constexpr PlyType PlyTypeOf() {
  if constexpr (std::is_same_v<T, std::int8_t>) return PlyType::kInt8;
  else if constexpr (std::is_same_v<T, std::uint8_t>) return PlyType::kUInt8;
  else if constexpr (std::is_same_v<T, std::int16_t>) return PlyType::kInt16;
  else if constexpr (std::is_same_v<T, std::uint16_t>) return PlyType::kUInt16;
  else if constexpr (std::is_same_v<T, std::int32_t>) return PlyType::kInt32;
  else if constexpr (std::is_same_v<T, std::uint32_t>) return PlyType::kUInt32;
  else if constexpr (std::is_same_v<T, float>) return PlyType::kFloat32;
  else {
    static_assert(std::is_same_v<T, double>, "unsupported PLY value type");
    return PlyType::kFloat64;
  }
}

double PlyDecode(const unsigned char* p, PlyType type);

// Whether `value` is a whole number T can hold (false for NaN and infinities): the check before
// a label or id stored as float or as a wider integer is narrowed to T.
template <typename T>
constexpr bool IsWholeIn(double value) {
  static_assert(std::is_integral_v<T> && sizeof(T) <= 4, "the range limits must be exact doubles");
  return value >= static_cast<double>(std::numeric_limits<T>::min()) &&
         value <= static_cast<double>(std::numeric_limits<T>::max()) &&
         static_cast<double>(static_cast<T>(value)) == value;
}

// One property, stored column-wise in its own type so reading and writing are exact.
struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;
  bool is_list = false;
  PlyType count_type = PlyType::kUInt8;  // lists only
  std::vector<unsigned char> bytes;      // values, back to back
  std::vector<std::uint32_t> offsets;    // lists only: row i is values [offsets[i], offsets[i+1])

  std::size_t NumValues() const { return bytes.size() / PlyTypeSize(type); }
  template <typename T>
  T Value(std::size_t i) const {
    if (PlyTypeOf<T>() == type) {
      T v;
      std::memcpy(&v, bytes.data() + i * sizeof(T), sizeof(T));
      return v;
    }
    return static_cast<T>(PlyDecode(bytes.data() + i * PlyTypeSize(type), type));
  }
};

struct PlyElement {
  std::string name;
  std::size_t count = 0;
  std::vector<PlyProperty> properties;

  bool Has(const std::string& property) const { return Find(property) != nullptr; }
  const PlyProperty* Find(const std::string& property) const;
  // Throws InputError naming the element and property when it is missing.
  const PlyProperty& Require(const std::string& property) const;

  // A scalar property converted to T (one value per row).
  template <typename T>
  std::vector<T> Get(const std::string& property) const {
    const PlyProperty& p = Require(property);
    std::vector<T> out(p.NumValues());
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = p.Value<T>(i);
    return out;
  }
  // A scalar property of whole numbers (labels, ids) as the integer type T, whatever type the
  // file stores it in. Throws InputError naming `file`, the element, the property, the row and
  // the value when a value is not a whole number in T's range (so 300 or 2.7 is not read as a
  // uint8 44 or 2).
  template <typename T>
  std::vector<T> GetWhole(const std::string& property, const std::string& file) const;
  // Adds or replaces a scalar property stored as T; sets `count` on the first property.
  template <typename T>
  void Set(const std::string& property, const std::vector<T>& values) {
    PlyProperty p{property, PlyTypeOf<T>(), false, PlyType::kUInt8, {}, {}};
    p.bytes.resize(values.size() * sizeof(T));
    if (!values.empty()) std::memcpy(p.bytes.data(), values.data(), p.bytes.size());
    Put(std::move(p), values.size());
  }
  // Adds or replaces a list property (e.g. face vertex_indices).
  template <typename T>
  void SetList(const std::string& property, const std::vector<std::vector<T>>& rows,
               PlyType count_type = PlyType::kUInt8) {
    PlyProperty p{property, PlyTypeOf<T>(), true, count_type, {}, {0}};
    for (const auto& row : rows) {
      const std::size_t at = p.bytes.size();
      p.bytes.resize(at + row.size() * sizeof(T));
      if (!row.empty()) std::memcpy(p.bytes.data() + at, row.data(), row.size() * sizeof(T));
      p.offsets.push_back(static_cast<std::uint32_t>(p.offsets.back() + row.size()));
    }
    Put(std::move(p), rows.size());
  }
  template <typename T>
  std::vector<std::vector<T>> GetList(const std::string& property) const {
    const PlyProperty& p = Require(property);
    std::vector<std::vector<T>> rows(count);
    for (std::size_t i = 0; i < count && p.is_list; ++i) {
      for (std::uint32_t j = p.offsets[i]; j < p.offsets[i + 1]; ++j) rows[i].push_back(p.Value<T>(j));
    }
    return rows;
  }

 private:
  void Put(PlyProperty property, std::size_t rows);
  [[noreturn]] void ThrowWholeValue(const PlyProperty& property, std::size_t row, double value, long long min,
                                    long long max, const std::string& file) const;
};

template <typename T>
std::vector<T> PlyElement::GetWhole(const std::string& property, const std::string& file) const {
  const PlyProperty& p = Require(property);
  std::vector<T> out(p.NumValues());
  for (std::size_t i = 0; i < out.size(); ++i) {
    const double v = p.Value<double>(i);
    if (!IsWholeIn<T>(v)) {
      ThrowWholeValue(p, i, v, std::numeric_limits<T>::min(), std::numeric_limits<T>::max(), file);
    }
    out[i] = static_cast<T>(v);
  }
  return out;
}

struct PlyData {
  enum class Format { kAscii, kBinaryLittleEndian, kBinaryBigEndian };
  Format format = Format::kBinaryLittleEndian;
  std::vector<std::string> comments;
  std::vector<PlyElement> elements;

  const PlyElement* Find(const std::string& element) const;
  PlyElement* Find(const std::string& element);
  const PlyElement& Require(const std::string& element) const;
  PlyElement& Add(const std::string& element);
};

// Throws InputError naming the file on a malformed header, a count the body does not
// hold, or a value that does not parse.
PlyData ReadPly(const std::filesystem::path& path);
// Writes in data.format (big endian is written as little endian); atomic.
void WritePly(const std::filesystem::path& path, const PlyData& data);

}  // namespace mavis
