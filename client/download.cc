// `mtc download JOB NAME` (an artifact, chunked) and `mtc plot JOB` (a
// train job's metrics.csv drawn with gnuplot).
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "client/commands.h"
#include "common/file_util.h"

namespace mtc::cli {

namespace {

// An artifact's bytes (chunked DownloadArtifact).
mtc::StatusOr<std::string> Fetch(Client& client, const std::string& job_id,
                                 const std::string& name) {
  std::string data;
  uint64_t total = 0;
  do {
    mtc::v1::DownloadArtifact q;
    q.set_job_id(job_id);
    q.set_name(name);
    q.set_offset(data.size());
    mtc::v1::DownloadArtifactReply reply;
    auto st = client.Call(q, &reply, 30s);
    if (!st.ok()) return st;
    data += reply.data();
    total = reply.total_size();
    if (reply.last()) break;
  } while (data.size() < total);
  return data;
}

}  // namespace

int Download(Client& client, const std::string& job_id, const std::string& name,
             const std::string& out) {
  auto data = Fetch(client, job_id, name);
  if (!data.ok()) return ExitFor(data.status());
  const char* ext = name == "report" ? ".md" : name == "metrics" ? ".csv" : ".pb";
  std::string path = out.empty() ? job_id + "-" + name + ext : out;
  auto st = mtc::WriteFileAtomic(path, *data);
  if (!st.ok()) return ExitFor(st);
  std::cout << path << " (" << data->size() << " bytes)\n";
  return 0;
}

namespace {

// Which series metrics.csv has rows of (gnuplot stops at a plot without any
// point).
struct Series {
  bool episode_int = false, episode_rb = false, learner = false, eval = false;
  bool any() const { return learner || episode_int || episode_rb || eval; }
};

Series SeriesOf(const std::string& data) {
  Series s;
  std::istringstream in(data);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("learner,", 0) == 0) s.learner = true;
    if (line.rfind("eval,", 0) == 0) s.eval = true;
    if (line.rfind("episode,", 0) == 0) {
      if (line.find(",intersection,") != std::string::npos) s.episode_int = true;
      if (line.find(",roundabout,") != std::string::npos) s.episode_rb = true;
    }
  }
  return s;
}

std::string When(const std::string& cond, const std::string& col) {
  return "(" + cond + " ? $" + col + " : 1/0)";
}

// Panel 1: the learning curve per category.
void EpisodePanel(std::ostringstream& g, const Series& s) {
  const std::string ep = "strcol(1) eq 'episode'";
  g << "set title 'training episodes: return per step'\nset xlabel 'environment steps'\n"
       "set ylabel 'global reward per step'\n";
  if (s.episode_int || s.episode_rb) {
    g << "plot ";
    if (s.episode_int)
      g << "f every ::1 using 5:" << When(ep + " && strcol(16) eq 'intersection'", "20")
        << " with points pt 7 ps 0.4 lc rgb '#4477aa' title 'intersection'";
    if (s.episode_int && s.episode_rb) g << ", ";
    if (s.episode_rb)
      g << "f every ::1 using 5:" << When(ep + " && strcol(16) eq 'roundabout'", "20")
        << " with points pt 7 ps 0.4 lc rgb '#ee6677' title 'roundabout'";
    g << "\n";
  } else {
    g << "set label 1 'no training episodes' at graph 0.3,0.5\nplot 0 notitle\nunset label 1\n";
  }
}

// Panels 2, 3: the learner.
void LearnerPanels(std::ostringstream& g, const Series& s) {
  const std::string ln = "strcol(1) eq 'learner'";
  if (s.learner) {
    g << "set title 'learner: updates per second'\nset xlabel 'wall time (min)'\n"
         "set ylabel 'updates/s'\n"
         "plot f every ::1 using ($3/60):" << When(ln, "6") << " with lines lc rgb '#228833' notitle\n";
    g << "set title 'learner: critic loss and alpha'\nset xlabel 'updates'\n"
         "set ylabel 'critic loss'\nset y2label 'alpha'\nset y2tics\n"
         "plot f every ::1 using 4:" << When(ln, "7") << " with lines lc rgb '#aa3377' title 'critic loss', "
         "f every ::1 using 4:" << When(ln, "9") << " axes x1y2 with lines lc rgb '#66ccee' title 'alpha'\n"
         "unset y2tics\nunset y2label\n";
  } else {
    g << "set label 1 'no learner reports' at graph 0.3,0.5\nplot 0 notitle\nplot 0 notitle\nunset label 1\n";
  }
}

// Panels 4-6: the periodic held-out evaluation beside TL.
void EvalPanels(std::ostringstream& g, const Series& s) {
  const std::string pol = "strcol(1) eq 'eval' && strcol(27) eq 'policy'";
  const std::string tl = "strcol(1) eq 'eval' && strcol(27) eq 'tl'";
  struct Panel {
    const char* title;
    const char* ylabel;
    const char* col;
  };
  for (const Panel& p : {Panel{"held-out evaluation: throughput", "throughput rate (x1e-3 per step)", "22"},
                         Panel{"held-out evaluation: average wait", "average wait (s)", "23"},
                         Panel{"held-out evaluation: collisions", "collisions per 1000 vehicles", "25"}}) {
    g << "set title '" << p.title << "'\nset xlabel 'updates'\nset ylabel '" << p.ylabel << "'\n";
    if (s.eval) {
      g << "plot f every ::1 using 4:" << When(pol, p.col)
        << " with linespoints pt 7 ps 0.6 lc rgb '#4477aa' title 'policy', "
           "f every ::1 using 4:" << When(tl, p.col) << " with linespoints pt 6 ps 0.8 dt 2 lc rgb '#999999' title 'TL'\n";
    } else {
      g << "set label 1 'no periodic evaluation (eval_every_updates 0)' at graph 0.1,0.5\n"
           "plot 0 notitle\nunset label 1\n";
    }
  }
}

