"""Names of the files and folders of a sequence on disk (EuRoC-style, like the released
ACDC D435i data; see shared/DESIGN.md "Dataset on disk")::

    <root>/<seq>/ir0/data.csv              #timestamp [ns],filename
    <root>/<seq>/ir0/data/<ts>.png         left IR, 8-bit
    <root>/<seq>/ir1/data.csv              #timestamp [ns],filename,laser_power
    <root>/<seq>/ir1/data/<ts>.png         right IR, 8-bit (laser power 0 = emitter off)
    <root>/<seq>/depth0/data.csv           #timestamp [ns],filename
    <root>/<seq>/depth0/data/<ts>.png      sensor depth z16 in depth units (mm)
    <root>/<seq>/imu0/data.csv             #timestamp [ns],w_x,w_y,w_z [rad/s],a_x,a_y,a_z [m/s^2]
    <root>/<seq>/calibration.json          StereoCalibration + T_body_ir0 (+ sim metadata)
    <root>/<seq>/state_groundtruth_estimate0/data.csv   GT pose of ir0: ts,px,py,pz,qw,qx,qy,qz
    <root>/<seq>/position_ssw/optimised_trajectory_0.csv  tracker poses: ts,tx,ty,tz,qw,qx,qy,qz
    <root>/<seq>/position_ssw/tracking.txt one tracking state per pose (1 or 3 = tracking)
    <root>/<seq>/seen_features/<ts>.ir0.csv  landmarks per active frame: "x y z id" rows
    <root>/colmap_gt_flt/<seq>/<ts>.png    ground-truth depth z16 (mm), sim only

The release keeps its sequences under split folders (<root>/<split>/<seq>) with
colmap_gt_flt at <root>, and its calibration in a separate YAML file (cameras with
SensorID / T_SC / focal_length / principal_point, imu_params T_BS); the reader looks in
both places and reads that YAML when it finds one (or is given it).
"""

from __future__ import annotations

IR0 = "ir0"
IR1 = "ir1"
DEPTH0 = "depth0"
IMU0 = "imu0"
DATA_CSV = "data.csv"
DATA_DIR = "data"
CALIBRATION = "calibration.json"
GT_POSES = "state_groundtruth_estimate0"
TRACKER = "position_ssw"
TRAJECTORY_CSV = "optimised_trajectory_0.csv"
TRACKING_TXT = "tracking.txt"
SEEN_FEATURES = "seen_features"
GT_DEPTH = "colmap_gt_flt"
SPLITS = "splits.json"
PREVIEWS = "previews"

IMAGE_HEADER = "#timestamp [ns],filename"
IR1_HEADER = "#timestamp [ns],filename,laser_power"
IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
POSE_HEADER = "#timestamp [ns],p_x [m],p_y [m],p_z [m],q_w,q_x,q_y,q_z"
LASER_POWER_ON = 150  # the value written for emitter-on frames (D435i: 0..360)


def image_name(timestamp_ns: int) -> str:
    return f"{int(timestamp_ns)}.png"


def features_name(timestamp_ns: int) -> str:
    return f"{int(timestamp_ns)}.ir0.csv"
