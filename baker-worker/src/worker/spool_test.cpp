// spool_test.cpp: results survive restarts, half-written ones never look whole, locks keep two
// daemons apart.
#include "util/scratch_dir.h"
#include "util/sha256.h"
#include "worker/spool.h"

#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

namespace bakefarm {
namespace {

namespace fs = std::filesystem;

fs::path temp_dir(const std::string& name) {
  return scratch_dir("spool-" + name);
}

void write(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out << bytes;
}

SpoolRecord record(const std::string& lease) {
  SpoolRecord r;
  r.lease_id = lease;
  r.job_id = "job-" + lease;
  r.worker_id = "w1";
  r.session_token = "secret";
  return r;
}

TEST(Spool, EntrySurvivesARestartWithItsRecord) {
  fs::path dir = temp_dir("restart");
  {
    Spool spool(dir.string());
    write(spool.result_path("L1"), "exr bytes");
    SpoolEntry e = spool.put(record("L1"));
    EXPECT_EQ(e.record().sha256, sha256_hex("exr bytes"));
    EXPECT_EQ(e.record().size, 9u);
  }  // the process ends: lock released
  Spool spool(dir.string());
  auto pending = spool.pending();
  ASSERT_EQ(pending.size(), 1u);
  EXPECT_EQ(pending[0].record().lease_id, "L1");
  EXPECT_EQ(pending[0].record().job_id, "job-L1");
  EXPECT_EQ(pending[0].record().session_token, "secret");
  EXPECT_EQ(pending[0].read_bytes(), "exr bytes");
  EXPECT_EQ(fs::status(dir / "L1.json").permissions() & fs::perms::others_read, fs::perms::none);
  spool.remove(pending[0]);
  EXPECT_TRUE(spool.pending().empty());
  EXPECT_FALSE(fs::exists(dir / "L1.exr"));
}

TEST(Spool, OldestFirst) {
  fs::path dir = temp_dir("order");
  Spool spool(dir.string());
  for (const char* id : {"b", "a", "c"}) {
    write(spool.result_path(id), id);
    SpoolRecord r = record(id);
    r.created = id[0] == 'a' ? 3 : id[0] == 'b' ? 1 : 2;
    spool.put(r);
  }
  auto pending = spool.pending();
  ASSERT_EQ(pending.size(), 3u);
  EXPECT_EQ(pending[0].record().lease_id, "b");
  EXPECT_EQ(pending[1].record().lease_id, "c");
  EXPECT_EQ(pending[2].record().lease_id, "a");
}

TEST(Spool, AResultWithoutItsRecordIsNoEntry) {
  fs::path dir = temp_dir("uncommitted");
  Spool spool(dir.string());
  write(spool.result_path("L1"), "half");                   // killed before put(): no .json
  write((dir / "L2.json.tmp").string(), "{\"lease_id\":");  // killed while writing the record
  EXPECT_TRUE(spool.pending().empty());
}

TEST(Spool, CorruptOrMismatchedEntriesAreSetAsideNotUploaded) {
  fs::path dir = temp_dir("corrupt");
  {
    Spool spool(dir.string());
    write(spool.result_path("L1"), "good");
    spool.put(record("L1"));
    write(spool.result_path("L2"), "good");
    spool.put(record("L2"));
  }
  write((dir / "L1.exr").string(), "bit rot");    // the result changed after its hash was taken
  fs::remove(dir / "L2.exr");                     // the result vanished
  write((dir / "L3.json").string(), "not json");  // an unreadable record
  Spool spool(dir.string());
  EXPECT_TRUE(spool.pending().empty());
  for (const char* f : {"L1.json", "L1.exr", "L1.why.txt", "L2.json", "L3.json"})
    EXPECT_TRUE(fs::exists(dir / "rejected" / f)) << f;
}

TEST(Spool, ALiveHolderKeepsOthersOff) {
  fs::path dir = temp_dir("lock");
  Spool spool(dir.string());
  write(spool.result_path("L1"), "r");
  SpoolEntry held = spool.put(record("L1"));
  EXPECT_TRUE(Spool(dir.string()).pending().empty());  // another daemon on this cache skips it
  // A child process sees it locked too, and sees it free once the holder is gone.
  pid_t child = fork();
  if (child == 0) _exit(Spool(dir.string()).pending().empty() ? 0 : 1);
  int status = 0;
  waitpid(child, &status, 0);
  EXPECT_EQ(WEXITSTATUS(status), 0);
  { SpoolEntry released = std::move(held); }
  EXPECT_EQ(Spool(dir.string()).pending().size(), 1u);
}

TEST(Spool, KilledHolderReleasesItsLock) {
  fs::path dir = temp_dir("kill");
  pid_t child = fork();
  if (child == 0) {
    Spool spool(dir.string());
    write(spool.result_path("L9"), "finished result");
    SpoolEntry e = spool.put(record("L9"));
    ::kill(::getpid(), SIGKILL);  // dies holding the lock, before any upload
    _exit(3);
  }
  int status = 0;
  waitpid(child, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  auto pending = Spool(dir.string()).pending();
  ASSERT_EQ(pending.size(), 1u);
  EXPECT_EQ(pending[0].read_bytes(), "finished result");
}

TEST(Spool, LeaseIdsThatCannotNameFilesAreHashed) {
  fs::path dir = temp_dir("ids");
  Spool spool(dir.string());
  const std::string id = "../../lease 1";
  EXPECT_EQ(fs::path(spool.result_path(id)).parent_path(), dir);
  write(spool.result_path(id), "r");
  spool.put(record(id));
  auto pending = spool.pending();
  ASSERT_EQ(pending.size(), 1u);
  EXPECT_EQ(pending[0].record().lease_id, id);
}

}  // namespace
}  // namespace bakefarm
