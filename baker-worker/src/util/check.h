// check.h: invariants and input errors.
//
// CHECK is for programming errors (a broken invariant aborts with file:line). InputError is for
// bad input: it carries the file and the field so the user can fix the asset, and main() turns
// it into exit code 2 with one line on stderr.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>

namespace bakefarm {

class InputError : public std::runtime_error {
 public:
  InputError(const std::string& file, const std::string& field, const std::string& why)
      : std::runtime_error(file + ": field '" + field + "': " + why), file_(file), field_(field) {}
  const std::string& file() const { return file_; }
  const std::string& field() const { return field_; }

 private:
  std::string file_, field_;
};

}  // namespace bakefarm

#define CHECK(cond)                                                                 \
  do {                                                                              \
    if (!(cond)) {                                                                  \
      std::fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                 \
    }                                                                               \
  } while (0)
