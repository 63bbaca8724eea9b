"""What a bag recorded from the realsense-ros wrapper looks like, and finding its topics.

realsense-ros (ROS 2 4.x: namespace ``/camera/camera`` by default; ROS 1 2.x:
``/camera``) publishes, under its namespace:

- ``infra1/image_rect_raw``, ``infra2/image_rect_raw`` (``sensor_msgs/Image``, mono8) and
  ``depth/image_rect_raw`` (16UC1, millimetres), each with its ``camera_info`` and
  ``metadata`` (``realsense2_camera_msgs/Metadata``: a header and a JSON string of the
  frame's librealsense metadata, ``frame_laser_power_mode`` among them when the host
  gives it); newer releases name the IR topics ``image_raw``;
- ``gyro/sample`` and ``accel/sample`` (``sensor_msgs/Imu``), or one ``imu`` topic when
  it unites them;
- ``extrinsics/depth_to_infra1``, ``depth_to_infra2`` (latched
  ``realsense2_camera_msgs/Extrinsics``: librealsense's extrinsics from depth, column-
  major rotation, translation in metres).

Frames are ``<camera>_<stream>_optical_frame`` (``camera_infra1_optical_frame``); the
right camera's ``camera_info`` carries the left's frame id and P[3] = -fx * baseline.
Every message of one exposure carries the frame's timestamp as its header stamp.

Topics are found by their message type and these names, in any namespace; a mapping
given by the user (``--topics ir1=...,depth=...``) overrides any of them.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field

from acdc_edge.sources.base import SourceError

STREAMS = {"ir1": "infra1", "ir2": "infra2", "depth": "depth"}  # our kind -> realsense-ros
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMU = "sensor_msgs/msg/Imu"
_IMAGE_TOPIC = re.compile(r"^(?P<ns>.*)/(?P<stream>infra1|infra2|depth)/image_(rect_)?raw$")
# what --topics may name: the images, their camera_info and metadata, the IMU
TOPIC_KEYS = ("ir1", "ir2", "depth", "ir1_info", "ir2_info", "depth_info", "ir1_metadata",
              "ir2_metadata", "depth_metadata", "imu", "gyro", "accel", "extrinsics_ir1",
              "extrinsics_ir2")


def optical_frame(camera: str, stream: str) -> str:
    """realsense-ros's frame id: ``camera_infra1_optical_frame``."""
    return f"{camera}_{stream}_optical_frame"


def parse_topics(text: str | None) -> dict[str, str]:
    """``"ir1=/a,depth=/b"`` -> {"ir1": "/a", "depth": "/b"}; ValueError naming the keys."""
    if not text:
        return {}
    out = {}
    for part in text.split(","):
        key, sep, topic = part.strip().partition("=")
        if not sep or key not in TOPIC_KEYS or not topic.startswith("/"):
            raise ValueError(f"--topics {text!r}: expected KEY=/topic pairs separated by "
                             f"commas, KEY one of {', '.join(TOPIC_KEYS)}")
        out[key] = topic
    return out


@dataclass
class RosTopics:
    """The topics of one camera in a bag (None: absent)."""

    namespace: str
    images: dict[str, str]  # kind (ir1, ir2, depth) -> topic
    infos: dict[str, str | None] = field(default_factory=dict)
    metadata: dict[str, str | None] = field(default_factory=dict)
    extrinsics: dict[str, str | None] = field(default_factory=dict)  # ir1, ir2 -> topic
    imu: str | None = None  # a united sensor_msgs/Imu topic
    gyro: str | None = None
    accel: str | None = None

    def describe(self) -> str:
        parts = [f"{k} {t}" for k, t in self.images.items()]
        imu = f"gyro {self.gyro} + accel {self.accel}" if self.gyro and self.accel \
            else (f"imu {self.imu}" if self.imu else "no IMU")
        return ", ".join(parts) + f"; {imu}"


def _namespaces(types: dict[str, str]) -> dict[str, dict[str, str]]:
    """{namespace: {kind: image topic}} of the image topics named the realsense-ros way."""
    found: dict[str, dict[str, str]] = {}
    kind_of = {v: k for k, v in STREAMS.items()}
    for topic, msgtype in types.items():
        m = _IMAGE_TOPIC.match(topic)
        if m and msgtype == IMAGE:
            found.setdefault(m["ns"], {})[kind_of[m["stream"]]] = topic
    return found


def _missing_message(types: dict[str, str], missing: list[str]) -> str:
    have = ", ".join(f"{t} ({m.rsplit('/', 1)[-1]})" for t, m in sorted(types.items())) or \
        "none"
    need = ", ".join(f"<ns>/{STREAMS[k]}/image_rect_raw" for k in missing)
    return (f"no {', '.join(missing)} image topic (sensor_msgs/Image): needs {need} "
            f"(realsense-ros) or --topics ir1=...,ir2=...,depth=...; the bag has: {have}")


