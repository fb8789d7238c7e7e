"""Wrench logs as ROS bags, read and written.

``geometry_msgs/msg/WrenchStamped`` on one topic and optionally
``geometry_msgs/msg/PoseStamped`` on another placing the sensor in the world, read and
written with `rosbags <https://gitlab.com/ternaris/rosbags>`_ (ROS 2 bag folders, bare
``.mcap`` and ``.db3`` files, ROS 1 ``.bag`` files).

Times are the messages' header stamps. Each wrench takes the latest pose stamped at or
before it; wrenches before the first pose, and messages with a non-finite value, cannot be
used and are counted in :attr:`WrenchLog.skipped`.
"""

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from .csv_log import SKIP_NON_FINITE, SKIP_ZERO_QUATERNION
from .wrench_log import WrenchLog, quaternion_from_rotation, rotation_from_quaternion

__all__ = ["read_wrench_bag", "write_wrench_bag", "WRENCH_TYPE", "POSE_TYPE",
           "SKIP_BEFORE_POSE", "BAG_SUFFIXES"]

WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
SKIP_BEFORE_POSE = "stamped before the first pose"
BAG_SUFFIXES = (".mcap", ".db3", ".bag")


def _rosbags():
    """The rosbags modules, or ParameterError saying how to install them."""
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ParameterError("reading and writing ROS bags needs rosbags: pip install "
                             "'itsense-cosim[ros]'") from None
    return AnyReader, AnyReaderError, StoragePlugin, Writer, Stores, get_typestore


def read_wrench_bag(path, topic: str | None = None, pose_topic: str | None = None
                    ) -> WrenchLog:
    """Read a wrench log from a ROS bag.

    Parameters
    ----------
    path : str or Path
        A ROS 2 bag folder, an ``.mcap`` or ``.db3`` file, or a ROS 1 ``.bag``.
    topic : str, optional
        The WrenchStamped topic; by default the bag's only one.
    pose_topic : str, optional
        A PoseStamped topic giving the sensor's pose in the world.

    Raises
    ------
    ParameterError
        For a missing or unreadable bag, an unknown topic, a topic of another message type,
        no usable message, or stamps that do not increase.
    """
    any_reader, reader_error, _, _, stores, get_typestore = _rosbags()
    path = Path(path)
    if not path.exists():
        raise ParameterError(f"{path}: no such file or folder")
    try:
        with any_reader([path], default_typestore=get_typestore(stores.ROS2_HUMBLE)) as bag:
            types = {c.topic: c.msgtype for c in bag.connections}
            topic = _topic(path, types, topic, WRENCH_TYPE, "--topic")
            wrench = _read(bag, topic, _wrench_row)
            pose = None if pose_topic is None else _read(
                bag, _topic(path, types, pose_topic, POSE_TYPE, "--pose-topic"), _pose_row)
    except (reader_error, OSError, KeyError, ValueError) as exc:
        if isinstance(exc, ParameterError):
            raise
        raise ParameterError(f"{path}: not a readable ROS bag ({exc})") from None
    return _log(path, topic, wrench, pose)


def _topic(path: Path, types: dict, topic, msgtype: str, flag: str) -> str:
    """``topic`` checked against the bag's topics, or its only one of ``msgtype``."""
    of_type = sorted(t for t, m in types.items() if m == msgtype)
    if topic is None:
        if len(of_type) != 1:
            found = f"several ({', '.join(of_type)})" if of_type else "none"
            raise ParameterError(f"{path}: expected one {msgtype} topic, found {found}; "
                                 f"choose one with {flag}")
        return of_type[0]
    if topic not in types:
        raise ParameterError(f"{path}: topic {topic!r} not in the bag; its {msgtype} "
                             f"topics: {', '.join(of_type) or 'none'}")
    if types[topic] != msgtype:
        raise ParameterError(f"{path}: topic {topic!r} has type {types[topic]}, expected "
                             f"{msgtype}")
    return topic


def _read(bag, topic: str, row) -> np.ndarray:
    """Rows ``[stamp (s), values...]`` of every message on ``topic``, in bag order."""
    connections = [c for c in bag.connections if c.topic == topic]
    rows = [row(bag.deserialize(raw, c.msgtype)) for c, _, raw in
            bag.messages(connections=connections)]
    return np.array(rows, dtype=float).reshape(len(rows), -1)


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _wrench_row(msg) -> list:
    f, t = msg.wrench.force, msg.wrench.torque
    return [_stamp(msg), f.x, f.y, f.z, t.x, t.y, t.z]


def _pose_row(msg) -> list:
    p, q = msg.pose.position, msg.pose.orientation
    return [_stamp(msg), p.x, p.y, p.z, q.w, q.x, q.y, q.z]


