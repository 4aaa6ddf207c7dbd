// blob_cache_test.cpp: hashing, verified downloads, name validation, zone layout.
#include "bake/job.h"
#include "util/check.h"
#include "util/scratch_dir.h"
#include "util/sha256.h"
#include "worker/blob_cache.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>

namespace bakefarm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path temp_dir(const std::string& name) {
  return scratch_dir(name);
}

std::string read(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// A fake server store: serves blobs from a map, counting downloads; can corrupt them.
struct FakeStore {
  std::map<std::string, std::string> blobs;
  std::map<std::string, int> downloads;
  bool corrupt = false;
  std::string put(const std::string& bytes) {
    std::string sha = sha256_hex(bytes);
    blobs[sha] = bytes;
    return sha;
  }
  BlobFetcher fetcher() {
    return [this](const std::string& sha, const std::function<void(const char*, size_t)>& sink) {
      ++downloads[sha];
      auto it = blobs.find(sha);
      if (it == blobs.end()) return false;
      std::string bytes = it->second;
      if (corrupt) bytes[0] ^= 1;
      sink(bytes.data(), bytes.size() / 2);  // in two pieces, like a network
      sink(bytes.data() + bytes.size() / 2, bytes.size() - bytes.size() / 2);
      return true;
    };
  }
};

TEST(Sha256, KnownVectors) {
  EXPECT_EQ(sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  std::string million(1000000, 'a');
  EXPECT_EQ(sha256_hex(million), "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  Sha256 pieces;
  for (int i = 0; i < 1000; ++i) pieces.update(million.data(), 1000);
  EXPECT_EQ(pieces.hex(), sha256_hex(million));
  fs::path d = temp_dir("sha");
  std::ofstream(d / "f", std::ios::binary) << "abc";
  EXPECT_EQ(sha256_file((d / "f").string()), sha256_hex("abc"));
  EXPECT_THROW(sha256_file((d / "none").string()), std::runtime_error);
}

TEST(Sha256, HexFormCheck) {
  EXPECT_TRUE(is_sha256_hex(sha256_hex("x")));
  EXPECT_FALSE(is_sha256_hex(std::string(63, 'a')));
  EXPECT_FALSE(is_sha256_hex(std::string(64, 'A')));
  EXPECT_FALSE(is_sha256_hex(std::string(62, 'a') + "/."));
}

TEST(BlobCache, DownloadsOnceAndVerifies) {
  fs::path root = temp_dir("blobs");
  BlobCache cache(root.string());
  FakeStore store;
  std::string sha = store.put("geometry bytes");
  std::string path = cache.fetch(sha, store.fetcher());
  EXPECT_EQ(path, (root / "blobs" / sha).string());
  EXPECT_EQ(read(path), "geometry bytes");
  cache.fetch(sha, store.fetcher());
  EXPECT_EQ(store.downloads[sha], 1);              // cached: no second download
  EXPECT_TRUE(BlobCache(root.string()).has(sha));  // and still there after a restart
}

TEST(BlobCache, HashMismatchLeavesNothingBehind) {
  fs::path root = temp_dir("mismatch");
  BlobCache cache(root.string());
  FakeStore store;
  std::string sha = store.put("the real bytes");
  store.corrupt = true;
  try {
    cache.fetch(sha, store.fetcher(), 3);
    FAIL() << "a corrupted download must not be accepted";
  } catch (const BlobError& e) {
    EXPECT_NE(std::string(e.what()).find(sha), std::string::npos);
  }
  EXPECT_EQ(store.downloads[sha], 3);
  EXPECT_FALSE(cache.has(sha));
  EXPECT_TRUE(fs::is_empty(root / "blobs"));  // no partial files either
  store.corrupt = false;
  EXPECT_EQ(read(cache.fetch(sha, store.fetcher())), "the real bytes");
}

TEST(BlobCache, MissingBlobAndFailingSinkAreErrors) {
  fs::path root = temp_dir("missing");
  BlobCache cache(root.string());
  FakeStore store;
  EXPECT_THROW(cache.fetch(sha256_hex("never stored"), store.fetcher()), BlobError);
  // A fetcher that dies midway (the connection dropped) leaves no partial file.
  BlobFetcher dying = [](const std::string&, const std::function<void(const char*, size_t)>& sink) -> bool {
    sink("abc", 3);
    throw std::runtime_error("connection reset");
  };
  EXPECT_THROW(cache.fetch(sha256_hex("abcdef"), dying), std::runtime_error);
  EXPECT_TRUE(fs::is_empty(root / "blobs"));
}

TEST(BlobCache, StaleDownloadLeftoversAreCleanedFreshOnesKept) {
  fs::path root = temp_dir("leftovers");
  BlobCache(root.string());
  const std::string sha = sha256_hex("x");
  fs::path stale = root / "blobs" / (sha + ".partial-1-2-3"), fresh = root / "blobs" / (sha + ".partial-4-5-6");
  std::ofstream(stale) << "half";
  std::ofstream(fresh) << "half";
  fs::last_write_time(stale, fs::file_time_type::clock::now() - std::chrono::hours(2));
  BlobCache restarted(root.string());
  EXPECT_FALSE(fs::exists(stale));
  EXPECT_TRUE(fs::exists(fresh));  // perhaps another daemon's download in progress
  EXPECT_FALSE(restarted.has(sha));
}

TEST(BlobNames, PlainFileNamesOnly) {
  for (const char* ok : {"city.glb", "city.bin", "a-b_c.1.gltf", "..hidden", "x..y"})
    EXPECT_NO_THROW(check_plain_file_name(ok, "lease", "name")) << ok;
  for (std::string bad : {std::string(""), std::string("."), std::string(".."), std::string("a/b"),
                          std::string("../etc/passwd"), std::string("/abs.glb"), std::string("a\\b"),
                          std::string("nul\0byte", 8), std::string("tab\there"), std::string(256, 'n')}) {
    try {
      check_plain_file_name(bad, "lease", "zone.geometry[0].name");
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), "zone.geometry[0].name");
    }
  }
}

json leased_job(const std::vector<json>& geometry) {
  return {{"schema", "bakefarm.job/1"},
          {"job_id", "z-ao-L0-T0_0"},
          {"zone",
           {{"name", "z"},
            {"bounds", {{"x0", -8.0}, {"z0", -8.0}, {"x1", 8.0}, {"z1", 8.0}}},
            {"resolution", 16},
            {"levels", {1.0, 4.0}},
            {"geometry", geometry}}},
          {"product", "ao"},
          {"level", 0},
          {"tile", {{"x", 0}, {"y", 0}, {"width", 16}, {"height", 16}}},
          {"samples", 4},
          {"seed", 1}};
}

TEST(BlobCache, MaterializeLaysOutZoneFilesAndRewritesPaths) {
  fs::path root = temp_dir("layout");
  BlobCache cache(root.string());
  FakeStore store;
  std::string gltf = store.put("{\"asset\":{}}"), bin = store.put("binary"), glb = store.put("glb bytes");
  json job =
      leased_job({{{"name", "city.gltf"}, {"sha256", gltf}, {"resources", {{{"name", "city.bin"}, {"sha256", bin}}}}},
                  {{"name", "props.glb"}, {"sha256", glb}}});
  json out = cache.materialize(job, store.fetcher());
  const json& g = out["zone"]["geometry"];
  ASSERT_EQ(g.size(), 2u);
  fs::path city = g[0]["path"].get<std::string>(), props = g[1]["path"].get<std::string>();
  EXPECT_EQ(city.filename(), "city.gltf");
  EXPECT_EQ(city.parent_path().parent_path(), root / "zones");
  EXPECT_EQ(city.parent_path(), props.parent_path());                  // one folder per geometry
  EXPECT_TRUE(is_sha256_hex(city.parent_path().filename().string()));  // named by the geometry hash
  EXPECT_EQ(read(city.parent_path() / "city.bin"), "binary");          // resources beside their file
  EXPECT_EQ(read(props), "glb bytes");
  EXPECT_EQ(g[0]["sha256"], gltf);
  EXPECT_FALSE(g[0].contains("resources"));
  // The rewritten document is a valid job document.
  Job parsed = parse_job(out, "lease", "");
  EXPECT_EQ(parsed.zone.geometry[0].path, city.string());
  // Same geometry again: same folder, no download; other geometry: another folder.
  json again = cache.materialize(job, store.fetcher());
  EXPECT_EQ(again["zone"]["geometry"][0]["path"], g[0]["path"]);
  EXPECT_EQ(store.downloads[gltf], 1);
  json other = cache.materialize(leased_job({{{"name", "props.glb"}, {"sha256", glb}}}), store.fetcher());
  EXPECT_NE(fs::path(other["zone"]["geometry"][0]["path"].get<std::string>()).parent_path(), props.parent_path());
}

TEST(BlobCache, MaterializeRejectsBadNamesHashesAndPathsBeforeDownloading) {
  fs::path root = temp_dir("reject");
  BlobCache cache(root.string());
  FakeStore store;
  std::string sha = store.put("x");
  struct Case {
    json geometry;
    std::string field;
  };
  std::vector<Case> cases = {
      {{{"name", "../../etc/passwd"}, {"sha256", sha}}, "zone.geometry[0].name"},
      {{{"name", "a/b.glb"}, {"sha256", sha}}, "zone.geometry[0].name"},
      {{{"name", "ok.glb"}, {"sha256", "../../x"}}, "zone.geometry[0].sha256"},
      {{{"name", "ok.glb"}, {"sha256", sha}, {"resources", {{{"name", ".."}, {"sha256", sha}}}}},
       "zone.geometry[0].resources[0].name"},
      {{{"path", "/etc/passwd"}, {"sha256", sha}}, "zone.geometry[0].path"},
      {{{"sha256", sha}}, "zone.geometry[0].name"},
  };
  for (const auto& c : cases) {
    try {
      cache.materialize(leased_job({c.geometry}), store.fetcher());
      ADD_FAILURE() << c.geometry.dump();
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), c.field) << c.geometry.dump();
    }
  }
  // Two files of one zone under one name would overwrite each other.
  json twice = leased_job({{{"name", "a.glb"}, {"sha256", sha}}, {{"name", "a.glb"}, {"sha256", store.put("y")}}});
  EXPECT_THROW(cache.materialize(twice, store.fetcher()), InputError);
  EXPECT_TRUE(store.downloads.empty());
}

TEST(BlobCache, EnvmapSkyByHash) {
  fs::path root = temp_dir("sky");
  BlobCache cache(root.string());
  FakeStore store;
  std::string glb = store.put("g"), sky = store.put("hdr bytes");
  json job = leased_job({{{"name", "g.glb"}, {"sha256", glb}}});
  job["product"] = "irradiance";
  job["lighting"] = {{"sky", {{"type", "envmap"}, {"sha256", sky}, {"name", "sky.hdr"}, {"scale", 2.0}}}};
  json out = cache.materialize(job, store.fetcher());
  const json& s = out["lighting"]["sky"];
  EXPECT_FALSE(s.contains("sha256"));
  EXPECT_EQ(fs::path(s["path"].get<std::string>()).filename(), "sky.hdr");
  EXPECT_EQ(read(s["path"].get<std::string>()), "hdr bytes");
  EXPECT_EQ(s["scale"], 2.0);
  job["lighting"]["sky"]["name"] = "../sky.hdr";
  EXPECT_THROW(cache.materialize(job, store.fetcher()), InputError);
}

}  // namespace
}  // namespace bakefarm
