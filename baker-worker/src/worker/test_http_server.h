// test_http_server.h: a tiny HTTP/1.1 server on a loopback port for the client's tests.
// One thread accepts; each connection is served on its own thread, one request per
// connection ("Connection: close"), by a handler the test gives.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <functional>
#include <map>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace bakefarm::testing {

struct TestRequest {
  std::string method, target;
  std::map<std::string, std::string> headers;  // names lowercased
  std::string body;
  std::string header(const std::string& name) const {
    auto it = headers.find(name);
    return it == headers.end() ? "" : it->second;
  }
};

struct TestResponse {
  TestResponse(int status_ = 200, std::string body_ = {}, std::vector<std::string> headers_ = {}, int delay_ms_ = 0)
      : status(status_), body(std::move(body_)), headers(std::move(headers_)), delay_ms(delay_ms_) {}
  int status = 200;
  std::string body;
  std::vector<std::string> headers;
  int delay_ms = 0;      // wait before answering (timeouts)
  bool hang_up = false;  // close the connection without an answer
};

class TestHttpServer {
 public:
  using Handler = std::function<TestResponse(const TestRequest&)>;
  explicit TestHttpServer(Handler handler) : handler_(std::move(handler)) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    int one = 1;
    ::setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || ::listen(fd_, 64) != 0)
      throw std::runtime_error("test server: cannot listen");
    socklen_t len = sizeof addr;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
    accept_thread_ = std::thread([this] { accept_loop(); });
  }
  ~TestHttpServer() {
    stop_ = true;
    accept_thread_.join();
    ::close(fd_);
    std::vector<std::thread> threads;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      threads.swap(connections_);
    }
    for (auto& t : threads) t.join();
  }
  int port() const { return port_; }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  std::vector<TestRequest> requests() {
    std::lock_guard<std::mutex> lock(mutex_);
    return requests_;
  }

 private:
  void accept_loop() {
    while (!stop_) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;
      int c = ::accept(fd_, nullptr, nullptr);
      if (c < 0) continue;
      std::lock_guard<std::mutex> lock(mutex_);
      connections_.emplace_back([this, c] { serve(c); });
    }
  }
  // Reads until the headers and Content-Length bytes of body have arrived.
  bool read_request(int c, TestRequest& req) {
    std::string data;
    char buf[65536];
    size_t header_end = std::string::npos, need = 0;
    while (true) {
      if (header_end == std::string::npos) {
        header_end = data.find("\r\n\r\n");
        if (header_end != std::string::npos) {
          std::string head = data.substr(0, header_end);
          size_t line_end = head.find("\r\n");
          std::string first = head.substr(0, line_end);
          size_t sp1 = first.find(' '), sp2 = first.rfind(' ');
          req.method = first.substr(0, sp1);
          req.target = first.substr(sp1 + 1, sp2 - sp1 - 1);
          size_t pos = line_end == std::string::npos ? head.size() : line_end + 2;
          while (pos < head.size()) {
            size_t e = head.find("\r\n", pos);
            if (e == std::string::npos) e = head.size();
            std::string line = head.substr(pos, e - pos);
            size_t colon = line.find(':');
            if (colon != std::string::npos) {
              std::string name = line.substr(0, colon);
              std::transform(name.begin(), name.end(), name.begin(), [](unsigned char ch) { return std::tolower(ch); });
              size_t v = line.find_first_not_of(' ', colon + 1);
              req.headers[name] = v == std::string::npos ? "" : line.substr(v);
            }
            pos = e + 2;
          }
          need = req.headers.count("content-length") ? std::stoul(req.headers["content-length"]) : 0;
        }
      }
      if (header_end != std::string::npos && data.size() >= header_end + 4 + need) {
        req.body = data.substr(header_end + 4, need);
        return true;
      }
      pollfd p{c, POLLIN, 0};
      if (::poll(&p, 1, 5000) <= 0) return false;
      ssize_t n = ::recv(c, buf, sizeof buf, 0);
      if (n <= 0) return false;
      data.append(buf, static_cast<size_t>(n));
    }
  }
  void serve(int c) {
    TestRequest req;
    if (read_request(c, req)) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        requests_.push_back(req);
      }
      TestResponse res = handler_(req);
      for (int waited = 0; waited < res.delay_ms && !stop_; waited += 10)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      if (!res.hang_up && !stop_) {
        std::string out = "HTTP/1.1 " + std::to_string(res.status) +
                          " X\r\nContent-Length: " + std::to_string(res.body.size()) + "\r\nConnection: close\r\n";
        for (const auto& h : res.headers) out += h + "\r\n";
        out += "\r\n" + res.body;
        size_t off = 0;
        while (off < out.size()) {
          ssize_t n = ::send(c, out.data() + off, out.size() - off, MSG_NOSIGNAL);
          if (n <= 0) break;
          off += static_cast<size_t>(n);
        }
      }
    }
    ::close(c);
  }

  Handler handler_;
  int fd_ = -1, port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread accept_thread_;
  std::mutex mutex_;
  std::vector<std::thread> connections_;
  std::vector<TestRequest> requests_;
};

}  // namespace bakefarm::testing
