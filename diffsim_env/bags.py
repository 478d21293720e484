"""ROS 2 bags as experiment logs (``diffsim identify run.mcap``), read with ``rosbags`` (no ROS
installation needed): MCAP or sqlite3 storage, a single ``.mcap`` / ``.db3`` file or a bag
directory (with its ``metadata.yaml``).

A **topic map** says which topic is which role:

- ``commands``: the wheel commands, a ``std_msgs/msg/Float64MultiArray`` of ``[right, left]``
  wheel speeds in rad/s (what ros2_control's velocity controllers take), or a
  ``geometry_msgs/msg/Twist`` / ``TwistStamped`` (``linear.x``, ``angular.z``) converted to
  wheel speeds with the problem's estimator ``wheel_radius`` and ``base_diameter`` (the
  nominal geometry a driver converts with);
- ``wheels``: the encoder wheel speeds, a ``sensor_msgs/msg/JointState`` (``velocity`` of the
  right and left wheel joints: the names ``right_joint`` / ``left_joint``, by default the one
  joint whose name holds "right" and the one whose name holds "left");
- ``pose``: the pose measurement, a ``geometry_msgs/msg/PoseStamped`` (motion capture) or a
  ``nav_msgs/msg/Odometry``; the heading is the yaw of the orientation quaternion.

A role the map does not name is the bag's one topic of that role's types. A message's time is
its header stamp where it has one (receive time if every stamp of the topic is zero), else the
bag's receive time; the note says which. The topics are then resampled onto the problem's time
step from the first command (:mod:`diffsim_env.resample`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from diffsim_env.logs import LogError
from diffsim_env.resample import Stream

#: The roles of a topic map, and the joint-name keys of the ``wheels`` topic.
ROLES = ("commands", "wheels", "pose")
JOINT_KEYS = ("right_joint", "left_joint")
#: The message types each role accepts.
TYPES = {
    "commands": (
        "std_msgs/msg/Float64MultiArray",
        "geometry_msgs/msg/Twist",
        "geometry_msgs/msg/TwistStamped",
    ),
    "wheels": ("sensor_msgs/msg/JointState",),
    "pose": ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry"),
}
#: A path is a bag by these file endings (or as a directory holding ``metadata.yaml``).
BAG_SUFFIXES = (".mcap", ".db3")
#: The most messages a role's topic may have (ten per tick of the longest experiment: a joint
#: state published at ten times the control rate), checked before any message is read.
MAX_TOPIC_MESSAGES = 10_000_000


def is_bag(path: Path) -> bool:
    """Whether ``path`` names a ROS 2 bag: a ``.mcap`` or ``.db3`` file, or a directory with a
    ``metadata.yaml``."""
    if path.suffix.lower() in BAG_SUFFIXES:
        return True
    try:
        return path.is_dir() and (path / "metadata.yaml").is_file()
    except OSError:
        return False


def topic_map(topics: str | Mapping[str, str] | None, arg: str = "topics") -> dict[str, str]:
    """The topic map from ``"commands=/cmd,wheels=/joint_states"`` or a dict, checked: known
    keys (:data:`ROLES`, :data:`JOINT_KEYS`), each once, non-empty values. Errors name
    ``arg``."""
    if topics is None:
        return {}
    if isinstance(topics, str):
        pairs = []
        for part in topics.split(","):
            key, eq, value = part.partition("=")
            if not eq:
                raise ValueError(
                    f"{arg}: {part.strip()!r} is not ROLE=TOPIC (expected e.g. "
                    "commands=/cmd,wheels=/joint_states,pose=/mocap/pose)"
                )
            pairs.append((key.strip(), value.strip()))
    elif isinstance(topics, Mapping):
        pairs = list(topics.items())
    else:
        raise TypeError(
            f"{arg}: expected a dict or a str ROLE=TOPIC,..., got {type(topics).__name__}"
        )
    out: dict[str, str] = {}
    for key, value in pairs:
        if key not in ROLES + JOINT_KEYS:
            raise ValueError(
                f"{arg}: unknown role {key!r} (expected {', '.join(ROLES + JOINT_KEYS)})"
            )
        if key in out:
            raise ValueError(f"{arg}: {key} is given twice")
        if not isinstance(value, str) or not value:
            raise ValueError(f"{arg}: {key} needs a topic or joint name, got {value!r}")
        out[key] = value
    return out


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _joints(names: list[str], wanted: dict[str, str], name: str, topic: str) -> tuple[int, int]:
    """The indices of the right and left wheel joints among a JointState's names."""
    out = []
    for side in ("right", "left"):
        key = f"{side}_joint"
        if key in wanted:
            if wanted[key] not in names:
                raise LogError(
                    f"{name}: {topic}: no joint {wanted[key]!r} ({key}); its joints: "
                    f"{', '.join(names) or 'none'}"
                )
            out.append(names.index(wanted[key]))
            continue
        hits = [i for i, n in enumerate(names) if side in n.lower()]
        if len(hits) != 1:
            how = "none" if not hits else f"{len(hits)}"
            raise LogError(
                f"{name}: {topic}: which joint is the {side} wheel is ambiguous ({how} of its "
                f"joints {', '.join(names) or '(none)'} hold {side!r}): name it with "
                f"topics {key}=NAME"
            )
        out.append(hits[0])
    if out[0] == out[1]:
        raise LogError(
            f"{name}: {topic}: joint {names[out[0]]!r} is both the right and the left wheel: "
            "name them with topics right_joint=NAME,left_joint=NAME"
        )
    return out[0], out[1]


