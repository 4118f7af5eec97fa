// The common command-line style of every mtc executable:
//   prog [subcommand] [--name value | --name=value | --bool-flag] [positional...]
// Every program gets --help, --version and --log=LEVEL for free.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace mtc {

// "a,b,,c" -> {a, b, c}: the comma lists of list-valued flags.
std::vector<std::string> SplitList(const std::string& s);

class Flags {
 public:
  // `program` is the executable name, `usage` one line such as
  // "mtc-worker rollout --scenario DIR [options]", `summary` a paragraph.
  Flags(std::string program, std::string usage, std::string summary);

  // Declares a flag with its default (as text) and help line. Boolean flags
  // (AddBool) take no value: "--name" sets true, "--no-name" sets false.
  void Add(const std::string& name, const std::string& default_value, const std::string& help);
  void AddBool(const std::string& name, bool default_value, const std::string& help);

  // Parses argv[first..argc). Returns an exit code when the program should
  // stop now: 0 after printing --help or --version, 2 after printing an
  // error (unknown flag, missing value) and the usage to stderr. Also calls
  // InitLogging with --log. Returns std::nullopt to go on.
  std::optional<int> Parse(int argc, char** argv, int first = 1);

  std::string Get(const std::string& name) const;
  // Numeric accessors print an error naming the flag and exit(2) on bad text.
  double GetDouble(const std::string& name) const;
  int64_t GetInt(const std::string& name) const;
  bool GetBool(const std::string& name) const;
  // True when the flag was given on the command line.
  bool IsSet(const std::string& name) const;
  const std::vector<std::string>& positional() const { return positional_; }

  std::string HelpText() const;

 private:
  struct Spec {
    std::string value;
    std::string help;
    bool is_bool = false;
    bool set = false;
  };
  std::string program_, usage_, summary_;
  std::map<std::string, Spec> specs_;
  std::vector<std::string> order_;
  std::vector<std::string> positional_;
};

}  // namespace mtc
