// clock.h: the monotonic clock the worker measures waits and durations with.
#pragma once

#include <chrono>

namespace bakefarm {

using Clock = std::chrono::steady_clock;

inline double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

}  // namespace bakefarm
