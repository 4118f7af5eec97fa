#include "common/proto_json.h"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/util/json_util.h>

#include <regex>
#include <set>

#include "common/file_util.h"

namespace mtc {
namespace {

// JSON names of the 64-bit integer fields of `d` and the messages it holds.
void Int64Names(const google::protobuf::Descriptor* d, bool proto_names, std::set<std::string>* out,
                std::set<const google::protobuf::Descriptor*>* seen) {
  if (!seen->insert(d).second) return;
  using FD = google::protobuf::FieldDescriptor;
  for (int i = 0; i < d->field_count(); ++i) {
    const FD* f = d->field(i);
    switch (f->cpp_type()) {
      case FD::CPPTYPE_INT64:
      case FD::CPPTYPE_UINT64:
        out->insert(proto_names ? f->name() : f->json_name());
        break;
      case FD::CPPTYPE_MESSAGE:
        Int64Names(f->message_type(), proto_names, out, seen);
        break;
      default:
        break;
    }
  }
}

std::string UnquoteInt64(const google::protobuf::Message& message, bool proto_names,
                         const std::string& json) {
  std::set<std::string> names;
  std::set<const google::protobuf::Descriptor*> seen;
  Int64Names(message.GetDescriptor(), proto_names, &names, &seen);
  if (names.empty()) return json;
  std::string alternatives;
  for (const auto& n : names) alternatives += (alternatives.empty() ? "" : "|") + n;
  // "name": "123" (also inside arrays: "name": ["1", "2"] is left as is).
  const std::regex re("\"(" + alternatives + ")\":( ?)\"(-?[0-9]+)\"");
  return std::regex_replace(json, re, "\"$1\":$2$3");
}

}  // namespace

std::string ToJson(const google::protobuf::Message& message, JsonStyle style) {
  google::protobuf::util::JsonPrintOptions opts;
  opts.add_whitespace = style.pretty;
  opts.preserve_proto_field_names = style.proto_names;
  opts.always_print_primitive_fields = style.all_fields;
  std::string out;
  auto st = google::protobuf::util::MessageToJsonString(message, &out, opts);
  MTC_CHECK(st.ok(), "MessageToJsonString failed: " + std::string(st.message()));
  if (style.int64_as_numbers) out = UnquoteInt64(message, style.proto_names, out);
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
