// The commands of `mtc`, one group a file; main.cc's dispatch table names
// them with their flags.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "client/cli.h"

namespace mtc::cli {

// submit.cc: `mtc submit train|eval` (parses its own flags: argv[2] is the kind).
int Submit(int argc, char** argv);
// keygen.cc: `mtc keygen --out BASE`.
int Keygen(int argc, char** argv);

// watch.cc: `mtc watch JOB` and `mtc events JOB`.
struct WatchOptions {
  bool verbose = false;    // every event, one line each
  double interval_s = 10;  // not a terminal: a progress line this often
};
int Watch(Client& client, const std::string& job_id, const WatchOptions& opt = {});
int Events(Client& client, const std::string& job_id);

// status.cc: `mtc list`, `mtc status JOB`, `mtc cancel JOB`.
int List(Client& client, uint32_t limit);
int ShowStatus(Client& client, const std::string& job_id, bool details);
int Cancel(Client& client, const std::string& job_id);

// results.cc: `mtc results JOB`.
int Results(Client& client, const std::string& job_id, const std::string& format,
            bool per_scenario, const std::string& vs, const std::vector<std::string>& with);

// download.cc: `mtc download JOB NAME` and `mtc plot JOB`.
int Download(Client& client, const std::string& job_id, const std::string& name,
             const std::string& out);
int Plot(Client& client, const std::string& job_id, std::string out);

}  // namespace mtc::cli
