// SHA-256 through libsodium (crypto_hash_sha256, already a dependency of
// libzmq's CURVE): content hashes for the catalog and checksum verification
// of downloaded maps, content addressing of the cluster API. Thread-safe.
#pragma once

#include <sodium.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "common/status.h"

namespace mtc {

// Incremental hasher: Update() any number of times, then Final() once.
class Sha256 {
 public:
  Sha256();
  void Update(const void* data, size_t size);
  void Update(std::string_view bytes) { Update(bytes.data(), bytes.size()); }
  // Returns the 32-byte digest; the hasher must not be used afterwards.
  std::array<uint8_t, 32> Final();

 private:
  crypto_hash_sha256_state state_;
};

// Lower-case hex digest of `bytes` (as `sha256sum` prints it).
std::string Sha256Hex(std::string_view bytes);
// Lower-case hex of the hasher's digest (finalizes a copy: `hasher` may go on).
std::string Sha256Hex(const Sha256& hasher);

// Hex digest of a file's content, streamed. NotFound / DataLoss name the file.
StatusOr<std::string> Sha256File(const std::string& path);
// The same for an open file, from offset 0 (pread: the offset is not moved);
// `path` names it in errors.
StatusOr<std::string> Sha256Fd(int fd, const std::string& path);

}  // namespace mtc
