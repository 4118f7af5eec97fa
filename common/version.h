#pragma once

namespace mtc {
// mtc release version, printed by --version of every executable.
inline constexpr const char* kVersion = "0.1.0";
// Envelope protocol version (mtc.v1.ProtocolVersion.PROTOCOL_VERSION_CURRENT).
inline constexpr int kProtocolVersion = 1;
}  // namespace mtc
