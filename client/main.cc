// mtc: thin client of mtc-server. Submits train and evaluation jobs, lists
// and watches them, fetches results and artifacts. This file is the
// dispatch: each command's positional arguments, flags and handler, in one
// table; the commands are in client/*.cc (client/README.md).
//
// Exit codes (client/cli.h): 0 success; 1 the job failed or was cancelled
// (watch, submit --wait); 2 usage error; 3 server unreachable; 4 request
// refused by the server (invalid spec, unknown job, ...).
#include <unistd.h>

#include <functional>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "client/commands.h"
#include "common/flags.h"

namespace {

using namespace mtc::cli;

// A command that takes JOB-style positional arguments and talks to the
// server: its usage, its flags beyond the global ones, and what it runs.
struct Command {
  const char* args;  // positional arguments
  size_t needs;      // how many
  const char* summary;
  std::function<void(mtc::Flags&)> flags;
  std::function<int(Client&, const mtc::Flags&, const std::vector<std::string>&)> run;
};

const std::map<std::string, Command>& Commands() {
  using Pos = std::vector<std::string>;
  static const std::map<std::string, Command> kCommands = {
      {"list",
       {"", 0, "Lists jobs, newest first.",
        [](mtc::Flags& f) { f.Add("limit", "50", "at most N jobs"); },
        [](Client& c, const mtc::Flags& f, const Pos&) {
          return List(c, static_cast<uint32_t>(f.GetInt("limit")));
        }}},
      {"status",
       {"JOB", 1, "Shows one job: kind, state, progress, reason.",
        [](mtc::Flags& f) {
          // Scripts read the one line (`mtc status JOB | awk '{print $3}'`): the
          // details are shown on a terminal, or when asked for.
          f.AddBool("details", isatty(STDOUT_FILENO) != 0,
                    "also times, spec, artifacts and the last periodic evaluation (default: on "
                    "on a terminal, off when piped)");
        },
        [](Client& c, const mtc::Flags& f, const Pos& pos) {
          return ShowStatus(c, pos[0], f.GetBool("details"));
        }}},
      {"cancel",
       {"JOB", 1, "Cancels a queued or running job.", nullptr,
        [](Client& c, const mtc::Flags&, const Pos& pos) { return Cancel(c, pos[0]); }}},
      {"watch",
       {"JOB", 1,
        "Follows a job until it ends: one progress line on a terminal, a line "
        "every --interval seconds otherwise; exit 0 when it succeeded, 1 when "
        "it failed or was cancelled.",
        [](mtc::Flags& f) {
          f.AddBool("verbose", false,
                    "print every event (each episode, learner report, lease refusal)");
          f.Add("interval", "10", "not a terminal: seconds between progress lines");
        },
        [](Client& c, const mtc::Flags& f, const Pos& pos) {
          WatchOptions opt;
          opt.verbose = f.GetBool("verbose");
          opt.interval_s = f.GetDouble("interval");
          return Watch(c, pos[0], opt);
        }}},
      {"results",
       {"JOB", 1,
        "Prints a job's evaluation tables (an eval job's Table III, a train "
        "job's periodic evaluations).",
        [](mtc::Flags& f) {
          f.Add("format", "md", "output format").Choices({"md", "csv", "json"});
          f.AddBool("per-scenario", false, "add the per-scenario table");
          f.Add("vs", "",
                "instead: each cell's difference from METHOD (e.g. tl) over the same scenario x "
                "seed episodes, with its paired 95 % interval; established only when it "
                "excludes zero");
          f.AddList("with", "",
                    "JOB[,JOB]: add the episodes of these eval jobs (one table, e.g. baselines "
                    "run once and a policy later on the same scenarios and seeds)");
        },
        [](Client& c, const mtc::Flags& f, const Pos& pos) {
          return Results(c, pos[0], f.Get("format"), f.GetBool("per-scenario"), f.Get("vs"),
                         f.GetList("with"));
        }}},
      {"events",
       {"JOB", 1, "Prints a job's progress events as CSV.", nullptr,
        [](Client& c, const mtc::Flags&, const Pos& pos) { return Events(c, pos[0]); }}},
      {"download",
       {"JOB NAME", 2,
        "Fetches an artifact: policy, best, checkpoint, metrics (train "
        "jobs: metrics.csv), report (eval jobs).",
        [](mtc::Flags& f) {
          f.Add("out", "", "output file (default: JOB-NAME.pb; .md for report, .csv for metrics)");
        },
        [](Client& c, const mtc::Flags& f, const Pos& pos) {
          return Download(c, pos[0], pos[1], f.Get("out"));
        }}},
      {"plot",
       {"JOB", 1,
        "Draws a train job's metrics (learning curve per category, learner "
        "rate and losses, periodic held-out evaluation beside TL) into a PNG "
        "with gnuplot.",
        [](mtc::Flags& f) { f.Add("out", "", "PNG file (default: JOB-metrics.png)"); },
        [](Client& c, const mtc::Flags& f, const Pos& pos) {
          return Plot(c, pos[0], f.Get("out"));
        }}},
  };
  return kCommands;
}

// Commands that parse their own arguments.
const std::map<std::string, int (*)(int, char**)> kOwnArgs = {{"submit", Submit},
                                                              {"keygen", Keygen}};

int Unknown(const std::string& cmd) {
  std::vector<std::string> names{"submit", "keygen"};
  for (const auto& [n, _] : Commands()) names.push_back(n);
  const std::string near = mtc::ClosestSpelling(cmd, names);
  std::cerr << "mtc: unknown command '" << Safe(cmd) << "'"
            << (near.empty() ? "" : " (did you mean '" + near + "'?)") << "\n\nusage: " << kUsage
            << "\n";
  return kExitUsage;
}

// `mtc --server URL list` -> `mtc list --server URL`: options before the
// command are moved after it (the ones that take a value keep it).
std::vector<char*> CommandFirst(int argc, char** argv) {
  std::vector<char*> out{argv[0]};
  std::vector<char*> leading;
  int i = 1;
  for (; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind("--", 0) != 0 || a == "--help" || a == "--version") break;
    leading.push_back(argv[i]);
    const bool takes_value = a.find('=') == std::string::npos &&
                             (a == "--server" || a == "--curve-secret" ||
                              a == "--curve-server-key" || a == "--log");
    if (takes_value && i + 1 < argc) leading.push_back(argv[++i]);
  }
  if (i < argc) out.push_back(argv[i++]);  // the command
  // A subcommand word stays second ("submit train").
  if (out.size() == 2 && std::string(out[1]) == "submit" && i < argc) out.push_back(argv[i++]);
  out.insert(out.end(), leading.begin(), leading.end());
  for (; i < argc; ++i) out.push_back(argv[i]);
  return out;
}

