// `mtc results JOB`: a job's evaluation tables (Markdown, CSV or JSON),
// other eval jobs' episodes joined (--with), or paired differences from one
// method (--vs).
#include <iostream>

#include "client/commands.h"
#include "common/proto_json.h"
#include "report/eval_report.h"

namespace mtc::cli {

int Results(Client& client, const std::string& job_id, const std::string& format, bool per_scenario,
            const std::string& vs, const std::vector<std::string>& with) {
  mtc::v1::GetResults q;
  q.set_job_id(job_id);
  mtc::v1::GetResultsReply reply;
  auto st = client.Call(q, &reply, 30s);
  if (!st.ok()) return ExitFor(st);
  // --with: the episodes of further eval jobs join this one's (e.g. the
  // baselines run once, a policy later, on the same scenarios and seeds).
  for (const std::string& other : with) {
    mtc::v1::GetResults oq;
    oq.set_job_id(other);
    mtc::v1::GetResultsReply more;
    if (auto ost = client.Call(oq, &more, 30s); !ost.ok()) {
      std::cerr << "mtc: results --with " << Safe(other) << ": " << Safe(ost.message()) << "\n";
      return ExitFor(ost);
    }
    for (const auto& e : more.report().episodes()) *reply.mutable_report()->add_episodes() = e;
    if (more.report().partial()) {
      reply.mutable_report()->set_partial(true);
      reply.mutable_report()->set_partial_reason(
          reply.report().partial_reason() + (reply.report().partial_reason().empty() ? "" : "; ") +
          other + ": " + more.report().partial_reason());
    }
  }
  if (!with.empty()) mtc::FillRows(reply.mutable_report());
  // Not the final result: said on stderr whatever the format (the Markdown
  // says it too, JSON carries `partial`), so that a script sees it.
  if (reply.report().partial()) {
    std::cerr << "mtc: partial result: " << Safe(reply.report().partial_reason()) << "\n";
  }
  if (!vs.empty()) {
    const std::vector<mtc::v1::EpisodeMetrics> eps(reply.report().episodes().begin(),
                                                   reply.report().episodes().end());
    const auto metrics = mtc::TableMetrics();
    auto cells = mtc::PairedComparison(eps, vs, metrics);
    if (!cells.ok()) {
      std::cerr << "mtc: results " << Safe(job_id) << ": " << Safe(cells.status().message())
                << "\n";
      return kExitRefused;
    }
    if (format == "csv") {
      std::cout << mtc::FormatPairedCsv(*cells, vs, metrics);
    } else if (format == "json") {
      std::cout << mtc::FormatPairedJson(*cells, vs, metrics);
    } else {
      if (reply.report().partial()) {
        std::cout << "**Partial result**: " << Safe(reply.report().partial_reason()) << "\n\n";
      }
      std::cout << mtc::FormatPairedMarkdown(*cells, vs, metrics);
    }
    return 0;
  }
  if (format == "csv") {
    // --per-scenario: one line per episode instead of one per table row.
    std::cout << (per_scenario ? mtc::FormatEpisodesCsv(reply.report())
                               : mtc::FormatCsv(reply.report()));
  } else if (format == "json") {
    // The proto's field names (snake_case, as mtc-worker rollout), every field.
    mtc::v1::EvalReport report = reply.report();
    if (!per_scenario) report.clear_episodes();
    std::cout << mtc::ToJson(report, {.pretty = true, .proto_names = true, .all_fields = true,
                                      .int64_as_numbers = true})
              << "\n";
  } else {
    std::cout << mtc::FormatMarkdown(reply.report(), per_scenario);
  }
  return 0;
}

}  // namespace mtc::cli
