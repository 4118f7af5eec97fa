// Round-trip tests for every message of proto/mtc/v1: each message type is
// filled, by reflection, with non-default values in every field (nested
// messages included), serialized, parsed back and compared field by field.
#include <google/protobuf/descriptor.h>
#include <google/protobuf/dynamic_message.h>
#include <google/protobuf/util/json_util.h>
#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

#include <memory>
#include <string>

#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/common.pb.h"
#include "mtc/v1/eval.pb.h"
#include "mtc/v1/jobs.pb.h"
#include "mtc/v1/learner.pb.h"
#include "mtc/v1/policy.pb.h"
#include "mtc/v1/rollout.pb.h"
#include "mtc/v1/scenario.pb.h"

namespace {

using google::protobuf::Descriptor;
using google::protobuf::FieldDescriptor;
using google::protobuf::Message;
using google::protobuf::Reflection;

// Sets every field of `msg` (recursively, to `depth`) to a value derived from
// `seed` that differs from the default. Oneofs: the last member set wins.
void Fill(Message* msg, int seed, int depth) {
  const Descriptor* d = msg->GetDescriptor();
  const Reflection* r = msg->GetReflection();
  for (int i = 0; i < d->field_count(); ++i) {
    const FieldDescriptor* f = d->field(i);
    int v = seed * 31 + i + 1;
    auto set_one = [&](bool repeated) {
      switch (f->cpp_type()) {
        case FieldDescriptor::CPPTYPE_INT32:
          repeated ? r->AddInt32(msg, f, -v) : r->SetInt32(msg, f, -v);
          break;
        case FieldDescriptor::CPPTYPE_INT64:
          repeated ? r->AddInt64(msg, f, -int64_t{v} * 1000000007LL)
                   : r->SetInt64(msg, f, -int64_t{v} * 1000000007LL);
          break;
        case FieldDescriptor::CPPTYPE_UINT32:
          repeated ? r->AddUInt32(msg, f, v) : r->SetUInt32(msg, f, v);
          break;
        case FieldDescriptor::CPPTYPE_UINT64:
          repeated ? r->AddUInt64(msg, f, uint64_t{v} << 40)
                   : r->SetUInt64(msg, f, uint64_t{v} << 40);
          break;
        case FieldDescriptor::CPPTYPE_DOUBLE:
          repeated ? r->AddDouble(msg, f, v + 0.25) : r->SetDouble(msg, f, v + 0.25);
          break;
        case FieldDescriptor::CPPTYPE_FLOAT:
          repeated ? r->AddFloat(msg, f, v - 0.5f) : r->SetFloat(msg, f, v - 0.5f);
          break;
        case FieldDescriptor::CPPTYPE_BOOL:
          repeated ? r->AddBool(msg, f, true) : r->SetBool(msg, f, true);
          break;
        case FieldDescriptor::CPPTYPE_ENUM: {
          const auto* e = f->enum_type();
          const auto* val = e->value(e->value_count() - 1);
          repeated ? r->AddEnum(msg, f, val) : r->SetEnum(msg, f, val);
          break;
        }
        case FieldDescriptor::CPPTYPE_STRING: {
          std::string s = f->type() == FieldDescriptor::TYPE_BYTES
                              ? std::string("\x00\xff\x01", 3) + std::to_string(v)
                              : "s" + std::to_string(v);
          repeated ? r->AddString(msg, f, s) : r->SetString(msg, f, s);
          break;
        }
        case FieldDescriptor::CPPTYPE_MESSAGE:
          if (depth > 0) {
            Message* sub = repeated ? r->AddMessage(msg, f) : r->MutableMessage(msg, f);
            Fill(sub, v, depth - 1);
          }
          break;
      }
    };
    if (f->is_repeated()) {
      set_one(true);
      set_one(true);
    } else {
      set_one(false);
    }
  }
}

// Every message type declared in the mtc.v1 files.
std::vector<const Descriptor*> AllMessages() {
  const google::protobuf::FileDescriptor* files[] = {
      mtc::v1::Envelope::descriptor()->file(),        mtc::v1::Scenario::descriptor()->file(),
      mtc::v1::TransitionBatch::descriptor()->file(), mtc::v1::PolicyWeights::descriptor()->file(),
      mtc::v1::Checkpoint::descriptor()->file(),      mtc::v1::EpisodeMetrics::descriptor()->file(),
      mtc::v1::TrainSpec::descriptor()->file(),       mtc::v1::Register::descriptor()->file(),
  };
  std::vector<const Descriptor*> out;
  for (const auto* file : files) {
    for (int i = 0; i < file->message_type_count(); ++i) out.push_back(file->message_type(i));
  }
  return out;
}

TEST(ProtoRoundTrip, EveryMessageSurvivesBinaryAndJson) {
  google::protobuf::DynamicMessageFactory factory;
  auto all = AllMessages();
  ASSERT_GE(all.size(), 40u) << "expected the full mtc.v1 contract";
  for (const Descriptor* d : all) {
    SCOPED_TRACE(d->full_name());
    std::unique_ptr<Message> a(factory.GetPrototype(d)->New());
    Fill(a.get(), 7, 3);
    std::string bytes;
    ASSERT_TRUE(a->SerializeToString(&bytes));
    if (d->field_count() > 0) EXPECT_FALSE(bytes.empty());
    std::unique_ptr<Message> b(factory.GetPrototype(d)->New());
    ASSERT_TRUE(b->ParseFromString(bytes));
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(*a, *b));

    std::string json;
    ASSERT_TRUE(google::protobuf::util::MessageToJsonString(*a, &json).ok());
    std::unique_ptr<Message> c(factory.GetPrototype(d)->New());
    ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(json, c.get()).ok()) << json;
    // JSON carries floats as decimal text; compare approximately.
    google::protobuf::util::MessageDifferencer diff;
    google::protobuf::util::DefaultFieldComparator cmp;
    cmp.set_float_comparison(google::protobuf::util::DefaultFieldComparator::APPROXIMATE);
    diff.set_field_comparator(&cmp);
    EXPECT_TRUE(diff.Compare(*a, *c)) << json;
  }
}

