// protocol.cpp: status codes to results, per docs/protocol.md.
#include "worker/protocol.h"

#include <cstdio>

namespace bakefarm {
namespace {

using nlohmann::json;

// Percent-encodes everything but RFC 3986's unreserved characters: ids from the server can
// never change the path they are put in.
std::string segment(const std::string& s) {
  std::string out;
  for (unsigned char c : s) {
    if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~') {
      out += static_cast<char>(c);
    } else {
      char buf[4];
      std::snprintf(buf, sizeof buf, "%%%02X", c);
      out += buf;
    }
  }
  return out;
}

json parse_body(const std::string& call, const HttpResponse& r) {
  try {
    return json::parse(r.body);
  } catch (const json::parse_error&) {
    throw ProtocolError(call, r.status, "answer is not JSON: " + r.body.substr(0, 200));
  }
}

template <class T>
T field(const std::string& call, const HttpResponse& r, const json& doc, const char* key) {
  if (!doc.is_object() || !doc.contains(key))
    throw ProtocolError(call, r.status, std::string("answer has no '") + key + "'");
  try {
    return doc.at(key).get<T>();
  } catch (const json::exception&) {
    throw ProtocolError(call, r.status, std::string("answer field '") + key + "' has the wrong type");
  }
}

}  // namespace

ProtocolError::ProtocolError(const std::string& call, long status, const std::string& body)
    : std::runtime_error(call + ": HTTP " + std::to_string(status) + ": " + body.substr(0, 500)),
      status_(status),
      detail_(body.substr(0, 500)) {}

ProtocolError::ProtocolError(const std::string& call, const HttpResponse& answer)
    : ProtocolError(call, answer.status, answer.body) {
  retry_after_s_ = answer.retry_after_s();
  try {
    json doc = json::parse(answer.body);
    if (doc.is_object() && doc.contains("detail") && doc["detail"].is_string())
      detail_ = doc["detail"].get<std::string>().substr(0, 500);
  } catch (const json::exception&) {}
}

const char* upload_outcome_name(UploadOutcome o) {
  switch (o) {
    case UploadOutcome::kRecorded: return "recorded";
    case UploadOutcome::kAlreadyRecorded: return "already_recorded";
    case UploadOutcome::kLost: return "lease_lost";
    case UploadOutcome::kRejected: return "rejected";
  }
  return "?";
}

std::string ProtocolClient::api_root(const std::string& server) {
  std::string s = server;
  while (!s.empty() && s.back() == '/') s.pop_back();
  const std::string suffix = "/api/v1";
  if (s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0)
    s.resize(s.size() - suffix.size());
  return s + suffix;
}

ProtocolClient::ProtocolClient(const std::string& server, HttpClient::Options options)
    : http_(api_root(server), std::move(options)) {}

void ProtocolClient::set_session(const std::string& worker_id, const std::string& session_token) {
  worker_id_ = worker_id;
  session_token_ = session_token;
}

Headers ProtocolClient::auth() const {
  return {"Authorization: Bearer " + session_token_};
}

HttpResponse ProtocolClient::call(const std::string&, const std::string& method, const std::string& path,
                                  const std::string& body, Headers headers, double timeout_s) {
  return http_.request(method, path, body, headers, timeout_s);
}

Registration ProtocolClient::register_worker(const std::string& worker_token, const std::string& name,
                                             const std::string& hostname, const std::string& version, int threads) {
  const std::string what = "register";
  json body = {{"name", name}, {"hostname", hostname}, {"version", version}, {"threads", threads}};
  HttpResponse r = call(what, "POST", "/workers/register", body.dump(),
                        {"Authorization: Bearer " + worker_token, "Content-Type: application/json"});
  if (r.status != 201 && r.status != 200) throw ProtocolError(what, r);
  json doc = parse_body(what, r);
  Registration reg;
  reg.worker_id = field<std::string>(what, r, doc, "worker_id");
  reg.session_token = field<std::string>(what, r, doc, "session_token");
  if (doc.contains("heartbeat_interval_s"))
    reg.heartbeat_interval_s = field<double>(what, r, doc, "heartbeat_interval_s");
  if (doc.contains("lease_seconds")) reg.lease_seconds = field<double>(what, r, doc, "lease_seconds");
  if (!(reg.heartbeat_interval_s > 0)) reg.heartbeat_interval_s = 5;
  set_session(reg.worker_id, reg.session_token);
  return reg;
}

namespace {

Lease lease_of(const std::string& what, const HttpResponse& r, const json& doc) {
  Lease lease;
  lease.lease_id = field<std::string>(what, r, doc, "lease_id");
  if (doc.contains("lease_expiry") && doc["lease_expiry"].is_string()) lease.lease_expiry = doc["lease_expiry"];
  if (!doc.contains("job") || !doc["job"].is_object())
    throw ProtocolError(what, r.status, "answer has no 'job' object");
  lease.job = doc["job"];
  return lease;
}

}  // namespace

std::optional<Lease> ProtocolClient::lease(int wait_s) {
  std::vector<Lease> leases = lease_batch(wait_s, 1);
  if (leases.empty()) return std::nullopt;
  return std::move(leases.front());
}

