// What a SubmitJob must satisfy before it is stored (README "Bad input"):
// bounds on every field a client sets, the learner's memory estimate, a
// fine-tune's compatibility with its checkpoint, each evaluated policy's
// rules/observation/safety, and that the scenarios resolve. Each refusal is
// an InvalidArgument (or the resolver's/artifact's own code) naming the field.
// No sockets, no store writes; thread rules of the Artifacts it reads.
#pragma once

#include <functional>
#include <vector>

#include "common/status.h"
#include "mtc/v1/jobs.pb.h"
#include "mtc/v1/scenario.pb.h"
#include "server/artifacts.h"
#include "server/eval_plan.h"

namespace mtc::server {

// Resolves a selector against the scenario catalog. NotFound names a
// scenario id that is not in the catalog; an empty result is an error too.
using ScenarioResolver =
    std::function<StatusOr<std::vector<ResolvedScenario>>(const mtc::v1::ScenarioSelector&)>;

// Ok, or why the submission is refused (the first rule it breaks).
Status ValidateSubmit(const mtc::v1::SubmitJob& submit, const Artifacts& artifacts,
                      const ScenarioResolver& resolver);

// The phases, in the order ValidateSubmit applies them.
Status ValidateTrainSpec(const mtc::v1::TrainSpec& t, const Artifacts& artifacts,
                         const ScenarioResolver& resolver);
Status ValidateEvalSpec(const mtc::v1::EvalSpec& e, const Artifacts& artifacts,
                        const ScenarioResolver& resolver);
// Names of TrainSpec/EvalSpec.env (the worker checks the numbers again with
// the rest of the config).
Status ValidateEnvNames(const mtc::v1::EnvConfig& env);

}  // namespace mtc::server
