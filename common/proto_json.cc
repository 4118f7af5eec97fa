#include "common/proto_json.h"

#include <google/protobuf/util/json_util.h>

#include "common/file_util.h"

namespace mtc {

std::string ToJson(const google::protobuf::Message& message, JsonStyle style) {
  google::protobuf::util::JsonPrintOptions opts;
  opts.add_whitespace = style.pretty;
  opts.preserve_proto_field_names = style.proto_names;
  opts.always_print_primitive_fields = style.all_fields;
  std::string out;
  auto st = google::protobuf::util::MessageToJsonString(message, &out, opts);
  MTC_CHECK(st.ok(), "MessageToJsonString failed: " + std::string(st.message()));
  return out;
}

Status FromJson(const std::string& json, google::protobuf::Message* message,
                const std::string& what, bool ignore_unknown) {
  google::protobuf::util::JsonParseOptions opts;
  opts.ignore_unknown_fields = ignore_unknown;
  auto st = google::protobuf::util::JsonStringToMessage(json, message, opts);
  if (!st.ok()) {
    return DataLoss(what + ": not a valid " + message->GetDescriptor()->full_name() + ": " +
                    std::string(st.message()));
  }
  return Status::Ok();
}

Status ReadJsonFile(const std::string& path, google::protobuf::Message* message,
                    bool ignore_unknown) {
  auto text = ReadFile(path);
  if (!text.ok()) return text.status();
  return FromJson(*text, message, path, ignore_unknown);
}

}  // namespace mtc
