// `mtc-worker serve`: a pool member of mtc-server. Registers on the cluster
// API, heartbeats, and runs its assignments: TrainWork (the training loop
// against the learner named in the assignment) and EvalWork (evaluation
// episodes, one EvalResult per task). Runs until SIGINT/SIGTERM.
#pragma once

#include "mtc/v1/jobs.pb.h"
#include "worker/env.h"

namespace mtc::worker {

// mtc.v1.EnvConfig (zero fields = the paper's defaults) -> EnvConfig.
EnvConfig EnvConfigFromProto(const mtc::v1::EnvConfig& proto);

// Entry point of the subcommand; argv[1] is "serve". Returns the exit code.
int ServeMain(int argc, char** argv);

}  // namespace mtc::worker
