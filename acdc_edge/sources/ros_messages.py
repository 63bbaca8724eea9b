"""ROS messages through ``rosbags`` (pure Python, the optional ``ros`` extra): the type
store, images and camera infos to and from numpy, and a bag writer for ROS 2 (MCAP or
SQLite 3) and ROS 1.

ROS 2 and ROS 1 differ here only in names the type store already knows: ROS 1's
``Header`` has a ``seq`` and its ``CameraInfo`` spells ``D, K, R, P`` in capitals, ROS
2's ``d, k, r, p``. Image encodings follow REP 118: ``16UC1`` depth in millimetres,
``32FC1`` in metres.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from acdc_edge.calibration import StereoCalibration
from acdc_edge.sources.base import SourceError

log = logging.getLogger(__name__)

INSTALL = "pip install 'acdc-edge[ros]'"
STORAGES = ("mcap", "sqlite3", "ros1")
IR_ENCODINGS = ("mono8", "8UC1")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")

# realsense-ros's own messages (realsense2_camera_msgs in ROS 2, realsense2_camera in ROS 1)
_RS_MSGS_ROS2 = {
    "realsense2_camera_msgs/msg/Metadata": "std_msgs/Header header\nstring json_data\n",
    "realsense2_camera_msgs/msg/Extrinsics": "float64[9] rotation\nfloat64[3] translation\n",
}
_RS_MSGS_ROS1 = {
    "realsense2_camera/msg/Metadata": "std_msgs/Header header\nstring json_data\n",
    "realsense2_camera/msg/Extrinsics":
        "std_msgs/Header header\nfloat64[9] rotation\nfloat64[3] translation\n",
}


def import_rosbags():
    """The ``rosbags`` package, or a one-line SourceError naming the extra."""
    try:
        import rosbags
        import rosbags.highlevel  # noqa: F401
        import rosbags.rosbag1  # noqa: F401
        import rosbags.rosbag2  # noqa: F401
    except ImportError as exc:
        raise SourceError(f"ROS bags need rosbags: {INSTALL} ({exc})") from None
    return rosbags


def typestore(ros1: bool = False):
    """ROS 1 Noetic's or ROS 2 Humble's message types plus realsense-ros's."""
    import_rosbags()
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    for name, text in (_RS_MSGS_ROS1 if ros1 else _RS_MSGS_ROS2).items():
        store.register(get_types_from_msg(text, name))
    return store


def metadata_type(ros1: bool) -> str:
    return "realsense2_camera/msg/Metadata" if ros1 else "realsense2_camera_msgs/msg/Metadata"


def extrinsics_type(ros1: bool) -> str:
    return "realsense2_camera/msg/Extrinsics" if ros1 else "realsense2_camera_msgs/msg/Extrinsics"


