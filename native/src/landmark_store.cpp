#include "acdc/landmark_store.hpp"

namespace acdc {

std::int64_t LandmarkStore::add(const Vec3& p_world, double weight, const Vec2& uv,
                                double disparity) {
  Landmark lm;
  lm.id = next_id_++;
  lm.p_world = p_world;
  lm.weight = weight;
  lm.observations = 1;
  lm.uv = uv;
  lm.disparity = disparity;
  landmarks_.push_back(lm);
  return lm.id;
}

void LandmarkStore::fuse(Landmark& lm, const Vec3& p_world, double w) {
  if (!(w > 0)) return;
  const double total = lm.weight + w;
  lm.p_world = (lm.p_world * lm.weight + p_world * w) * (1.0 / total);
  lm.weight = total;
}

void LandmarkStore::keep(const std::vector<std::uint8_t>& keep) {
  std::size_t j = 0;
  for (std::size_t i = 0; i < landmarks_.size(); ++i) {
    if (i < keep.size() && keep[i]) landmarks_[j++] = landmarks_[i];
  }
  landmarks_.resize(j);
}

}  // namespace acdc
