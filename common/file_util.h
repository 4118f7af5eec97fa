// Atomic file writes and whole-file reads.
#pragma once

#include <cstddef>
#include <string>

#include "common/status.h"

namespace mtc {

// Writes `bytes` to `path` atomically: a temp file in the same directory,
// fsync, then rename over `path`. On failure `path` is untouched and the temp
// file removed. Creates missing parent directories. Blocking; thread-safe
// for distinct paths.
Status WriteFileAtomic(const std::string& path, const std::string& bytes);

// Writes all of [data, data + size) to fd, EINTR retried: 0, or the errno
// of the write that failed.
int WriteAll(int fd, const char* data, size_t size);

// Reads the whole file. NotFound when missing, DataLoss on read errors.
StatusOr<std::string> ReadFile(const std::string& path);

}  // namespace mtc