def stamp_ns(header) -> int:
    """A header's stamp as integer nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _field(msg, name: str):
    """A CameraInfo matrix by its ROS 2 name (``k``), or its ROS 1 one (``K``)."""
    return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper())


def camera_info_k(msg) -> np.ndarray:
    return np.asarray(_field(msg, "k"), np.float64).reshape(3, 3)


def camera_info_p(msg) -> np.ndarray:
    return np.asarray(_field(msg, "p"), np.float64).reshape(3, 4)


class MessageBuilder:
    """Makes the messages of one type store (ROS 1 or ROS 2)."""

    def __init__(self, store):
        self.store = store
        self.types = store.types
        self.ros1 = "seq" in self.types["std_msgs/msg/Header"].__dataclass_fields__

    def header(self, t_ns: int, frame_id: str):
        T = self.types["builtin_interfaces/msg/Time"]
        stamp = T(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))
        extra = {"seq": 0} if self.ros1 else {}
        return self.types["std_msgs/msg/Header"](**extra, stamp=stamp, frame_id=frame_id)

    def image(self, t_ns: int, frame_id: str, array: np.ndarray, encoding: str):
        a = np.ascontiguousarray(array)
        if a.dtype.byteorder == ">":
            a = a.astype(a.dtype.newbyteorder("<"))
        h, w = a.shape[:2]
        return self.types["sensor_msgs/msg/Image"](
            header=self.header(t_ns, frame_id), height=h, width=w, encoding=encoding,
            is_bigendian=0, step=w * a.dtype.itemsize,
            data=a.reshape(-1).view(np.uint8))

    def camera_info(self, t_ns: int, frame_id: str, c: StereoCalibration, tx: float = 0.0):
        """realsense-ros's camera_info: plumb_bob with zero distortion (the streams are
        rectified), K, identity R, P = [K | (tx, 0, 0)] (tx = -fx * baseline for the
        right camera)."""
        k = [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
        p = [c.fx, 0.0, c.cx, tx, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        mats = dict(zip(names, (np.zeros(5), np.array(k), np.array(r), np.array(p)),
                        strict=True))
        roi = self.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return self.types["sensor_msgs/msg/CameraInfo"](
            header=self.header(t_ns, frame_id), height=c.height, width=c.width,
            distortion_model="plumb_bob", **mats, binning_x=0, binning_y=0, roi=roi)

    def serialize(self, msg, msgtype: str) -> bytes | memoryview:
        if self.ros1:
            return self.store.serialize_ros1(msg, msgtype)
        return self.store.serialize_cdr(msg, msgtype)


def image_array(msg, what: str) -> np.ndarray:
    """An Image message's pixels, copied out: HxW uint8 for ``mono8`` / ``8UC1``, uint16
    for ``16UC1`` / ``mono16``, float32 for ``32FC1``. ValueError (one line, naming
    ``what``) for another encoding or a message shorter than its size says."""
    enc = str(msg.encoding)
    dtype = {"mono8": "u1", "8UC1": "u1", "16UC1": "u2", "mono16": "u2", "32FC1": "f4"}.get(enc)
    if dtype is None:
        raise ValueError(f"{what}: image encoding {enc!r} is not supported (IR: "
                         f"{', '.join(IR_ENCODINGS)}; depth: {', '.join(DEPTH_ENCODINGS)})")
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    if h <= 0 or w <= 0 or step < w * dt.itemsize or data.size < h * step \
            or step % dt.itemsize:
        raise ValueError(f"{what}: a {w}x{h} {enc} image with step {step} and "
                         f"{data.size} bytes (corrupt message?)")
    rows = data[: h * step].view(dt).reshape(h, step // dt.itemsize)
    return np.ascontiguousarray(rows[:, :w]).astype(dt.newbyteorder("="), copy=False)


def depth_to_mm_u16(depth: np.ndarray) -> np.ndarray:
    """Depth as a source gives it (uint16 depth units): uint16 passes, float32 metres
    (``32FC1``) become millimetres (NaN, <= 0 and beyond 65.535 m: 0)."""
    if depth.dtype == np.uint16:
        return depth
    mm = np.round(np.nan_to_num(depth.astype(np.float64), nan=0.0, posinf=0.0) * 1000.0)
    mm[(mm < 0) | (mm > 65535)] = 0
    return mm.astype(np.uint16)


@dataclass
class BagWriter:
    """A new bag at ``path`` in ``storage`` (``mcap`` or ``sqlite3``: a rosbag2 folder;
    ``ros1``: a ``.bag`` file). Connections are made on first use of a topic; every
    message is written with its stamp as the bag time. :meth:`close` finishes the bag
    (its index and ``metadata.yaml``): call it on every exit, an interrupt included."""

    path: Path
    storage: str = "mcap"
    written: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        import_rosbags()
        self.path = Path(self.path)
        if self.storage not in STORAGES:
            raise ValueError(f"storage must be one of {', '.join(STORAGES)}, got "
                             f"{self.storage!r}")
        if self.path.exists():
            raise OSError(f"{self.path} exists already (a bag is never overwritten): "
                          "remove it or name another")
        if not self.path.parent.is_dir():
            raise OSError(f"folder {self.path.parent} does not exist")
        self.build = MessageBuilder(typestore(ros1=self.storage == "ros1"))
        self._writer = self._open()
        self._connections: dict[str, object] = {}
        self._closed = False

    def _open(self):
        if self.storage == "ros1":
            from rosbags.rosbag1 import Writer

            writer = Writer(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
            writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
        writer.open()
        return writer

    def write(self, topic: str, msg, t_ns: int) -> None:
        msgtype = msg.__msgtype__
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.build.store)
            self._connections[topic] = conn
        self._writer.write(conn, int(t_ns), self.build.serialize(msg, msgtype))
        self.written[topic] = self.written.get(topic, 0) + 1

    def close(self) -> None:
        """Finish the bag (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._writer.close()
        log.info("bag %s: %s", self.path, self.written)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
