#include "common/flags.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>

#include "common/log.h"
#include "common/version.h"

namespace mtc {

std::vector<std::string> SplitList(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string item; std::getline(ss, item, ',');) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

namespace {

// Optimal string alignment distance: insertions, deletions, substitutions
// and swaps of neighbours ("lsit" is one from "list").
size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<std::vector<size_t>> d(a.size() + 1, std::vector<size_t>(b.size() + 1));
  for (size_t i = 0; i <= a.size(); ++i) d[i][0] = i;
  for (size_t j = 0; j <= b.size(); ++j) d[0][j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    for (size_t j = 1; j <= b.size(); ++j) {
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1,
                          d[i - 1][j - 1] + (a[i - 1] != b[j - 1])});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) {
        d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
      }
    }
  }
  return d[a.size()][b.size()];
}

std::string Join(const std::vector<std::string>& v, const char* sep) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : sep) + s;
  return out;
}

}  // namespace

std::string ClosestSpelling(const std::string& word, const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_d = std::max<size_t>(1, word.size() / 4) + 1;
  for (const auto& c : candidates) {
    size_t d = EditDistance(word, c);
    // A prefix of a longer option ("--scen" for "--scenario") counts as close.
    if (c.size() > word.size() && word.size() >= 3 && c.compare(0, word.size(), word) == 0) d = 1;
    if (d < best_d) {
      best_d = d;
      best = c;
    }
  }
  return best;
}

Flags::Flags(std::string program, std::string usage, std::string summary)
    : program_(std::move(program)), usage_(std::move(usage)), summary_(std::move(summary)) {
  Add("log", "", "log level: trace|debug|info|warn|error|off (default: $MTC_LOG or info)");
}

Flags::~Flags() = default;

Flags::Spec& Flags::Named(const std::string& name) {
  const std::string& n = name.empty() ? order_.back() : name;
  auto it = specs_.find(n);
  if (it == specs_.end()) {
    std::fprintf(stderr, "%s: internal error: undeclared flag --%s\n", program_.c_str(),
                 n.c_str());
    std::exit(2);
  }
  return it->second;
}

Flags& Flags::Add(const std::string& name, const std::string& default_value,
                  const std::string& help) {
  if (!specs_.count(name)) order_.push_back(name);
  Spec s;
  s.value = s.default_value = default_value;
  s.help = help;
  specs_[name] = std::move(s);
  return *this;
}

Flags& Flags::AddBool(const std::string& name, bool default_value, const std::string& help) {
  Add(name, default_value ? "true" : "false", help);
  specs_[name].is_bool = true;
  return *this;
}

Flags& Flags::AddList(const std::string& name, const std::string& default_value,
                      const std::string& help) {
  Add(name, default_value, help);
  Spec& s = specs_[name];
  s.is_list = true;
  s.items = SplitList(default_value);
  return *this;
}

Flags& Flags::Required(const std::string& name) {
  Named(name).required = true;
  return *this;
}

Flags& Flags::Choices(const std::vector<std::string>& choices, const std::string& name) {
  Named(name).choices = choices;
  return *this;
}

Flags& Flags::Env(const std::string& var, const std::string& name) {
  Named(name).env = var;
  return *this;
}

Flags& Flags::EnableConfig() {
  config_ = true;
  return *this;
}

std::string Flags::HelpText() const {
  std::ostringstream os;
  os << "usage: " << usage_ << "\n\n" << summary_ << "\n\noptions:\n";
  auto line = [&os](const std::string& lhs, const std::string& rhs) {
    os << lhs;
    if (lhs.size() < 28)
      os << std::string(28 - lhs.size(), ' ');
    else
      os << "\n" << std::string(28, ' ');
    os << rhs << "\n";
  };
  for (const auto& name : order_) {
    const Spec& s = specs_.at(name);
    std::string lhs = "  --" + name;
    if (s.is_bool) {
      lhs += ", --no-" + name;
    } else if (!s.choices.empty() && s.choices.size() <= 6) {
      lhs += " " + Join(s.choices, "|");
    } else {
      lhs += s.is_list ? " LIST" : " VALUE";
    }
    std::string rhs = s.help;
    if (!s.choices.empty() && s.choices.size() > 6) rhs += " (one of " + Join(s.choices, ", ") + ")";
    if (s.is_list) rhs += " (comma list, or repeat the option)";
    if (!s.env.empty() && rhs.find("$" + s.env) == std::string::npos) rhs += " (or $" + s.env + ")";
    if (s.required) {
      rhs += " (required)";
    } else if (s.is_bool) {
      rhs += std::string(" (default: ") + (s.default_value == "true" ? "on" : "off") + ")";
    } else if (!s.default_value.empty()) {
      rhs += " (default: " + s.default_value + ")";
    }
    line(lhs, rhs);
  }
  if (config_) line("  --config FILE", "read options from FILE: `name = value` lines, the long names");
  line("  --help", "print this help and exit");
  line("  --version", "print the version and exit");
  return os.str();
}

