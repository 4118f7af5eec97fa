# Every third-party dependency, found once. All come from Debian 12 packages
# (deploy/setup.sh installs them).
find_package(Threads REQUIRED)
find_package(Protobuf REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)
pkg_check_modules(SODIUM REQUIRED IMPORTED_TARGET libsodium)
find_path(CPPZMQ_INCLUDE_DIR zmq.hpp REQUIRED)
find_package(spdlog REQUIRED)
# CLI11 (libcli11-dev, header-only): the command-line parser of every executable (common/flags).
find_package(CLI11 CONFIG REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(SQLite3 REQUIRED)
find_package(SUMO)
if(MTC_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
