#pragma once

#include <cstddef>
#include <cstdint>

namespace mtc {
// CRC-32 (IEEE 802.3, reflected, poly 0xEDB88320). Pure, thread-safe.
// Chain by passing the previous result as `crc`.
uint32_t Crc32(const void* data, size_t size, uint32_t crc = 0);
}  // namespace mtc
