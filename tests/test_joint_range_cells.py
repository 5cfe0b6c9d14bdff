"""The joint-range check leaves non-finite cells to the log checks, which name them; a
degrees column with a missing cell still gets its hint."""

from __future__ import annotations

import numpy as np
import pytest

from ndob.errors import LogFormatError
from ndob.io.checks import check_joint_range


class _Limited:
    name = "arm"
    n = 2
    q_min = np.array([4.0, -1.8])  # a range that excludes 0 even with the margin
    q_max = np.array([4.5, 1.8])


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_cells_are_not_out_of_range(value):
    q = np.column_stack([np.full(50, 4.2), np.zeros(50)])
    q[7, 0] = value
    check_joint_range(q, _Limited())  # passes: the log checks name the cell
    q[9, 1] = 6.0  # a real violation after it is still found
    with pytest.raises(LogFormatError, match=r"'q2', row 9: q = 6 "):
        check_joint_range(q, _Limited())


def test_degrees_hint_with_a_missing_cell():
    t = np.arange(100) * 1e-3
    q = np.column_stack([np.full(100, 4.2), np.degrees(np.linspace(-1.0, 1.5, 100))])
    q[3, 1] = np.inf
    with pytest.raises(LogFormatError, match="degrees?") as e:
        check_joint_range(q, _Limited(), t=t)
    assert "'q2', row 0 (t = 0 s)" in str(e.value)


def test_replay_names_the_infinite_cell_not_a_range(tmp_path):
    import ndob
    from ndob.io import write_log

    model = ndob.load_model("panda")
    rows = 200
    t = np.arange(rows) * 1e-3
    cols = {"t": t}
    cols.update({f"q{i}": np.full(rows, 0.1 * i) for i in range(1, 8)})
    cols.update({f"tau{i}": np.zeros(rows) for i in range(1, 8)})
    cols["q3"][42] = np.inf
    log = write_log(cols, tmp_path / "log.csv")
    with pytest.raises(LogFormatError, match=r"log row 42 .*column q3 is inf"):
        ndob.replay(log, model, "proposed", y=20.0, a_v=50.0)
