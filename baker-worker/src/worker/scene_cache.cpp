// scene_cache.cpp
#include "worker/scene_cache.h"

namespace bakefarm {

std::string geometry_key(const Job& job) {
  std::string key;
  for (const auto& g : job.zone.geometry) key += g.path + "|" + g.sha256 + ";";
  return key;
}

std::shared_ptr<const Scene> SceneCache::get(const Job& job) {
  const std::string key = geometry_key(job);
  for (auto it = scenes_.begin(); it != scenes_.end(); ++it) {
    if (it->first == key) {
      scenes_.splice(scenes_.begin(), scenes_, it);
      return scenes_.front().second;
    }
  }
  // Make room first, so the old scenes' memory is free before the new BVH is built.
  while (scenes_.size() >= capacity_) scenes_.pop_back();
  auto scene = std::make_shared<Scene>();
  for (const auto& g : job.zone.geometry) scene->load_file(g.path);
  scene->commit();
  ++loads_;
  scenes_.emplace_front(key, scene);
  return scene;
}

}  // namespace bakefarm
