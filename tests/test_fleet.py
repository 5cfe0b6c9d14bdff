"""ndob fleet: many logs on a real local Dask cluster of two worker processes.

The logs are slices of the shipped real UR10e logs (examples/data/ur10e: header-less CSVs
of motor currents), written to a temporary directory; each log's outputs are compared with `ndob replay` and
`ndob detect` run on it alone.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("distributed")

import ndob  # noqa: E402
from ndob.cli import main  # noqa: E402
from ndob.dask_fleet import read_manifest, start_client  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "examples" / "data" / "ur10e"  # shipped
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="UR10e logs not available")

GAINS = "10.0,10.6956,8.4566,9.0029,9.48,10.1232"  # N m/A, the data's README
LOG_OPTIONS = {
    "columns": "t=0,q=1:7,dq=7:13,tau=13:19",
    "torque": "sampled",
    "torque_scale": GAINS,
}
# (file name, source log, first row, rows): a push of the static log, moving contacts
SLICES = [
    ("static_a.csv", "ur-static.csv", 0, 700),
    ("moving.csv", "link4.csv", 200, 500),
    ("static_b.csv", "ur-static.csv", 1100, 700),
]


def _cli_args(name: str) -> list[str]:
    out = []
    for k, v in LOG_OPTIONS.items():
        out += [f"--{k.replace('_', '-')}", v]
    return [name, "--model", "ur10e.urdf", "--observer", "mohammadi", "--y", "20", *out]


@pytest.fixture(scope="module")
def client():
    c = start_client(workers=2)
    yield c
    cluster = c._ndob_owns_cluster
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A directory with three UR10e slices, a corrupt log and a manifest that also names
    a missing log."""
    d = tmp_path_factory.mktemp("fleet")
    lines = {}
    for src in {s for _, s, _, _ in SLICES}:
        lines[src] = (DATA / src).read_text().splitlines(keepends=True)
    for name, src, first, rows in SLICES:
        (d / name).write_text("".join(lines[src][first : first + rows]))
    (d / "corrupt.csv").write_text("3017.18,-0.0000,-1.5708\n3017.19,abc\n")
    shutil.copy(DATA / "ur10e.urdf", d / "ur10e.urdf")
    rows = [
        {"log": name, "model": "ur10e.urdf", "observer": "mohammadi", "y": "20",
         "threshold": "15", **LOG_OPTIONS}
        for name in [s[0] for s in SLICES] + ["corrupt.csv", "missing.csv"]
    ]  # fmt: skip
    pd.DataFrame(rows).to_csv(d / "manifest.csv", index=False)
    return d


def test_equal_to_single_log_runs(client, logs, tmp_path, monkeypatch):
    res = ndob.fleet(logs / "manifest.csv", client, out=tmp_path / "out")
    s = res.summary
    assert list(s["log"]) == [n for n, *_ in SLICES] + ["corrupt.csv", "missing.csv"]
    assert list(s["status"]) == ["ok"] * 3 + ["error"] * 2
    assert "missing.csv" in s.loc[4, "error"] and "no such file" in s.loc[4, "error"]
    assert s.loc[3, "error"] != ""
    assert res.workers == 2
    # the files on disk are the returned tables
    on_disk = pd.read_csv(tmp_path / "out" / "summary.csv", keep_default_na=False)
    assert list(on_disk["status"]) == list(s["status"])
    events = pd.read_csv(tmp_path / "out" / "events.csv")
    assert len(events) == len(res.events) == int(s["events"].sum()) > 0

    monkeypatch.chdir(logs)
    for i, (name, *_rest) in enumerate(SLICES):
        est, ev = tmp_path / f"{name}.parquet", tmp_path / f"{name}.events.csv"
        assert main(["replay", *_cli_args(name), "--out", str(est)]) == 0
        assert main(["detect", *_cli_args(name), "--threshold", "15", "--out", str(ev)]) == 0
        got = pd.read_parquet(tmp_path / "out" / "estimates" / f"{Path(name).stem}.parquet")
        pd.testing.assert_frame_equal(got, pd.read_parquet(est), check_exact=True)
        want_ev = pd.read_csv(ev)
        got_ev = events[events["log"] == name].drop(columns="log").reset_index(drop=True)
        pd.testing.assert_frame_equal(got_ev, want_ev, check_exact=True)
        assert s.loc[i, "rows"] == len(got) and s.loc[i, "events"] == len(want_ev)
        # false torque: RMS of tau_ext after the settling time, outside the events
        t = got["t"].to_numpy()
        quiet = t >= t[0] + 0.5
        for e in want_ev.itertuples():
            quiet &= ~((t >= e.t_start) & (t <= e.t_end))
        rms = (got.loc[quiet, "tau_ext2"] ** 2).mean() ** 0.5
        assert abs(s.loc[i, "false_tau_rms2"] - rms) <= 1e-9 * max(rms, 1.0)
        force = (got[["fx", "fy", "fz"]] ** 2).sum(axis=1).max() ** 0.5
        assert abs(s.loc[i, "max_force_N"] - force) <= 1e-9 * force


