// log.cpp: JSON lines on stderr, one write per line so threads never interleave.
#include "util/log.h"

#include <chrono>
#include <cstdio>
#include <ctime>
#include <map>
#include <mutex>

namespace bakefarm {
namespace {

std::mutex& log_mutex() {
  static std::mutex m;
  return m;
}
std::map<std::string, std::string>& context() {
  static std::map<std::string, std::string> c;
  return c;
}

std::string timestamp() {
  auto now = std::chrono::system_clock::now();
  std::time_t t = std::chrono::system_clock::to_time_t(now);
  int ms =
      static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, ms);
  return buf;
}

}  // namespace

void Log::set_context(const std::string& key, const std::string& value) {
  std::lock_guard<std::mutex> lock(log_mutex());
  context()[key] = value;
}

void Log::clear_context(const std::string& key) {
  std::lock_guard<std::mutex> lock(log_mutex());
  context().erase(key);
}

void Log::info(const std::string& msg, const nlohmann::json& fields) {
  write("info", msg, fields);
}
void Log::warn(const std::string& msg, const nlohmann::json& fields) {
  write("warning", msg, fields);
}
void Log::error(const std::string& msg, const nlohmann::json& fields) {
  write("error", msg, fields);
}

void Log::write(const char* level, const std::string& msg, const nlohmann::json& fields) {
  nlohmann::json line = {{"ts", timestamp()}, {"level", level}, {"msg", msg}};
  std::lock_guard<std::mutex> lock(log_mutex());
  for (const auto& [k, v] : context()) line[k] = v;
  if (fields.is_object())
    for (auto it = fields.begin(); it != fields.end(); ++it) line[it.key()] = it.value();
  std::string text = line.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
  std::fwrite(text.data(), 1, text.size(), stderr);
  std::fflush(stderr);
}

}  // namespace bakefarm
