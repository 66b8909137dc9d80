// SHA-256 content hashes (OpenSSL) for cache keys and file identity, and base64 (OpenSSL) for
// bytes embedded in text files.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

namespace mavis {

class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;

  void Update(std::string_view bytes);
  std::string HexDigest();  // finalises; the object must not be updated afterwards

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

std::string Sha256Hex(std::string_view bytes);
// Hash of a file's bytes; of a folder, of its sorted relative paths and file hashes.
std::string Sha256OfPath(const std::filesystem::path& path);

// Standard base64 (RFC 4648, with padding, no line breaks), and back; Base64Decode throws
// InputError on text that is not base64.
std::string Base64(std::string_view bytes);
std::string Base64Decode(std::string_view text);

}  // namespace mavis
