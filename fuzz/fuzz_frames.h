// Input format of the mtc fuzz targets: a sequence of frames, each
// [tag: 1 byte][length: 2 bytes, little endian][bytes: length], so that one
// input can be several messages in a row (Register, then Heartbeat, ...).
// A truncated last frame keeps what is there. Seeds are written in the same
// format by mtc-fuzz-seeds (fuzz/make_seeds.cc).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace mtc::fuzz {

struct Frame {
  uint8_t tag = 0;
  std::string bytes;
};

inline std::vector<Frame> SplitFrames(const uint8_t* data, size_t size) {
  std::vector<Frame> out;
  size_t i = 0;
  while (i < size && out.size() < 64) {
    Frame f;
    f.tag = data[i++];
    size_t n = 0;
    if (i + 2 <= size) {
      n = data[i] | (static_cast<size_t>(data[i + 1]) << 8);
      i += 2;
    }
    n = std::min(n, size - i);
    f.bytes.assign(reinterpret_cast<const char*>(data + i), n);
    i += n;
    out.push_back(std::move(f));
  }
  return out;
}

inline std::string JoinFrames(const std::vector<Frame>& frames) {
  std::string out;
  for (const auto& f : frames) {
    out.push_back(static_cast<char>(f.tag));
    out.push_back(static_cast<char>(f.bytes.size() & 0xff));
    out.push_back(static_cast<char>((f.bytes.size() >> 8) & 0xff));
    out += f.bytes;
  }
  return out;
}

}  // namespace mtc::fuzz
