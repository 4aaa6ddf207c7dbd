// blob_cache.cpp: verified downloads, atomic appearance, zone layout by hard links.
#include "worker/blob_cache.h"

#include "util/check.h"
#include "util/sha256.h"

#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

namespace bakefarm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string unique_suffix() {
  static std::atomic<uint64_t> counter{0};
  static const uint64_t salt = std::random_device{}();
  return std::to_string(::getpid()) + "-" + std::to_string(salt % 100000) + "-" + std::to_string(counter++);
}

bool same_file(const std::string& a, const std::string& b) {
  struct stat sa, sb;
  return ::stat(a.c_str(), &sa) == 0 && ::stat(b.c_str(), &sb) == 0 && sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
}

const char* kSource = "lease";

}  // namespace

void check_plain_file_name(const std::string& name, const std::string& source, const std::string& field) {
  const char* why = nullptr;
  if (name.empty()) why = "is empty";
  else if (name == "." || name == "..") why = "must not be '.' or '..'";
  else if (name.size() > 255) why = "is longer than 255 bytes";
  else if (name.find('/') != std::string::npos || name.find('\\') != std::string::npos)
    why = "must be a plain file name (no '/' or '\\')";
  else
    for (unsigned char c : name)
      if (c < 0x20 || c == 0x7f) why = "must not contain control characters";
  if (why) throw InputError(source, field, std::string(why) + ", got '" + name.substr(0, 80) + "'");
}

void check_sha256(const std::string& sha, const std::string& source, const std::string& field) {
  if (!is_sha256_hex(sha))
    throw InputError(source, field, "must be a sha256 (64 lowercase hex digits), got '" + sha.substr(0, 80) + "'");
}

BlobCache::BlobCache(std::string root) : root_(std::move(root)) {
  fs::create_directories(fs::path(root_) / "blobs");
  fs::create_directories(fs::path(root_) / "zones");
  // Downloads cut off by a kill -9 leave temporary files. A live download (perhaps by another
  // daemon sharing this cache) writes to its file all the time, so only untouched ones go.
  std::error_code ec;
  const auto now = fs::file_time_type::clock::now();
  for (const auto& item : fs::directory_iterator(fs::path(root_) / "blobs", ec)) {
    if (item.path().filename().string().find(".partial-") == std::string::npos) continue;
    auto mtime = fs::last_write_time(item.path(), ec);
    if (!ec && now - mtime > std::chrono::minutes(10)) fs::remove(item.path(), ec);
  }
}

std::string BlobCache::blob_path(const std::string& sha256) const {
  CHECK(is_sha256_hex(sha256));
  return (fs::path(root_) / "blobs" / sha256).string();
}

bool BlobCache::has(const std::string& sha256) const {
  return fs::is_regular_file(blob_path(sha256));
}

std::string BlobCache::fetch(const std::string& sha256, const BlobFetcher& fetcher, int attempts) {
  const std::string final_path = blob_path(sha256);
  if (fs::is_regular_file(final_path)) return final_path;
  std::string last_error;
  for (int attempt = 0; attempt < std::max(1, attempts); ++attempt) {
    const std::string temp = final_path + ".partial-" + unique_suffix();
    std::FILE* out = std::fopen(temp.c_str(), "wb");
    if (!out) throw std::runtime_error("cannot write " + temp);
    Sha256 hash;
    size_t bytes = 0;
    bool found = false;
    try {
      found = fetcher(sha256, [&](const char* data, size_t n) {
        if (std::fwrite(data, 1, n, out) != n) throw std::runtime_error("cannot write " + temp + " (disk full?)");
        hash.update(data, n);
        bytes += n;
      });
    } catch (...) {
      std::fclose(out);
      fs::remove(temp);
      throw;
    }
    bool ok = std::fflush(out) == 0 && ::fsync(fileno(out)) == 0;
    std::fclose(out);
    if (!ok) {
      fs::remove(temp);
      throw std::runtime_error("cannot write " + temp + " (disk full?)");
    }
    if (!found) {
      fs::remove(temp);
      throw BlobError("blob " + sha256 + " is not in the server's store (404)");
    }
    const std::string got = hash.hex();
    if (got == sha256) {
      fs::rename(temp, final_path);  // atomic: a blob under its hash is always whole and verified
      return final_path;
    }
    fs::remove(temp);
    last_error = "blob " + sha256 + ": downloaded " + std::to_string(bytes) + " bytes hash to " + got;
  }
  throw BlobError(last_error);
}

std::string BlobCache::link_into(const std::string& dir, const std::string& name, const std::string& sha256) {
  const std::string target = (fs::path(dir) / name).string();
  const std::string blob = blob_path(sha256);
  if (same_file(target, blob)) return target;
  const std::string temp = (fs::path(dir) / (".link-" + unique_suffix())).string();
  std::error_code ec;
  fs::create_hard_link(blob, temp, ec);
  if (ec) fs::copy_file(blob, temp, fs::copy_options::overwrite_existing);  // another file system
  fs::rename(temp, target);
  return target;
}

