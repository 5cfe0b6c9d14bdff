"""The README's commands and examples are the ones that work, run from the clone."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
WALKTHROUGH = "## Your robot in five steps"
#: the UR10e's drive gains, N m / A (the walkthrough's --torque-scale)
DRIVE_GAINS = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])


def measured_pushes() -> list[tuple[float, float]]:
    """The pushes of ur-static.csv, (start, end) in s after its first sample, measured from
    its joint torques (drive gain x motor current) and nothing the observers compute.

    The torque of joints 1-3 (the ones a push on the arm loads) is averaged over 0.1 s; a
    sample is "changing" where that mean moves by more than 5 N m (norm over the three
    joints) within 0.2 s, against a noise of about 2 N m peak to peak at rest. The changing
    samples fall into eight bursts, alternately a push's rise and its release: a push runs
    from the start of its rise's burst to the end of its release's. On the shipped log:
    (2.92, 6.10), (11.37, 16.40), (25.09, 31.27), (37.71, 43.74) s.
    """
    raw = np.loadtxt(ROOT / "examples" / "data" / "ur10e" / "ur-static.csv", delimiter=",")
    t = raw[:, 0] - raw[0, 0]
    tau = raw[:, 13:16] * DRIVE_GAINS[:3]
    w, lag = 10, 20  # samples (100 Hz): the 0.1 s mean, the 0.2 s change
    csum = np.cumsum(np.vstack([np.zeros(3), tau]), axis=0)
    mean = (csum[w:] - csum[:-w]) / w  # row i: the mean of samples i .. i + w - 1
    change = np.linalg.norm(mean[lag:] - mean[:-lag], axis=1)
    idx = np.flatnonzero(change > 5.0)
    bursts = np.split(idx, np.flatnonzero(np.diff(idx) > 30) + 1)  # apart by > 0.3 s
    assert len(bursts) == 8, f"expected 4 pushes (rise, release) in ur-static.csv, got {bursts}"
    edges = [(float(t[b[0]]), float(t[b[-1] + lag + w])) for b in bursts]
    return [(edges[i][0], edges[i + 1][1]) for i in range(0, 8, 2)]


PUSHES = measured_pushes()


def section(title: str) -> str:
    """The README's text from the heading ``title`` to the next level-2 heading."""
    start = README.index(title)
    end = README.find("\n## ", start + len(title))
    return README[start : len(README) if end < 0 else end]


def blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, re.S)


def run_env() -> dict[str, str]:
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "src"), *filter(None, [os.environ.get("PYTHONPATH")])]
    )
    return env


def test_readme_starts_with_the_main_job_and_the_test_command():
    fenced = re.findall(r"```(\w*)\n(.*?)```", README, re.S)
    assert [lang for lang, _ in fenced[:2]] == ["bash", "bash"]
    main_job, tests = (body.strip() for _, body in fenced[:2])
    assert "ndob reproduce table2" in main_job
    assert tests == 'python -m pip install -e ".[test]" && ruff check . && python -m pytest'
    # nothing but the title comes before the two commands
    assert README.index("```bash") < README.index("\n## ")


def test_ci_runs_the_readme_test_command_verbatim():
    test_command = blocks(README, "bash")[1].strip()
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_command in ci.splitlines()
    assert 'python -m pip install -e ".[docs]"' in ci and "mkdocs build --strict" in ci


def test_readme_has_no_dates_or_measured_history():
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", README), "dates belong in docs/results.md"
    for word in ("before/after", "changelog", "samples/s", "rows/s"):
        assert word not in README.lower()


def test_readme_paths_exist():
    """Every file or directory of the clone the README names (docs, scripts, example data,
    benchmarks) is there."""
    named = set(
        re.findall(r"\b((?:docs|scripts|examples|benchmarks|src|tests)/[\w./-]*\w)", README)
    )
    assert {"docs/results.md", "examples/data/ur10e", "docs/ur10e-pushes.png"} <= {
        p.rstrip("/") for p in named
    }
    missing = sorted(p for p in named if "<" not in p and not (ROOT / p).exists())
    assert not missing, f"the README names paths the clone does not have: {missing}"


def test_readme_api_example_runs(capsys):
    code = blocks(section("## The API in ten lines"), "python")[0]
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102 - our own README
    est, f_e = scope["est"], scope["f_e"]
    # at rest with gravity-compensating torque the estimate stays zero
    np.testing.assert_allclose(est.tau_d, 0.0, atol=1e-9)
    assert f_e.method == "solve" and np.isfinite(f_e.cond)
    assert capsys.readouterr().out.strip()


