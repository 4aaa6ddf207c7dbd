// signals.h: SIGTERM / SIGINT as a stop request the daemon's threads poll (docs/protocol.md,
// "Shutdown"): the first signal asks for a graceful stop, the second for an immediate one.
#pragma once

#include "util/clock.h"

#include <mutex>
#include <optional>

namespace bakefarm {

// Installs the handlers of SIGTERM and SIGINT and ignores SIGPIPE (a closed connection is an
// error the HTTP client reports, not a reason to die). Call once, before any thread starts.
void install_stop_signals();

// Reads the signals counted by the handlers. A signal within 1 s of the first is the same
// request: a terminal's Ctrl-C reaches `bakefarm worker` and its children at once, and it
// forwards one more.
class Shutdown {
 public:
  bool requested();
  bool immediate();
  // Seconds left of the grace period (infinite before any signal).
  double grace_left(double grace_s);

 private:
  std::mutex mutex_;
  std::optional<Clock::time_point> since_;
};

}  // namespace bakefarm
