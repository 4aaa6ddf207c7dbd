// http_client.cpp: libcurl easy interface.
#include "worker/http_client.h"

#include <curl/curl.h>

#include <algorithm>
#include <chrono>
#include <cctype>
#include <cmath>
#include <ctime>
#include <mutex>
#include <thread>

namespace bakefarm {
namespace {

void global_init() {
  static std::once_flag once;
  std::call_once(once, [] { curl_global_init(CURL_GLOBAL_DEFAULT); });
}

struct Transfer {
  const std::string* upload = nullptr;
  size_t upload_pos = 0;
  std::string body;
  const std::function<void(const char*, size_t)>* sink = nullptr;
  long status = 0;
  CURL* curl = nullptr;
  std::map<std::string, std::string> headers;
  const std::function<bool()>* abort = nullptr;
  std::string sink_error;
};

size_t on_write(char* data, size_t size, size_t n, void* user) {
  auto* t = static_cast<Transfer*>(user);
  const size_t bytes = size * n;
  if (t->status == 0) curl_easy_getinfo(t->curl, CURLINFO_RESPONSE_CODE, &t->status);
  if (t->sink && t->status >= 200 && t->status < 300) {
    try {
      (*t->sink)(data, bytes);
    } catch (const std::exception& e) {
      t->sink_error = e.what();
      return 0;  // makes curl fail with CURLE_WRITE_ERROR
    }
  } else {
    t->body.append(data, bytes);
  }
  return bytes;
}

size_t on_read(char* buffer, size_t size, size_t n, void* user) {
  auto* t = static_cast<Transfer*>(user);
  size_t left = t->upload->size() - t->upload_pos;
  size_t bytes = std::min(left, size * n);
  std::copy_n(t->upload->data() + t->upload_pos, bytes, buffer);
  t->upload_pos += bytes;
  return bytes;
}

size_t on_header(char* data, size_t size, size_t n, void* user) {
  auto* t = static_cast<Transfer*>(user);
  std::string line(data, size * n);
  if (line.rfind("HTTP/", 0) == 0) t->headers.clear();  // a new response (after 100 Continue)
  auto colon = line.find(':');
  if (colon != std::string::npos) {
    std::string name = line.substr(0, colon), value = line.substr(colon + 1);
    std::transform(name.begin(), name.end(), name.begin(), [](unsigned char c) { return std::tolower(c); });
    auto b = value.find_first_not_of(" \t"), e = value.find_last_not_of(" \t\r\n");
    t->headers[name] = b == std::string::npos ? "" : value.substr(b, e - b + 1);
  }
  return size * n;
}

int on_progress(void* user, curl_off_t, curl_off_t, curl_off_t, curl_off_t) {
  auto* t = static_cast<Transfer*>(user);
  return (t->abort && *t->abort && (*t->abort)()) ? 1 : 0;
}

}  // namespace

std::string HttpResponse::header(const std::string& lowercase_name) const {
  auto it = headers.find(lowercase_name);
  return it == headers.end() ? std::string() : it->second;
}

double HttpResponse::retry_after_s() const {
  const std::string v = header("retry-after");
  if (v.empty()) return -1;
  double seconds;
  if (std::all_of(v.begin(), v.end(), [](unsigned char c) { return std::isdigit(c); })) {
    seconds = v.size() > 6 ? 3600 : std::stod(v);
  } else {
    const time_t at = curl_getdate(v.c_str(), nullptr);  // an HTTP date
    if (at < 0) return -1;
    seconds = std::difftime(at, std::time(nullptr));
  }
  return std::clamp(seconds, 0.0, 3600.0);
}

HttpClient::HttpClient(std::string base_url, Options options)
    : base_url_(std::move(base_url)), options_(std::move(options)) {
  global_init();
  while (!base_url_.empty() && base_url_.back() == '/') base_url_.pop_back();
  curl_ = curl_easy_init();
  if (!curl_) throw std::runtime_error("cannot initialise libcurl");
}

HttpClient::~HttpClient() {
  curl_easy_cleanup(static_cast<CURL*>(curl_));
}

HttpResponse HttpClient::request(const std::string& method, const std::string& path, const std::string& body,
                                 const Headers& headers, double timeout_s) {
  return perform(method, path, &body, headers, timeout_s, nullptr);
}

HttpResponse HttpClient::download(const std::string& path, const std::function<void(const char*, size_t)>& sink,
                                  const Headers& headers, double timeout_s) {
  return perform("GET", path, nullptr, headers, timeout_s, &sink);
}

HttpResponse HttpClient::perform(const std::string& method, const std::string& path, const std::string* body,
                                 const Headers& headers, double timeout_s,
                                 const std::function<void(const char*, size_t)>* sink) {
  CURL* c = static_cast<CURL*>(curl_);
  curl_easy_reset(c);
  Transfer t;
  t.curl = c;
  t.sink = sink;
  t.abort = &options_.abort;
  const std::string url = base_url_ + path;
  const double timeout = timeout_s > 0 ? timeout_s : options_.timeout_s;
  curl_easy_setopt(c, CURLOPT_URL, url.c_str());
  curl_easy_setopt(c, CURLOPT_NOSIGNAL, 1L);
  curl_easy_setopt(c, CURLOPT_CONNECTTIMEOUT_MS, static_cast<long>(options_.connect_timeout_s * 1000));
  curl_easy_setopt(c, CURLOPT_TIMEOUT_MS, static_cast<long>(timeout * 1000));
  curl_easy_setopt(c, CURLOPT_USERAGENT, options_.user_agent.c_str());
  curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, on_write);
  curl_easy_setopt(c, CURLOPT_WRITEDATA, &t);
  curl_easy_setopt(c, CURLOPT_HEADERFUNCTION, on_header);
  curl_easy_setopt(c, CURLOPT_HEADERDATA, &t);
  curl_easy_setopt(c, CURLOPT_NOPROGRESS, 0L);
  curl_easy_setopt(c, CURLOPT_XFERINFOFUNCTION, on_progress);
  curl_easy_setopt(c, CURLOPT_XFERINFODATA, &t);
  curl_easy_setopt(c, CURLOPT_PROTOCOLS_STR, "http,https");
  if (sink) {
    // Downloads may be large: give up on a stalled one (under 1 KB/s for 60 s), not a slow one.
    curl_easy_setopt(c, CURLOPT_LOW_SPEED_LIMIT, 1024L);
    curl_easy_setopt(c, CURLOPT_LOW_SPEED_TIME, 60L);
  }