def test_readme_signs_hold_for_a_known_push():
    """The sign table: a push F on the tool of an arm held still reads tau_d = J^T F,
    tau_ext = -tau_d = J^T f_e and f = -F (the force the robot exerts on its environment)."""
    sign_text = section("## What the outputs mean, and their signs")
    assert "A person pushing the tool with a force F reads f = -F" in sign_text
    assert "tau_ext = -tau_d - f(v)" in sign_text and "or -tau_d (modified)" in sign_text
    import ndob

    model = ndob.paper_arm3()
    q = np.deg2rad([-10.0, 110.0, -75.0])
    push = np.array([3.0, -2.0, 5.0])  # N, the environment on the robot's tool
    jac = model.jacobian(q)
    tau = model.gravity(q) - jac.T @ push  # the torque that holds the arm still against it
    obs = ndob.ProposedNDOB(model, 50.0, 200.0, dt=0.002)
    obs.reset(q)
    for _ in range(1500):  # 3 s, many time constants of the estimate
        est = obs.step(q, tau)
    np.testing.assert_allclose(est.tau_d, jac.T @ push, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(est.tau_ext, -est.tau_d - model.friction(est.velocity), atol=1e-9)
    force = ndob.contact_force(model, q, est.tau_ext).force
    np.testing.assert_allclose(force, -push, rtol=1e-5, atol=1e-6)


def claimed_outputs(commands: str) -> list[str]:
    """Every file a command of the walkthrough says it writes (--out, --plot)."""
    words = shlex.split(commands.replace("\\\n", " "))
    return [words[i + 1] for i, w in enumerate(words[:-1]) if w in ("--out", "--plot")]


@pytest.fixture(scope="module")
def walkthrough(tmp_path_factory) -> tuple[Path, str, str]:
    """Run the walkthrough's shell blocks, then its Python block, in a fresh directory that
    sees the clone's ``examples/`` (the commands' relative paths)."""
    work = tmp_path_factory.mktemp("walkthrough")
    (work / "examples").symlink_to(ROOT / "examples", target_is_directory=True)
    text = section(WALKTHROUGH)
    shell = blocks(text, "bash")
    assert len(shell) == 4, "convert, calibrate, replay, detect"
    # `ndob` is this clone's CLI, whatever is installed
    script = (
        "set -euo pipefail\n"
        f'ndob() {{ {shlex.quote(sys.executable)} -m ndob.cli "$@"; }}\n' + "\n".join(shell)
    )
    env = run_env()
    done = subprocess.run(
        ["bash", "-c", script], cwd=work, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout + done.stderr
    (python,) = blocks(text, "python")
    (work / "loop.py").write_text(python)
    loop = subprocess.run(
        [sys.executable, "loop.py"], cwd=work, env=env, capture_output=True, text=True, timeout=120
    )
    assert loop.returncode == 0, loop.stdout + loop.stderr
    return work, "\n".join(shell), loop.stdout


def test_walkthrough_writes_what_it_claims(walkthrough):
    work, shell, _ = walkthrough
    claimed = claimed_outputs(shell)
    assert {"free.csv", "static.csv", "cal.json", "est.csv", "events.csv"} <= set(claimed)
    for name in claimed:
        assert (work / name).is_file() and (work / name).stat().st_size > 0, name


def test_walkthrough_outputs_hold_what_the_readme_says(walkthrough):
    work, _, _ = walkthrough
    log = pd.read_csv(work / "static.csv")
    assert list(log.columns) == ["t"] + [f"{c}{i}" for c in ("q", "dq", "tau") for i in range(1, 7)]
    est = pd.read_csv(work / "est.csv")
    for col in [f"tau_ext{i}" for i in range(1, 7)] + ["fx", "fy", "fz", "mx", "my", "mz"]:
        assert col in est.columns and np.isfinite(est[col]).all(), col
    assert len(est) == len(log)
    # the replay's external torque is the one the README's sign table describes: tau_ext =
    # -tau_d for a modified observer, less the tare's offset (--tare auto), which is held
    # through every contact (the rows flagged upstream of tool0: all four pushes)
    tau_d = est[[f"tau_d{i}" for i in range(1, 7)]].to_numpy()
    tau_ext = est[[f"tau_ext{i}" for i in range(1, 7)]].to_numpy()
    offset = -tau_d - tau_ext
    up = est["upstream"].to_numpy(dtype=bool)
    runs = np.split(np.flatnonzero(up), np.flatnonzero(np.diff(np.flatnonzero(up)) > 1) + 1)
    assert len(runs) == len(PUSHES), runs
    for rows in runs:
        np.testing.assert_allclose(offset[rows] - offset[rows[0]], 0.0, atol=1e-9)

    # ... and it lowers tau_ext outside the contacts on the joints the pushes load (1-3)
    def rms(a):
        return np.sqrt(np.mean(a[~up, :3] ** 2, axis=0))

    assert (rms(tau_ext) < 0.75 * rms(-tau_d)).all(), (rms(tau_ext), rms(-tau_d))
    events = pd.read_csv(work / "events.csv")
    assert events["at_rest"].all()  # the arm is held still throughout
    # --localize: the link of every event; no point without the URDF's meshes
    assert events["contact_link"].isin(["forearm_link", "wrist_1_link", "wrist_2_link"]).all()
    assert events["localized"].str.contains("not found").all()
    assert len(events) >= 1
    t0 = float(log["t"].iloc[0])
    starts = (events["t_start"] - t0).to_numpy()
    for start in starts:  # every event starts inside a push (0.5 s slack)
        assert any(a - 0.5 <= start <= b + 0.5 for a, b in PUSHES), (start, PUSHES)
    for a, b in PUSHES:  # and every push is found
        assert ((starts >= a - 0.5) & (starts <= b)).any(), ((a, b), starts)


def test_walkthrough_online_loop_sees_the_first_push(walkthrough):
    _, _, out = walkthrough
    match = re.search(r"contact at t = ([\d.]+) s, link (\d)", out)
    assert match, out
    a, b = PUSHES[0]
    assert a - 0.5 <= float(match.group(1)) <= b


def test_readme_figure_command_runs_on_the_walkthrough(walkthrough, tmp_path):
    work, _, _ = walkthrough
    cmd = re.search(r"`(python scripts/readme_figure\.py [^`]+)`", README).group(1)
    args = shlex.split(cmd)
    args[args.index("--out") + 1] = str(tmp_path / "fig.png")
    done = subprocess.run(
        [sys.executable, str(ROOT / args[1]), *args[2:]],
        cwd=work,
        env=run_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "fig.png").stat().st_size > 1000
    assert (ROOT / "docs" / "ur10e-pushes.png").stat().st_size < 200_000