def test_resume_skips_complete_outputs(client, logs, tmp_path):
    out = tmp_path / "out"
    first = ndob.fleet(logs / "manifest.csv", client, out=out)
    est = out / "estimates"
    stamps = {p.name: p.stat().st_mtime_ns for p in est.glob("*.parquet")}
    assert len(stamps) == 3
    # a half output (the record gone) is redone, the complete ones are kept
    (est / "moving.json").unlink()
    again = ndob.fleet(logs / "manifest.csv", client, out=out, resume=True)
    assert again.resumed == 2
    assert list(again.summary["resumed"]) == [True, False, True, False, False]
    assert (est / "static_a.parquet").stat().st_mtime_ns == stamps["static_a.parquet"]
    assert (est / "moving.parquet").stat().st_mtime_ns != stamps["moving.parquet"]
    cols = [c for c in first.summary.columns if c not in ("wall_s", "cpu_s", "resumed")]
    pd.testing.assert_frame_equal(first.summary[cols], again.summary[cols])
    kept = [0, 2]  # a resumed row keeps the times of the run that made it
    pd.testing.assert_frame_equal(
        first.summary.loc[kept, ["wall_s", "cpu_s"]], again.summary.loc[kept, ["wall_s", "cpu_s"]]
    )
    pd.testing.assert_frame_equal(first.events, again.events)
    # a log that changed since its outputs were written is replayed again
    text = (logs / "static_a.csv").read_text().splitlines(keepends=True)
    (logs / "static_a.csv").write_text("".join(text[:-50]))
    try:
        third = ndob.fleet(logs / "manifest.csv", client, out=out, resume=True)
    finally:
        (logs / "static_a.csv").write_text("".join(text))
    assert list(third.summary["resumed"][:3]) == [False, True, True]
    assert third.summary.loc[0, "rows"] == 650
    # no staging directory or temporary file is left behind
    assert sorted(p.name for p in out.iterdir()) == ["estimates", "events.csv", "summary.csv"]
    assert all(not p.name.startswith(".") for p in est.iterdir())


def test_cli_on_a_scheduler_address_and_a_lost_worker(client, logs, tmp_path, capsys):
    """`ndob fleet --scheduler ADDRESS`: the same numbers as the library on a local
    cluster; a worker killed while it processes a log is replaced and its log redone."""
    manifest = logs / "manifest.csv"
    rows = pd.read_csv(manifest, dtype=str, keep_default_na=False)
    copies = []
    for k in range(3):
        for name, *_ in SLICES:
            copy = f"copy{k}_{name}"
            shutil.copy(logs / name, tmp_path / copy)
            copies.append(copy)
    shutil.copy(logs / "ur10e.urdf", tmp_path / "ur10e.urdf")
    big = pd.DataFrame([{**rows.iloc[0].to_dict(), "log": c} for c in copies])
    big.to_csv(tmp_path / "many.csv", index=False)
    killed = []

    def kill_a_busy_worker(done, total, rows_done, seconds):
        if done < total and not killed:
            busy = [w for w, keys in client.processing().items() if keys]
            pids = client.run(os.getpid, workers=busy[:1])
            for pid in pids.values():
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

    res = ndob.fleet(tmp_path / "many.csv", client, out=tmp_path / "lib",
                     progress=kill_a_busy_worker)  # fmt: skip
    assert killed, "no worker was busy while the logs ran"
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker
    assert list(res.summary["status"]) == ["ok"] * len(copies)
    for k in range(3):
        for name, *_ in SLICES:
            a = pd.read_parquet(
                tmp_path / "lib" / "estimates" / f"copy{k}_{Path(name).stem}.parquet"
            )
            b = pd.read_parquet(tmp_path / "lib" / "estimates" / f"copy0_{Path(name).stem}.parquet")
            pd.testing.assert_frame_equal(a, b, check_exact=True)

    address = client.scheduler.address
    code = main(["fleet", str(manifest), "--out", str(tmp_path / "cli"), "--scheduler", address,
                 "--json"])  # fmt: skip
    assert code == 1  # two logs fail
    info = json.loads(capsys.readouterr().out)
    assert (info["ok"], info["failed"]) == (3, 2)
    lib = ndob.fleet(manifest, client, out=tmp_path / "lib2").summary
    cli = pd.read_csv(tmp_path / "cli" / "summary.csv", keep_default_na=False)
    num = ["rows", "events", "max_force_N", *[f"false_tau_rms{j}" for j in range(1, 7)]]
    pd.testing.assert_frame_equal(
        cli.loc[:2, num].astype(float), lib.loc[:2, num].astype(float), check_exact=True
    )