def find_topics(types: dict[str, str], overrides: dict[str, str] | None = None) -> RosTopics:
    """The camera's topics among ``types`` ({topic: message type}); SourceError (one
    line, listing the bag's topics) when the IR pair or the depth is not there."""
    overrides = dict(overrides or {})
    for key, topic in overrides.items():
        if topic not in types:
            raise SourceError(f"--topics {key}={topic}: no such topic in the bag (it has "
                              f"{', '.join(sorted(types)) or 'none'})")
    spaces = _namespaces(types)
    complete = {ns: t for ns, t in spaces.items() if len(t) == len(STREAMS)}
    images = {k: overrides[k] for k in STREAMS if k in overrides}
    if len(images) < len(STREAMS):
        if len(complete) > 1:
            raise SourceError(f"the bag holds {len(complete)} cameras "
                              f"({', '.join(sorted(complete))}): name one with --topics "
                              "ir1=...,ir2=...,depth=...")
        guess = next(iter(complete.values()), max(spaces.values(), key=len, default={}))
        images = {**guess, **images}
    missing = [k for k in STREAMS if k not in images]
    if missing:
        raise SourceError(_missing_message(types, missing))
    for kind, topic in images.items():
        if types[topic] != IMAGE:
            raise SourceError(f"{topic} ({kind}) is a {types[topic]}, not a sensor_msgs/Image")
    m = _IMAGE_TOPIC.match(images["ir1"])
    ns = m["ns"] if m else images["ir1"].rsplit("/", 2)[0]
    return _siblings(ns, images, types, overrides)


def _siblings(ns: str, images: dict[str, str], types: dict[str, str],
              overrides: dict[str, str]) -> RosTopics:
    """The camera_info, metadata, extrinsics and IMU topics beside the images."""

    def pick(key: str, topic: str, want: str | tuple[str, ...]) -> str | None:
        topic = overrides.get(key, topic)
        wants = (want,) if isinstance(want, str) else want
        return topic if types.get(topic) in wants else None

    metadata_types = ("realsense2_camera_msgs/msg/Metadata", "realsense2_camera/msg/Metadata")
    extrinsics_types = ("realsense2_camera_msgs/msg/Extrinsics",
                        "realsense2_camera/msg/Extrinsics")
    out = RosTopics(ns, images)
    for kind, topic in images.items():
        folder = topic.rsplit("/", 1)[0]
        out.infos[kind] = pick(f"{kind}_info", f"{folder}/camera_info", CAMERA_INFO)
        out.metadata[kind] = pick(f"{kind}_metadata", f"{folder}/metadata", metadata_types)
    for kind in ("ir1", "ir2"):
        out.extrinsics[kind] = pick(f"extrinsics_{kind}", f"{ns}/extrinsics/depth_to_"
                                    f"{STREAMS[kind]}", extrinsics_types)
    out.gyro = pick("gyro", f"{ns}/gyro/sample", IMU)
    out.accel = pick("accel", f"{ns}/accel/sample", IMU)
    out.imu = pick("imu", f"{ns}/imu", IMU)
    if out.gyro is None or out.accel is None:
        out.gyro = out.accel = None
    return out


# -- the metadata JSON --------------------------------------------------------------------
def emitter_from_json(text: str) -> bool | None:
    """The emitter state a realsense-ros metadata JSON says (``frame_laser_power_mode``,
    else ``frame_emitter_mode``), or None when it says neither or is not JSON."""
    from acdc_edge.sources.realsense import emitter_state

    try:
        md = json.loads(text)
    except (TypeError, ValueError):
        return None
    if not isinstance(md, dict):
        return None

    def value(key: str) -> int | None:
        v = md.get(key)
        return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    return emitter_state(value("frame_laser_power_mode"), value("frame_emitter_mode"))


def metadata_json(frame_number: int, t_ns: int, emitter_on: bool | None,
                  laser_power: int = 150) -> str:
    """The JSON realsense-ros writes for one IR / depth frame (its key order: frame
    number, clock domain, timestamp in ms, then librealsense's metadata by enum order,
    ``frame_timestamp`` renamed ``hw_timestamp``); the emitter fields only when
    ``emitter_on`` is not None (a host without them)."""
    t_ms = t_ns / 1e6
    md = {"frame_number": int(frame_number), "clock_domain": "global_time",
          "frame_timestamp": float(f"{t_ms:.6f}"), "frame_counter": int(frame_number),
          "hw_timestamp": int(t_ns // 1000), "sensor_timestamp": int(t_ns // 1000),
          "actual_exposure": 8500, "gain_level": 16, "auto_exposure": 1,
          "time_of_arrival": int(t_ms), "backend_timestamp": int(t_ms), "actual_fps": 30}
    if emitter_on is not None:
        md["frame_laser_power"] = laser_power if emitter_on else 0
        md["frame_laser_power_mode"] = int(bool(emitter_on))
    md.update({"exposure_priority": 1, "exposure_roi_left": 0, "exposure_roi_right": 847,
               "exposure_roi_top": 0, "exposure_roi_bottom": 479})
    if emitter_on is not None:
        md["frame_emitter_mode"] = int(bool(emitter_on))
    md["raw_frame_size"] = 0
    return json.dumps(md, separators=(",", ":"))
