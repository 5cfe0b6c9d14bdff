"""Every arm of example-robot-data registered by name loads with a positive definite M(q)."""

from __future__ import annotations

import numpy as np
import pytest

import ndob
from ndob.models.robots import ARMS


@pytest.mark.parametrize("name", [*sorted(ARMS), "panda", "ur5"])
def test_arm_loads_and_mass_matrix_is_positive_definite(name):
    assert name in ndob.models.available_models()
    model = ndob.load_model(name)
    n = model.n
    assert n >= 2 and len(model.joint_names) == n
    if name in ARMS:
        assert model.ee_frame == ARMS[name][1]
    rng = np.random.default_rng(0)
    lo = np.maximum(model.q_min, -np.pi)
    hi = np.minimum(model.q_max, np.pi)
    for q in rng.uniform(lo, hi, size=(5, n)):
        m = model.mass(q)
        np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-12)
        assert np.linalg.eigvalsh(m).min() > 0
        assert model.jacobian(q).shape == (3, n)
        assert np.isfinite(model.fk(q)).all()


def test_arm_options_override_the_table():
    model = ndob.load_model("ur10", ee_frame="wrist_3_link")
    assert model.ee_frame == "wrist_3_link" and model.name == "ur10"
    with pytest.raises(ndob.UnknownNameError, match="ee_frame"):
        ndob.load_model("xarm7", ee_frame="nope")


def test_robots_dir_is_where_importlib_metadata_locates_it(monkeypatch, tmp_path):
    """The robots directory is found without importlib.metadata where it is in its usual
    place: the one ``distribution("example-robot-data").locate_file`` gives; an earlier
    copy of the package's metadata on sys.path takes precedence, as it does there."""
    import importlib.metadata
    import subprocess
    import sys
    from pathlib import Path

    from ndob.models.robots import robots_dir

    dist = importlib.metadata.distribution("example-robot-data")
    usual = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    assert robots_dir() == usual
    code = "import sys; from ndob.models.robots import robots_dir; robots_dir(); "
    code += "print('importlib.metadata' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "False", out.stderr
    # metadata of the package in a directory first on sys.path, with its own robots
    (tmp_path / "Example_Robot.Data-9.dist-info").mkdir()
    (tmp_path / "Example_Robot.Data-9.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: example-robot-data\nVersion: 9\n"
    )
    mine = tmp_path / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
    mine.mkdir(parents=True)
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    there = importlib.metadata.distribution("example-robot-data").locate_file("")
    assert Path(str(there)) == tmp_path
    assert robots_dir() == mine