int Flags::UsageError(const std::string& message) const {
  std::cerr << program_ << ": " << message << "\n(usage: " << usage_ << "; --help lists the options)\n";
  return 2;
}

// --help and --version anywhere before "--" answer at once.
std::optional<int> Flags::HelpOrVersion(int argc, char** argv, int first) const {
  for (int i = first; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--") break;
    if (a == "--help" || a == "-h") {
      std::cout << HelpText();
      return 0;
    }
    if (a == "--version") {
      std::cout << program_ << " " << kVersion << " (protocol v" << kProtocolVersion << ")\n";
      return 0;
    }
  }
  return std::nullopt;
}

// The arguments CLI11 sees: --config FILE's lines first (so that the
// command line, later, wins: scalars take the last value), and an empty
// value given as `--name=` (or a list of only commas) as its own argument
// (CLI11 would take the next argument as the value).
std::optional<int> Flags::Words(std::vector<std::string> given,
                                std::vector<std::string>* words) const {
  if (config_) {
    for (size_t i = 0; i < given.size(); ++i) {
      std::string file;
      if (given[i] == "--") break;
      if (given[i] == "--config" && i + 1 < given.size()) {
        file = given[i + 1];
        given.erase(given.begin() + static_cast<long>(i), given.begin() + static_cast<long>(i) + 2);
      } else if (given[i].rfind("--config=", 0) == 0) {
        file = given[i].substr(9);
        given.erase(given.begin() + static_cast<long>(i));
      } else {
        continue;
      }
      --i;
      if (auto rc = ReadConfig(file, words)) return rc;
    }
  }
  for (size_t i = 0; i < given.size(); ++i) {
    const std::string& a = given[i];
    if (a == "--") {
      words->insert(words->end(), given.begin() + static_cast<long>(i), given.end());
      break;
    }
    const auto eq = a.find('=');
    if (a.rfind("--", 0) == 0 && eq != std::string::npos) {
      auto it = specs_.find(a.substr(2, eq - 2));
      const std::string value = a.substr(eq + 1);
      if (it != specs_.end() && !it->second.is_bool &&
          value.find_first_not_of(',') == std::string::npos) {
        words->push_back(a.substr(0, eq));
        words->push_back("");
        continue;
      }
    }
    words->push_back(a);
  }
  return std::nullopt;
}

// One --config FILE: its `name = value` lines as arguments.
std::optional<int> Flags::ReadConfig(const std::string& file,
                                     std::vector<std::string>* words) const {
  std::ifstream in(file);
  if (!in) return UsageError("--config " + file + ": cannot read it");
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    auto trim = [](std::string t) {
      const auto b = t.find_first_not_of(" \t\r"), e = t.find_last_not_of(" \t\r");
      return b == std::string::npos ? std::string() : t.substr(b, e - b + 1);
    };
    line = trim(line);
    if (line.empty() || line[0] == '#' || line[0] == ';' || line[0] == '[') continue;
    const auto eq = line.find('=');
    if (eq == std::string::npos) {
      return UsageError("--config " + file + ":" + std::to_string(n) + ": want `name = value`");
    }
    const std::string key = trim(line.substr(0, eq));
    std::string value = trim(line.substr(eq + 1));
    if (value.size() >= 2 && (value.front() == '"' || value.front() == '\'') &&
        value.back() == value.front()) {
      value = value.substr(1, value.size() - 2);
    }
    auto it = specs_.find(key);
    if (it == specs_.end()) {
      std::vector<std::string> known(order_.begin(), order_.end());
      const std::string near = ClosestSpelling(key, known);
      return UsageError("--config " + file + ":" + std::to_string(n) + ": unknown option '" + key +
                        "'" + (near.empty() ? "" : " (did you mean '" + near + "'?)"));
    }
    if (it->second.is_bool) {
      words->push_back("--" + key + "=" + value);
    } else {
      words->push_back("--" + key);
      words->push_back(value);
    }
  }
  return std::nullopt;
}

// The usage error for CLI11's extras: the first one, with the closest option.
int Flags::UnknownOption(const std::vector<std::string>& extras) const {
  std::string bad = extras.empty() ? "?" : extras.front();
  std::string word = bad.substr(0, bad.find('='));
  while (!word.empty() && word[0] == '-') word.erase(0, 1);
  std::vector<std::string> known{"help", "version"};
  for (const auto& name : order_) {
    known.push_back(name);
    if (specs_.at(name).is_bool) known.push_back("no-" + name);
  }
  if (config_) known.push_back("config");
  const std::string near = ClosestSpelling(word, known);
  return UsageError("unknown option " + bad +
                    (near.empty() ? "" : " (did you mean --" + near + "?)"));
}

