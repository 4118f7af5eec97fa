#include "client/cli.h"

#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <iostream>

#include "common/file_util.h"

namespace mtc::cli {

const char* const kUsage =
    "mtc <command> [options]\n\n"
    "commands:\n"
    "  submit train [options]     submit a training job (or --spec FILE.json: a TrainSpec)\n"
    "  submit eval [options]      submit an evaluation job (or --spec FILE.json: an EvalSpec)\n"
    "  list                       list jobs, newest first\n"
    "  status JOB                 show one job\n"
    "  watch JOB                  follow a job's progress until it ends\n"
    "  cancel JOB                 cancel a queued or running job\n"
    "  results JOB [--format md|csv|json] [--per-scenario] [--vs METHOD] [--with JOB,...]\n"
    "                                       evaluation tables\n"
    "  download JOB NAME [--out FILE]   fetch an artifact: policy, best, checkpoint, metrics, "
    "report\n"
    "  plot JOB [--out PNG]       draw a train job's metrics (gnuplot)\n"
    "  events JOB                 a job's progress events as CSV (for learning curves)\n"
    "  keygen --out BASE [--force]   write a CURVE key pair: BASE.key (secret, 0600) and\n"
    "                             BASE.pub (add it to the server's allow-list); prints the key\n\n"
    "A server that requires CURVE keys needs --curve-secret FILE (this client's BASE.key) and\n"
    "--curve-server-key KEY|FILE (the server's public key; default: $MTC_HOME/server.json).";

namespace {

std::string DefaultServer() {
  if (const char* s = std::getenv("MTC_SERVER")) return s;
  std::string home = std::getenv("MTC_HOME") ? std::getenv("MTC_HOME") : "./mtc-data";
  auto json = mtc::ReadFile(home + "/server.json");
  if (json.ok()) {
    auto pos = json->find("\"client\":\"");
    if (pos != std::string::npos) {
      auto start = pos + 10;
      return json->substr(start, json->find('"', start) - start);
    }
  }
  return "tcp://127.0.0.1:7700";
}

// The server's CURVE public key from $MTC_HOME/server.json ("" when none).
std::string DefaultServerKey() {
  std::string home = std::getenv("MTC_HOME") ? std::getenv("MTC_HOME") : "./mtc-data";
  auto json = mtc::ReadFile(home + "/server.json");
  if (!json.ok()) return "";
  const std::string tag = "\"curve_server_key\":\"";
  auto pos = json->find(tag);
  if (pos == std::string::npos) return "";
  auto start = pos + tag.size();
  return json->substr(start, json->find('"', start) - start);
}

// --curve-secret / --curve-server-key, the latter defaulting to the local
// server's key when this client has a key of its own.
void AddClientCurveFlags(mtc::Flags& f) {
  mtc::transport::AddCurveFlags(f, /*connects=*/true);
  if (std::getenv("MTC_CURVE_SERVER_KEY") == nullptr) {
    f.Add("curve-server-key", "",
          "the server's CURVE public key: 40 Z85 characters or its .pub file "
          "($MTC_CURVE_SERVER_KEY; default with --curve-secret: $MTC_HOME/server.json)");
  }
}


}  // namespace

void AddGlobalFlags(mtc::Flags& f) {
  f.Add("server", DefaultServer(), "client API endpoint of mtc-server (or $MTC_SERVER)");
  AddClientCurveFlags(f);
}


int ExitFor(const mtc::Status& st) {
  // The server's error code is already in the status code: "INVALID_ARGUMENT:
  // <message>", not "INVALID_ARGUMENT: ERROR_CODE_INVALID_ARGUMENT: <message>".
  std::string message = st.message();
  if (message.rfind("ERROR_CODE_", 0) == 0) {
    if (auto colon = message.find(": "); colon != std::string::npos) message = message.substr(colon + 2);
  }
  std::cerr << "mtc: " << mtc::StatusCodeName(st.code()) << ": " << message << "\n";
  return st.code() == mtc::StatusCode::kUnavailable ? kExitUnreachable : kExitRefused;
}

std::string StateName(mtc::v1::JobState s) {
  std::string n = mtc::v1::JobState_Name(s);
  n = n.substr(std::string("JOB_STATE_").size());
  for (auto& c : n) c = static_cast<char>(std::tolower(c));
  return n;
}

std::string Safe(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (unsigned char c : s) out += (c < 0x20 || c == 0x7f) ? '?' : static_cast<char>(c);
  return out;
}

void PrintJob(const mtc::v1::JobStatus& j) {
  std::cout << Safe(j.job_id()) << "  " << Safe(j.kind()) << "  " << StateName(j.state());
  if (!j.name().empty()) std::cout << "  '" << Safe(j.name()) << "'";
  std::cout << "  " << static_cast<int>(j.progress() * 100) << "%";
  if (!j.reason().empty()) std::cout << "  (" << Safe(j.reason()) << ")";
  if (j.metrics_rows_dropped() > 0) {
    std::cout << "  metrics.csv: " << j.metrics_rows_dropped() << " rows not written";
  }
  std::cout << "\n";
}

bool Terminal(mtc::v1::JobState s) {
  return s == mtc::v1::JOB_STATE_SUCCEEDED || s == mtc::v1::JOB_STATE_FAILED ||
         s == mtc::v1::JOB_STATE_CANCELLED;
}

mtc::transport::SocketSecurity CurveOrExit(const mtc::Flags& f) {
  auto sec = mtc::transport::CurveFromFlags(f, /*connects=*/true, DefaultServerKey());
  if (!sec.ok()) {
    std::cerr << "mtc: " << sec.status().ToString() << "\n";
    std::exit(kExitUsage);
  }
  return *sec;
}

std::string Duration(double s) {
  char buf[32];
  const long t = static_cast<long>(s + 0.5);
  if (t >= 3600) {
    std::snprintf(buf, sizeof(buf), "%ldh%02ldm", t / 3600, (t % 3600) / 60);
  } else if (t >= 60) {
    std::snprintf(buf, sizeof(buf), "%ldm%02lds", t / 60, t % 60);
  } else {
    std::snprintf(buf, sizeof(buf), "%lds", t);
  }
  return buf;
}

std::string Time(int64_t unix_ms) {
  if (unix_ms <= 0) return "-";
  const std::time_t t = static_cast<std::time_t>(unix_ms / 1000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%d %H:%M:%S UTC", &tm);
  return buf;
}

}  // namespace mtc::cli
