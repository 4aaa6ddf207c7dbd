// heartbeat.h: the thread that keeps one job's lease (docs/protocol.md, "Heartbeat"): it
// heartbeats every interval with the bake's progress, and turns "abort", 409 (or 403/404) and a
// SIGTERM that the job would not survive into the bake's cancel flag.
#pragma once

#include "util/clock.h"
#include "worker/contact.h"
#include "worker/protocol.h"
#include "worker/signals.h"

#include <atomic>
#include <condition_variable>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace bakefarm {

enum class StopReason { kNone = 0, kAbort, kLost, kShutdown };

// What stopped a job, for the log.
const char* reason_name(StopReason r);

// The shared state of one job between the main thread and its heartbeat thread.
struct JobState {
  std::atomic<bool> cancel{false};
  std::atomic<int> reason{0};
  std::atomic<long> done{0}, total{0};
  enum Phase { kPreparing, kBaking, kFinishing };
  std::atomic<int> phase{kPreparing};  // downloads and scene / the bake / spool and upload
  Clock::time_point bake_start = Clock::now();
  std::mutex mutex;
  void stop(StopReason r) {
    int expected = 0;
    reason.compare_exchange_strong(expected, static_cast<int>(r));
    cancel = true;
  }
  StopReason why() const { return static_cast<StopReason>(reason.load()); }
  // The server said the lease is no longer ours (409, 403/404) or asked to abort: nothing of
  // this job can be recorded any more.
  bool lease_gone() const { return why() == StopReason::kLost || why() == StopReason::kAbort; }
};

// Runs from construction until stop() (or destruction), with its own HTTP client on the
// session of `main`.
class Heartbeat {
 public:
  // `grace_s` is the SIGTERM grace period of DaemonConfig.
  // `waiting`: leases of the same batch not started yet, renewed with each beat (one
  // heartbeatLeases call) so that a job longer than expected does not let them expire.
  Heartbeat(const std::string& server, double grace_s, const ProtocolClient& main, double interval_s,
            std::string lease_id, JobState& state, Shutdown& shutdown, ServerContact& contact,
            std::vector<std::string> waiting = {});
  ~Heartbeat();
  void stop();

 private:
  bool stopping();
  void run();
  void check_shutdown();
  void beat();

  double grace_s_;
  double interval_s_;
  std::string lease_id_;
  std::vector<std::string> waiting_;
  JobState& state_;
  Shutdown& shutdown_;
  ServerContact& contact_;
  ProtocolClient client_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace bakefarm
