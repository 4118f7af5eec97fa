// `mtc submit train|eval`: a TrainSpec or EvalSpec from flags (over an
// optional --spec JSON file), printed (--print-spec) or submitted, then
// optionally watched (--wait). Phases: flags, spec file, spec from flags,
// print or send.
#include <iostream>

#include "client/commands.h"
#include "common/file_util.h"
#include "common/proto_json.h"

namespace mtc::cli {

namespace {

void AddScenarioFlags(mtc::Flags& f, bool train) {
  f.Add("spec", "", "JSON file with a TrainSpec / EvalSpec; flags given override it");
  f.Add("name", "", "job name");
  f.Add("split", train ? "train" : "test", "scenario split: train, test or '' for any");
  f.Add("category", "", "intersection or roundabout (default: both)")
      .Choices({"intersection", "roundabout"});
  f.AddList("ids", "", "scenario ids (override split/category)");
  f.AddList("demands", "", "demand levels, veh/h (default: all)");
  f.Add("limit", "0", "use at most N scenarios (0 = all)");
  f.Add("workers", "0", "workers to use (0 = every idle worker)");
  f.Add("seed", "1", "seed");
  f.AddBool("wait", false, "watch the job until it ends; exit code tells how it ended");
}

void AddTrainFlags(mtc::Flags& f) {
  f.AddList("penetration", "1.0", "RV penetration; several: one drawn per episode");
  f.Add("max-updates", "0", "budget: SAC updates (0: none; at least one budget is required)");
  f.Add("max-env-steps", "0", "budget: environment steps, all workers (0: none)");
  f.Add("max-wall-s", "0", "budget: wall-clock seconds (0: none)");
  f.Add("checkpoint-every", "0", "checkpoint every N updates (0 = learner default)");
  f.Add("episode-steps", "0", "steps per training episode (0 = 1000)");
  f.Add("batch-size", "0", "SAC minibatch (0 = 256)");
  f.Add("replay-capacity", "0", "replay capacity (0 = 1e6 for training jobs)");
  f.AddList("hidden", "", "hidden layer sizes, e.g. 256,256");
  f.Add("eval-every", "0",
        "evaluate a policy snapshot every N updates on held-out scenarios (0 = never); "
        "the best one becomes job:<id>:best");
  f.Add("eval-split", "test", "periodic evaluation: scenario split");
  f.AddList("eval-ids", "", "periodic evaluation: scenario ids (override split)");
  f.AddList("eval-demands", "", "periodic evaluation: demand levels, veh/h");
  f.Add("init-from", "",
        "fine-tune: start from the newest checkpoint of an earlier train job, job:<id> "
        "(its networks and SAC settings; same observation)");
}

void AddEvalFlags(mtc::Flags& f) {
  f.AddList("methods", "notl,tl",
        "notl, tl, full-throttle, shielded-full-throttle, random, job:<id>[:best], or a policy file");
  f.AddList("penetrations", "0.4,0.5,0.6,0.7,0.8,0.9,1.0", "RV penetrations for policies");
  f.Add("repeats", "5", "episodes per scenario and penetration (seeds seed..seed+n-1)");
  f.Add("horizon", "3000", "steps per evaluation episode");
}

void AddEnvFlags(mtc::Flags& f, bool train) {
  f.Add("rules", "",
        "rule set: mtc (default: one speed mode, 7, for every vehicle; per-agent learning "
        "signal) or paper (the authors' code); an eval job defaults to its policy's")
      .Choices({"mtc", "paper"});
  f.Add("observation", "",
        "RV observation: paper (60 floats, default) or conflict (88: + ego and conflict "
        "features); an eval job defaults to each policy's")
      .Choices({"paper", "conflict"});
  f.Add("safety", "",
        "safety layer of the RVs: off (default) or shield (worker/shield.h); an eval job "
        "defaults to each policy's")
      .Choices({"off", "shield"});
  f.Add("shield-margin", "", "the shield's time gap at a conflict area, s (default 2; merges twice it)");
  // The paper's reward (reported always; the learning signal under rules paper).
  f.Add("reward-alpha", "", "reward weight of throughput (default 1)");
  f.Add("reward-beta", "", "reward weight of collisions (default 2)");
  f.Add("reward-gamma", "", "reward weight of waiting (default 5)");
  f.Add("wait-low", "", "waiting band W_l, s (default 20)");
  f.Add("wait-high", "", "waiting band W_h, s (default 30)");
  if (train) {
    f.Add("discount", "", "SAC discount gamma (default 0.99)");
    f.Add("lr", "", "SAC learning rate (default 3e-4)");
    f.Add("tau", "", "SAC target smoothing tau (default 5e-3)");
  }
  f.AddBool("print-spec", false,
            "print the spec these options make (JSON, every field; 0 or empty: the server's "
            "default) and exit: a template for --spec");
}

void FillSelector(const mtc::Flags& f, mtc::v1::ScenarioSelector* sel) {
  if (f.IsSet("split")) sel->set_split(f.Get("split"));
  if (f.IsSet("category")) sel->set_category(f.Get("category"));
  for (const auto& id : f.GetList("ids")) sel->add_ids(id);
  for (double d : f.GetNumbers("demands"))
    sel->add_demands(static_cast<uint32_t>(d));
  if (f.IsSet("limit")) sel->set_limit(static_cast<uint32_t>(f.GetInt("limit")));
}

void SetEnv(const mtc::Flags& f, mtc::v1::EnvConfig* env) {
  if (f.IsSet("rules")) env->set_rules(f.Get("rules"));
  if (f.IsSet("observation")) env->set_observation(f.Get("observation"));
  if (f.IsSet("safety")) env->set_safety(f.Get("safety"));
  if (f.IsSet("shield-margin")) env->set_shield_margin_s(f.GetDouble("shield-margin"));
  if (f.IsSet("reward-alpha")) env->set_reward_alpha(f.GetDouble("reward-alpha"));
  if (f.IsSet("reward-beta")) env->set_reward_beta(f.GetDouble("reward-beta"));
  if (f.IsSet("reward-gamma")) env->set_reward_gamma(f.GetDouble("reward-gamma"));
  if (f.IsSet("wait-low")) env->set_wait_low_s(f.GetDouble("wait-low"));
  if (f.IsSet("wait-high")) env->set_wait_high_s(f.GetDouble("wait-high"));
}

// The --spec file's JSON into `m` (nothing without one); false, said on
// stderr, when it does not parse.
bool ParseSpec(const mtc::Flags& f, const std::string& spec_json, google::protobuf::Message* m) {
  if (spec_json.empty()) return true;
  auto st = mtc::FromJson(spec_json, m, "--spec " + f.Get("spec"));
  if (!st.ok()) {
    std::cerr << "mtc: " << st.message() << "\n";
    return false;
  }
  return true;
}

// Whether the flags replace the spec file's scenario selector.
bool SelectorGiven(const mtc::Flags& f, const std::string& spec_json) {
  return spec_json.empty() || f.IsSet("split") || f.IsSet("category") || f.IsSet("ids") ||
         f.IsSet("demands") || f.IsSet("limit");
}

// The TrainSpec from the flags over the spec file's; false (said on stderr)
// when a count flag is negative.
bool TrainFromFlags(const mtc::Flags& f, const std::string& spec_json, mtc::v1::TrainSpec* t) {
  SetEnv(f, t->mutable_env());
  if (f.IsSet("name") || t->name().empty()) t->set_name(f.Get("name"));
  if (SelectorGiven(f, spec_json)) {
    t->clear_scenarios();
    FillSelector(f, t->mutable_scenarios());
  }
  if (spec_json.empty() || f.IsSet("penetration")) {
    t->clear_penetrations();
    for (double p : f.GetNumbers("penetration")) t->add_penetrations(p);
  }
  bool negative = false;
  auto set_u64 = [&](const char* flag, auto setter) {
    if (!(f.IsSet(flag) || spec_json.empty())) return;
    const int64_t v = f.GetInt(flag);
    if (v < 0) {
      std::cerr << "mtc: --" << flag << " must not be negative (got " << v << ")\n";
      negative = true;
      return;
    }
    setter(static_cast<uint64_t>(v));
  };
  set_u64("max-updates", [&](uint64_t v) { t->set_max_updates(v); });
  set_u64("max-env-steps", [&](uint64_t v) { t->set_max_env_steps(v); });
  if (f.IsSet("max-wall-s") || spec_json.empty()) t->set_max_wall_s(f.GetDouble("max-wall-s"));
  if (f.IsSet("init-from")) t->set_init_from(f.Get("init-from"));
  set_u64("workers", [&](uint64_t v) { t->set_workers(static_cast<uint32_t>(v)); });
  set_u64("seed", [&](uint64_t v) { t->set_seed(v); });
  set_u64("checkpoint-every",
          [&](uint64_t v) { t->set_checkpoint_every(static_cast<uint32_t>(v)); });
  set_u64("episode-steps", [&](uint64_t v) { t->set_episode_steps(static_cast<uint32_t>(v)); });
  if (f.GetInt("batch-size") > 0)
    t->mutable_sac()->set_batch_size(static_cast<uint32_t>(f.GetInt("batch-size")));
  if (f.GetInt("replay-capacity") > 0)
    t->mutable_sac()->set_replay_capacity(static_cast<uint64_t>(f.GetInt("replay-capacity")));
  set_u64("eval-every", [&](uint64_t v) { t->set_eval_every_updates(static_cast<uint32_t>(v)); });
  if (spec_json.empty() || f.IsSet("eval-split") || f.IsSet("eval-ids") ||
      f.IsSet("eval-demands")) {
    auto* es = t->mutable_eval_scenarios();
    es->Clear();
    es->set_split(f.Get("eval-split"));
    for (const auto& id : f.GetList("eval-ids")) es->add_ids(id);
    for (double d : f.GetNumbers("eval-demands"))
      es->add_demands(static_cast<uint32_t>(d));
  }
  if (!f.Get("hidden").empty()) {
    t->mutable_sac()->clear_hidden();
    for (double h : f.GetNumbers("hidden"))
      t->mutable_sac()->add_hidden(static_cast<uint32_t>(h));
  }
  if (f.IsSet("discount")) t->mutable_sac()->set_gamma(static_cast<float>(f.GetDouble("discount")));
  if (f.IsSet("lr")) t->mutable_sac()->set_lr(static_cast<float>(f.GetDouble("lr")));
  if (f.IsSet("tau")) t->mutable_sac()->set_tau(static_cast<float>(f.GetDouble("tau")));
  return !negative;
}

// The EvalSpec from the flags over the spec file's.
void EvalFromFlags(const mtc::Flags& f, const std::string& spec_json, mtc::v1::EvalSpec* e) {
  SetEnv(f, e->mutable_env());
  if (f.IsSet("name") || e->name().empty()) e->set_name(f.Get("name"));
  if (SelectorGiven(f, spec_json)) {
    e->clear_scenarios();
    FillSelector(f, e->mutable_scenarios());
  }
  if (spec_json.empty() || f.IsSet("methods")) {
    e->clear_methods();
    for (const auto& m : f.GetList("methods")) e->add_methods(m);
  }
  if (spec_json.empty() || f.IsSet("penetrations")) {
    e->clear_penetrations();
    for (double p : f.GetNumbers("penetrations")) e->add_penetrations(p);
  }
  if (spec_json.empty() || f.IsSet("repeats"))
    e->set_repeats(static_cast<uint32_t>(f.GetInt("repeats")));
  if (spec_json.empty() || f.IsSet("horizon"))
    e->set_horizon_steps(static_cast<uint32_t>(f.GetInt("horizon")));
  if (spec_json.empty() || f.IsSet("workers"))
    e->set_workers(static_cast<uint32_t>(f.GetInt("workers")));
  if (spec_json.empty() || f.IsSet("seed")) e->set_seed(static_cast<uint64_t>(f.GetInt("seed")));
}

// --print-spec: every field shown, the nested settings too.
int PrintSpec(mtc::v1::SubmitJob& submit, bool train) {
  google::protobuf::Message* spec = train ? static_cast<google::protobuf::Message*>(submit.mutable_train())
                                          : submit.mutable_eval();
  if (train) {
    submit.mutable_train()->mutable_sac();
    submit.mutable_train()->mutable_env();
    submit.mutable_train()->mutable_eval_scenarios();
  } else {
    submit.mutable_eval()->mutable_env();
  }
  std::cout << mtc::ToJson(*spec, {.pretty = true, .proto_names = true, .all_fields = true,
                                   .int64_as_numbers = true})
            << "\n";
  return 0;
}

}  // namespace

int Submit(int argc, char** argv) {
  if (argc < 3 || (std::string(argv[2]) != "train" && std::string(argv[2]) != "eval")) {
    std::cerr << "mtc: submit needs 'train' or 'eval'\n\nusage: " << kUsage << "\n";
    return kExitUsage;
  }
  const bool train = std::string(argv[2]) == "train";
  mtc::Flags f(std::string("mtc submit ") + argv[2], std::string("mtc submit ") + argv[2] + " [options]",
               train ? "Submits a training job (SAC on the selected catalog scenarios)."
                     : "Submits an evaluation job (methods x scenarios x penetrations x repeats).");
  AddGlobalFlags(f);
  AddScenarioFlags(f, train);
  train ? AddTrainFlags(f) : AddEvalFlags(f);
  AddEnvFlags(f, train);
  if (auto rc = f.Parse(argc, argv, 3)) return *rc;

  std::string spec_json;
  if (!f.Get("spec").empty()) {
    auto text = mtc::ReadFile(f.Get("spec"));
    if (!text.ok()) return ExitFor(text.status());
    spec_json = *text;
  }
  mtc::v1::SubmitJob submit;
  if (train) {
    if (!ParseSpec(f, spec_json, submit.mutable_train())) return kExitUsage;
    if (!TrainFromFlags(f, spec_json, submit.mutable_train())) return kExitUsage;
  } else {
    if (!ParseSpec(f, spec_json, submit.mutable_eval())) return kExitUsage;
    EvalFromFlags(f, spec_json, submit.mutable_eval());
  }
  if (f.GetBool("print-spec")) return PrintSpec(submit, train);
  Client client(f.Get("server"), CurveOrExit(f));
  mtc::v1::SubmitJobReply reply;
  auto st = client.Call(submit, &reply);
  if (!st.ok()) return ExitFor(st);
  std::cout << reply.job_id() << "\n";
  if (f.GetBool("wait")) return Watch(client, reply.job_id());
  return 0;
}

}  // namespace mtc::cli
