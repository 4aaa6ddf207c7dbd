// spool.cpp: write-ahead results with fsync and flock.
#include "worker/spool.h"

#include "util/check.h"
#include "util/sha256.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace bakefarm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

void fsync_path(const std::string& path, bool directory) {
  int fd = ::open(path.c_str(), (directory ? O_RDONLY | O_DIRECTORY : O_RDONLY) | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error("cannot open " + path + " to sync it: " + std::strerror(errno));
  int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) throw std::runtime_error("cannot sync " + path + ": " + std::strerror(errno));
}

void write_all(int fd, const std::string& text, const std::string& path) {
  size_t off = 0;
  while (off < text.size()) {
    ssize_t n = ::write(fd, text.data() + off, text.size() - off);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw std::runtime_error("cannot write " + path + ": " + std::strerror(errno));
    off += static_cast<size_t>(n);
  }
}

double now_unix() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Same inode as the path still names (the entry was not removed while we waited for the lock).
bool fd_is_path(int fd, const std::string& path) {
  struct stat a, b;
  return ::fstat(fd, &a) == 0 && ::stat(path.c_str(), &b) == 0 && a.st_dev == b.st_dev && a.st_ino == b.st_ino;
}

}  // namespace

bool safe_spool_id(const std::string& id) {
  if (id.empty() || id.size() > 200 || id == "." || id == "..") return false;
  for (char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) return false;
  return true;
}

json SpoolRecord::to_json() const {
  return {{"lease_id", lease_id}, {"job_id", job_id}, {"worker_id", worker_id}, {"session_token", session_token},
          {"sha256", sha256},     {"size", size},     {"created", created}};
}

SpoolRecord SpoolRecord::from_json(const json& j) {
  SpoolRecord r;
  r.lease_id = j.at("lease_id").get<std::string>();
  r.job_id = j.value("job_id", "");
  r.worker_id = j.value("worker_id", "");
  r.session_token = j.value("session_token", "");
  r.sha256 = j.at("sha256").get<std::string>();
  r.size = j.value("size", uint64_t{0});
  r.created = j.value("created", 0.0);
  return r;
}

SpoolEntry::SpoolEntry(SpoolRecord record, std::string exr_path, std::string json_path, int lock_fd)
    : record_(std::move(record)), exr_path_(std::move(exr_path)), json_path_(std::move(json_path)), lock_fd_(lock_fd) {}

SpoolEntry::SpoolEntry(SpoolEntry&& o) noexcept
    : record_(std::move(o.record_)),
      exr_path_(std::move(o.exr_path_)),
      json_path_(std::move(o.json_path_)),
      lock_fd_(o.lock_fd_) {
  o.lock_fd_ = -1;
}

SpoolEntry& SpoolEntry::operator=(SpoolEntry&& o) noexcept {
  if (this != &o) {
    if (lock_fd_ >= 0) ::close(lock_fd_);
    record_ = std::move(o.record_);
    exr_path_ = std::move(o.exr_path_);
    json_path_ = std::move(o.json_path_);
    lock_fd_ = o.lock_fd_;
    o.lock_fd_ = -1;
  }
  return *this;
}

SpoolEntry::~SpoolEntry() {
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

std::string SpoolEntry::read_bytes() const {
  std::ifstream in(exr_path_, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open spooled result " + exr_path_);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Spool::Spool(std::string dir) : dir_(std::move(dir)) {
  fs::create_directories(dir_);
}

std::string Spool::file_id(const std::string& lease_id) {
  return safe_spool_id(lease_id) ? lease_id : sha256_hex(lease_id);
}

std::string Spool::result_path(const std::string& lease_id) const {
  return (fs::path(dir_) / (file_id(lease_id) + ".exr")).string();
}

SpoolEntry Spool::put(SpoolRecord record) {
  const std::string exr = result_path(record.lease_id);
  const std::string final_json = (fs::path(dir_) / (file_id(record.lease_id) + ".json")).string();
  fsync_path(exr, false);
  record.sha256 = sha256_file(exr);
  record.size = fs::file_size(exr);
  if (record.created == 0) record.created = now_unix();

  const std::string temp = final_json + ".tmp";
  int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);  // it holds a session token
  if (fd < 0) throw std::runtime_error("cannot create " + temp + ": " + std::strerror(errno));
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    ::close(fd);
    throw std::runtime_error("spool entry " + record.lease_id + " is locked by another process");
  }
  try {
    write_all(fd, record.to_json().dump() + "\n", temp);
    if (::fsync(fd) != 0) throw std::runtime_error("cannot sync " + temp + ": " + std::strerror(errno));
    fs::rename(temp, final_json);  // the lock stays with the inode
    fsync_path(dir_, true);
  } catch (...) {
    ::close(fd);
    std::error_code ec;
    fs::remove(temp, ec);
    throw;
  }
  return SpoolEntry(std::move(record), exr, final_json, fd);
}

