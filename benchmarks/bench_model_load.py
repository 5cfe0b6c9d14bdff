"""Loading a model in a fresh process: from the model cache, without it, and with another tree.

    python benchmarks/bench_model_load.py [--models panda,ur5,CAL.json] [--repeat 10]
                                          [--compare-src OTHER/src]

For each model, the CPU time of a child process running
``import numpy, pyarrow.csv, ndob.models; ndob.load_model(MODEL)`` with this tree and the
model cache warm (``ndob.models.model_cache``: the URDF parsed and checked by an earlier load,
Pinocchio not imported), with the cache off (``NDOB_MODEL_CACHE=off``: parsed, checked and
Pinocchio imported, as without a cache) and, with ``--compare-src``, with that source tree;
the cases run in turns ``--repeat`` times after a warm-up run each (which also writes the
cache entry). Printed: min and median CPU s, and the same minus a bare
``import numpy, pyarrow.csv`` (the model's own share). The cache of the warm runs is a
temporary directory, so the user's is not touched.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

LOAD = "import sys, numpy, pyarrow.csv, ndob, ndob.models; ndob.load_model(sys.argv[1])"
BARE = "import numpy, pyarrow.csv"


def _cpu(cmd: list[str], env: dict[str, str]) -> float:
    """CPU s (user + system) of one child process running ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", default="panda,ur5", help="comma-separated names or paths")
    p.add_argument("--repeat", type=int, default=10)
    p.add_argument("--compare-src", default=None, help="another tree's src/ directory")
    args = p.parse_args(argv)
    here = str(Path(__file__).resolve().parent.parent / "src")
    # Python's bytecode cache on, as for an installed package (see bench_replay.child_env)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    with tempfile.TemporaryDirectory(prefix="ndob-model-cache-") as cache:
        cases = {
            "this tree, cache warm": {**env, "PYTHONPATH": here, "NDOB_MODEL_CACHE": cache},
            "this tree, cache off": {**env, "PYTHONPATH": here, "NDOB_MODEL_CACHE": "off"},
        }
        if args.compare_src:
            cases["compared tree"] = {**env, "PYTHONPATH": str(Path(args.compare_src).resolve())}
        bare = [_cpu([sys.executable, "-c", BARE], env) for _ in range(max(3, args.repeat // 2))]
        print(f"CPU s of `{LOAD}` in a fresh process, min / median of {args.repeat} in turns;")
        print(f"  bare `{BARE}`: min {min(bare):.3f} s (subtracted in the last column)")
        for model in args.models.split(","):
            cmd = [sys.executable, "-c", LOAD, model]
            runs: dict[str, list[float]] = {k: [] for k in cases}
            for e in cases.values():
                _cpu(cmd, e)  # warm-up: bytecode, the OS's file cache, the cache entry
            for _ in range(max(1, args.repeat)):
                for name, e in cases.items():
                    runs[name].append(_cpu(cmd, e))
            print(f"  {model}:")
            for name, v in runs.items():
                print(f"    {name:24s} {min(v):.3f} / {statistics.median(v):.3f} s   "
                      f"model's share {min(v) - min(bare):.3f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
