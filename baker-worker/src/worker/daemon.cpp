// daemon.cpp: register, lease, download, bake, spool, upload, loop (docs/protocol.md).
//
// Threads: the main thread runs the loop and the bake (TBB workers under it); a heartbeat
// thread per job (heartbeat.h) keeps the lease, reports progress, and turns "abort", 409 or a
// SIGTERM that the job would not survive (signals.h) into the bake's cancel flag. Each thread
// has its own HTTP client.
#include "worker/daemon.h"

#include "bake/bake.h"
#include "bake/exr_io.h"
#include "bake/job.h"
#include "util/check.h"
#include "util/clock.h"
#include "util/log.h"
#include "worker/blob_cache.h"
#include "worker/heartbeat.h"
#include "worker/protocol.h"
#include "worker/scene_cache.h"
#include "worker/signals.h"
#include "worker/spool.h"

#include <OpenImageIO/imageio.h>
#include <tbb/info.h>
#include <unistd.h>

#include <deque>
#include <filesystem>
#include <functional>
#include <iterator>
#include <optional>

namespace bakefarm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

class FatalError : public std::runtime_error {
 public:
  FatalError(const std::string& what, int code) : std::runtime_error(what), code_(code) {}
  int code() const { return code_; }

 private:
  int code_;
};

class Daemon {
 public:
  explicit Daemon(DaemonConfig config)
      : config_(std::move(config)),
        client_(config_.server, HttpClient::Options{5, 60, {}, "bakefarm-worker", &contact_}),
        blobs_(config_.cache_dir),
        spool_((fs::path(config_.cache_dir) / "spool").string()),
        scenes_(config_.scenes),
        backoff_(config_.backoff_initial_s, config_.backoff_max_s) {}

  int run() {
    const int threads = config_.threads > 0 ? config_.threads : tbb::info::default_concurrency();
    ThreadSetup thread_setup(config_.threads);
    Log::info("starting", {{"server", config_.server},
                           {"cache", config_.cache_dir},
                           {"threads", threads},
                           {"version", BAKEFARM_VERSION}});
    try {
      client_.http().set_abort([this] { return shutdown_.requested(); });
      register_worker(threads);
      flush_spool();
      while (!shutdown_.requested()) {
        if (pending_.empty()) {
          pending_ = lease_next(threads);
          pending_renewed_ = Clock::now();
        }
        if (pending_.empty()) continue;
        Lease lease = std::move(pending_.front());
        pending_.pop_front();
        const auto start = Clock::now();
        process(lease);
        small_jobs_ = seconds_since(start) < config_.batch_below_s;
        if (config_.once) break;  // leases still pending go back with the sign-off
        renew_pending();
      }
    } catch (const Stopped&) {
      // a shutdown interrupted a wait; fall through to sign-off
    } catch (const FatalError& e) {
      Log::error(e.what());
      return e.code();
    }
    sign_off();
    Log::info("stopped");
    return 0;
  }

 private:
  std::function<bool()> on_shutdown() {
    return [this] { return shutdown_.requested(); };
  }
  std::function<void(const RetryReason&)> retry_log(const std::string& call) {
    return [call](const RetryReason& why) {
      if (why.status == 0) {
        Log::warn("server unreachable, retrying",
                  {{"call", call}, {"error", why.message}, {"retry_in_s", why.delay_s}});
      } else {  // the server answered: say what it said (a full store, an overloaded proxy, ...)
        Log::warn(why.server_delay ? "server busy, retrying when it asked" : "server error, retrying",
                  {{"call", call}, {"status", why.status}, {"error", why.message}, {"retry_in_s", why.delay_s}});
      }
    };
  }

  void register_worker(int threads) {
    char host[256] = {0};
    ::gethostname(host, sizeof host - 1);
    const std::string name = config_.name.empty() ? host : config_.name;
    try {
      reg_ =
          retry_protocol([&] { return client_.register_worker(config_.token, name, host, BAKEFARM_VERSION, threads); },
                         backoff_, on_shutdown(), retry_log("register"), &contact_);
    } catch (const ProtocolError& e) {
      if (e.status() == 401 || e.status() == 403)
        throw FatalError(std::string("the server refused the worker token: ") + e.what(), 2);
      throw FatalError(e.what(), 1);
    }
    registered_ = true;
    Log::set_context("worker_id", reg_.worker_id);
    Log::info(
        "registered",
        {{"name", name}, {"heartbeat_interval_s", reg_.heartbeat_interval_s}, {"lease_seconds", reg_.lease_seconds}});
  }

