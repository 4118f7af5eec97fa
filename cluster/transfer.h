// The member side of content over the cluster API (issue 18): fetching the
// content of an assignment into the member's ContentCache, and a learner's
// upload of its artifacts to the server. Both run on the thread that runs
// the assignment (they use WorkContext's socket).
#pragma once

#include <string>

#include "cluster/content_cache.h"
#include "cluster/member_agent.h"
#include "common/status.h"

namespace mtc::cluster {

// FetchContent requests for `job_id` on ctx's socket.
ChunkFetcher ServerFetcher(WorkContext& ctx, const std::string& job_id);

// What an upload did (for the closing figures).
struct UploadStats {
  uint64_t files = 0;
  uint64_t bytes = 0;
  double seconds = 0;  // wall time spent uploading (the caller waits)
};

// Uploads the file at local_path as artifact `name` of job_id (see
// UploadArtifact), in chunks of ContentCache::kChunkBytes. A refused chunk
// that names the server's offset is resumed from there once; anything else
// is returned naming the file.
Status UploadFile(WorkContext& ctx, const std::string& job_id, const std::string& name,
                  const std::string& local_path, UploadStats* stats = nullptr);

}  // namespace mtc::cluster
