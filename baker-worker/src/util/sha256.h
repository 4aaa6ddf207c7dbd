// sha256.h: SHA-256 of bytes and files (OpenSSL EVP), as lowercase hex.
#pragma once

#include <cstddef>
#include <memory>
#include <string>

namespace bakefarm {

// Incremental hashing, for data that arrives in pieces (a download).
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void update(const void* data, size_t size);
  std::string hex();  // finishes; call once

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

std::string sha256_hex(const std::string& bytes);
// Throws std::runtime_error when the file cannot be read.
std::string sha256_file(const std::string& path);
// True for exactly 64 lowercase hex digits (the form the protocol uses).
bool is_sha256_hex(const std::string& s);

}  // namespace bakefarm
