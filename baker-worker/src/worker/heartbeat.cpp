// heartbeat.cpp: the lease keeper of one job.
#include "worker/heartbeat.h"

#include "util/log.h"

#include <algorithm>

namespace bakefarm {

const char* reason_name(StopReason r) {
  switch (r) {
    case StopReason::kAbort: return "server asked to abort";
    case StopReason::kLost: return "lease lost (409)";
    case StopReason::kShutdown: return "shutdown: the job would not end within the grace period";
    default: return "none";
  }
}

Heartbeat::Heartbeat(const std::string& server, double grace_s, const ProtocolClient& main, double interval_s,
                     std::string lease_id, JobState& state, Shutdown& shutdown, ServerContact& contact,
                     std::vector<std::string> waiting)
    : grace_s_(grace_s),
      interval_s_(interval_s),
      lease_id_(std::move(lease_id)),
      waiting_(std::move(waiting)),
      state_(state),
      shutdown_(shutdown),
      contact_(contact),
      client_(server, HttpClient::Options{5, std::max(5.0, interval_s * 2), [this] { return stopping(); }}) {
  client_.set_session(main.worker_id(), main.session_token());
  thread_ = std::thread([this] { run(); });
}

Heartbeat::~Heartbeat() {
  stop();
}

void Heartbeat::stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

bool Heartbeat::stopping() {
  std::lock_guard<std::mutex> lock(mutex_);
  return stop_;
}

void Heartbeat::run() {
  auto next = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(interval_s_));
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stop_) {
    wake_.wait_for(lock, std::chrono::milliseconds(50), [this] { return stop_; });
    if (stop_) break;
    lock.unlock();
    check_shutdown();
    if (Clock::now() >= next && !state_.lease_gone()) {  // a lost lease is not beaten back to life
      beat();
      next = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(interval_s_));
    }
    lock.lock();
  }
}

// On SIGTERM: keep baking only if the progress so far says the job ends within the grace
// period (with room for the upload); a second signal stops at once.
void Heartbeat::check_shutdown() {
  if (state_.cancel || !shutdown_.requested() || state_.phase == JobState::kFinishing) return;
  if (state_.phase == JobState::kPreparing) {  // nothing baked yet: hand the job back now
    Log::info("stopping the job for shutdown before its bake");
    state_.stop(StopReason::kShutdown);
    return;
  }
  const double left = shutdown_.grace_left(grace_s_) - 2.0;  // room for spool + upload
  const long done = state_.done, total = state_.total;
  const double elapsed = seconds_since(state_.bake_start);
  bool give_up = shutdown_.immediate() || left <= 0;
  if (!give_up && total > 0) {
    if (done > 0) give_up = elapsed / done * (total - done) > left;
    else give_up = elapsed > std::min(2.0, left);  // no progress yet: no estimate
  }
  if (give_up) {
    Log::info("stopping the bake for shutdown", {{"done", done}, {"total", total}, {"grace_left_s", left}});
    state_.stop(StopReason::kShutdown);
  }
}

// Any answer also tells contact_ (after acting on it: a retry it wakes sees the lease's fate).
void Heartbeat::beat() {
  try {
    std::string expiry;
    HeartbeatAction a = client_.heartbeat(lease_id_, state_.done, state_.total, &expiry);
    if (a == HeartbeatAction::kAbort) {
      Log::warn("heartbeat: server asked to abort");
      state_.stop(StopReason::kAbort);
    } else if (a == HeartbeatAction::kLost) {
      Log::warn("heartbeat: lease lost (409)");
      state_.stop(StopReason::kLost);
    }
    contact_.answered();
  } catch (const TransportError& e) {
    if (!e.aborted()) Log::warn("heartbeat: no answer", {{"error", e.what()}});
  } catch (const ProtocolError& e) {
    if (e.status() == 403 || e.status() == 404) {  // not (or no longer) a lease of ours: it cannot come back
      Log::warn("heartbeat: the server does not know this lease as ours; dropping the job", {{"error", e.what()}});
      state_.stop(StopReason::kLost);
    } else {
      Log::warn("heartbeat: unexpected answer", {{"error", e.what()}});
    }
    contact_.answered();
  } catch (const std::exception& e) {
    Log::warn("heartbeat: unexpected answer", {{"error", e.what()}});
  }
  if (waiting_.empty()) return;
  try {  // what they answer is acted on when each one's turn comes (the daemon renews them again)
    client_.heartbeat_batch(waiting_);
  } catch (const std::exception& e) {
    Log::warn("heartbeat: renewing the batch's waiting leases failed", {{"error", e.what()}});
  }
}

}  // namespace bakefarm