  // The next jobs: one, or after small jobs up to max_batch of one bake, each with its own lease.
  std::deque<Lease> lease_next(int threads) {
    const int max_jobs = small_jobs_ && !config_.once ? config_.max_batch : 1;
    try {
      std::vector<Lease> got = retry_protocol([&] { return client_.lease_batch(config_.wait_s, max_jobs); }, backoff_,
                                              on_shutdown(), retry_log("lease"), &contact_);
      if (got.size() > 1) Log::info("leased a batch", {{"jobs", got.size()}});
      return std::deque<Lease>(std::make_move_iterator(got.begin()), std::make_move_iterator(got.end()));
    } catch (const ProtocolError& e) {
      if (e.status() == 401 || e.status() == 403 || e.status() == 404) {
        // The server no longer knows this session (its state was reset): register again.
        Log::warn("session rejected, registering again", {{"error", e.what()}});
        register_worker(threads);
        return {};
      }
      Log::error("lease: unexpected answer", {{"error", e.what()}});
      sleep_unless(backoff_.next(), on_shutdown());
      return {};
    }
  }

  // The leases of a batch not started yet are renewed in one call once a heartbeat interval has
  // passed (the job being baked has its own heartbeat); those the server no longer holds for us,
  // or asks to abort, are dropped. Without an answer they are kept: the next try or the job's
  // own heartbeat finds out.
  void renew_pending() {
    if (pending_.empty() || seconds_since(pending_renewed_) < reg_.heartbeat_interval_s) return;
    std::vector<std::string> ids;
    for (const Lease& l : pending_) ids.push_back(l.lease_id);
    std::vector<HeartbeatAction> actions;
    try {
      actions = client_.heartbeat_batch(ids);
    } catch (const std::exception& e) {
      Log::warn("renewing the batch's waiting leases failed", {{"error", e.what()}});
      return;
    }
    pending_renewed_ = Clock::now();
    std::deque<Lease> kept;
    for (size_t i = 0; i < ids.size(); ++i) {
      if (actions[i] == HeartbeatAction::kContinue) kept.push_back(std::move(pending_[i]));
      else
        Log::warn("dropped a waiting lease of the batch",
                  {{"lease_id", ids[i]}, {"reason", actions[i] == HeartbeatAction::kAbort ? "abort" : "lost"}});
    }
    pending_ = std::move(kept);
  }

  void process(const Lease& lease) {
    std::string job_id = lease.job.value("job_id", std::string());
    Log::set_context("lease_id", lease.lease_id);
    Log::set_context("job_id", job_id);
    Log::info("leased", {{"lease_expiry", lease.lease_expiry}});
    JobState state;
    try {
      state.total = lease.job.at("tile").at("height").get<long>();
    } catch (const std::exception&) {}
    std::vector<std::string> waiting;
    for (const Lease& l : pending_) waiting.push_back(l.lease_id);
    Heartbeat heartbeat(config_.server, config_.grace_s, client_, reg_.heartbeat_interval_s, lease.lease_id, state,
                        shutdown_, contact_, std::move(waiting));
    // While this job runs, a transfer stops when the job is cancelled or on a second signal.
    client_.http().set_abort([&] { return state.cancel.load() || shutdown_.immediate(); });
    auto job_stopped = [&] { return state.cancel.load() || shutdown_.immediate(); };

    std::string failure;
    bool bad_input = false;
    try {
      const auto start = Clock::now();
      json doc = retry_protocol(
          [&] {
            return blobs_.materialize(
                lease.job, [&](const std::string& sha, const std::function<void(const char*, size_t)>& sink) {
                  Log::info("downloading blob", {{"sha256", sha}});
                  return client_.get_blob(sha, sink);
                });
          },
          backoff_, job_stopped, retry_log("blob"), &contact_);
      Job job = parse_job(doc, "lease " + lease.lease_id, "");
      if (!job.times.empty())  // the farm's protocol has one tile a job: one time of day
        throw InputError("lease " + lease.lease_id, "times", "the farm bakes one time of day a job");
      state.total = job.tile.height;
      const size_t loads = scenes_.loads();
      std::shared_ptr<const Scene> scene = scenes_.get(job);
      Log::info(scenes_.loads() > loads ? "scene loaded" : "scene reused",
                {{"triangles", scene->triangle_count()}, {"seconds", seconds_since(start)}});
      state.bake_start = Clock::now();
      state.phase = JobState::kBaking;
      TileResult tile = bake_tile(
          *scene, job,
          [&](int rows) {
            long prev = state.done;
            while (rows > prev && !state.done.compare_exchange_weak(prev, rows)) {}
          },
          &state.cancel);
      if (tile.cancelled) throw Stopped();
      state.phase = JobState::kFinishing;
      const double bake_s = seconds_since(state.bake_start);
      write_tile_exr(spool_.result_path(lease.lease_id), job, tile);
      SpoolRecord record;
      record.lease_id = lease.lease_id;
      record.job_id = job.job_id;
      record.worker_id = client_.worker_id();
      record.session_token = client_.session_token();
      SpoolEntry entry = spool_.put(record);
      Log::info("baked", {{"seconds", bake_s},
                          {"rays", tile.intersect_rays + tile.occluded_rays},
                          {"sha256", entry.record().sha256},
                          {"bytes", entry.record().size}});
      // The heartbeat goes on during the upload, so a slow upload keeps its lease, and it ends
      // the upload (and its back-off) the moment the server says the lease is gone.
      client_.http().set_abort([&] { return upload_stop() || state.lease_gone(); });
      upload(entry, &state);
    } catch (const Stopped&) {
      if (state.why() != StopReason::kNone) Log::warn("job stopped", {{"reason", reason_name(state.why())}});
      else Log::warn("job interrupted");
    } catch (const InputError& e) {
      failure = e.what();
      bad_input = true;
    } catch (const std::exception& e) {
      failure = e.what();
    }
    heartbeat.stop();
    client_.http().set_abort([this] { return shutdown_.requested(); });
    if (!failure.empty() && !state.cancel) report_failure(lease.lease_id, failure, bad_input);
    Log::clear_context("lease_id");
    Log::clear_context("job_id");
  }

