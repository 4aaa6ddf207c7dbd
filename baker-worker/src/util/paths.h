// paths.h: file-name helpers.
#pragma once

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <string>

namespace bakefarm {

// Whether `path` ends in `ext` (".glb"), ignoring case.
inline bool has_extension(const std::string& path, const char* ext) {
  std::string e = std::filesystem::path(path).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), ::tolower);
  return e == ext;
}

}  // namespace bakefarm
