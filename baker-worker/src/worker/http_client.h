// http_client.h: a small blocking HTTP/1.1 client over libcurl, and retries with backoff.
//
// An HttpClient owns one curl handle (so connections are reused) and is used from one thread at
// a time; give each thread its own. Any status code is an answer (HttpResponse); only failing
// to get an answer (refused, reset, timed out, aborted) throws TransportError.
#pragma once

#include "worker/contact.h"

#include <functional>
#include <map>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace bakefarm {

struct HttpResponse {
  long status = 0;
  std::string body;
  std::map<std::string, std::string> headers;  // names lowercased
  std::string header(const std::string& lowercase_name) const;
  // The server's Retry-After (delta-seconds or an HTTP date) in seconds, clamped to 0..3600;
  // negative when there is none or it cannot be read.
  double retry_after_s() const;
};

class TransportError : public std::runtime_error {
 public:
  TransportError(const std::string& what, bool aborted) : std::runtime_error(what), aborted_(aborted) {}
  bool aborted() const { return aborted_; }  // stopped by the abort predicate

 private:
  bool aborted_;
};

using Headers = std::vector<std::string>;  // "Name: value"

class HttpClient {
 public:
  struct Options {
    double connect_timeout_s = 5;
    double timeout_s = 30;        // whole request, unless a call gives its own
    std::function<bool()> abort;  // polled during transfers; true stops the request
    std::string user_agent = "bakefarm-worker";
    ServerContact* contact = nullptr;  // told of every answer (any status)
  };
  explicit HttpClient(std::string base_url, Options options);
  explicit HttpClient(std::string base_url) : HttpClient(std::move(base_url), Options{}) {}
  ~HttpClient();
  HttpClient(const HttpClient&) = delete;
  HttpClient& operator=(const HttpClient&) = delete;

  const std::string& base_url() const { return base_url_; }
  void set_abort(std::function<bool()> abort) { options_.abort = std::move(abort); }
  void set_contact(ServerContact* contact) { options_.contact = contact; }

  // `path` is appended to the base URL. timeout_s <= 0 uses the client's default.
  HttpResponse request(const std::string& method, const std::string& path, const std::string& body = {},
                       const Headers& headers = {}, double timeout_s = 0);
  // Streams the body of a GET to `sink` (the body of HttpResponse stays empty on 2xx; on other
  // statuses the body is kept in memory for the error message and `sink` is not called).
  HttpResponse download(const std::string& path, const std::function<void(const char*, size_t)>& sink,
                        const Headers& headers = {}, double timeout_s = 0);

 private:
  HttpResponse perform(const std::string& method, const std::string& path, const std::string* body,
                       const Headers& headers, double timeout_s, const std::function<void(const char*, size_t)>* sink);
  std::string base_url_;
  Options options_;
  void* curl_ = nullptr;
};

// Exponential backoff with jitter: the n-th delay is uniform in [d/2, d] with
// d = min(max_s, initial_s * 2^n) ("equal jitter"), so retrying clients spread out.
class Backoff {
 public:
  Backoff(double initial_s = 1, double max_s = 60, uint64_t seed = std::random_device{}());
  double next();
  // A delay the server asked for (Retry-After), at least initial_s, plus up to 10% jitter so the
  // clients it told to wait do not come back in step.
  double after(double server_delay_s);
  void reset() { attempt_ = 0; }
  int attempts() const { return attempt_; }
  double initial() const { return initial_s_; }
  double max() const { return max_s_; }

 private:
  double initial_s_, max_s_;
  int attempt_ = 0;
  std::mt19937_64 rng_;
};

// Sleeps up to `seconds`, waking early (returning false) when `stop` turns true.
bool sleep_unless(double seconds, const std::function<bool()>& stop);

// Thrown by with_retries when `stop` turned true before an answer came.
class Stopped : public std::runtime_error {
 public:
  Stopped() : std::runtime_error("stopped") {}
};

// Calls `call` until it returns a final answer: a TransportError or a 5xx/429 status is retried
// after backoff.next() seconds (`on_retry` hears why). Gives up by rethrowing / returning the
// last answer after max_attempts calls (0 = never), or throws Stopped when `stop` turns true.
HttpResponse with_retries(const std::function<HttpResponse()>& call, Backoff& backoff,
                          const std::function<bool()>& stop, int max_attempts = 0,
                          const std::function<void(const std::string& why, double delay_s)>& on_retry = {});

bool retryable_status(long status);

}  // namespace bakefarm