  // After a SIGTERM the upload may take what is left of the grace period; the result stays
  // spooled (and goes up after the restart) if the server does not answer by then.
  bool upload_stop() { return shutdown_.immediate() || shutdown_.grace_left(config_.grace_s) <= 0; }

  // Uploads one spooled entry; deletes it after 2xx or 409, moves it aside after 422 (or when
  // no session is accepted for it). Throws Stopped when the upload must wait for a restart.
  // When the job's heartbeat hears the lease is gone (`job` given) the upload and its back-off
  // end at once. After "abort" the entry is deleted. After 409 one more try goes at once: the
  // server records a late result while nobody else has the job (else 409; 200 if it already has
  // these bytes); whatever it answers, or if it does not, the entry is then deleted, since no
  // later try can do better and waiting would only delay the next lease.
  void upload(SpoolEntry& entry, const JobState* job = nullptr) {
    const SpoolRecord& rec = entry.record();
    std::function<bool()> lease_gone;
    if (job) lease_gone = [job] { return job->lease_gone(); };
    std::pair<UploadOutcome, std::string> result;
    try {
      result = send(rec, entry.read_bytes(), lease_gone);
    } catch (const Stopped&) {
      if (job && job->lease_gone()) {
        std::string outcome = "not tried (aborted)";
        if (job->why() == StopReason::kLost) outcome = last_try(rec, entry.read_bytes());
        spool_.remove(entry);
        Log::warn("upload dropped: the server no longer holds this lease for us; back to leasing",
                  {{"lease_id", rec.lease_id},
                   {"sha256", rec.sha256},
                   {"reason", reason_name(job->why())},
                   {"last_try", outcome}});
        return;
      }
      Log::warn("shutdown before the upload was answered: the result stays spooled for the next start",
                {{"lease_id", rec.lease_id}, {"sha256", rec.sha256}});
      left_spooled_ = true;
      throw;
    } catch (const ProtocolError& e) {
      Log::error("upload refused; result kept in spool/rejected", {{"error", e.what()}, {"sha256", rec.sha256}});
      spool_.reject(entry, e.what());
      return;
    }
    const json fields = {{"lease_id", rec.lease_id},
                         {"job_id", rec.job_id},
                         {"sha256", rec.sha256},
                         {"outcome", upload_outcome_name(result.first)}};
    switch (result.first) {
      case UploadOutcome::kRecorded:
      case UploadOutcome::kAlreadyRecorded:
        spool_.remove(entry);
        Log::info("uploaded", fields);
        break;
      case UploadOutcome::kLost:
        spool_.remove(entry);
        Log::warn("upload: lease lost and a different result is recorded; dropped", fields);
        break;
      case UploadOutcome::kRejected:
        spool_.reject(entry, "422: " + result.second);
        Log::error("upload rejected as not a valid result (kept in spool/rejected)",
                   {{"lease_id", rec.lease_id}, {"job_id", rec.job_id}, {"answer", result.second}});
        break;
    }
  }

