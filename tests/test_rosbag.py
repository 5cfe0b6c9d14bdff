"""ROS bags (JointState) written with rosbags' own writers and read back."""

from __future__ import annotations

import numpy as np
import pytest

import ndob
from ndob.errors import InputError, LogFormatError
from ndob.io import log_arrays
from ndob.io.rosbag import model_joint_names, read_bag
from ndob.io.tables import LogNoteWarning

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

ARM = ["shoulder", "elbow", "wrist"]
ROWS = 30


def _signals(seed: int = 0):
    rng = np.random.default_rng(seed)
    ns = 1_700_000_000 * 10**9 + np.cumsum(rng.integers(900_000, 1_100_000, ROWS))
    return ns, rng.normal(size=(ROWS, 3)), rng.normal(size=(ROWS, 3)), rng.normal(size=(ROWS, 3))


def _write(
    path,
    kind: str,
    seed: int = 0,
    stamps: bool = True,
    velocity: bool = True,
    arm=None,
    signals=None,
):
    """A bag whose messages list the joints in a shuffled order, plus two finger joints."""
    ros1 = kind == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    js = store.types["sensor_msgs/msg/JointState"]
    header, stamp = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    ns, q, dq, tau = _signals(seed) if signals is None else signals
    arm = ARM if arm is None else list(arm)
    rows = len(ns)
    rng = np.random.default_rng(seed + 1)
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        conn = writer.add_connection("/joint_states", js.__msgtype__, typestore=store)
        other = writer.add_connection("/other/joint_states", js.__msgtype__, typestore=store)
        for k in range(rows):
            names = [*arm, "finger_1", "finger_2"]
            perm = rng.permutation(5)
            values = [np.r_[a[k], 0.01, 0.02][perm] for a in (q, dq, tau)]
            sec, nsec = divmod(int(ns[k]), 10**9) if stamps else (0, 0)
            extra = {"seq": k} if ros1 else {}
            msg = js(
                header=header(**extra, stamp=stamp(sec=sec, nanosec=nsec), frame_id=""),
                name=[names[i] for i in perm],
                position=values[0],
                velocity=values[1] if velocity else np.zeros(0),
                effort=values[2],
            )
            data = (
                store.serialize_ros1(msg, js.__msgtype__)
                if ros1
                else store.serialize_cdr(msg, js.__msgtype__)
            )
            recv = int(ns[k]) + 2_000_000 + 1000 * k
            writer.write(conn, recv, data)
            if k == 0:
                writer.write(other, recv, data)
    return ns, q, dq, tau


@pytest.mark.parametrize("kind", ["ros1", "sqlite", "mcap"])
def test_joint_states_read_back_by_name(tmp_path, kind):
    path = tmp_path / ("b.bag" if kind == "ros1" else "bag2")
    ns, q, dq, tau = _write(path, kind)
    order = [2, 0, 1]  # the model's joints in another order than the messages'
    with pytest.warns(
        LogNoteWarning, match=r"ignored joints not in the model: \['finger_1', 'finger_2'\]"
    ):
        frame = read_bag(path, joint_names=[ARM[i] for i in order])
    data = log_arrays(frame, 3, need_velocity=True)
    np.testing.assert_array_equal(data.q, q[:, order])
    np.testing.assert_array_equal(data.dq, dq[:, order])
    np.testing.assert_array_equal(data.tau, tau[:, order])
    np.testing.assert_allclose(data.t, (ns - ns[0]) * 1e-9, rtol=0, atol=1e-15)
    if kind != "ros1":  # the storage file inside the directory reads as the bag
        inner = next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
        with pytest.warns(LogNoteWarning):
            again = read_bag(inner, joint_names=ARM)
        np.testing.assert_array_equal(again["q1"], q[:, 0])


def test_missing_joints_and_topics_are_named(tmp_path):
    path = tmp_path / "b.bag"
    _write(path, "ros1")
    with pytest.raises(LogFormatError, match=r"no joints \['elbow_2'\]; the message has"):
        read_bag(path, joint_names=["shoulder", "elbow_2", "wrist"])
    with pytest.raises(
        LogFormatError,
        match=r"no topic '/joint_state'; its JointState topics: \['/joint_states', '/other",
    ):
        read_bag(path, "/joint_state", joint_names=ARM)
    with pytest.raises(InputError, match="expected a ROS bag"):
        (tmp_path / "x.csv").write_text("t\n")
        read_bag(tmp_path / "x.csv")
    with pytest.raises(InputError, match="distinct joint names"):
        read_bag(path, joint_names=["wrist", "wrist"])


@pytest.mark.filterwarnings("ignore:.*ignored joints")
def test_unset_stamps_fall_back_to_receive_time(tmp_path):
    path = tmp_path / "b.mcap"
    ns, q, _, tau = _write(path, "mcap", stamps=False, velocity=False)
    bag = next(path.glob("*.mcap"))  # a bare .mcap file
    with pytest.warns(LogNoteWarning, match="receive time"):
        frame = read_bag(bag, joint_names=ARM)
    assert "dq1" not in frame
    recv = ns + 2_000_000 + 1000 * np.arange(ROWS)
    np.testing.assert_allclose(frame["t"], (recv - recv[0]) * 1e-9, atol=1e-15)
    np.testing.assert_array_equal(frame[["tau1", "tau2", "tau3"]].to_numpy(), tau)


def test_model_joint_names_match_the_bag(tmp_path):
    arm = ndob.paper_arm3()
    assert model_joint_names(arm) == ("joint1", "joint2", "joint3")
    ur5 = ndob.load_model("ur5")
    assert model_joint_names(ur5)[0] == "shoulder_pan_joint" and len(model_joint_names(ur5)) == 6
    path = tmp_path / "b.bag"
    _write(path, "ros1")
    with pytest.raises(LogFormatError, match=r"no joints \['joint1', 'joint2', 'joint3'\]"):
        read_bag(path, model=arm)
