// log.h: structured log lines (one JSON object per line) on stderr.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

namespace bakefarm {

// Every line: {"ts": ISO-8601 UTC, "level", "msg", ...context (worker_id, job_id, lease_id), ...fields}.
class Log {
 public:
  // Fields every later line carries (worker_id once registered).
  static void set_context(const std::string& key, const std::string& value);
  static void clear_context(const std::string& key);
  static void info(const std::string& msg, const nlohmann::json& fields = nlohmann::json::object());
  static void warn(const std::string& msg, const nlohmann::json& fields = nlohmann::json::object());
  static void error(const std::string& msg, const nlohmann::json& fields = nlohmann::json::object());
  static void write(const char* level, const std::string& msg, const nlohmann::json& fields);
};

}  // namespace bakefarm
