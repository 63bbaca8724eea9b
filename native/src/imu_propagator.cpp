#include "acdc/imu_propagator.hpp"

#include <algorithm>

namespace acdc {

int ImuPropagator::add(const ImuSample* samples, std::size_t n) {
  int added = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!samples_.empty() && samples[i].t_ns <= samples_.back().t_ns) continue;
    samples_.push_back(samples[i]);
    ++added;
  }
  // Bounded memory: an integrator never needs more than a few seconds of samples.
  while (samples_.size() > 20000) samples_.pop_front();
  return added;
}

bool ImuPropagator::rotation_between(std::int64_t t0, std::int64_t t1, Mat3& R) const {
  R = Mat3();
  if (t0 == t1) return !samples_.empty();
  if (t1 < t0) {
    Mat3 Rf;
    if (!rotation_between(t1, t0, Rf)) return false;
    R = Rf.transpose();
    return true;
  }
  if (samples_.empty()) return false;
  if (samples_.front().t_ns > t0 + max_gap_ns_ || samples_.back().t_ns < t1 - max_gap_ns_)
    return false;
  // Piecewise-linear angular velocity between samples (held constant beyond the ends).
  auto it = std::upper_bound(samples_.begin(), samples_.end(), t0,
                             [](std::int64_t t, const ImuSample& s) { return t < s.t_ns; });
  std::int64_t t = t0;
  Vec3 w_prev = (it == samples_.begin()) ? it->gyro : std::prev(it)->gyro;
  while (t < t1) {
    std::int64_t t_next;
    Vec3 w_next;
    if (it == samples_.end()) {
      t_next = t1;
      w_next = w_prev;
    } else {
      t_next = std::min(it->t_ns, t1);
      w_next = it->gyro;
    }
    if (t_next - t > max_gap_ns_ && it != samples_.end() && it != samples_.begin()) return false;
    const double dt = static_cast<double>(t_next - t) * 1e-9;
    // Interpolated rate at the segment's ends, then its midpoint.
    Vec3 w_mid = (w_prev + w_next) * 0.5;
    if (it != samples_.end() && it != samples_.begin()) {
      const ImuSample& a = *std::prev(it);
      const ImuSample& b = *it;
      const double span = static_cast<double>(b.t_ns - a.t_ns);
      const double tm = 0.5 * static_cast<double>(t + t_next);
      const double s = span > 0 ? (tm - static_cast<double>(a.t_ns)) / span : 0.5;
      w_mid = a.gyro + (b.gyro - a.gyro) * s;
    } else if (it == samples_.begin()) {
      w_mid = it->gyro;
    }
    R = R * so3_exp(w_mid * dt);
    t = t_next;
    if (it != samples_.end() && it->t_ns <= t) {
      w_prev = it->gyro;
      ++it;
    }
  }
  return true;
}

void ImuPropagator::prune(std::int64_t t_ns) {
  while (samples_.size() > 1 && samples_[1].t_ns < t_ns) samples_.pop_front();
}

}  // namespace acdc