  struct curl_slist* list = nullptr;
  for (const auto& h : headers) list = curl_slist_append(list, h.c_str());
  list = curl_slist_append(list, "Expect:");  // no 100-continue round trip before uploads
  curl_easy_setopt(c, CURLOPT_HTTPHEADER, list);

  if (method == "GET") {
    curl_easy_setopt(c, CURLOPT_HTTPGET, 1L);
  } else if (method == "PUT") {
    t.upload = body;
    curl_easy_setopt(c, CURLOPT_UPLOAD, 1L);
    curl_easy_setopt(c, CURLOPT_READFUNCTION, on_read);
    curl_easy_setopt(c, CURLOPT_READDATA, &t);
    curl_easy_setopt(c, CURLOPT_INFILESIZE_LARGE, static_cast<curl_off_t>(body ? body->size() : 0));
  } else {
    curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, method.c_str());
    curl_easy_setopt(c, CURLOPT_POSTFIELDS, body ? body->data() : "");
    curl_easy_setopt(c, CURLOPT_POSTFIELDSIZE_LARGE, static_cast<curl_off_t>(body ? body->size() : 0));
  }
  std::string empty;
  if (method == "PUT" && !body) t.upload = &empty;

  CURLcode rc = curl_easy_perform(c);
  curl_slist_free_all(list);
  if (rc != CURLE_OK) {
    if (!t.sink_error.empty()) throw std::runtime_error(t.sink_error);
    throw TransportError(method + " " + url + ": " + curl_easy_strerror(rc), rc == CURLE_ABORTED_BY_CALLBACK);
  }
  HttpResponse r;
  curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &r.status);
  if (options_.contact) options_.contact->answered();
  r.body = std::move(t.body);
  r.headers = std::move(t.headers);
  return r;
}

Backoff::Backoff(double initial_s, double max_s, uint64_t seed)
    : initial_s_(initial_s), max_s_(std::max(initial_s, max_s)), rng_(seed) {}

double Backoff::next() {
  double d = initial_s_ * std::pow(2.0, std::min(attempt_, 60));
  d = std::min(d, max_s_);
  ++attempt_;
  return std::uniform_real_distribution<double>(d / 2, d)(rng_);
}

double Backoff::after(double server_delay_s) {
  const double d = std::max(server_delay_s, initial_s_);
  return std::uniform_real_distribution<double>(d, d * 1.1)(rng_);
}

bool sleep_unless(double seconds, const std::function<bool()>& stop) {
  using Clock = std::chrono::steady_clock;
  const Clock::time_point end =
      Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(std::max(0.0, seconds)));
  while (true) {
    if (stop && stop()) return false;
    const Clock::time_point now = Clock::now();
    if (now >= end) return true;
    std::this_thread::sleep_for(std::min<Clock::duration>(end - now, std::chrono::milliseconds(20)));
  }
}

bool retryable_status(long status) {
  return status == 429 || (status >= 500 && status <= 599);
}

HttpResponse with_retries(const std::function<HttpResponse()>& call, Backoff& backoff,
                          const std::function<bool()>& stop, int max_attempts,
                          const std::function<void(const std::string&, double)>& on_retry) {
  for (int attempt = 1;; ++attempt) {
    if (stop && stop()) throw Stopped();
    std::string why;
    try {
      HttpResponse r = call();
      if (!retryable_status(r.status) || (max_attempts && attempt >= max_attempts)) {
        backoff.reset();
        return r;
      }
      why = "HTTP " + std::to_string(r.status);
    } catch (const TransportError& e) {
      if (e.aborted() && stop && stop()) throw Stopped();
      if (max_attempts && attempt >= max_attempts) throw;
      why = e.what();
    }
    double delay = backoff.next();
    if (on_retry) on_retry(why, delay);
    if (!sleep_unless(delay, stop)) throw Stopped();
  }
}

}  // namespace bakefarm
