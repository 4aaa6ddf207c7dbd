// daemon.h: the lease loop of docs/protocol.md (`bakefarm-worker run`, cmd/run.cpp).
#pragma once

#include <string>

namespace bakefarm {

struct DaemonConfig {
  std::string server;     // scheduler base URL
  std::string token;      // the farm's worker token (registration only)
  std::string name;       // default: host name
  std::string cache_dir;  // blobs, zone layouts, spool
  int threads = 0;        // 0 = all cores
  bool once = false;      // one job, then sign off and exit
  int wait_s = 30;        // long-poll wait (the server caps it at 60)
  double grace_s = 25;    // on SIGTERM: finish the job if it ends within this, else sign off
  // Retries when the server is unreachable or busy. The cap is short because an answer to any
  // call (a heartbeat) already ends the wait early, and a refused connection costs nothing.
  double backoff_initial_s = 1, backoff_max_s = 10;
  size_t scenes = 2;  // Embree scenes kept in memory (last zones)
  // Batch leases (docs/protocol.md): after a job that took less than `batch_below_s` from its
  // lease to its upload, the next lease asks for up to `max_batch` jobs; 1 = one job a lease.
  int max_batch = 1;
  double batch_below_s = 1.0;
};

// Runs until SIGTERM/SIGINT (or one job with `once`). Returns the process exit code: 0 after a
// clean stop, 2 when the server refuses the worker token, 1 on other fatal errors.
int run_daemon(const DaemonConfig& config);

}  // namespace bakefarm
