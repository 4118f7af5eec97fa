#include "common/sha256.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <vector>
#include <cstdio>
#include <cstring>

#include "common/status.h"

namespace mtc {

Sha256::Sha256() {
  static const int ready = sodium_init();  // once; 1 = already initialised
  MTC_CHECK(ready >= 0, "sodium_init failed");
  crypto_hash_sha256_init(&state_);
}

void Sha256::Update(const void* data, size_t size) {
  crypto_hash_sha256_update(&state_, static_cast<const unsigned char*>(data), size);
}

std::array<uint8_t, 32> Sha256::Final() {
  std::array<uint8_t, 32> out{};
  crypto_hash_sha256_final(&state_, out.data());
  return out;
}

namespace {
std::string ToHex(const std::array<uint8_t, 32>& digest) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string hex(64, '0');
  for (size_t i = 0; i < digest.size(); ++i) {
    hex[2 * i] = kHex[digest[i] >> 4];
    hex[2 * i + 1] = kHex[digest[i] & 0xf];
  }
  return hex;
}
}  // namespace

std::string Sha256Hex(const Sha256& hasher) {
  Sha256 copy = hasher;
  return ToHex(copy.Final());
}

std::string Sha256Hex(std::string_view bytes) {
  Sha256 hasher;
  hasher.Update(bytes);
  return ToHex(hasher.Final());
}

StatusOr<std::string> Sha256Fd(int fd, const std::string& path) {
  Sha256 hasher;
  std::vector<char> buf(1 << 16);
  for (off_t at = 0;;) {
    ssize_t n = ::pread(fd, buf.data(), buf.size(), at);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return DataLoss(path + ": read error: " + std::strerror(errno));
    if (n == 0) break;
    hasher.Update(buf.data(), static_cast<size_t>(n));
    at += n;
  }
  return ToHex(hasher.Final());
}

StatusOr<std::string> Sha256File(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return NotFound(path + ": no such file");
    return DataLoss(path + ": cannot open: " + std::strerror(errno));
  }
  auto sha = Sha256Fd(fd, path);
  ::close(fd);
  return sha;
}

}  // namespace mtc