std::vector<SpoolEntry> Spool::pending() {
  std::vector<SpoolEntry> out;
  std::error_code ec;
  for (const auto& item : fs::directory_iterator(dir_, ec)) {
    const fs::path p = item.path();
    if (p.extension() != ".json" || !item.is_regular_file()) continue;
    const std::string json_path = p.string();
    int fd = ::open(json_path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) continue;  // removed meanwhile
    if (::flock(fd, LOCK_EX | LOCK_NB) != 0 || !fd_is_path(fd, json_path)) {
      ::close(fd);  // a live process holds it, or it was removed while we waited
      continue;
    }
    const std::string exr = (p.parent_path() / (p.stem().string() + ".exr")).string();
    SpoolRecord record;
    std::string problem;
    try {
      std::ifstream in(json_path);
      record = SpoolRecord::from_json(json::parse(in));
      if (file_id(record.lease_id) != p.stem().string()) problem = "record names lease " + record.lease_id;
      else if (!fs::is_regular_file(exr)) problem = "result file is missing";
      else if (sha256_file(exr) != record.sha256) problem = "result does not match its recorded sha256";
    } catch (const std::exception& e) {
      problem = std::string("unreadable record: ") + e.what();
      record.lease_id = p.stem().string();
    }
    SpoolEntry entry(record, exr, json_path, fd);
    if (!problem.empty()) {
      reject(entry, problem);
      continue;
    }
    out.push_back(std::move(entry));
  }
  // Leftovers of a crash before the commit: results without a record (kept in rejected/, they
  // are whole files) and temporary files. Only old ones: a live daemon may be writing a new one.
  const auto now = fs::file_time_type::clock::now();
  for (const auto& item : fs::directory_iterator(dir_, ec)) {
    const fs::path p = item.path();
    const std::string name = p.filename().string();
    if (!item.is_regular_file(ec)) continue;
    auto age = now - fs::last_write_time(p, ec);
    if (ec || age < std::chrono::minutes(10)) continue;
    auto ends = [&](const std::string& suffix) {
      return name.size() >= suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
    };
    if (ends(".partial.exr") || ends(".json.tmp")) {
      fs::remove(p, ec);
    } else if (p.extension() == ".exr" && !fs::exists(p.parent_path() / (p.stem().string() + ".json"))) {
      fs::create_directories(fs::path(dir_) / "rejected", ec);
      fs::rename(p, fs::path(dir_) / "rejected" / name, ec);
    }
  }
  std::sort(out.begin(), out.end(),
            [](const SpoolEntry& a, const SpoolEntry& b) { return a.record().created < b.record().created; });
  return out;
}

void Spool::remove(SpoolEntry& entry) {
  std::error_code ec;
  fs::remove(entry.json_path_, ec);  // the entry ends here; a leftover .exr alone is no entry
  fs::remove(entry.exr_path_, ec);
  fsync_path(dir_, true);
}

void Spool::reject(SpoolEntry& entry, const std::string& why) {
  const fs::path rejected = fs::path(dir_) / "rejected";
  fs::create_directories(rejected);
  std::error_code ec;
  const std::string stem = fs::path(entry.json_path_).stem().string();
  if (fs::exists(entry.exr_path_)) fs::rename(entry.exr_path_, rejected / (stem + ".exr"), ec);
  {
    std::ofstream note(rejected / (stem + ".why.txt"));
    note << why << "\n";
  }
  fs::rename(entry.json_path_, rejected / (stem + ".json"), ec);
  fsync_path(dir_, true);
}

}  // namespace bakefarm
