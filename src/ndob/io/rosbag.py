"""ROS bags: sensor_msgs/JointState to ndob's canonical log frame.

Reads ROS 1 ``.bag`` files, ROS 2 bag directories (``.db3`` SQLite or ``.mcap`` storage,
or the storage file inside one) and bare ``.mcap`` files through the ``rosbags`` package
(pure Python, no ROS installation). JointState messages are indexed by name, so:

* the joints are matched to the model's joint names (in any order in the messages);
  joints the model does not have (gripper fingers, a second arm) are ignored, with a
  note; joints the model has but a message lacks are an error naming them;
* time comes from the header stamps (the robot driver's clock), as seconds from the
  first message; when the stamps are not set (zero), from the time the recorder received
  each message (the bag's log time), with a note saying so;
* position, velocity and effort become q (rad), dq (rad/s, when every message carries
  it) and tau (N m). ROS's ``effort`` is usually a measured torque or a current-based
  estimate, i.e. *sampled*: replay it with the sampled torque convention.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import InputError, LogFormatError, MissingDependencyError
from .tables import note

__all__ = ["BAG_SUFFIXES", "is_bag", "model_joint_names", "read_bag"]

BAG_SUFFIXES = (".bag", ".mcap", ".db3")
JOINT_STATE = "sensor_msgs/msg/JointState"


def is_bag(path: str | os.PathLike[str]) -> bool:
    """True for a ROS 1 bag, an .mcap/.db3 file or a ROS 2 bag directory."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.name.lower().endswith(BAG_SUFFIXES)


def model_joint_names(model: object) -> tuple[str, ...]:
    """The joint names of a model: its ``joint_names`` (URDF models), else ``joint1..n``
    (analytic models, matched by position)."""
    names = getattr(model, "joint_names", None)
    if names:
        return tuple(str(n) for n in names)
    return tuple(f"joint{i}" for i in range(1, int(model.n) + 1))  # type: ignore[attr-defined]


def _bag_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{os.fspath(path)!r}: no such file or directory")
    if p.is_dir():
        if not (p / "metadata.yaml").is_file():
            raise InputError(
                f"{os.fspath(path)!r}: a directory without metadata.yaml, expected a ROS 2 bag "
                "directory (or give a .bag, .mcap or .db3 file)"
            )
        return p
    name = p.name.lower()
    if name.endswith(".db3"):  # the SQLite storage file: the bag is its directory
        return p.parent
    if not name.endswith((".bag", ".mcap")):
        raise InputError(
            f"{os.fspath(path)!r}: expected a ROS bag (.bag, .mcap, .db3 or a ROS 2 bag directory)"
        )
    return p


def _reader(path: Path):
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise MissingDependencyError(
            f"reading ROS bags needs the rosbags package, which is not installed: pip install "
            f"rosbags ({exc})"
        ) from None
    return AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def read_bag(
    path: str | os.PathLike[str],
    topic: str = "/joint_states",
    joint_names: Sequence[str] | None = None,
    *,
    model: object = None,
    notes: list[str] | None = None,
):
    """Read sensor_msgs/JointState messages of ``topic`` into the canonical frame.

    See the module docstring for the matching of joint names and the time base.

    Parameters
    ----------
    path : str or path
        A ROS 1 ``.bag``, a ROS 2 bag directory, a ``.db3`` or an ``.mcap`` file.
    topic : str
        The JointState topic.
    joint_names : sequence of str, optional
        Joint i of the log is ``joint_names[i-1]`` (default: the model's joint names, see
        :func:`model_joint_names`; without a model, the joints of the first message in its
        order).
    model : RobotModel or str, optional
        The model whose joint names to take.
    notes : list of str, optional
        Collects what the reader changed or skipped (also issued as warnings).

    Returns
    -------
    pandas.DataFrame
        t (s from the first message), q1..qn (rad), dq1..dqn (rad/s, when logged),
        tau1..taun (N m, the ``effort`` field).

    Raises
    ------
    InputError
        If the path does not exist or the joint names are not distinct.
    LogFormatError
        If the bag has no such topic, the topic is not JointState, or the bag cannot be read.
    """
    if joint_names is None and model is not None:
        joint_names = model_joint_names(model)
    if joint_names is not None:
        joint_names = [str(j) for j in joint_names]
        dup = sorted({j for j in joint_names if joint_names.count(j) > 1})
        if dup or not joint_names:
            raise InputError(f"joint_names: expected distinct joint names, got {joint_names}")
    p = _bag_path(path)
    where = os.fspath(path)
    try:
        with _reader(p) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                states = sorted({c.topic for c in reader.connections if c.msgtype == JOINT_STATE})
                raise LogFormatError(
                    f"{where!r}: no topic {topic!r}; its JointState topics: {states or 'none'}"
                    f" (all topics: {sorted({c.topic for c in reader.connections})})"
                )
            bad = sorted({c.msgtype for c in conns} - {JOINT_STATE})
            if bad:
                raise LogFormatError(
                    f"{where!r}: topic {topic!r} carries {bad}, expected {JOINT_STATE}"
                )
            rows = _collect(reader, conns, joint_names, where, notes)
    except (LogFormatError, InputError, MissingDependencyError):
        raise
    except (UnicodeDecodeError, EOFError, OSError, ValueError, KeyError, IndexError) as exc:
        # a file that is not a bag at all (random bytes named .bag) fails in the decoding
        raise LogFormatError(
            f"{where!r}: could not read the bag (not a ROS bag, or corrupt): "
            f"{type(exc).__name__}: {str(exc)[:120]}"
        ) from None
    except Exception as exc:  # rosbags' reader errors (corrupt or unknown storage)
        if type(exc).__module__.split(".")[0] == "rosbags":
            raise LogFormatError(f"{where!r}: could not read the bag: {exc}") from exc
        raise
    return _frame(rows, where, topic, notes)