def test_manifest_errors(tmp_path):
    (tmp_path / "m.csv").write_text("log,model\nx.csv,panda\n")
    with pytest.raises(ndob.InputError, match=r"missing \['observer'\]"):
        read_manifest(tmp_path / "m.csv", tmp_path / "out")
    (tmp_path / "m.csv").write_text("log,model,observer,gian\nx.csv,panda,gmob,3\n")
    with pytest.raises(ndob.InputError, match="unknown column.*gian"):
        read_manifest(tmp_path / "m.csv", tmp_path / "out")
    (tmp_path / "m.csv").write_text("log,model,observer\na/x.csv,panda,gmob\nb/x.csv,p,gmob\n")
    tasks = read_manifest(tmp_path / "m.csv", tmp_path / "out")  # folders keep them apart
    assert [Path(t.estimates).relative_to(tmp_path / "out") for t in tasks] == [
        Path("estimates/a/x.parquet"),
        Path("estimates/b/x.parquet"),
    ]
    assert tasks[0].path == str(tmp_path / "a" / "x.csv")
    (tmp_path / "m.csv").write_text("log,model,observer\n/d/x.csv,panda,gmob\n/e/x.csv,p,gmob\n")
    with pytest.raises(ndob.InputError, match="both write"):
        read_manifest(tmp_path / "m.csv", tmp_path / "out")
    with pytest.raises(ndob.InputError, match="no such file"):
        read_manifest(tmp_path / "none.csv", tmp_path / "out")


def test_collision_seeds_pool_the_per_seed_runs(client):
    """`ndob validate mujoco --collisions --seeds 0:2`: each seed's trials are those of the
    per-seed validation run alone; counts and times add up over the seeds."""
    pytest.importorskip("mujoco")
    from ndob.dask_fleet import collision_seeds
    from ndob.validation.mujoco_collisions import CollisionConfig, run_collision_validation

    cfg = CollisionConfig(links=(4,), speeds=(1.0,), kinds=("strike",), learn_duration=1.0,
                          free_duration=0.8, model="exact")  # fmt: skip
    pooled = collision_seeds(run_collision_validation, cfg, range(0, 2), client)
    alone = run_collision_validation(cfg.replace(seed=1))
    table = pooled.to_frame()
    assert list(table["seed"]) == [0, 1]
    got = table[table["seed"] == 1].drop(columns="seed").reset_index(drop=True)
    pd.testing.assert_frame_equal(got, alone.to_frame(), check_exact=True)
    assert pooled.thresholds["seed_1"] == alone.thresholds
    per = pooled.info["per_seed"]
    assert pooled.free_motion_events == sum(p["false_alarms_free_motion"] for p in per.values())
    assert pooled.free_motion_s == pytest.approx(2 * alone.free_motion_s, rel=1e-12)
    assert pooled.summary()["trials"] == 2
    with pytest.raises(ndob.InputError, match="distinct"):
        collision_seeds(run_collision_validation, cfg, [1, 1], client)


def test_the_readme_manifest_runs_on_the_shipped_logs(client, tmp_path):
    """examples/fleet/manifest.csv, the README's example: every log ok, and the static log's
    four pushes (the data's README) are its events."""
    manifest = DATA.parents[1] / "fleet" / "manifest.csv"
    res = ndob.fleet(manifest, client, out=tmp_path / "out")
    summary = res.summary.set_index("log")
    assert (summary["status"] == "ok").all(), summary[["status", "error"]]
    assert int(summary.loc["../data/ur10e/ur-static.csv", "events"]) == 4
    assert (tmp_path / "out" / "estimates" / "ur-static.parquet").is_file()
