// The stereo landmark tracker of the passive (emitter OFF) frames and the projection of its
// landmarks into the active (emitter ON) frames. Wires the pieces: ImagePyramid,
// CornerDetector, StereoMatcher, KltTracker, LandmarkStore, PoseEstimator, ImuPropagator.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "acdc/corner_detector.hpp"
#include "acdc/geometry.hpp"
#include "acdc/image.hpp"
#include "acdc/imu_propagator.hpp"
#include "acdc/klt_tracker.hpp"
#include "acdc/landmark_store.hpp"
#include "acdc/pose_estimator.hpp"
#include "acdc/stereo_matcher.hpp"

namespace acdc {

// A rectified stereo pair sharing K; the right camera at +baseline along x.
struct StereoCamera {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double baseline = 0;  // metres
};

struct TrackerConfig {
  CornerConfig corners;
  StereoConfig stereo;
  KltConfig klt;
  PoseConfig pose;
  int max_landmarks = 300;        // tracked at once
  int min_landmarks = 20;         // needed to (re)initialise
  double topup_fraction = 0.9;    // detect new corners once below this share of max_landmarks
  int topup_row_stride = 3;       // a top-up searches every n-th grid row, rotating
  int topup_max_new = 40;         // landmarks a top-up may add (stereo-matched) per frame
  int detect_half_resolution = 1; // 1: find corners on the 2x2-averaged image (4x cheaper)
  int min_inliers = 12;           // pose inliers needed to call a frame tracked
  double min_depth = 0.2;         // metres
  double max_depth = 20.0;        // metres
  double track_search_px = 3.0;   // disparity search around a tracked landmark's last one
  double disparity_sigma_px = 0.15;  // stereo noise used to weight the fusion
  int fuse_max_observations = 1000;  // refine a landmark's position over its first n views
  double max_predict_s = 1.0;     // longest prediction of landmarks_at / a frame gap
};

enum class TrackState : int { kTracked = 0, kReinitialised = 1, kLost = 2 };

struct TrackOutput {
  TrackState state = TrackState::kLost;
  std::string reason;
  Pose T_world_cam;
  std::vector<std::int64_t> ids;
  std::vector<Vec3> points_world;
  std::vector<Vec2> uv;
  std::vector<double> depth;       // stereo depth of this frame, metres (0 = none)
  std::vector<int> observations;
  int n_tracked = 0;   // KLT tracks that survived the forward-backward check
  int n_inliers = 0;   // of the pose
  int n_new = 0;       // landmarks created this frame
  int n_dropped = 0;   // landmarks removed this frame
  bool imu_used = false;
  // Wall time of the stages, milliseconds.
  double ms_pyramid = 0, ms_klt = 0, ms_stereo = 0, ms_pose = 0, ms_detect = 0;
};

struct Projection {
  std::vector<std::int64_t> ids;
  std::vector<Vec3> uvz;  // u, v pixels, z metres
  Pose T_world_cam;
  bool imu_used = false;
};

class LandmarkTracker {
 public:
  LandmarkTracker(const StereoCamera& camera, const TrackerConfig& config);

  // One passive stereo frame at t_ns with the IMU samples since the last call.
  TrackOutput track(const ImageU8View& left, const ImageU8View& right, std::int64_t t_ns,
                    const ImuSample* imu, std::size_t n_imu);

  // The landmarks of the last passive frame in the camera at t_ns (inside the image,
  // z > 0). Throws std::invalid_argument when t_ns is further than max_predict_s away.
  Projection project_at(std::int64_t t_ns, const ImuSample* imu, std::size_t n_imu);

  void reset();
  bool has_frame() const { return has_prev_; }
  std::int64_t last_timestamp() const { return t_prev_; }
  const StereoCamera& camera() const { return camera_; }
  const TrackerConfig& config() const { return config_; }

 private:
  Pose predict(std::int64_t t_ns, bool& imu_used) const;
  void add_new_landmarks(const ImageU8View& left, const ImageU8View& right, const Pose& T_wc,
                         bool topup, int& n_new);
  bool stereo_point(const ImageU8View& left, const ImageU8View& right, const Vec2& uv,
                    double d_lo, double d_hi, Vec3& p_cam, double& disparity) const;

  StereoCamera camera_;
  TrackerConfig config_;
  CornerDetector detector_;       // full resolution
  CornerDetector detector_half_;  // on the 2x2-averaged image, cells and distances halved
  StereoMatcher matcher_;
  KltTracker klt_;
  PoseEstimator pose_;
  ImuPropagator imu_;
  LandmarkStore store_;

  ImagePyramid prev_left_, cur_left_, cur_right_;
  std::vector<std::uint8_t> half_;  // 2x2-averaged left image for detection
  bool has_prev_ = false;
  std::int64_t t_prev_ = 0;
  Pose T_wc_prev_;
  Vec3 velocity_;        // world frame, m/s
  Vec3 omega_;           // camera frame, rad/s
  bool motion_valid_ = false;
  int topup_phase_ = 0;
};

}  // namespace acdc