int Run(int argc, char** argv) {
  std::string cmd = argv[1];
  if (cmd == "--help" || cmd == "-h" || cmd == "help") {
    mtc::Flags f("mtc", kUsage, "Thin client of mtc-server. 'mtc COMMAND --help' shows a command's options.");
    AddGlobalFlags(f);
    std::cout << f.HelpText();
    return 0;
  }
  if (cmd == "--version") {
    mtc::Flags f("mtc", kUsage, "");
    char* args[] = {argv[0], argv[1]};
    return f.Parse(2, args).value_or(0);
  }
  if (auto own = kOwnArgs.find(cmd); own != kOwnArgs.end()) return own->second(argc, argv);
  auto it = Commands().find(cmd);
  if (it == Commands().end()) return Unknown(cmd);
  const Command& c = it->second;
  mtc::Flags f("mtc " + cmd,
               "mtc " + cmd + (c.args[0] ? std::string(" ") + c.args : "") + " [options]",
               c.summary);
  AddGlobalFlags(f);
  if (c.flags) c.flags(f);
  if (auto rc = f.Parse(argc, argv, 2)) return *rc;
  const auto& pos = f.positional();
  if (pos.size() != c.needs) {
    std::cerr << "mtc " << cmd << ": "
              << (pos.size() < c.needs
                      ? std::string("needs ") + c.args
                      : "takes " + std::to_string(c.needs) + " argument(s), got " +
                            std::to_string(pos.size()))
              << "\n(usage: mtc " << cmd << " " << c.args << " [options])\n";
    return kExitUsage;
  }
  Client client(f.Get("server"), CurveOrExit(f));
  return c.run(client, f, pos);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: " << kUsage << "\n";
    return kExitUsage;
  }
  std::vector<char*> args = CommandFirst(argc, argv);
  if (args.size() < 2) {
    std::cerr << "mtc: no command\n\nusage: " << kUsage << "\n";
    return kExitUsage;
  }
  return Run(static_cast<int>(args.size()), args.data());
}