def _collect(reader, conns, joint_names, where: str, notes: list[str] | None) -> dict:
    stamps, received, pos, vel, eff = [], [], [], [], []
    index: dict[tuple[str, ...], np.ndarray] = {}
    ignored: set[str] = set()
    foreign: dict[tuple[str, ...], int] = {}  # messages without any of the model's joints
    for k, (conn, log_time, raw) in enumerate(reader.messages(connections=conns)):
        msg = reader.deserialize(raw, conn.msgtype)
        names = tuple(msg.name)
        if joint_names is None:
            joint_names = list(names)
            note(f"{where!r}: joints taken from the first message: {joint_names}", notes)
        idx = index.get(names)
        if idx is None and names in foreign:
            foreign[names] += 1
            continue
        if idx is None:
            missing = [j for j in joint_names if j not in names]
            if len(missing) == len(joint_names):  # another publisher (a gripper) on the topic
                foreign[names] = 1
                continue
            if missing:
                raise LogFormatError(
                    f"{where!r}: message {k}: no joints {missing}; the message has {list(names)} "
                    f"(expected {list(joint_names)})"
                )
            idx = index[names] = np.array([names.index(j) for j in joint_names])
            ignored.update(set(names) - set(joint_names))
        n_msg = len(names)
        p, v, e = (np.asarray(a, dtype=float) for a in (msg.position, msg.velocity, msg.effort))
        if p.size != n_msg:
            raise LogFormatError(
                f"{where!r}: message {k}: {p.size} positions for {n_msg} joint names"
            )
        if e.size != n_msg:
            raise LogFormatError(
                f"{where!r}: message {k}: {e.size} efforts for {n_msg} joints; the observers need "
                "the joint torque (JointState.effort) of every joint"
            )
        stamp = msg.header.stamp
        stamps.append(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))
        received.append(int(log_time))
        pos.append(p[idx])
        eff.append(e[idx])
        vel.append(v[idx] if v.size == n_msg else None)
    if ignored:
        note(f"{where!r}: ignored joints not in the model: {sorted(ignored)}", notes)
    if foreign and not pos:  # no message has the model's joints: name what they have
        names = next(iter(foreign))
        raise LogFormatError(
            f"{where!r}: message 0: no joints {list(joint_names or [])}; the message has "
            f"{list(names)} (expected {list(joint_names or [])})"
        )
    if foreign:
        shown = "; ".join(f"{c} with {list(n)}" for n, c in list(foreign.items())[:3])
        note(
            f"{where!r}: skipped {sum(foreign.values())} messages without any of the joints "
            f"{list(joint_names or [])} (another publisher on the topic): {shown}",
            notes,
        )
    return {
        "names": joint_names,
        "stamps": stamps,
        "received": received,
        "q": pos,
        "dq": vel,
        "tau": eff,
    }


def _frame(rows: dict, where: str, topic: str, notes: list[str] | None):
    import pandas as pd

    if len(rows["q"]) < 2:
        raise LogFormatError(
            f"{where!r}: topic {topic!r} has {len(rows['q'])} JointState messages, expected at "
            "least 2"
        )
    ns = np.asarray(rows["stamps"], dtype=np.int64)
    if (ns == 0).any():
        ns = np.asarray(rows["received"], dtype=np.int64)
        note(
            f"{where!r}: header stamps not set (zero): time from the recorder's receive time",
            notes,
        )
    order = np.argsort(ns, kind="stable")
    if (order != np.arange(len(ns))).any():
        note(f"{where!r}: messages sorted by their time stamps", notes)
    t = (ns[order] - ns[order][0]).astype(float) * 1e-9
    n = len(rows["names"])
    out: dict[str, np.ndarray] = {"t": t}
    q = np.asarray(rows["q"])[order]
    out.update({f"q{i + 1}": q[:, i] for i in range(n)})
    if all(v is not None for v in rows["dq"]):
        dq = np.asarray(rows["dq"])[order]
        out.update({f"dq{i + 1}": dq[:, i] for i in range(n)})
    elif any(v is not None for v in rows["dq"]):
        note(f"{where!r}: velocity missing in some messages: no dq columns", notes)
    tau = np.asarray(rows["tau"])[order]
    out.update({f"tau{i + 1}": tau[:, i] for i in range(n)})
    return pd.DataFrame(out)
