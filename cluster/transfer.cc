#include "cluster/transfer.h"

#include <chrono>

#include "common/file_util.h"
#include "common/sha256.h"

namespace mtc::cluster {

ChunkFetcher ServerFetcher(WorkContext& ctx, const std::string& job_id) {
  return [&ctx, job_id](const mtc::v1::ContentRef& ref, const mtc::v1::ContentFile& file,
                        uint64_t offset, uint32_t max_bytes) -> StatusOr<mtc::v1::ContentChunk> {
    mtc::v1::FetchContent req;
    req.set_job_id(job_id);
    req.set_kind(ref.kind());
    req.set_id(ref.id());
    req.set_file(file.name());
    req.set_offset(offset);
    req.set_max_bytes(max_bytes);
    mtc::v1::ContentChunk chunk;
    Status st = ctx.Call(req, &chunk);
    if (!st.ok()) {
      return Status(st.code(), "fetching " + ref.kind() + " " + ref.id() + " file " + file.name() +
                                   " at " + std::to_string(offset) + ": " + st.message());
    }
    return chunk;
  };
}

Status UploadFile(WorkContext& ctx, const std::string& job_id, const std::string& name,
                  const std::string& local_path, UploadStats* stats) {
  const auto t0 = std::chrono::steady_clock::now();
  auto data = ReadFile(local_path);
  if (!data.ok()) return data.status();
  const std::string sha = Sha256Hex(*data);
  uint64_t offset = 0;
  bool resumed = false;
  for (;;) {
    const uint64_t n = std::min<uint64_t>(ContentCache::kChunkBytes, data->size() - offset);
    mtc::v1::UploadArtifact u;
    u.set_job_id(job_id);
    u.set_name(name);
    u.set_offset(offset);
    u.set_data(data->substr(offset, n));
    u.set_total_size(data->size());
    u.set_sha256(sha);
    mtc::v1::UploadReply reply;
    Status st = ctx.Call(u, &reply);
    if (!st.ok()) {
      // A lost reply leaves the server a chunk ahead: start over once.
      if (!resumed && offset > 0) {
        resumed = true;
        offset = 0;
        continue;
      }
      return Status(st.code(), "uploading " + local_path + " as " + name + " at " +
                                   std::to_string(offset) + ": " + st.message());
    }
    offset += n;
    if (reply.complete()) break;
    if (offset >= data->size()) {
      return DataLoss("uploading " + local_path + " as " + name + ": the server holds " +
                      std::to_string(reply.received()) + " of " + std::to_string(data->size()) +
                      " bytes and did not keep the file");
    }
  }
  if (stats) {
    ++stats->files;
    stats->bytes += data->size();
    stats->seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  return Status::Ok();
}

}  // namespace mtc::cluster