json BlobCache::materialize(const json& leased_job, const BlobFetcher& fetcher) {
  if (!leased_job.is_object()) throw InputError(kSource, "job", "must be an object");
  json job = leased_job;
  if (!job.contains("zone") || !job["zone"].is_object()) throw InputError(kSource, "zone", "missing");
  json& zone = job["zone"];
  if (!zone.contains("geometry") || !zone["geometry"].is_array())
    throw InputError(kSource, "zone.geometry", "must be an array");

  // Check everything before downloading anything.
  struct File {
    std::string name, sha256;
  };
  std::vector<std::vector<File>> files;  // per geometry entry: the file, then its resources
  std::string layout_key;
  std::set<std::string> names;
  for (size_t i = 0; i < zone["geometry"].size(); ++i) {
    const json& g = zone["geometry"][i];
    const std::string field = "zone.geometry[" + std::to_string(i) + "]";
    if (!g.is_object()) throw InputError(kSource, field, "must be an object");
    for (auto it = g.begin(); it != g.end(); ++it)
      if (it.key() != "name" && it.key() != "sha256" && it.key() != "resources")
        throw InputError(kSource, field + "." + it.key(),
                         it.key() == "path" ? "a leased job names geometry by content hash (name, sha256), not by path"
                                            : "unknown field");
    std::vector<File> entry;
    auto add = [&](const json& f, const std::string& where) {
      if (!f.is_object() || !f.contains("name") || !f["name"].is_string())
        throw InputError(kSource, where + ".name", "missing (a string)");
      if (!f.contains("sha256") || !f["sha256"].is_string())
        throw InputError(kSource, where + ".sha256", "missing (a string)");
      File file{f["name"], f["sha256"]};
      check_plain_file_name(file.name, kSource, where + ".name");
      check_sha256(file.sha256, kSource, where + ".sha256");
      if (!names.insert(file.name).second)
        throw InputError(kSource, where + ".name", "'" + file.name + "' names two files of this zone");
      layout_key += file.name + '\0' + file.sha256 + '\n';
      entry.push_back(file);
    };
    add(g, field);
    if (g.contains("resources")) {
      if (!g["resources"].is_array()) throw InputError(kSource, field + ".resources", "must be an array");
      for (size_t r = 0; r < g["resources"].size(); ++r)
        add(g["resources"][r], field + ".resources[" + std::to_string(r) + "]");
    }
    files.push_back(entry);
  }

  std::string envmap_sha, envmap_name = "sky.exr";
  json* sky = nullptr;
  if (job.contains("lighting") && job["lighting"].is_object() && job["lighting"].contains("sky") &&
      job["lighting"]["sky"].is_object() && job["lighting"]["sky"].value("type", "") == "envmap") {
    sky = &job["lighting"]["sky"];
    if (sky->contains("path"))
      throw InputError(kSource, "lighting.sky.path", "a leased job names the sky map by sha256, not by path");
    if (!sky->contains("sha256") || !(*sky)["sha256"].is_string())
      throw InputError(kSource, "lighting.sky.sha256", "missing (a string)");
    envmap_sha = (*sky)["sha256"];
    check_sha256(envmap_sha, kSource, "lighting.sky.sha256");
    if (sky->contains("name")) {
      if (!(*sky)["name"].is_string()) throw InputError(kSource, "lighting.sky.name", "must be a string");
      envmap_name = (*sky)["name"];
      check_plain_file_name(envmap_name, kSource, "lighting.sky.name");
    }
  }

  const std::string geometry_hash = sha256_hex(layout_key);
  const fs::path dir = fs::path(root_) / "zones" / geometry_hash;
  fs::create_directories(dir);
  json geometry = json::array();
  for (const auto& entry : files) {
    std::string main_path;
    for (size_t k = 0; k < entry.size(); ++k) {
      fetch(entry[k].sha256, fetcher);
      std::string path = link_into(dir.string(), entry[k].name, entry[k].sha256);
      if (k == 0) main_path = path;
    }
    geometry.push_back({{"path", main_path}, {"sha256", entry[0].sha256}});
  }
  zone["geometry"] = geometry;

  if (sky) {
    fetch(envmap_sha, fetcher);
    const fs::path sky_dir = fs::path(root_) / "skies" / envmap_sha;
    fs::create_directories(sky_dir);
    (*sky)["path"] = link_into(sky_dir.string(), envmap_name, envmap_sha);
    sky->erase("sha256");
    sky->erase("name");
  }
  return job;
}

}  // namespace bakefarm
