// protocol.h: the worker calls of docs/protocol.md, typed.
//
// Each method makes one HTTP call and maps the status codes the protocol defines to results;
// an answer the protocol does not define throws ProtocolError (with the status and body), and
// no answer at all throws TransportError. Retrying is the caller's choice (daemon.cpp).
#pragma once

#include "worker/http_client.h"

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <vector>

namespace bakefarm {

class ProtocolError : public std::runtime_error {
 public:
  ProtocolError(const std::string& call, long status, const std::string& body);
  // From an answer: keeps the server's message ("detail" of a JSON body) and its Retry-After.
  ProtocolError(const std::string& call, const HttpResponse& answer);
  long status() const { return status_; }
  const std::string& detail() const { return detail_; }
  double retry_after_s() const { return retry_after_s_; }  // negative: the server gave none

 private:
  long status_;
  std::string detail_;
  double retry_after_s_ = -1;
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

  Registration register_worker(const std::string& worker_token, const std::string& name, const std::string& hostname,
                               const std::string& version, int threads);
  // Long poll: std::nullopt on 204.
  std::optional<Lease> lease(int wait_s);
  // Up to `max_jobs` jobs of one bake, each with its own lease (leaseJob's max_jobs and `more`);
  // empty on 204. A server without batch leases answers one job.
  std::vector<Lease> lease_batch(int wait_s, int max_jobs);
  HeartbeatAction heartbeat(const std::string& lease_id, long done, long total, std::string* lease_expiry = nullptr);
  // One heartbeatLeases call for leases held but not started (done = total = 0): one action per
  // lease, in order; 403, 404 and 409 of a lease are kLost for that lease only.
  std::vector<HeartbeatAction> heartbeat_batch(const std::vector<std::string>& lease_ids);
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

// Why a call is retried, for the log: no answer (status 0), or a retryable answer with the
// server's message and, when it gave one, its Retry-After.
struct RetryReason {
  long status = 0;
  std::string message;
  double delay_s = 0;
  bool server_delay = false;  // delay_s is the server's Retry-After (plus jitter)
};

// Retries `f` (one protocol call) while there is no answer (TransportError) or the answer is a
// retryable status (5xx, 429); throws Stopped when `stop` turns true. Other answers and errors
// go to the caller. Between tries it sleeps the server's Retry-After if it gave one, else
// backoff.next(); after no answer, the sleep ends early (and the back-off restarts) as soon as
// `contact` hears an answer to any other call: the server is back. Whoever tells `contact`
// must first act on the answer (the heartbeat sets the lease lost, then tells), so that `stop`
// already holds when the sleep wakes.
template <class F>
auto retry_protocol(F&& f, Backoff& backoff, const std::function<bool()>& stop,
                    const std::function<void(const RetryReason&)>& on_retry = {},
                    const ServerContact* contact = nullptr) -> decltype(f()) {
  while (true) {
    if (stop && stop()) throw Stopped();
    RetryReason why;
    uint64_t answers_before = 0;
    try {
      auto result = f();
      backoff.reset();
      return result;
    } catch (const TransportError& e) {
      if (e.aborted() && stop && stop()) throw Stopped();
      why.message = e.what();
      // Only answers from now on say the server is back (one that came while this try failed
      // may well be the news that makes `stop` true, e.g. a heartbeat's 409).
      if (contact) answers_before = contact->answers();
    } catch (const ProtocolError& e) {
      if (!retryable_status(e.status())) throw;
      why.status = e.status();
      why.message = e.detail();
      why.server_delay = e.retry_after_s() >= 0;
      if (why.server_delay) why.delay_s = backoff.after(e.retry_after_s());
    }
    if (!why.server_delay) why.delay_s = backoff.next();
    if (on_retry) on_retry(why);
    std::function<bool()> wake = stop;
    if (why.status == 0 && contact) wake = [&] { return (stop && stop()) || contact->answers() != answers_before; };
    if (!sleep_unless(why.delay_s, wake)) {
      if (stop && stop()) throw Stopped();
      backoff.reset();  // woken by contact
    }
  }
}

}  // namespace bakefarm
