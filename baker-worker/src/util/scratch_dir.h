// scratch_dir.h: scratch folders for tests, removed when the test process exits. ctest runs each
// test in a process of its own, so folders named by the pid alone piled up in /tmp, about twenty
// a run.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>
#include <system_error>
#include <vector>

namespace bakefarm {

// An empty folder <temp>/bakefarm-<name>-<pid>, removed with everything in it at exit.
inline std::filesystem::path scratch_dir(const std::string& name) {
  namespace fs = std::filesystem;
  struct Registry {
    std::vector<fs::path> dirs;
    pid_t owner = ::getpid();  // a forked child that exits normally must not remove them
    ~Registry() {
      if (::getpid() != owner) return;
      for (const fs::path& d : dirs) {
        std::error_code ignored;  // a test that failed may hold files open: best effort
        fs::remove_all(d, ignored);
      }
    }
  };
  static Registry registry;
  fs::path d = fs::temp_directory_path() / ("bakefarm-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  registry.dirs.push_back(d);
  return d;
}

}  // namespace bakefarm
