"""Adversarial inputs and interrupted runs: strict JSON, URDF size / mimic / axis checks,
joint-range checks of logs, all-or-none outputs and SIGTERM clean-up."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ndob._json import json_safe

SRC = str(Path(__file__).resolve().parents[1] / "src")


def chain_urdf(n: int, axes: dict[int, str] | None = None, mimic: dict[int, int] | None = None):
    """A spatial serial chain of ``n`` revolute joints j0..j{n-1} (axes alternating z, y),
    links l0.. of 0.5 kg; ``axes`` overrides the axis of some joints, ``mimic`` makes joint
    i follow joint k."""
    parts = ['<?xml version="1.0"?>', f'<robot name="chain{n}">', '<link name="base"/>']
    for i in range(n):
        axis = (axes or {}).get(i, "0 0 1" if i % 2 == 0 else "0 1 0")
        follow = (mimic or {}).get(i)
        extra = f'<mimic joint="j{follow}" multiplier="1" offset="0"/>' if follow is not None else ""
        parent = "base" if i == 0 else f"l{i - 1}"
        parts += [
            f'<link name="l{i}"><inertial><origin xyz="0.05 0 0"/><mass value="0.5"/>'
            '<inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>'
            "</inertial></link>",
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
            f'<child link="l{i}"/><origin xyz="0.1 0 0"/><axis xyz="{axis}"/>'
            f'<limit lower="-3" upper="3" velocity="2" effort="50"/>{extra}</joint>',
        ]
    parts.append("</robot>")
    return "\n".join(parts)


def run_cli(*args: str, **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run(
        [sys.executable, "-m", "ndob", *args], capture_output=True, text=True, env=env, **kwargs
    )


def strict_loads(text: str):
    """json.loads that rejects Infinity / NaN (not JSON)."""

    def bad(name: str):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=bad)


def rest_log(model, path: Path, rows: int = 200, dt: float = 1e-3) -> np.ndarray:
    """A log of the model at rest at q0, holding its gravity torque; returns q0."""
    from ndob.io.logs import make_log, write_log

    q0 = np.linspace(0.1, 0.7, model.n)
    t = np.arange(rows) * dt
    q = np.tile(q0, (rows, 1))
    tau = np.tile(model.gravity(q0), (rows, 1))
    write_log(make_log(t, q, tau), path)
    return q0


# --------------------------------------------------------------------------------------
# Item 4: valid JSON everywhere
# --------------------------------------------------------------------------------------


def test_json_safe_maps_non_finite_to_null():
    doc = {"a": math.inf, "b": [np.float64(-np.inf), np.nan, 1.5], "c": np.array([1.0, np.nan])}
    out = json_safe(doc)
    assert out == {"a": None, "b": [None, None, 1.5], "c": [1.0, None]}
    assert strict_loads(json.dumps(out, allow_nan=False)) == out
    assert json_safe((np.int64(3), "x", None, True)) == [3, "x", None, True]


def test_replay_json_at_a_singular_frame_is_valid_json(tmp_path):
    from ndob.models.urdf import from_urdf

    urdf = tmp_path / "chain3.urdf"
    urdf.write_text(chain_urdf(3))
    log = tmp_path / "rest.csv"
    rest_log(from_urdf(urdf), log)
    out = tmp_path / "est.csv"
    r = run_cli(
        "replay", str(log), "--model", str(urdf), "--ee-frame", "base", "--observer",
        "proposed", "--y", "1", "--a-v", "50", "--out", str(out), "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = strict_loads(r.stdout)  # the base frame has J = 0: cond(J) is infinite
    assert doc["max_cond"] is None
    assert doc["max_force_N"] == pytest.approx(0.0, abs=1e-12)
