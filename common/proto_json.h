// Protobuf JSON, one way for every module: the catalog's *.json files, train
// and eval specs, scenario.json, rollout and results output. Thread-safe.
#pragma once

#include <google/protobuf/message.h>

#include <string>

#include "common/status.h"

namespace mtc {

struct JsonStyle {
  bool pretty = true;          // indented, one field per line
  bool proto_names = true;     // field names as in the .proto (else lowerCamelCase)
  bool all_fields = false;     // also fields at their default value
  // 64-bit integers as JSON numbers ("seed": 3) instead of protobuf's strings
  // ("seed": "3"); FromJson reads both. For output people and scripts read
  // (rollout metrics, results); exact up to 2^53 in most JSON readers.
  bool int64_as_numbers = false;
};

// The message as JSON (aborts only on a message protobuf cannot print).
std::string ToJson(const google::protobuf::Message& message, JsonStyle style = {});

// Parses `json` into *message. Unknown fields are refused unless
// `ignore_unknown`. DataLoss naming `what` (a path or a flag), the message
// type and protobuf's reason.
Status FromJson(const std::string& json, google::protobuf::Message* message,
                const std::string& what, bool ignore_unknown = false);

// ReadFile + FromJson (NotFound / DataLoss name the file).
Status ReadJsonFile(const std::string& path, google::protobuf::Message* message,
                    bool ignore_unknown = false);

}  // namespace mtc
