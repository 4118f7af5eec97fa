// `mtc-learner serve`: a pool member of mtc-server. Registers on the cluster
// API and runs LearnWork assignments: a LearnerService for the job (resumed
// from the assignment's checkpoint when given), its endpoints reported with
// LearnerReady, metrics and checkpoints with LearnerProgress, and the final
// policy and checkpoint written into the job's artifact directory.
#pragma once

namespace mtc::learner {

// Entry point of the subcommand; argv[1] is "serve". Returns the exit code.
int ServeMain(int argc, char** argv);

}  // namespace mtc::learner
