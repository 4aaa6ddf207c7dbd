// protocol.h: the worker calls of docs/protocol.md, typed.
//
// Each method makes one HTTP call and maps the status codes the protocol defines to results;
// an answer the protocol does not define throws ProtocolError (with the status and body), and
// no answer at all throws TransportError. Retrying is the caller's choice (daemon.cpp).
#pragma once

#include "http_client.h"

#include <nlohmann/json.hpp>

#include <optional>
#include <string>

namespace bakefarm {

class ProtocolError : public std::runtime_error {
 public:
  ProtocolError(const std::string& call, long status, const std::string& body);
  long status() const { return status_; }

 private:
  long status_;
};

struct Registration {
  std::string worker_id;
  std::string session_token;
  double heartbeat_interval_s = 5;
  double lease_seconds = 30;
};

struct Lease {
  std::string lease_id;
  std::string lease_expiry;
  nlohmann::json job;  // the job document, geometry by content hash
};

enum class HeartbeatAction { kContinue, kAbort, kLost /* 409: the lease is gone */ };

enum class UploadOutcome {
  kRecorded,         // 201
  kAlreadyRecorded,  // 200: this exact result was already there
  kLost,             // 409: lease lost and a different result is recorded
  kRejected,         // 422: not a valid result; the job goes back to the queue
};
const char* upload_outcome_name(UploadOutcome o);

class ProtocolClient {
 public:
  // `server` is the scheduler's base URL ("http://host:8000"; a trailing /api/v1 is accepted).
  ProtocolClient(const std::string& server, HttpClient::Options options = {});

  HttpClient& http() { return http_; }
  // The session every later call authenticates with (set by register_worker, or from a spool).
  void set_session(const std::string& worker_id, const std::string& session_token);
  const std::string& worker_id() const { return worker_id_; }
  const std::string& session_token() const { return session_token_; }

  Registration register_worker(const std::string& worker_token, const std::string& name,
                               const std::string& hostname, const std::string& version, int threads);
  // Long poll: std::nullopt on 204.
  std::optional<Lease> lease(int wait_s);
  HeartbeatAction heartbeat(const std::string& lease_id, long done, long total, std::string* lease_expiry = nullptr);
  UploadOutcome upload_result(const std::string& lease_id, const std::string& bytes, const std::string& sha256,
                              std::string* message = nullptr);
  // False when the lease is already gone (409): nothing left to report.
  bool report_failure(const std::string& lease_id, const std::string& message, bool bad_input);
  void sign_off();
  // Streams blob `sha256` to `sink`; false on 404 (the store does not have it).
  bool get_blob(const std::string& sha256, const std::function<void(const char*, size_t)>& sink);

  static std::string api_root(const std::string& server);

 private:
  Headers auth() const;
  HttpResponse call(const std::string& name, const std::string& method, const std::string& path,
                    const std::string& body, Headers headers, double timeout_s = 0);
  HttpClient http_;
  std::string worker_id_, session_token_;
};

}  // namespace bakefarm

namespace bakefarm {

// Retries `f` (one protocol call) while there is no answer (TransportError) or the answer is a
// retryable status (5xx, 429), sleeping backoff.next() between tries; throws Stopped when
// `stop` turns true. Other answers and errors go to the caller.
template <class F>
auto retry_protocol(F&& f, Backoff& backoff, const std::function<bool()>& stop,
                    const std::function<void(const std::string& why, double delay_s)>& on_retry = {}) -> decltype(f()) {
  while (true) {
    if (stop && stop()) throw Stopped();
    std::string why;
    try {
      auto result = f();
      backoff.reset();
      return result;
    } catch (const TransportError& e) {
      if (e.aborted() && stop && stop()) throw Stopped();
      why = e.what();
    } catch (const ProtocolError& e) {
      if (!retryable_status(e.status())) throw;
      why = e.what();
    }
    double delay = backoff.next();
    if (on_retry) on_retry(why, delay);
    if (!sleep_unless(delay, stop)) throw Stopped();
  }
}

}  // namespace bakefarm