std::vector<Lease> ProtocolClient::lease_batch(int wait_s, int max_jobs) {
  const std::string what = "lease";
  // The server may add up to 20% jitter to the wait: leave room for it before timing out.
  const double timeout = wait_s * 1.25 + 10;
  std::string path = "/workers/" + segment(worker_id_) + "/lease?wait=" + std::to_string(wait_s);
  if (max_jobs > 1) path += "&max_jobs=" + std::to_string(max_jobs);
  HttpResponse r = call(what, "POST", path, "", auth(), timeout);
  if (r.status == 204) return {};
  if (r.status != 200) throw ProtocolError(what, r);
  json doc = parse_body(what, r);
  std::vector<Lease> leases{lease_of(what, r, doc)};
  if (doc.contains("more")) {
    if (!doc["more"].is_array()) throw ProtocolError(what, r.status, "answer's 'more' is not a list");
    for (const json& more : doc["more"]) {
      if (!more.is_object()) throw ProtocolError(what, r.status, "answer's 'more' holds a non-object");
      leases.push_back(lease_of(what, r, more));
    }
  }
  return leases;
}

std::vector<HeartbeatAction> ProtocolClient::heartbeat_batch(const std::vector<std::string>& lease_ids) {
  const std::string what = "heartbeat";
  json items = json::array();
  for (const std::string& id : lease_ids) items.push_back({{"lease_id", id}, {"done", 0}, {"total", 0}});
  Headers h = auth();
  h.push_back("Content-Type: application/json");
  HttpResponse r = call(what, "POST", "/leases/heartbeat", json{{"leases", items}}.dump(), h);
  if (r.status != 200) throw ProtocolError(what, r);
  json doc = parse_body(what, r);
  if (!doc.contains("leases") || !doc["leases"].is_array() || doc["leases"].size() != lease_ids.size())
    throw ProtocolError(what, r.status, "answer does not hold one entry per lease");
  std::vector<HeartbeatAction> out;
  for (const json& one : doc["leases"]) {
    const long status = one.value("status", 0L);
    const std::string action = one.contains("action") && one["action"].is_string() ? one["action"] : "";
    if (status == 403 || status == 404 || status == 409) out.push_back(HeartbeatAction::kLost);
    else if (status == 200 && action == "continue") out.push_back(HeartbeatAction::kContinue);
    else if (status == 200 && action == "abort") out.push_back(HeartbeatAction::kAbort);
    else throw ProtocolError(what, r.status, "unknown entry " + one.dump());
  }
  return out;
}

HeartbeatAction ProtocolClient::heartbeat(const std::string& lease_id, long done, long total,
                                          std::string* lease_expiry) {
  const std::string what = "heartbeat";
  json body = {{"done", done}, {"total", total}};
  Headers h = auth();
  h.push_back("Content-Type: application/json");
  HttpResponse r = call(what, "POST", "/leases/" + segment(lease_id) + "/heartbeat", body.dump(), h);
  if (r.status == 409) return HeartbeatAction::kLost;
  if (r.status != 200) throw ProtocolError(what, r);
  json doc = parse_body(what, r);
  std::string action = field<std::string>(what, r, doc, "action");
  if (lease_expiry && doc.contains("lease_expiry") && doc["lease_expiry"].is_string())
    *lease_expiry = doc["lease_expiry"];
  if (action == "continue") return HeartbeatAction::kContinue;
  if (action == "abort") return HeartbeatAction::kAbort;
  throw ProtocolError(what, r.status, "unknown action '" + action + "'");
}

UploadOutcome ProtocolClient::upload_result(const std::string& lease_id, const std::string& bytes,
                                            const std::string& sha256, std::string* message) {
  const std::string what = "upload";
  Headers h = auth();
  h.push_back("Content-Type: application/octet-stream");
  h.push_back("X-Content-SHA256: " + sha256);
  // Large results on slow links: allow a minute per 16 MB on top of the default.
  const double timeout = 60 + 60.0 * static_cast<double>(bytes.size()) / (16 << 20);
  HttpResponse r = http_.request("PUT", "/leases/" + segment(lease_id) + "/result", bytes, h, timeout);
  if (message) *message = r.body.substr(0, 500);
  switch (r.status) {
    case 201: return UploadOutcome::kRecorded;
    case 200: return UploadOutcome::kAlreadyRecorded;
    case 409: return UploadOutcome::kLost;
    case 422: return UploadOutcome::kRejected;
    default: throw ProtocolError(what, r);
  }
}

bool ProtocolClient::report_failure(const std::string& lease_id, const std::string& message, bool bad_input) {
  const std::string what = "failure";
  json body = {{"message", message}, {"bad_input", bad_input}};
  Headers h = auth();
  h.push_back("Content-Type: application/json");
  HttpResponse r = call(what, "POST", "/leases/" + segment(lease_id) + "/failure",
                        body.dump(-1, ' ', false, json::error_handler_t::replace), h);
  if (r.status == 409) return false;
  if (r.status < 200 || r.status >= 300) throw ProtocolError(what, r);
  return true;
}

void ProtocolClient::sign_off() {
  const std::string what = "sign-off";
  HttpResponse r = call(what, "POST", "/workers/" + segment(worker_id_) + "/sign-off", "", auth(), 10);
  if (r.status < 200 || r.status >= 300) throw ProtocolError(what, r);
}

bool ProtocolClient::get_blob(const std::string& sha256, const std::function<void(const char*, size_t)>& sink) {
  const std::string what = "blob " + sha256;
  HttpResponse r = http_.download("/blobs/" + segment(sha256), sink, auth(), 6 * 3600);  // stalls end it sooner
  if (r.status == 404) return false;
  if (r.status != 200) throw ProtocolError(what, r);
  return true;
}

}  // namespace bakefarm
