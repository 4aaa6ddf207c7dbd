// blob_cache.h: zone inputs by content hash on disk, and the job's paths rewritten to them.
//
// <cache>/blobs/<sha256>                 every blob, written once, verified before it appears
// <cache>/zones/<geometry hash>/<name>   the files of one zone geometry under their own names
//                                        (resources beside their file), hard links into blobs/
// The geometry hash is the sha256 of the zone's list of (name, sha256) pairs, so one layout
// per distinct geometry, and file names never collide across zones.
#pragma once

#include <nlohmann/json.hpp>

#include <functional>
#include <string>

namespace bakefarm {

// Writes the bytes of a blob to `sink`; returns false when the server does not have it.
using BlobFetcher =
    std::function<bool(const std::string& sha256, const std::function<void(const char*, size_t)>& sink)>;

// A blob that could not be had: missing on the server, or its bytes did not match the hash.
class BlobError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Throws InputError(source, field, why) unless `name` is a plain file name: not empty, no '/'
// or '\\', not "." or "..", no control characters, at most 255 bytes.
void check_plain_file_name(const std::string& name, const std::string& source, const std::string& field);
// Throws InputError unless `sha` is 64 lowercase hex digits.
void check_sha256(const std::string& sha, const std::string& source, const std::string& field);

class BlobCache {
 public:
  explicit BlobCache(std::string root);
  const std::string& root() const { return root_; }

  std::string blob_path(const std::string& sha256) const;
  bool has(const std::string& sha256) const;
  // The path of blob `sha256`, downloading it first when it is not cached. The download goes
  // to a temporary file, is hashed as it arrives and appears under blobs/ only when it matches.
  // Throws BlobError (missing, or a hash mismatch after `attempts` downloads).
  std::string fetch(const std::string& sha256, const BlobFetcher& fetcher, int attempts = 2);

  // Takes the job document of a lease (geometry by name + sha256, envmap sky by sha256),
  // fetches what is missing, lays the files out and returns the job document of
  // docs/job-format.md with absolute paths. Bad names and hashes throw InputError naming the field.
  nlohmann::json materialize(const nlohmann::json& leased_job, const BlobFetcher& fetcher);

 private:
  std::string link_into(const std::string& dir, const std::string& name, const std::string& sha256);
  std::string root_;
};

}  // namespace bakefarm