// A parsed option's value (bool and list options from what CLI11 filled
// in), checked against its choices.
std::optional<int> Flags::Settle(const std::string& name, bool set) {
  Spec& s = specs_[name];
  s.set = set;
  if (s.is_bool) {
    s.value = s.flag_value ? "true" : "false";
  } else if (s.is_list) {
    std::vector<std::string> items;
    for (const auto& it : s.items) {
      for (auto& part : SplitList(it)) items.push_back(part);
    }
    s.items = s.set ? items : SplitList(s.default_value);
    s.value = Join(s.items, ",");
  }
  if (!s.choices.empty()) {
    const std::vector<std::string> values = s.is_list ? s.items : std::vector<std::string>{s.value};
    for (const auto& v : values) {
      // Empty: "not set" (a spec's value or the server's default stands).
      if (v.empty() || std::find(s.choices.begin(), s.choices.end(), v) != s.choices.end())
        continue;
      const std::string near = ClosestSpelling(v, s.choices);
      return UsageError("--" + name + ": '" + v + "' is not one of " + Join(s.choices, "|") +
                        (near.empty() ? "" : " (did you mean '" + near + "'?)"));
    }
  }
  return std::nullopt;
}

// Phases: HelpOrVersion, the options declared to CLI11, the Words it
// parses, its errors as usage errors (UnknownOption), Settle each value.
std::optional<int> Flags::Parse(int argc, char** argv, int first) {
  if (auto rc = HelpOrVersion(argc, argv, first)) return rc;
  CLI::App app{summary_, program_};
  app.set_help_flag();  // ours, above
  app.allow_extras(false);
  std::map<std::string, CLI::Option*> options;
  for (const auto& name : order_) {
    Spec& s = specs_[name];
    CLI::Option* o = nullptr;
    if (s.is_bool) {
      s.flag_value = s.default_value == "true";
      o = app.add_flag("--" + name + ",!--no-" + name, s.flag_value, s.help);
    } else if (s.is_list) {
      s.items.clear();
      o = app.add_option("--" + name, s.items, s.help)->delimiter(',')->allow_extra_args(false);
    } else {
      // Given twice, the last one counts (a wrapper's defaults, then the user's).
      o = app.add_option("--" + name, s.value, s.help)
              ->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
    }
    if (!s.env.empty()) o->envname(s.env);
    if (s.required) o->required();
    options[name] = o;
  }
  std::vector<std::string> positional;
  app.add_option("mtc-positional-arguments", positional);
  std::vector<std::string> words;
  if (auto rc = Words(std::vector<std::string>(argv + first, argv + argc), &words)) return rc;
  std::vector<const char*> args{program_.c_str()};
  for (const auto& w : words) args.push_back(w.c_str());
  try {
    app.parse(static_cast<int>(args.size()), args.data());
  } catch (const CLI::ExtrasError&) {
    return UnknownOption(app.remaining());
  } catch (const CLI::ArgumentMismatch& e) {
    const std::string what = e.what();
    if (what.find("missing") == std::string::npos) return UsageError(what);
    return UsageError(what.substr(0, what.find(':')) + " needs a value");
  } catch (const CLI::RequiredError& e) {
    return UsageError(std::string("missing a required option: ") + e.what());
  } catch (const CLI::ParseError& e) {
    return UsageError(e.what());
  }
  positional_ = positional;
  for (const auto& name : order_) {
    if (auto rc = Settle(name, options[name]->count() > 0)) return rc;
  }
  InitLogging(Get("log"));
  return std::nullopt;
}

std::string Flags::Get(const std::string& name) const {
  auto it = specs_.find(name);
  if (it == specs_.end()) {
    std::fprintf(stderr, "%s: internal error: undeclared flag --%s\n", program_.c_str(),
                 name.c_str());
    std::exit(2);
  }
  return it->second.value;
}

double Flags::GetDouble(const std::string& name) const {
  std::string v = Get(name);
  char* end = nullptr;
  double d = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0') {
    std::fprintf(stderr, "%s: --%s expects a number, got '%s'\n", program_.c_str(), name.c_str(),
                 v.c_str());
    std::exit(2);
  }
  return d;
}

int64_t Flags::GetInt(const std::string& name) const {
  std::string v = Get(name);
  char* end = nullptr;
  errno = 0;
  long long n = std::strtoll(v.c_str(), &end, 10);
  if (v.empty() || *end != '\0' || errno == ERANGE) {
    std::fprintf(stderr, "%s: --%s expects an integer, got '%s'\n", program_.c_str(), name.c_str(),
                 v.c_str());
    std::exit(2);
  }
  return n;
}

bool Flags::GetBool(const std::string& name) const { return Get(name) == "true"; }

std::vector<std::string> Flags::GetList(const std::string& name) const {
  auto it = specs_.find(name);
  if (it != specs_.end() && it->second.is_list) return it->second.items;
  return SplitList(Get(name));
}

std::vector<double> Flags::GetNumbers(const std::string& name) const {
  std::vector<double> out;
  for (const auto& item : GetList(name)) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || *end != '\0') {
      std::fprintf(stderr, "%s: --%s expects numbers, got '%s'\n", program_.c_str(), name.c_str(),
                   item.c_str());
      std::exit(2);
    }
    out.push_back(v);
  }
  return out;
}

bool Flags::IsSet(const std::string& name) const {
  auto it = specs_.find(name);
  return it != specs_.end() && it->second.set;
}

}  // namespace mtc
