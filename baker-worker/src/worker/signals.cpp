// signals.cpp: the async-signal-safe handler (atomics and clock_gettime only) and Shutdown.
#include "worker/signals.h"

#include "util/log.h"

#include <atomic>
#include <cmath>
#include <csignal>
#include <ctime>

namespace bakefarm {
namespace {

// Signals counted, and when the first came (CLOCK_MONOTONIC ns; clock_gettime is
// async-signal-safe).
std::atomic<int> g_signals{0};
std::atomic<long long> g_first_signal_ns{0};
extern "C" void on_signal(int) {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  const long long now = ts.tv_sec * 1000000000LL + ts.tv_nsec;
  long long first = 0;
  if (g_first_signal_ns.compare_exchange_strong(first, now)) {
    g_signals.store(1);
  } else if (now - first > 1000000000LL) {
    g_signals.fetch_add(1);
  }
}

}  // namespace

void install_stop_signals() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
}

bool Shutdown::requested() {
  if (g_signals.load() == 0) return false;
  std::lock_guard<std::mutex> lock(mutex_);
  if (!since_) {
    since_ = Clock::now();
    Log::info("shutdown requested", {{"signals", g_signals.load()}});
  }
  return true;
}

bool Shutdown::immediate() {
  return requested() && g_signals.load() > 1;
}

double Shutdown::grace_left(double grace_s) {
  if (!requested()) return INFINITY;
  std::lock_guard<std::mutex> lock(mutex_);
  return grace_s - seconds_since(*since_);
}

}  // namespace bakefarm