def _log(path: Path, topic: str, wrench: np.ndarray, pose) -> WrenchLog:
    """The WrenchLog of the messages' rows, the unusable ones counted."""
    usable = np.all(np.isfinite(wrench), axis=1) if len(wrench) else np.zeros(0, bool)
    skipped = {SKIP_NON_FINITE: int(np.count_nonzero(~usable))}
    origin = rotation = None
    if pose is not None:
        good = np.all(np.isfinite(pose), axis=1) & (np.linalg.norm(pose[:, 4:], axis=1) > 0)
        skipped[f"pose {SKIP_NON_FINITE} or {SKIP_ZERO_QUATERNION}"] = int((~good).sum())
        pose = pose[good]
        _check_stamps(path, "pose", pose[:, 0])
        at = np.searchsorted(pose[:, 0], wrench[:, 0], side="right") - 1
        before = usable & (at < 0)
        skipped[SKIP_BEFORE_POSE] = int(before.sum())
        usable &= ~before
        held = pose[at[usable]]
        origin = held[:, 1:4]
        rotation = rotation_from_quaternion(held[:, 4:] / np.linalg.norm(
            held[:, 4:], axis=1)[:, None])
    rows = wrench[usable]
    if not len(rows):
        counts = "; ".join(f"{n}: {why}" for why, n in skipped.items() if n)
        raise ParameterError(f"{path}: topic {topic}: no usable messages"
                             f"{' (' + counts + ')' if counts else ''}")
    _check_stamps(path, topic, rows[:, 0])
    return WrenchLog(rows[:, 0], rows[:, 1:4], rows[:, 4:7], origin, rotation, str(path),
                     {k: v for k, v in skipped.items() if v})


def _check_stamps(path: Path, topic: str, stamps: np.ndarray) -> None:
    bad = np.flatnonzero(~(np.diff(stamps) > 0))
    if bad.size:
        i = int(bad[0]) + 1
        raise ParameterError(f"{path}: topic {topic}: expected increasing header stamps, "
                             f"message {i + 1} is stamped {float(stamps[i])!r} s after "
                             f"{float(stamps[i - 1])!r} s")


def write_wrench_bag(path, log: WrenchLog, topic: str = "/ft_sensor/wrench",
                     pose_topic: str = "/ft_sensor/pose", frame: str = "ft_sensor",
                     world: str = "base", storage: str = "mcap") -> None:
    """Write ``log`` as a ROS 2 bag folder.

    The folder is written beside ``path`` and renamed once complete; an existing one is
    replaced.

    Parameters
    ----------
    path : str or pathlib.Path
        The bag folder.
    log : WrenchLog
        The wrenches (N, N m, sensor frame) and, optionally, the sensor pose.
    topic : str
        Topic of the wrenches, as ``geometry_msgs/WrenchStamped``.
    pose_topic : str
        Topic of the pose, if the log has one, as ``geometry_msgs/PoseStamped``.
    frame : str
        ``frame_id`` of the wrenches: the sensor's frame.
    world : str
        ``frame_id`` of the poses: the frame the sensor moves in.
    storage : {"mcap", "sqlite3"}
        The bag's storage plugin.
    """
    _, _, plugins, writer, stores, get_typestore = _rosbags()
    if storage not in ("mcap", "sqlite3"):
        raise ParameterError(f"storage: expected 'mcap' or 'sqlite3', got {storage!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    store = get_typestore(stores.ROS2_HUMBLE)
    scratch = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        with writer(scratch / "bag", version=9,
                    storage_plugin=getattr(plugins, storage.upper())) as bag:
            _write_messages(bag, store, log, topic, pose_topic, frame, world)
        if path.exists():
            shutil.rmtree(path)
        os.replace(scratch / "bag", path)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _write_messages(bag, store, log: WrenchLog, topic, pose_topic, frame, world) -> None:
    """Every sample of ``log`` as WrenchStamped (and PoseStamped) messages on ``bag``."""
    t = store.types
    wrench_conn = bag.add_connection(topic, WRENCH_TYPE, typestore=store)
    pose_conn = bag.add_connection(pose_topic, POSE_TYPE, typestore=store) \
        if log.has_pose else None
    quaternion = quaternion_from_rotation(log.rotation) if log.has_pose else None
    for i, time in enumerate(log.time):
        ns = int(round(time * 1e9))
        stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        vec = t["geometry_msgs/msg/Vector3"]
        msg = t[WRENCH_TYPE](header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame),
                             wrench=t["geometry_msgs/msg/Wrench"](
                                 force=vec(*log.force[i]), torque=vec(*log.torque[i])))
        bag.write(wrench_conn, ns, store.serialize_cdr(msg, WRENCH_TYPE))
        if pose_conn is not None:
            w, x, y, z = quaternion[i]
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](*log.origin[i]),
                orientation=t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w))
            msg = t[POSE_TYPE](header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=world),
                               pose=pose)
            bag.write(pose_conn, ns, store.serialize_cdr(msg, POSE_TYPE))