  // One upload of a result whose lease was lost, no retry: what came of it, for the log.
  std::string last_try(const SpoolRecord& rec, const std::string& bytes) {
    client_.http().set_abort([this] { return upload_stop(); });
    try {
      std::string message;
      UploadOutcome o = client_.upload_result(rec.lease_id, bytes, rec.sha256, &message);
      if (o == UploadOutcome::kRecorded || o == UploadOutcome::kAlreadyRecorded)
        Log::info("uploaded", {{"lease_id", rec.lease_id},
                               {"job_id", rec.job_id},
                               {"sha256", rec.sha256},
                               {"outcome", upload_outcome_name(o)},
                               {"late", true}});
      return upload_outcome_name(o);
    } catch (const std::exception& e) {
      return e.what();
    }
  }

  // PUTs the result with the session that holds its lease, retrying while there is no answer.
  std::pair<UploadOutcome, std::string> send(const SpoolRecord& rec, const std::string& bytes,
                                             const std::function<bool()>& lease_gone) {
    auto stop = [&] { return upload_stop() || (lease_gone && lease_gone()); };
    auto attempt = [&](ProtocolClient& c) {
      std::string message;
      UploadOutcome outcome = retry_protocol([&] { return c.upload_result(rec.lease_id, bytes, rec.sha256, &message); },
                                             backoff_, stop, retry_log("upload"), &contact_);
      return std::make_pair(outcome, message);
    };
    if (rec.worker_id.empty() || rec.session_token == client_.session_token()) return attempt(client_);
    // A result spooled by an earlier run: its lease belongs to that run's session.
    ProtocolClient old(config_.server, HttpClient::Options{5, 60, stop, "bakefarm-worker", &contact_});
    old.set_session(rec.worker_id, rec.session_token);
    try {
      return attempt(old);
    } catch (const ProtocolError& e) {
      if (e.status() != 401 && e.status() != 403 && e.status() != 404) throw;
      Log::warn("the earlier session was rejected, uploading with this one", {{"error", e.what()}});
      return attempt(client_);
    }
  }

  // Spooled results of this or an earlier run go up before any new lease.
  void flush_spool() {
    std::vector<SpoolEntry> entries = spool_.pending();
    if (entries.empty()) return;
    Log::info("uploading spooled results", {{"count", entries.size()}});
    client_.http().set_abort([this] { return upload_stop(); });
    for (auto& entry : entries) upload(entry);
    client_.http().set_abort([this] { return shutdown_.requested(); });
  }

  void report_failure(const std::string& lease_id, const std::string& message, bool bad_input) {
    Log::error("job failed", {{"error", message}, {"bad_input", bad_input}});
    try {
      bool held = retry_protocol([&] { return client_.report_failure(lease_id, message, bad_input); }, backoff_,
                                 [this] { return shutdown_.immediate() || shutdown_.grace_left(config_.grace_s) <= 0; },
                                 retry_log("failure"), &contact_);
      if (!held) Log::warn("failure not recorded: lease already lost (409)");
    } catch (const Stopped&) {
      Log::warn("failure not reported before shutdown; the lease will expire");
    } catch (const std::exception& e) {
      Log::error("failure report refused", {{"error", e.what()}});
    }
  }

  void sign_off() {
    if (!registered_) return;
    if (left_spooled_) {
      // Signing off would end the session the spooled result's lease belongs to: keep it, so
      // the result can still go up after a restart (the lease expires on its own otherwise).
      Log::warn("not signing off: a finished result is still spooled for the next start");
      return;
    }
    try {
      ProtocolClient c(config_.server, HttpClient::Options{3, 5, {}});
      c.set_session(client_.worker_id(), client_.session_token());
      c.sign_off();
      Log::info("signed off");
    } catch (const std::exception& e) {
      Log::warn("sign-off failed; leases will expire", {{"error", e.what()}});
    }
  }

  DaemonConfig config_;
  ServerContact contact_;  // every client's answers: a sleeping retry wakes when the server is back
  ProtocolClient client_;
  BlobCache blobs_;
  Spool spool_;
  SceneCache scenes_;
  Backoff backoff_;
  Shutdown shutdown_;
  Registration reg_;
  bool registered_ = false;
  bool left_spooled_ = false;  // a result of this run is still in the spool
  std::deque<Lease> pending_;  // leased jobs of a batch not started yet, in the bake's order
  Clock::time_point pending_renewed_ = Clock::now();
  bool small_jobs_ = false;  // the last job took less than batch_below_s: lease a batch
};

}  // namespace

int run_daemon(const DaemonConfig& config) {
  install_stop_signals();
  OIIO::attribute("debug", 0);  // stderr carries JSON lines only
  Daemon daemon(config);
  return daemon.run();
}

}  // namespace bakefarm