def read_bag(
    path: Path, topics: Mapping[str, str] | None, problem: Any
) -> tuple[tuple[Stream, Stream, Stream], str]:
    """The commands, wheel speeds and poses of a ROS 2 bag as streams (seconds from the first
    command), and how they were read (topics, types, stamps). Every error is a
    :class:`~diffsim_env.identify.LogError` naming the bag and the topic or message."""
    from diffsim_env.extras import missing_extra

    name = str(path)
    wanted = dict(topics or {})
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ModuleNotFoundError as e:
        raise LogError(f"{name}: reading a ROS 2 bag: {missing_extra(e) or e}") from None
    if not path.exists():
        raise LogError(f"{name}: does not exist")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as e:
        raise LogError(f"{name}: not a readable ROS 2 bag ({e})") from None
    try:
        have = {t: info.msgtype for t, info in reader.topics.items()}
        listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(have.items())) or "none"
        chosen: dict[str, str] = {}
        for role in ROLES:
            if role in wanted:
                topic = wanted[role]
                if topic not in have:
                    raise LogError(
                        f"{name}: the {role} topic {topic} is not in the bag; its topics: {listing}"
                    )
                if have[topic] not in TYPES[role]:
                    raise LogError(
                        f"{name}: the {role} topic {topic} is a {have[topic]}, expected "
                        f"{' or '.join(TYPES[role])}"
                    )
            else:
                fits = sorted(t for t, ty in have.items() if ty in TYPES[role])
                if len(fits) != 1:
                    how = "no topic" if not fits else f"{len(fits)} topics ({', '.join(fits)})"
                    raise LogError(
                        f"{name}: {how} of a {role} type ({' or '.join(TYPES[role])}): name "
                        f"it with topics {role}=TOPIC; the bag's topics: {listing}"
                    )
                topic = fits[0]
            chosen[role] = topic
        clash = [r for r in ROLES if list(chosen.values()).count(chosen[r]) > 1]
        if clash:
            raise LogError(f"{name}: {', '.join(clash)} name the same topic {chosen[clash[0]]}")
        conns = {role: [c for c in reader.connections if c.topic == chosen[role]] for role in ROLES}
        for role in ROLES:
            count = sum(c.msgcount for c in conns[role])
            if count > MAX_TOPIC_MESSAGES:
                raise LogError(
                    f"{name}: {chosen[role]} has {count} messages, more than a topic may have "
                    f"({MAX_TOPIC_MESSAGES})"
                )
        samples: dict[str, list[tuple[int, int, list[float]]]] = {r: [] for r in ROLES}
        by_topic = {t: r for r, t in chosen.items()}
        joints: dict[tuple[str, ...], tuple[int, int]] = {}
        dropped = 0
        every = [c for cs in conns.values() for c in cs]
        for conn, received, raw in reader.messages(connections=every):
            role = by_topic[conn.topic]
            msg = reader.deserialize(raw, conn.msgtype)
            i = len(samples[role]) + 1
            header = _stamp(msg) if hasattr(msg, "header") else None
            where = f"message {i} of {conn.topic}"
            if conn.msgtype == "std_msgs/msg/Float64MultiArray":
                v = [float(x) for x in msg.data]
                if len(v) != 2:
                    raise LogError(
                        f"{name}: {where}: {len(v)} values, expected 2 (the right and left "
                        "wheel speeds, rad/s)"
                    )
            elif conn.msgtype.startswith("geometry_msgs/msg/Twist"):
                tw = msg.twist if hasattr(msg, "twist") else msg
                lin, ang = float(tw.linear.x), float(tw.angular.z)
                v = list(problem.model_wheel_speeds(lin, ang))
            elif role == "wheels":
                names = tuple(str(n) for n in msg.name)
                if names not in joints:
                    joints[names] = _joints(list(names), wanted, name, conn.topic)
                r, le = joints[names]
                if len(msg.velocity) != len(names):
                    raise LogError(
                        f"{name}: {where}: {len(msg.velocity)} velocities for {len(names)} "
                        "joints (the wheel speeds are the joints' velocity)"
                    )
                v = [float(msg.velocity[r]), float(msg.velocity[le])]
            else:
                pose = msg.pose.pose if conn.msgtype == "nav_msgs/msg/Odometry" else msg.pose
                v = [float(pose.position.x), float(pose.position.y), _yaw(pose.orientation)]
                if not all(math.isfinite(x) for x in v):
                    dropped += 1  # a lost frame (tracking lost): no measurement
                    continue
            if role != "pose" and not all(math.isfinite(x) for x in v):
                raise LogError(f"{name}: {where}: a non-finite {role} value {v}")
            samples[role].append((header if header is not None else -1, received, v))
    except LogError:
        raise
    except (AnyReaderError, KeyError, ValueError, AttributeError, OSError) as e:
        raise LogError(f"{name}: not a readable ROS 2 bag ({type(e).__name__}: {e})") from None
    finally:
        reader.close()
    stamps, times = {}, {}
    for role in ROLES:
        s = samples[role]
        if role != "pose" and not s:
            raise LogError(f"{name}: the {role} topic {chosen[role]} has no messages")
        headers = [h for h, _, _ in s]
        if s and headers[0] != -1 and any(h != 0 for h in headers):
            stamps[role], times[role] = "header stamps", np.array(headers, dtype=np.int64)
        else:
            why = (
                "receive times"
                if not s or headers[0] == -1
                else "receive times (header stamps all zero)"
            )
            stamps[role], times[role] = why, np.array([r for _, r, _ in s], dtype=np.int64)
    t0 = times["commands"][0]

    def stream(role: str, what: str, m: int) -> Stream:
        vals = np.array([v for _, _, v in samples[role]], dtype=float).reshape(-1, m)
        topic = chosen[role]
        return Stream(
            (times[role] - t0) * 1e-9, vals, what, lambda i: f"message {i + 1} of {topic}"
        )

    desc = []
    for role in ROLES:
        extra = ""
        if role == "wheels" and joints:
            r, le = next(iter(joints.values()))
            names = next(iter(joints))
            extra = f", joints {names[r]} and {names[le]}"
        if role == "pose" and dropped:
            extra = f", {dropped} non-finite poses dropped"
        desc.append(f"{role} {chosen[role]} ({have[chosen[role]]}, {stamps[role]}{extra})")
    return (
        stream("commands", "commands", 2),
        stream("wheels", "wheel speeds", 2),
        stream("pose", "poses", 3),
    ), "; ".join(desc)
