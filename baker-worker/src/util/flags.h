// flags.h: the subcommands' command-line reader. Bad flags are InputErrors naming the flag,
// so every subcommand reports them the same way (exit code 2, one line).
#pragma once

#include "util/check.h"

#include <cstdlib>
#include <string>

namespace bakefarm {

class Flags {
 public:
  // Reads argv[first..]; argv[1] is the subcommand.
  Flags(int argc, char** argv, const char* command, int first = 2)
      : argc_(argc), argv_(argv), command_(command), next_(first) {}

  // Moves to the next flag; false when there is none.
  bool next() {
    if (next_ >= argc_) return false;
    flag_ = argv_[next_++];
    return true;
  }
  const std::string& flag() const { return flag_; }
  bool is(const char* name) const { return flag_ == name; }
  bool help() const { return flag_ == "--help" || flag_ == "-h"; }

  std::string value() {
    if (next_ >= argc_) throw InputError("command line", flag_, "needs a value");
    return argv_[next_++];
  }
  // A value that must not stay in the process list (/proc/PID/cmdline is world-readable): it is
  // copied, then overwritten in argv. Other users may still have seen it before that.
  std::string secret() {
    std::string v = value();
    for (char* c = argv_[next_ - 1]; *c; ++c) *c = 'x';
    return v;
  }
  double number(double lo, double hi) {
    std::string v = value();
    char* end = nullptr;
    double d = std::strtod(v.c_str(), &end);
    if (v.empty() || *end || !(d >= lo && d <= hi))
      throw InputError("command line", flag_, "must be a number within " + show(lo) + ".." + show(hi) + ", got " + v);
    return d;
  }
  long long count(long long lo, long long hi) {
    std::string v = value();
    char* end = nullptr;
    long long n = std::strtoll(v.c_str(), &end, 10);
    if (v.empty() || *end || n < lo || n > hi)
      throw InputError("command line", flag_,
                       "must be a count within " + std::to_string(lo) + ".." + std::to_string(hi) + ", got " + v);
    return n;
  }
  [[noreturn]] void unknown() const {
    throw InputError("command line", flag_,
                     std::string("unknown option (see bakefarm-worker ") + command_ + " --help)");
  }
  static void require(const std::string& value, const char* flag, const char* why = "missing") {
    if (value.empty()) throw InputError("command line", flag, why);
  }

 private:
  static std::string show(double d) {
    std::string s = std::to_string(d);
    s.erase(s.find_last_not_of('0') + 1);
    if (!s.empty() && s.back() == '.') s.pop_back();
    return s;
  }
  int argc_;
  char** argv_;
  const char* command_;
  int next_;
  std::string flag_;
};

}  // namespace bakefarm
