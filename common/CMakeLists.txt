# mtc_common: status, flags, logging, atomic files, ZeroMQ transport.
add_library(mtc_common STATIC
  status.cc log.cc flags.cc crc32.cc file_util.cc transport.cc security.cc eval_report.cc
  member_agent.cc)
target_include_directories(mtc_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_common
  PUBLIC mtc_proto spdlog::spdlog PkgConfig::ZMQ Threads::Threads
  PRIVATE mtc_warnings)
target_include_directories(mtc_common PUBLIC ${CPPZMQ_INCLUDE_DIR})
