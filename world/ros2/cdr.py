"""ROS 2 messages the bridge speaks, (de)serialised to CDR by ``rosbags``, never by hand.

Rules:
1. Pure: bytes in, numbers out (and back). No session, no clock.
2. Poses are planar: ``(x, y, yaw)`` in the pose's frame (the bridge takes it as the compass
   frame: x east, y north), yaw from the quaternion about z.
3. Bad bytes raise ``ProtocolError("bad-cdr", ...)``; nothing else escapes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from protocol.errors import ProtocolError
from world.ros2.keys import typestore

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
#: Command types by their config name (``cmd_type``).
CMD_TYPES = {"Twist": TWIST, "TwistStamped": TWIST_STAMPED}
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_TYPES = {"PoseStamped": POSE_STAMPED, "Odometry": ODOMETRY}


@dataclass(frozen=True)
class Pose2D:
    """A planar pose read from a ROS message.

    Attributes:
        x, y: Position, units (metres in a lab).
        yaw: Heading from +x, counter-clockwise, rad.
        stamp: Header stamp, s.
        vel: Measured velocity in the pose frame ``(vx, vy)``, units/s, or None if the message
            carries none (PoseStamped).
    """

    x: float
    y: float
    yaw: float
    stamp: float
    vel: tuple[float, float] | None = None


def _t(name: str) -> Any:
    return typestore().types[name]


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw (rad) of a unit quaternion."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _quat(yaw: float) -> Any:
    return _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(yaw / 2),
                                              w=math.cos(yaw / 2))


def _header(stamp: float, frame: str) -> Any:
    return _header_ns(round(stamp * 1e9), frame)


def _header_ns(stamp_ns: int, frame: str) -> Any:
    sec, nanosec = divmod(int(stamp_ns), 10**9)
    return _t("std_msgs/msg/Header")(
        stamp=_t("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec), frame_id=frame)


def _vec(x: float, y: float, z: float) -> Any:
    return _t("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def encode_twist(vx: float, vy: float, wz: float) -> bytes:
    """A ``geometry_msgs/msg/Twist`` (body frame: vx forward, vy left, wz yaw rate) as CDR."""
    msg = _t(TWIST)(linear=_vec(vx, vy, 0.0), angular=_vec(0.0, 0.0, wz))
    return bytes(typestore().serialize_cdr(msg, TWIST))


def decode_twist(data: bytes) -> tuple[float, float, float]:
    """``(vx, vy, wz)`` of a CDR Twist."""
    msg = _decode(data, TWIST)
    return float(msg.linear.x), float(msg.linear.y), float(msg.angular.z)


def encode_twist_stamped(vx: float, vy: float, wz: float, stamp_ns: int,
                         frame: str = "base_link") -> bytes:
    """A ``geometry_msgs/msg/TwistStamped`` as CDR: the body twist of ``encode_twist`` under a
    header stamped ``stamp_ns`` (ns since the epoch) in frame ``frame``."""
    msg = _t(TWIST_STAMPED)(header=_header_ns(stamp_ns, frame),
                            twist=_t(TWIST)(linear=_vec(vx, vy, 0.0), angular=_vec(0.0, 0.0, wz)))
    return bytes(typestore().serialize_cdr(msg, TWIST_STAMPED))


def decode_twist_stamped(data: bytes) -> tuple[tuple[float, float, float], int, str]:
    """``((vx, vy, wz), stamp_ns, frame_id)`` of a CDR TwistStamped."""
    msg = _decode(data, TWIST_STAMPED)
    tw = msg.twist
    stamp = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
    return ((float(tw.linear.x), float(tw.linear.y), float(tw.angular.z)), stamp,
            str(msg.header.frame_id))


def encode_cmd(ros_type: str, twist: tuple[float, float, float], stamp_ns: int,
               frame: str) -> bytes:
    """A body twist ``(vx, vy, wz)`` as CDR of ``ros_type`` (Twist or TwistStamped; a Twist
    carries neither stamp nor frame)."""
    if ros_type == TWIST:
        return encode_twist(*twist)
    if ros_type == TWIST_STAMPED:
        return encode_twist_stamped(*twist, stamp_ns, frame)
    raise ProtocolError("bad-type", f"{ros_type!r} is not a command type "
                                    f"({', '.join(CMD_TYPES.values())})")


def decode_cmd(data: bytes, ros_type: str) -> tuple[float, float, float]:
    """The body twist ``(vx, vy, wz)`` of a CDR Twist or TwistStamped."""
    if ros_type == TWIST_STAMPED:
        return decode_twist_stamped(data)[0]
    if ros_type == TWIST:
        return decode_twist(data)
    raise ProtocolError("bad-type", f"{ros_type!r} is not a command type")


def _decode(data: bytes, ros_type: str) -> Any:
    try:
        return typestore().deserialize_cdr(data, ros_type)
    except Exception as exc:  # rosbags raises several types on short or garbled input
        raise ProtocolError("bad-cdr", f"{ros_type}: {exc}") from None


def encode_pose_stamped(x: float, y: float, yaw: float, stamp: float,
                        frame: str = "world") -> bytes:
    """A ``geometry_msgs/msg/PoseStamped`` as CDR (what motion capture publishes)."""
    pose = _t("geometry_msgs/msg/Pose")(position=_t("geometry_msgs/msg/Point")(
        x=float(x), y=float(y), z=0.0), orientation=_quat(yaw))
    msg = _t(POSE_STAMPED)(header=_header(stamp, frame), pose=pose)
    return bytes(typestore().serialize_cdr(msg, POSE_STAMPED))


def encode_odometry(x: float, y: float, yaw: float, stamp: float, v_body: tuple[float, float],
                    wz: float, frame: str = "odom", child: str = "base_link") -> bytes:
    """A ``nav_msgs/msg/Odometry`` as CDR; the twist is in the body (child) frame."""
    import numpy as np

    pose = _t("geometry_msgs/msg/Pose")(position=_t("geometry_msgs/msg/Point")(
        x=float(x), y=float(y), z=0.0), orientation=_quat(yaw))
    cov = np.zeros(36, dtype=np.float64)
    twist = _t("geometry_msgs/msg/Twist")(linear=_vec(v_body[0], v_body[1], 0.0),
                                          angular=_vec(0.0, 0.0, wz))
    msg = _t(ODOMETRY)(header=_header(stamp, frame), child_frame_id=child,
                       pose=_t("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=cov),
                       twist=_t("geometry_msgs/msg/TwistWithCovariance")(twist=twist,
                                                                         covariance=cov))
    return bytes(typestore().serialize_cdr(msg, ODOMETRY))


def decode_pose(data: bytes, ros_type: str) -> Pose2D:
    """The planar pose of a CDR PoseStamped or Odometry (Odometry's body twist is rotated
    into the pose frame)."""
    msg = _decode(data, ros_type)
    stamp = float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)
    pose = msg.pose if ros_type == POSE_STAMPED else msg.pose.pose
    q = pose.orientation
    yaw = yaw_of(q.x, q.y, q.z, q.w)
    vel = None
    if ros_type == ODOMETRY:
        bx, by = float(msg.twist.twist.linear.x), float(msg.twist.twist.linear.y)
        c, s = math.cos(yaw), math.sin(yaw)
        vel = (c * bx - s * by, s * bx + c * by)
    values = (pose.position.x, pose.position.y, yaw, stamp)
    if not all(math.isfinite(v) for v in values):
        raise ProtocolError("bad-cdr", f"{ros_type}: non-finite pose {values}")
    return Pose2D(float(pose.position.x), float(pose.position.y), yaw, stamp, vel)
