// The common command-line style of every mtc executable, parsed by CLI11:
//   prog [subcommand] [--name value | --name=value | --flag | --no-flag] [positional...]
// Every program gets --help, --version and --log=LEVEL for free; --config
// FILE (`name = value` lines, the long option names; a value is taken as
// text, quotes around it stripped, `#` only as a line's first character)
// where EnableConfig is called. Precedence: the command line, then the
// config file, then an option's environment variable, then its default. A
// scalar option given twice takes the last value; `--name=` is the empty
// value.
//
// Errors are usage errors (Parse returns 2, the message on stderr names the
// option): an unknown option (with the closest valid spelling), a missing
// value, a missing required option, a value outside its choices (with the
// closest choice), a number that is not one (GetInt/GetDouble exit 2).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace mtc {

// "a,b,,c" -> {a, b, c}: the comma lists of list-valued flags.
std::vector<std::string> SplitList(const std::string& s);

// The closest of `candidates` to `word` (edit distance at most a quarter of
// its length, at least 1; a candidate it is a prefix of counts as 1), or ""
// when none is close.
std::string ClosestSpelling(const std::string& word, const std::vector<std::string>& candidates);

class Flags {
 public:
  // `program` is the executable name, `usage` one line such as
  // "mtc-worker rollout --scenario DIR [options]", `summary` a paragraph.
  Flags(std::string program, std::string usage, std::string summary);
  ~Flags();
  Flags(const Flags&) = delete;
  Flags& operator=(const Flags&) = delete;

  // Declares an option with its default (as text) and help line. Boolean
  // flags (AddBool) take no value: "--name" sets true, "--no-name" false.
  // List options (AddList) take a comma list, or the option repeated.
  // Each returns *this so that Required/Choices/Env can follow.
  Flags& Add(const std::string& name, const std::string& default_value, const std::string& help);
  Flags& AddBool(const std::string& name, bool default_value, const std::string& help);
  Flags& AddList(const std::string& name, const std::string& default_value,
                 const std::string& help);
  // The last declared (or the named) option must be given.
  Flags& Required(const std::string& name = "");
  // Its value (each item for a list) must be one of `choices`.
  Flags& Choices(const std::vector<std::string>& choices, const std::string& name = "");
  // Its value is taken from environment variable `var` when not given.
  Flags& Env(const std::string& var, const std::string& name = "");
  // Adds --config FILE: options read from FILE (`name = value` lines).
  Flags& EnableConfig();

  // Parses argv[first..argc). Returns an exit code when the program should
  // stop now: 0 after printing --help or --version, 2 after printing a usage
  // error to stderr. Also calls InitLogging with --log. std::nullopt: go on.
  std::optional<int> Parse(int argc, char** argv, int first = 1);

  std::string Get(const std::string& name) const;
  // Numeric accessors print an error naming the flag and exit(2) on bad text.
  double GetDouble(const std::string& name) const;
  int64_t GetInt(const std::string& name) const;
  bool GetBool(const std::string& name) const;
  // A list option's items (comma lists and repeats joined, empty items dropped).
  std::vector<std::string> GetList(const std::string& name) const;
  // A list option's items as numbers; exits 2 naming the flag on bad text.
  std::vector<double> GetNumbers(const std::string& name) const;
  // True when the flag was given on the command line (or its environment
  // variable or the config file set it).
  bool IsSet(const std::string& name) const;
  const std::vector<std::string>& positional() const { return positional_; }

  std::string HelpText() const;

 private:
  struct Spec {
    std::string value;
    std::string default_value;
    std::vector<std::string> items;  // list options
    std::string help;
    bool is_bool = false;
    bool is_list = false;
    bool required = false;
    bool set = false;
    bool flag_value = false;  // bool flags: the parsed value
    std::vector<std::string> choices;
    std::string env;
  };
  Spec& Named(const std::string& name);
  int UsageError(const std::string& message) const;
  // Phases of Parse (flags.cc).
  std::optional<int> HelpOrVersion(int argc, char** argv, int first) const;
  std::optional<int> Words(std::vector<std::string> given, std::vector<std::string>* words) const;
  std::optional<int> ReadConfig(const std::string& file, std::vector<std::string>* words) const;
  int UnknownOption(const std::vector<std::string>& extras) const;
  std::optional<int> Settle(const std::string& name, bool set);

  std::string program_, usage_, summary_;
  std::map<std::string, Spec> specs_;
  std::vector<std::string> order_;
  std::vector<std::string> positional_;
  bool config_ = false;
};

}  // namespace mtc
