// http_client_test.cpp: the libcurl client, backoff and the typed protocol calls against a
// loopback server.
#include "worker/http_client.h"
#include "worker/protocol.h"
#include "worker/test_http_server.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <ctime>
#include <mutex>

namespace bakefarm {
namespace {

using testing::TestHttpServer;
using testing::TestRequest;
using testing::TestResponse;
using nlohmann::json;

// A one-way event between the test and a server handler. Waits are bounded (60 s) only so a
// broken client fails the test instead of hanging it; no test depends on how long they take.
class Event {
 public:
  void set() {
    std::lock_guard<std::mutex> lock(mutex_);
    set_ = true;
    cv_.notify_all();
  }
  bool wait() {
    std::unique_lock<std::mutex> lock(mutex_);
    return cv_.wait_for(lock, std::chrono::seconds(60), [this] { return set_; });
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  bool set_ = false;
};

// A port nothing listens on: bind, read the port, close.
int closed_port() {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  ::close(fd);
  return ntohs(addr.sin_port);
}

TEST(HttpClient, SendsMethodHeadersAndBodyAndReadsTheAnswer) {
  TestHttpServer server([](const TestRequest& r) {
    return TestResponse{201, "{\"echo\":\"" + r.body + "\"}", {"X-Reply: yes"}};
  });
  HttpClient client(server.url() + "/");
  HttpResponse r = client.request("POST", "/api/v1/thing", "hello", {"Authorization: Bearer abc"});
  EXPECT_EQ(r.status, 201);
  EXPECT_EQ(json::parse(r.body)["echo"], "hello");
  EXPECT_EQ(r.header("x-reply"), "yes");
  auto requests = server.requests();
  ASSERT_EQ(requests.size(), 1u);
  EXPECT_EQ(requests[0].method, "POST");
  EXPECT_EQ(requests[0].target, "/api/v1/thing");
  EXPECT_EQ(requests[0].header("authorization"), "Bearer abc");
  EXPECT_EQ(requests[0].header("expect"), "");  // no 100-continue round trip
}

TEST(HttpClient, PutUploadsTheExactBytes) {
  std::string big(3 << 20, '\0');
  for (size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>(i * 7 + (i >> 9));
  TestHttpServer server([](const TestRequest& r) { return TestResponse{200, std::to_string(r.body.size())}; });
  HttpClient client(server.url());
  HttpResponse r = client.request("PUT", "/blob", big, {"X-Content-SHA256: 00"});
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.body, std::to_string(big.size()));
  EXPECT_EQ(server.requests()[0].body, big);
  EXPECT_EQ(server.requests()[0].method, "PUT");
}

TEST(HttpClient, ErrorStatusesAreAnswersNotExceptions) {
  TestHttpServer server([](const TestRequest& r) { return TestResponse{r.target == "/missing" ? 404 : 503, "nope"}; });
  HttpClient client(server.url());
  EXPECT_EQ(client.request("GET", "/missing").status, 404);
  EXPECT_EQ(client.request("GET", "/busy").status, 503);
}

TEST(HttpClient, DownloadStreamsTheBodyOnlyOnSuccess) {
  TestHttpServer server([](const TestRequest& r) {
    return r.target == "/ok" ? TestResponse{200, std::string(100000, 'x')} : TestResponse{404, "not here"};
  });
  HttpClient client(server.url());
  std::string got;
  HttpResponse r = client.download("/ok", [&](const char* d, size_t n) { got.append(d, n); });
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(got, std::string(100000, 'x'));
  got.clear();
  r = client.download("/gone", [&](const char* d, size_t n) { got.append(d, n); });
  EXPECT_EQ(r.status, 404);
  EXPECT_EQ(got, "");
  EXPECT_EQ(r.body, "not here");
}

TEST(HttpClient, RefusedConnectionIsATransportError) {
  HttpClient client("http://127.0.0.1:" + std::to_string(closed_port()));
  try {
    client.request("GET", "/");
    FAIL() << "expected a TransportError";
  } catch (const TransportError& e) {
    EXPECT_FALSE(e.aborted());
  }
}

TEST(HttpClient, SlowServerTimesOut) {
  Event release;  // the handler answers only when the test says so (or after the 60 s bound)
  TestHttpServer server([&](const TestRequest&) {
    release.wait();
    return TestResponse{200, "late"};
  });
  HttpClient client(server.url());
  try {
    client.request("GET", "/", "", {}, 0.3);
    ADD_FAILURE() << "expected a timeout before the server answered";
  } catch (const TransportError& e) {
    EXPECT_FALSE(e.aborted());
  }
  release.set();
}

TEST(HttpClient, HangUpWithoutAnswerIsATransportError) {
  TestHttpServer server([](const TestRequest&) {
    TestResponse r;
    r.hang_up = true;
    return r;
  });
  HttpClient client(server.url());
  EXPECT_THROW(client.request("GET", "/"), TransportError);
}

TEST(HttpClient, AbortPredicateStopsALongPoll) {
  Event arrived, release;
  TestHttpServer server([&](const TestRequest&) {
    arrived.set();
    release.wait();  // a long poll that would answer only after the 60 s bound
    return TestResponse{204, ""};
  });
  std::atomic<bool> stop{false};
  HttpClient client(server.url(), HttpClient::Options{5, 120, [&] { return stop.load(); }});
  std::thread t([&] {
    arrived.wait();  // the poll is open on the server: now stop it
    stop = true;
  });
  try {
    client.request("POST", "/lease?wait=60");
    ADD_FAILURE() << "expected an aborted transfer";
  } catch (const TransportError& e) {
    EXPECT_TRUE(e.aborted());
  }
  t.join();
  release.set();
}

TEST(HttpClient, EveryAnswerIsToldToTheContactNoAnswerIsNot) {
  TestHttpServer server([](const TestRequest&) { return TestResponse{503, "busy"}; });
  ServerContact contact;
  HttpClient::Options options;
  options.contact = &contact;
  HttpClient client(server.url(), options);
  EXPECT_EQ(client.request("GET", "/").status, 503);
  EXPECT_EQ(contact.answers(), 1u);
  HttpClient refused("http://127.0.0.1:" + std::to_string(closed_port()), options);
  EXPECT_THROW(refused.request("GET", "/"), TransportError);
  EXPECT_EQ(contact.answers(), 1u);
}

TEST(HttpClient, RetryAfterInSecondsOrAsADate) {
  HttpResponse r;
  EXPECT_LT(r.retry_after_s(), 0);
  r.headers["retry-after"] = "7";
  EXPECT_EQ(r.retry_after_s(), 7);
  r.headers["retry-after"] = "99999999999";
  EXPECT_EQ(r.retry_after_s(), 3600);  // clamped: a server cannot park a worker for days
  r.headers["retry-after"] = "soon";
  EXPECT_LT(r.retry_after_s(), 0);
  char date[64];
  const time_t later = std::time(nullptr) + 120;
  std::strftime(date, sizeof date, "%a, %d %b %Y %H:%M:%S GMT", std::gmtime(&later));
  r.headers["retry-after"] = date;
  EXPECT_GE(r.retry_after_s(), 100);  // 120 s minus the seconds this test took
  EXPECT_LE(r.retry_after_s(), 120);
}

TEST(Backoff, DoublesToTheCapWithJitterInTheUpperHalf) {
  Backoff b(1, 60, 42);
  double nominal = 1;
  for (int i = 0; i < 12; ++i) {
    double d = b.next();
    EXPECT_GE(d, nominal / 2) << i;
    EXPECT_LE(d, nominal) << i;
    nominal = std::min(60.0, nominal * 2);
  }
  b.reset();
  EXPECT_LE(b.next(), 1.0);
}

TEST(Backoff, JitterSpreadsClients) {
  Backoff a(1, 60, 1), b(1, 60, 2);
  for (int i = 0; i < 5; ++i) {
    a.next();
    b.next();
  }
  EXPECT_NE(a.next(), b.next());
}

TEST(Retries, RetriesServerErrorsAndTransportErrorsThenSucceeds) {
  std::atomic<int> calls{0};
  TestHttpServer server([&](const TestRequest&) {
    int n = ++calls;
    if (n == 1) {
      TestResponse r;
      r.hang_up = true;
      return r;
    }
    return n < 4 ? TestResponse{503, "busy"} : TestResponse{200, "ok"};
  });
  HttpClient client(server.url());
  Backoff backoff(0.01, 0.05);
  std::vector<std::string> reasons;
  HttpResponse r = with_retries([&] { return client.request("GET", "/"); }, backoff, {}, 0,
                                [&](const std::string& why, double) { reasons.push_back(why); });
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(calls.load(), 4);
  ASSERT_EQ(reasons.size(), 3u);
  EXPECT_NE(reasons[1].find("503"), std::string::npos);
}

TEST(Retries, ClientErrorsAreNotRetried) {
  std::atomic<int> calls{0};
  TestHttpServer server([&](const TestRequest&) {
    ++calls;
    return TestResponse{422, "bad"};
  });
  HttpClient client(server.url());
  Backoff backoff(0.01, 0.05);
  EXPECT_EQ(with_retries([&] { return client.request("GET", "/"); }, backoff, {}).status, 422);
  EXPECT_EQ(calls.load(), 1);
}

TEST(Retries, GivesUpAfterMaxAttemptsAndStopsOnRequest) {
  HttpClient client("http://127.0.0.1:" + std::to_string(closed_port()));
  Backoff backoff(0.01, 0.02);
  int tries = 0;
  EXPECT_THROW(with_retries(
                   [&] {
                     ++tries;
                     return client.request("GET", "/");
                   },
                   backoff, {}, 3),
               TransportError);
  EXPECT_EQ(tries, 3);
  // Stop turns true while the retry sleeps an hour: only an interrupted sleep lets this end.
  std::atomic<bool> stop{false};
  Backoff slow(3600, 3600);
  int calls = 0;
  EXPECT_THROW(with_retries(
                   [&] {
                     ++calls;
                     return client.request("GET", "/");
                   },
                   slow, [&] { return stop.load(); }, 0, [&](const std::string&, double) { stop = true; }),
               Stopped);
  EXPECT_EQ(calls, 1);
}

TEST(Protocol, ApiRootAcceptsBaseUrlOrApiUrl) {
  EXPECT_EQ(ProtocolClient::api_root("http://h:1"), "http://h:1/api/v1");
  EXPECT_EQ(ProtocolClient::api_root("http://h:1/"), "http://h:1/api/v1");
  EXPECT_EQ(ProtocolClient::api_root("http://h:1/api/v1/"), "http://h:1/api/v1");
}

TEST(Protocol, CallsMapStatusesPerTheContract) {
  TestHttpServer server([](const TestRequest& r) -> TestResponse {
    const std::string& t = r.target;
    if (t == "/api/v1/workers/register") {
      if (r.header("authorization") != "Bearer farm") return {401, "{\"detail\":\"token\"}"};
      json body = json::parse(r.body);
      if (!body.contains("name") || !body.contains("threads")) return {422, "{}"};
      return {201, R"({"worker_id":"w/1","session_token":"s1","heartbeat_interval_s":2,"lease_seconds":10})"};
    }
    if (r.header("authorization") != "Bearer s1") return {403, "{}"};
    if (t == "/api/v1/workers/w%2F1/lease?wait=1") {
      return {200, R"({"lease_id":"L1","lease_expiry":"2030-01-01T00:00:00Z","job":{"job_id":"j"}})"};
    }
    if (t == "/api/v1/leases/L1/heartbeat") return {200, R"({"action":"continue","lease_expiry":"x"})"};
    if (t == "/api/v1/leases/L2/heartbeat") return {200, R"({"action":"abort","lease_expiry":"x"})"};
    if (t == "/api/v1/leases/L3/heartbeat") return {409, "{}"};
    if (t == "/api/v1/leases/L1/result") {
      if (r.header("x-content-sha256") != "abc") return {422, "{\"detail\":\"hash\"}"};
      return {201, R"({"sha256":"abc"})"};
    }
    if (t == "/api/v1/leases/L2/result") return {200, R"({"sha256":"abc"})"};
    if (t == "/api/v1/leases/L3/result") return {409, "{}"};
    if (t == "/api/v1/leases/L1/failure") {
      json body = json::parse(r.body);
      return body["bad_input"] == true ? TestResponse{200, "{}"} : TestResponse{500, "{}"};
    }
    if (t == "/api/v1/leases/L3/failure") return {409, "{}"};
    if (t == "/api/v1/workers/w%2F1/sign-off") return {204, ""};
    if (t.rfind("/api/v1/blobs/", 0) == 0)
      return t.size() == 14 + 64 ? TestResponse{404, "{}"} : TestResponse{422, "{}"};
    return {404, "unknown " + t};
  });
  ProtocolClient client(server.url());
  EXPECT_THROW(client.register_worker("wrong", "n", "h", "0.1", 2), ProtocolError);
  Registration reg = client.register_worker("farm", "n", "h", "0.1", 2);
  EXPECT_EQ(reg.worker_id, "w/1");
  EXPECT_EQ(reg.heartbeat_interval_s, 2);
  EXPECT_EQ(reg.lease_seconds, 10);
  auto lease = client.lease(1);
  ASSERT_TRUE(lease);
  EXPECT_EQ(lease->lease_id, "L1");
  EXPECT_EQ(lease->job["job_id"], "j");
  EXPECT_EQ(client.heartbeat("L1", 1, 4), HeartbeatAction::kContinue);
  EXPECT_EQ(client.heartbeat("L2", 1, 4), HeartbeatAction::kAbort);
  EXPECT_EQ(client.heartbeat("L3", 1, 4), HeartbeatAction::kLost);
  EXPECT_EQ(client.upload_result("L1", "bytes", "abc"), UploadOutcome::kRecorded);
  EXPECT_EQ(client.upload_result("L1", "bytes", "abd"), UploadOutcome::kRejected);
  EXPECT_EQ(client.upload_result("L2", "bytes", "abc"), UploadOutcome::kAlreadyRecorded);
  EXPECT_EQ(client.upload_result("L3", "bytes", "abc"), UploadOutcome::kLost);
  EXPECT_TRUE(client.report_failure("L1", "broken", true));
  EXPECT_FALSE(client.report_failure("L3", "broken", false));
  try {
    client.report_failure("L1", "broken", false);
    FAIL();
  } catch (const ProtocolError& e) {
    EXPECT_EQ(e.status(), 500);
  }
  EXPECT_FALSE(client.get_blob(std::string(64, 'a'), [](const char*, size_t) {}));
  client.sign_off();
  // Every call after registration carried the session token, and the heartbeat its progress.
  for (const auto& r : server.requests())
    if (r.target != "/api/v1/workers/register") {
      EXPECT_EQ(r.header("authorization"), "Bearer s1") << r.target;
    }
  for (const auto& r : server.requests())
    if (r.target == "/api/v1/leases/L1/heartbeat") {
      EXPECT_EQ(json::parse(r.body), json({{"done", 1}, {"total", 4}}));
    }
}

TEST(Protocol, LeaseAnswers204AsNoJob) {
  TestHttpServer server([](const TestRequest&) { return TestResponse{204, ""}; });
  ProtocolClient client(server.url());
  client.set_session("w", "s");
  EXPECT_FALSE(client.lease(1).has_value());
}

TEST(Protocol, ErrorsKeepTheServersMessageAndRetryAfter) {
  HttpResponse r;
  r.status = 507;
  r.body = R"({"detail":"result store full: 0 bytes free on /data"})";
  r.headers["retry-after"] = "30";
  ProtocolError e("upload", r);
  EXPECT_EQ(e.status(), 507);
  EXPECT_EQ(e.detail(), "result store full: 0 bytes free on /data");
  EXPECT_EQ(e.retry_after_s(), 30);
  r.body = "<html>bad gateway</html>";
  r.headers.clear();
  ProtocolError plain("upload", r);
  EXPECT_EQ(plain.detail(), "<html>bad gateway</html>");
  EXPECT_LT(plain.retry_after_s(), 0);
}

TEST(Protocol, RetryProtocolWaitsTheServersRetryAfterAndSaysWhy) {
  std::atomic<int> calls{0};
  TestHttpServer server([&](const TestRequest&) {
    return ++calls == 1 ? TestResponse{507, R"({"detail":"store full"})", {"Retry-After: 1"}}
                        : TestResponse{200, R"({"action":"continue"})"};
  });
  ProtocolClient client(server.url());
  client.set_session("w", "s");
  Backoff backoff(0.01, 0.02);  // far shorter than what the server asked for
  std::vector<RetryReason> reasons;
  EXPECT_EQ(retry_protocol([&] { return client.heartbeat("L", 0, 1); }, backoff, {},
                           [&](const RetryReason& why) { reasons.push_back(why); }),
            HeartbeatAction::kContinue);
  ASSERT_EQ(reasons.size(), 1u);
  EXPECT_EQ(reasons[0].status, 507);
  EXPECT_EQ(reasons[0].message, "store full");
  EXPECT_TRUE(reasons[0].server_delay);
  EXPECT_GE(reasons[0].delay_s, 1.0);
  EXPECT_LE(reasons[0].delay_s, 1.1);  // jitter kept, within 10%
}

TEST(Protocol, AnAnswerToAnotherCallEndsTheBackOffAfterNoAnswer) {
  // The first try finds nobody and would sleep an hour; while it sleeps another client (the
  // heartbeat) gets an answer: the retry goes at once, and the back-off starts over.
  TestHttpServer server([](const TestRequest&) { return TestResponse{200, R"({"action":"continue"})"}; });
  ServerContact contact;
  HttpClient::Options options;
  options.contact = &contact;
  ProtocolClient down("http://127.0.0.1:" + std::to_string(closed_port()), options);
  ProtocolClient up(server.url(), options), beat(server.url(), options);  // one client per thread
  down.set_session("w", "s");
  up.set_session("w", "s");
  beat.set_session("w", "s");
  Backoff backoff(3600, 3600);
  std::thread heartbeat;
  int tries = 0;
  HeartbeatAction a =
      retry_protocol([&] { return ++tries == 1 ? down.heartbeat("L", 0, 1) : up.heartbeat("L", 0, 1); }, backoff, {},
                     [&](const RetryReason& why) {
                       EXPECT_EQ(why.status, 0);
                       heartbeat = std::thread([&] { beat.heartbeat("L", 0, 1); });
                     },
                     &contact);
  heartbeat.join();
  EXPECT_EQ(a, HeartbeatAction::kContinue);
  EXPECT_EQ(tries, 2);
  EXPECT_EQ(backoff.attempts(), 0);
}

TEST(Protocol, RetryProtocolRetriesOnlyWhatTheServerMightStillAnswer) {
  std::atomic<int> calls{0};
  TestHttpServer server([&](const TestRequest&) {
    return ++calls < 3 ? TestResponse{502, "gateway"} : TestResponse{200, R"({"action":"continue"})"};
  });
  ProtocolClient client(server.url());
  client.set_session("w", "s");
  Backoff backoff(0.01, 0.02);
  EXPECT_EQ(retry_protocol([&] { return client.heartbeat("L", 0, 1); }, backoff, {}), HeartbeatAction::kContinue);
  EXPECT_EQ(calls.load(), 3);
  TestHttpServer refusing([](const TestRequest&) { return TestResponse{403, "{}"}; });
  ProtocolClient other(refusing.url());
  EXPECT_THROW(retry_protocol([&] { return other.heartbeat("L", 0, 1); }, backoff, {}), ProtocolError);
}

TEST(Protocol, BatchLeaseAsksForMaxJobsAndReadsEveryLease) {
  std::string target;
  TestHttpServer server([&](const TestRequest& r) {
    target = r.target;
    return TestResponse{200, R"({"lease_id":"a","lease_expiry":"t1","job":{"job_id":"j0"},"more":[)"
                             R"({"lease_id":"b","lease_expiry":"t2","job":{"job_id":"j1"}}]})"};
  });
  ProtocolClient client(server.url());
  client.set_session("w1", "s");
  std::vector<Lease> leases = client.lease_batch(0, 8);
  EXPECT_EQ(target, "/api/v1/workers/w1/lease?wait=0&max_jobs=8");
  ASSERT_EQ(leases.size(), 2u);
  EXPECT_EQ(leases[0].lease_id, "a");
  EXPECT_EQ(leases[1].lease_id, "b");
  EXPECT_EQ(leases[1].job["job_id"], "j1");
  // one job a lease: the old query and document
  ASSERT_TRUE(client.lease(0).has_value());
  EXPECT_EQ(target, "/api/v1/workers/w1/lease?wait=0");
}

TEST(Protocol, BatchHeartbeatAnswersEachLeaseOnItsOwn) {
  std::string body;
  TestHttpServer server([&](const TestRequest& r) {
    body = r.body;
    return TestResponse{200, R"({"leases":[{"lease_id":"a","status":200,"action":"continue"},)"
                             R"({"lease_id":"b","status":409,"action":null,"detail":"gone"},)"
                             R"({"lease_id":"c","status":200,"action":"abort"}]})"};
  });
  ProtocolClient client(server.url());
  client.set_session("w1", "s");
  std::vector<HeartbeatAction> got = client.heartbeat_batch({"a", "b", "c"});
  EXPECT_EQ(
      got, (std::vector<HeartbeatAction>{HeartbeatAction::kContinue, HeartbeatAction::kLost, HeartbeatAction::kAbort}));
  EXPECT_NE(body.find(R"("lease_id":"b")"), std::string::npos);
  EXPECT_THROW(client.heartbeat_batch({"a"}), ProtocolError);  // three answers for one lease
}

}  // namespace
}  // namespace bakefarm
