"""The local fleet cluster's start: the fork server started ahead of the cluster.

Run in a fresh Python process (a fork server is one per process: the other fleet tests'
cluster may already have started this process's).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from ndob.dask_fleet import prestart  # noqa: E402

SRC = str(Path(__file__).resolve().parents[1] / "src")

SCRIPT = """
import json, os, sys

def probe():
    import os, sys
    with open(f"/proc/{os.getppid()}/environ", "rb") as f:
        server_env = dict(
            e.split(b"=", 1) for e in f.read().split(b"\\0") if b"=" in e
        )
    return {
        "preloaded": "ndob.pipeline" in sys.modules and "ndob.detection" in sys.modules,
        "server_trim": server_env.get(b"MALLOC_TRIM_THRESHOLD_", b"").decode(),
        "server_omp": server_env.get(b"OMP_NUM_THREADS", b"").decode(),
    }

def main():
    from ndob.dask_fleet import start_client
    client = start_client(workers=1)
    try:
        got = list(client.run(probe).values())
    finally:
        cluster = client._ndob_owns_cluster
        client.close()
        cluster.close()
    print(json.dumps(got))

if __name__ == "__main__":
    main()
"""


@pytest.mark.skipif(
    "forkserver" not in multiprocessing.get_all_start_methods() or not Path("/proc").is_dir(),
    reason="needs a fork server and /proc",
)
def test_workers_fork_from_a_preloaded_server_without_the_nannies_environment(tmp_path):
    script = tmp_path / "probe.py"
    script.write_text(SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    env["PYTHONPATH"] = SRC
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    (got,) = json.loads(proc.stdout.strip().splitlines()[-1])
    # the task's modules were imported in the server, before any plugin or task ran
    assert got["preloaded"] is True
    # the server has BLAS on one thread but not the nannies' malloc trim threshold
    assert got["server_omp"] == "1"
    assert got["server_trim"] == ""


@pytest.mark.parametrize("workers", [0, -1, True, 2.0, "2"])
def test_prestart_starts_nothing_for_a_bad_worker_count(workers):
    assert prestart(workers) is False
