// spool.h: finished results on disk until the server has them.
//
// <cache>/spool/<lease_id>.exr   the result, fsynced
// <cache>/spool/<lease_id>.json  {lease_id, job_id, worker_id, session_token, sha256, size, created}
// The .json is written (temporary file, fsync, rename, fsync of the folder) only after its .exr
// is on disk, so an entry exists exactly when its .json does: a crash at any point leaves
// either no entry or a whole one. An open entry holds an exclusive flock on its .json, so two
// daemons sharing a cache never upload the same entry at once, and a killed daemon's locks
// vanish with it.
#pragma once

#include <nlohmann/json.hpp>

#include <memory>
#include <string>
#include <vector>

namespace bakefarm {

struct SpoolRecord {
  std::string lease_id, job_id, worker_id, session_token, sha256;
  uint64_t size = 0;
  double created = 0;  // unix seconds
  nlohmann::json to_json() const;
  static SpoolRecord from_json(const nlohmann::json& j);
};

class Spool;

// One spooled result, locked while this object lives.
class SpoolEntry {
 public:
  SpoolEntry(SpoolEntry&& other) noexcept;
  SpoolEntry& operator=(SpoolEntry&& other) noexcept;
  ~SpoolEntry();
  const SpoolRecord& record() const { return record_; }
  const std::string& exr_path() const { return exr_path_; }
  std::string read_bytes() const;  // the whole result

 private:
  friend class Spool;
  SpoolEntry(SpoolRecord record, std::string exr_path, std::string json_path, int lock_fd);
  SpoolRecord record_;
  std::string exr_path_, json_path_;
  int lock_fd_ = -1;
};

class Spool {
 public:
  explicit Spool(std::string dir);
  const std::string& dir() const { return dir_; }

  // Where to write a result before put(). A lease id that cannot name a file is spooled under
  // its sha256 (the record keeps the id itself).
  std::string result_path(const std::string& lease_id) const;
  static std::string file_id(const std::string& lease_id);
  // Commits the result at result_path(record.lease_id): fsyncs it, hashes it (record.sha256 and
  // size are filled in) and writes the record. The returned entry is locked.
  SpoolEntry put(SpoolRecord record);
  // Every entry no live process holds, oldest first. Entries whose result is missing or does not
  // match its hash are moved to <spool>/rejected/ (never deleted unseen).
  std::vector<SpoolEntry> pending();
  // Deletes the entry (the server has the result, or no longer wants it).
  void remove(SpoolEntry& entry);
  // Keeps the entry for a human: moves it to <spool>/rejected/ with a note.
  void reject(SpoolEntry& entry, const std::string& why);

 private:
  std::string dir_;
};

// True when `id` can name a spool file: letters, digits, '-', '_', '.', not "." or "..".
bool safe_spool_id(const std::string& id);

}  // namespace bakefarm