// The gnuplot script drawing `csv` into `png`. Columns (server/artifacts.h
// kMetricsHeader): 1 kind, 3 wall_s, 4 updates, 5 env_steps, 6 updates_per_s,
// 7 critic_loss, 9 alpha, 16 category, 20 return_per_step, 22 throughput_e3,
// 23 avg_wait_s, 25 collisions_per_1000, 27 method.
std::string GnuplotScript(const std::string& job_id, const std::string& csv,
                          const std::string& png, const Series& s) {
  std::string title_id = Safe(job_id);
  for (auto& c : title_id) {
    if (c == '\'' || c == '"' || c == '\\') c = '_';
  }
  std::ostringstream g;
  g << "set datafile separator ','\n"
       "set terminal pngcairo size 1500,900 font ',10'\n"
       "set output '" << png << "'\n"
       "set key top left\nset grid\n"
       "set multiplot layout 2,3 title 'mtc job " << title_id << ": training metrics'\n"
       "f='" << csv << "'\n";
  EpisodePanel(g, s);
  LearnerPanels(g, s);
  EvalPanels(g, s);
  g << "unset multiplot\n";
  return g.str();
}

// Runs gnuplot on `gp` (in `dir`); false, said on stderr, when it made no PNG.
bool RunGnuplot(const std::string& dir, const std::string& gp, const std::string& png) {
  std::string gnuplot = std::getenv("MTC_GNUPLOT") ? std::getenv("MTC_GNUPLOT") : "gnuplot";
  const std::string cmd = gnuplot + " '" + gp + "' 2>'" + dir + "/gnuplot.err'";
  const int rc = std::system(cmd.c_str());
  std::error_code ec;
  if (rc == 0 && std::filesystem::is_regular_file(png, ec) &&
      std::filesystem::file_size(png, ec) != 0) {
    return true;
  }
  auto err = mtc::ReadFile(dir + "/gnuplot.err");
  const int code = rc == -1 ? -1 : WIFEXITED(rc) ? WEXITSTATUS(rc) : 128 + WTERMSIG(rc);
  std::cerr << "mtc plot: gnuplot failed ("
            << (code == -1 ? std::string("not run")
                           : code == 127 ? std::string("not installed: apt-get install gnuplot-nox")
                                         : "exit " + std::to_string(code))
            << "): " << (err.ok() ? err->substr(0, 500) : "") << "\n";
  return false;
}

}  // namespace

// `mtc plot JOB`: the job's metrics.csv drawn with gnuplot into one PNG:
// training episodes' return per step against environment steps (one series
// per category), learner updates/s against wall time, critic loss and
// alpha against updates, and the periodic held-out evaluation (throughput,
// wait, collisions per 1000 beside TL) against updates.
int Plot(Client& client, const std::string& job_id, std::string out) {
  auto data = Fetch(client, job_id, "metrics");
  if (!data.ok()) {
    if (data.status().code() == mtc::StatusCode::kNotFound) {
      std::cerr << "mtc plot: job " << Safe(job_id) << " has no metrics (" << data.status().message()
                << ")\n";
      return kExitRefused;
    }
    return ExitFor(data.status());
  }
  const Series series = SeriesOf(*data);
  if (!series.any()) {
    std::cerr << "mtc plot: job " << Safe(job_id) << " has no metrics rows yet\n";
    return kExitRefused;
  }
  if (out.empty()) out = job_id + "-metrics.png";
  char tmpl[] = "/tmp/mtc-plot-XXXXXX";
  if (!mkdtemp(tmpl)) {
    std::cerr << "mtc plot: cannot make a temporary directory\n";
    return kExitRefused;
  }
  const std::string dir = tmpl, csv = dir + "/metrics.csv", gp = dir + "/plot.gp",
                    png = dir + "/plot.png";
  struct Cleanup {
    std::string dir;
    ~Cleanup() {
      std::error_code ec;
      std::filesystem::remove_all(dir, ec);
    }
  } cleanup{dir};
  if (auto st = mtc::WriteFileAtomic(csv, *data); !st.ok()) return ExitFor(st);
  if (auto st = mtc::WriteFileAtomic(gp, GnuplotScript(job_id, csv, png, series)); !st.ok()) {
    return ExitFor(st);
  }
  if (!RunGnuplot(dir, gp, png)) return kExitRefused;
  auto bytes = mtc::ReadFile(png);
  if (!bytes.ok()) return ExitFor(bytes.status());
  if (auto st = mtc::WriteFileAtomic(out, *bytes); !st.ok()) return ExitFor(st);
  std::cout << out << " (" << bytes->size() << " bytes)\n";
  return 0;
}

}  // namespace mtc::cli
