#include "common/flags.h"

#include <cerrno>

#include <cstdio>
#include <cstdlib>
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

Flags::Flags(std::string program, std::string usage, std::string summary)
    : program_(std::move(program)), usage_(std::move(usage)), summary_(std::move(summary)) {
  Add("log", "", "log level: trace|debug|info|warn|error|off (default: $MTC_LOG or info)");
}

void Flags::Add(const std::string& name, const std::string& default_value,
                const std::string& help) {
  if (!specs_.count(name)) order_.push_back(name);
  specs_[name] = Spec{default_value, help, false, false};
}

void Flags::AddBool(const std::string& name, bool default_value, const std::string& help) {
  if (!specs_.count(name)) order_.push_back(name);
  specs_[name] = Spec{default_value ? "true" : "false", help, true, false};
}

std::string Flags::HelpText() const {
  std::ostringstream os;
  os << "usage: " << usage_ << "\n\n" << summary_ << "\n\noptions:\n";
  for (const auto& name : order_) {
    const Spec& s = specs_.at(name);
    std::string lhs = "  --" + name + (s.is_bool ? "" : " VALUE");
    os << lhs;
    if (lhs.size() < 28)
      os << std::string(28 - lhs.size(), ' ');
    else
      os << "\n" << std::string(28, ' ');
    os << s.help;
    if (!s.is_bool && !s.value.empty()) os << " (default: " << s.value << ")";
    os << "\n";
  }
  os << "  --help                    print this help and exit\n";
  os << "  --version                 print the version and exit\n";
  return os.str();
}

std::optional<int> Flags::Parse(int argc, char** argv, int first) {
  for (int i = first; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::cout << HelpText();
      return 0;
    }
    if (arg == "--version") {
      std::cout << program_ << " " << kVersion << " (protocol v" << kProtocolVersion << ")\n";
      return 0;
    }
    if (arg == "--") {
      for (++i; i < argc; ++i) positional_.push_back(argv[i]);
      break;
    }
    if (arg.rfind("--", 0) != 0 || arg.size() == 2) {
      positional_.push_back(arg);
      continue;
    }
    std::string name = arg.substr(2), value;
    bool has_value = false;
    if (auto eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      has_value = true;
    }
    auto it = specs_.find(name);
    if (it == specs_.end() && name.rfind("no-", 0) == 0) {
      auto neg = specs_.find(name.substr(3));
      if (neg != specs_.end() && neg->second.is_bool && !has_value) {
        neg->second.value = "false";
        neg->second.set = true;
        continue;
      }
    }
    if (it == specs_.end()) {
      std::cerr << program_ << ": unknown flag --" << name << "\n\n" << HelpText();
      return 2;
    }
    Spec& s = it->second;
    if (s.is_bool) {
      if (has_value && value != "true" && value != "false" && value != "1" && value != "0") {
        std::cerr << program_ << ": --" << name << " takes true or false, got '" << value << "'\n";
        return 2;
      }
      s.value = has_value ? ((value == "true" || value == "1") ? "true" : "false") : "true";
    } else {
      if (!has_value) {
        if (i + 1 >= argc) {
          std::cerr << program_ << ": --" << name << " needs a value\n";
          return 2;
        }
        value = argv[++i];
      }
      s.value = value;
    }
    s.set = true;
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

bool Flags::IsSet(const std::string& name) const {
  auto it = specs_.find(name);
  return it != specs_.end() && it->second.set;
}

}  // namespace mtc
