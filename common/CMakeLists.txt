# mtc_common: infrastructure only — status, flags, logging, CRC-32, atomic
# files, protobuf JSON, SHA-256 (libsodium), the ZeroMQ transport and its
# security.
add_library(mtc_common STATIC
  status.cc log.cc flags.cc crc32.cc file_util.cc proto_json.cc transport.cc security.cc sha256.cc)
target_include_directories(mtc_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_common
  PUBLIC mtc_proto spdlog::spdlog PkgConfig::ZMQ PkgConfig::SODIUM Threads::Threads
  PRIVATE CLI11::CLI11 mtc_warnings)
target_include_directories(mtc_common PUBLIC ${CPPZMQ_INCLUDE_DIR})
