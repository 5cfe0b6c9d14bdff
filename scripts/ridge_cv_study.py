"""The prior weight's cross-validation against held-out data (docs/calibration.md).

    python scripts/ridge_cv_study.py [--data examples/data/ur10e]

For simulated UR5 logs (the known truth of tests/test_calibration.py, short and long) and the
UR10e's free-motion log split in time, the held-out residual RMS over all joints with the
ridge 1, the cross-validated ridge (``ridge="auto"``) and two other rules read off the same
cross-validation curve: the one-standard-error rule with the unpaired spread of the block
costs, and the plain minimum (those two refitted with that ridge given).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

import ndob
from ndob.calibration import identify, prepare, residuals

DRIVE_GAINS = (10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232)


def _total(model, p) -> float:
    return float(np.sqrt(np.mean(residuals(model, p) ** 2)))


def _other_rules(sel) -> dict[str, float]:
    cost = np.array(sel.cost)
    per_block = np.array(sel.per_block)
    best = int(np.argmin(cost))
    se = per_block.std(axis=0, ddof=1) / np.sqrt(len(per_block))
    pick = best
    while pick + 1 < len(cost) and cost[pick + 1] <= cost[best] + se[best]:
        pick += 1
    return {"unpaired one-SE": sel.grid[pick], "minimum": sel.grid[best]}


def _cases(data: Path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_calibration import _log, _truth  # the known truth of the tests

    ur5 = ndob.load_model("ur5")
    truth = _truth(ur5)
    held = prepare(_log(truth, 6.0, 2, amplitude=0.8, frequency=0.1), 6, torque="sampled")
    for dur, amp, seed in ((20.0, 1.2, 1), (4.0, 0.5, 23), (3.0, 0.3, 22), (3.0, 0.2, 11),
                           (2.0, 0.3, 11), (2.0, 0.3, 21), (2.0, 0.1, 11), (1.5, 0.3, 24)):  # fmt: skip
        train = prepare(_log(truth, dur, seed, amplitude=amp), 6, torque="sampled")
        yield f"UR5 {dur:g} s, amplitude {amp:g}, seed {seed}", ur5, train, held
    log = ndob.read_log(data / "no_torque.csv", columns="t=0,q=1:7,dq=7:13,tau=13:19",
                        torque_scale=DRIVE_GAINS, header=False)  # fmt: skip
    ur10e = ndob.load_model(str(data / "ur10e.urdf"))
    h, k = len(log) // 2, int(0.7 * len(log))

    def prep(x):
        return prepare(x.reset_index(drop=True), 6, torque="sampled")

    yield "UR10e second half -> first", ur10e, prep(log.iloc[h:]), prep(log.iloc[:h])
    yield "UR10e first half -> second", ur10e, prep(log.iloc[:h]), prep(log.iloc[h:])
    yield "UR10e first 70 % -> rest", ur10e, prep(log.iloc[:k]), prep(log.iloc[k:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=str(Path(__file__).resolve().parents[1] / "examples/data/ur10e")
    )
    args = ap.parse_args()
    warnings.simplefilter("ignore", ndob.io.LogNoteWarning)
    print("| training log | ridge 1 | auto (chosen) | unpaired one-SE | minimum |")
    print("|---|---|---|---|---|")
    for name, base, train, held in _cases(Path(args.data)):
        auto = identify([train], base)
        cells = [f"{_total(identify([train], base, ridge=1.0).model, held):.4g}"]
        cells.append(f"{_total(auto.model, held):.4g} ({auto.ridge:.3g})")
        for r in _other_rules(auto.ridge_selection).values():
            cells.append(f"{_total(identify([train], base, ridge=r).model, held):.4g} ({r:.3g})")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
