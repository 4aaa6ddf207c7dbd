// contact.h: "the server answered". Every HTTP client of one daemon bumps the same count on each
// answer (any status), so a retry that sleeps because it got no answer wakes as soon as another
// call (a heartbeat) gets through, instead of waiting out its back-off.
#pragma once

#include <atomic>
#include <cstdint>

namespace bakefarm {

class ServerContact {
 public:
  void answered() { answers_.fetch_add(1, std::memory_order_relaxed); }
  uint64_t answers() const { return answers_.load(std::memory_order_relaxed); }

 private:
  std::atomic<uint64_t> answers_{0};
};

}  // namespace bakefarm