TEST(ProtoRoundTrip, FilledMessagesDifferFromDefaults) {
  // Guards the test above: Fill must really set fields, else equality is trivial.
  google::protobuf::DynamicMessageFactory factory;
  for (const Descriptor* d : AllMessages()) {
    if (d->field_count() == 0) continue;
    std::unique_ptr<Message> a(factory.GetPrototype(d)->New());
    Fill(a.get(), 3, 2);
    std::unique_ptr<Message> empty(factory.GetPrototype(d)->New());
    EXPECT_FALSE(google::protobuf::util::MessageDifferencer::Equals(*a, *empty)) << d->full_name();
  }
}

TEST(ProtoRoundTrip, TransitionBatchPackedLayout) {
  mtc::v1::TransitionBatch b;
  b.set_worker_id("w1");
  b.set_episode_id(9);
  b.set_policy_version(4);
  b.set_obs_dim(60);
  b.set_act_dim(1);
  for (int i = 0; i < 3 * 60; ++i) {
    b.add_obs(i * 0.01f);
    b.add_next_obs(-i * 0.01f);
  }
  for (int i = 0; i < 3; ++i) {
    b.add_action(i - 1.0f);
    b.add_reward(0.5f * i);
    b.add_done(i == 2);
    b.add_truncated(false);
  }
  std::string bytes = b.SerializeAsString();
  // Packed floats: 2 * 180 * 4 bytes of observations dominate the size.
  EXPECT_LT(bytes.size(), 2 * 180 * 4 + 100u);
  mtc::v1::TransitionBatch c;
  ASSERT_TRUE(c.ParseFromString(bytes));
  EXPECT_EQ(c.obs_size(), 180);
  EXPECT_FLOAT_EQ(c.next_obs(179), -1.79f);
  EXPECT_TRUE(c.done(2));
  EXPECT_EQ(c.policy_version(), 4u);
}

TEST(ProtoRoundTrip, SubmitJobOneofKeepsOneSpec) {
  mtc::v1::SubmitJob s;
  s.mutable_train()->set_name("t");
  s.mutable_eval()->set_name("e");  // replaces the train spec
  mtc::v1::SubmitJob t;
  ASSERT_TRUE(t.ParseFromString(s.SerializeAsString()));
  EXPECT_EQ(t.spec_case(), mtc::v1::SubmitJob::kEval);
  EXPECT_EQ(t.eval().name(), "e");
}

}  // namespace
