// SHA-256 (FIPS 180-4), own implementation: content hashes for the catalog
// and checksum verification of downloaded maps. Pure functions, thread-safe.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "common/status.h"

namespace mtc::scenarios {

// Incremental hasher: Update() any number of times, then Final() once.
class Sha256 {
 public:
  Sha256();
  void Update(const void* data, size_t size);
  void Update(std::string_view bytes) { Update(bytes.data(), bytes.size()); }
  // Returns the 32-byte digest; the hasher must not be used afterwards.
  std::array<uint8_t, 32> Final();

 private:
  void Compress(const uint8_t* block);
  std::array<uint32_t, 8> h_;
  std::array<uint8_t, 64> buffer_{};
  size_t buffered_ = 0;
  uint64_t total_bytes_ = 0;
};

// Lower-case hex digest of `bytes` (as `sha256sum` prints it).
std::string Sha256Hex(std::string_view bytes);

// Hex digest of a file's content, streamed. NotFound / DataLoss name the file.
StatusOr<std::string> Sha256File(const std::string& path);

}  // namespace mtc::scenarios
