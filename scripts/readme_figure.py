"""The README's figure: the UR10e held still and pushed by hand, as ndob reads it.

    python scripts/readme_figure.py EST.csv EVENTS.csv --out docs/ur10e-pushes.png

EST.csv and EVENTS.csv are the outputs of the README's walkthrough (``ndob replay ...
--wrench --out est.csv`` and ``ndob detect ... --out events.csv`` on the shipped
``examples/data/ur10e/ur-static.csv``): the external joint torque tau_ext of the three large
joints (N m), the detected events shaded. The force at the tool frame is left out: these
pushes are on the upper arm, not at the tool. Written small (about 50 kB) so that it can live
in the repository.
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("estimates", help="ndob replay output with tau_ext1.. and fx, fy, fz")
    ap.add_argument("events", help="ndob detect output (t_start, t_end, link)")
    ap.add_argument("--out", required=True, help="figure to write (.png)")
    args = ap.parse_args()
    est = pd.read_csv(args.estimates)
    ev = pd.read_csv(args.events)
    t0 = float(est["t"].iloc[0])
    t = est["t"].to_numpy() - t0
    fig, ax1 = plt.subplots(figsize=(7.0, 2.6), dpi=100)
    for j in (1, 2, 3):
        ax1.plot(t, est[f"tau_ext{j}"], lw=0.8, label=f"joint {j}")
    for k, row in enumerate(ev.itertuples()):
        ax1.axvspan(
            row.t_start - t0,
            row.t_end - t0,
            color="tab:red",
            alpha=0.15,
            lw=0,
            label="detected contact" if k == 0 else None,
        )
    ax1.set_ylabel("tau_ext (N m)")
    ax1.set_xlabel("t (s)")
    ax1.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax1.set_title(
        "UR10e held still, pushed four times by hand: read from joint currents", fontsize=10
    )
    ax1.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
