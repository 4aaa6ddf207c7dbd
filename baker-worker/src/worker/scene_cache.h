// scene_cache.h: the Embree scenes of the last zones, kept across jobs.
#pragma once

#include "bake/job.h"
#include "bake/scene.h"

#include <list>
#include <memory>
#include <string>

namespace bakefarm {

// Identifies a zone's geometry: its files' paths and hashes, in order.
std::string geometry_key(const Job& job);

// Least recently used scenes, at most `capacity` of them: consecutive jobs of one zone share
// its BVH, and a worker alternating between a few zones does not rebuild them.
class SceneCache {
 public:
  explicit SceneCache(size_t capacity = 1) : capacity_(capacity ? capacity : 1) {}
  // Loads and commits the job's geometry unless a cached scene has the same key. The scene
  // stays valid while the returned pointer lives, even if the cache evicts it.
  std::shared_ptr<const Scene> get(const Job& job);
  size_t size() const { return scenes_.size(); }
  size_t loads() const { return loads_; }  // scenes built so far

 private:
  size_t capacity_;
  size_t loads_ = 0;
  std::list<std::pair<std::string, std::shared_ptr<const Scene>>> scenes_;  // most recent first
};

}  // namespace bakefarm
