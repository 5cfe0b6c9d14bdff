"""What if the encoders saw a structural vibration? The bound on the original-vs-modified gap.

The two forms of the proposed observer differ exactly by the high-pass part of the nominal
friction f(v) (docs/paper-notes.md, "an exact bound on their gap"), so the RMS of
f_hat(original) - f_hat(modified) bounds how far apart their errors can be in one run. It
depends only on the sampled positions and the applied torques. This script takes the
default Table 4 twin run, adds a band-limited 18 Hz joint vibration (the resonance the F/T
sensor noise model uses) of a given RMS in encoder counts to the TRUE positions before they
are quantized, replays the two forms on those samples with the same torques, and prints the
bound. It is an open-loop what-if for the bound only: the vibration does not act on the
plant, the controller or the true force.

    python scripts/gap_vs_vibration.py [--counts 0 0.25 0.5 1 2] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

from ndob import ProposedNDOB, paper_scara2
from ndob.contact import DEFAULT_COND_MAX, contact_forces
from ndob.sim.sensors import Encoder, resonance_noise
from ndob.studies import table4

FREQ, ZETA = 18.0, 0.15  # Hz, damping ratio: the sensor's vibration model (FTNoise)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", type=float, nargs="+", default=[0, 0.1, 0.2, 0.3, 0.5, 1, 2])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    config = table4.Table4Config()
    run = table4.simulate(config)
    loop, gains, nominal = run.loop, run.gains, paper_scara2()
    encoder = Encoder(config.encoder_counts, config.encoder_rounding)
    count = 2.0 * np.pi / config.encoder_counts
    jac = np.array([nominal._jacobian(q) for q in loop.q_meas])
    rng = np.random.default_rng(args.seed)
    shape = resonance_noise(FREQ, ZETA, config.dt, len(loop.t), 2, rng)  # unit RMS per joint
    paper_gap = table4.PAPER_TABLE4["proposed"] - table4.PAPER_TABLE4["proposed_modified"]
    print(f"default twin run, {config.duration:g} s; paper gap {paper_gap:.3f} N")
    print(
        "| vibration, counts RMS per joint | tool motion, mm RMS | tool acceleration, m/s^2 RMS | bound, N |"
    )
    print("| ---: | ---: | ---: | ---: |")
    for amp in args.counts:
        delta = amp * count * shape
        q_meas = np.array([encoder.measure(q) for q in loop.q + delta])
        forces = []
        for modified in (False, True):
            obs = ProposedNDOB(nominal, gains["y"], gains["a_v"], config.dt, modified=modified)
            tau_ext = [obs.reset(q_meas[0]).tau_ext]
            for k in range(len(loop.t) - 1):
                tau_ext.append(obs.step(q_meas[k + 1], loop.tau[k]).tau_ext)
            f = contact_forces(
                None, None, np.array(tau_ext), cond_max=DEFAULT_COND_MAX, jacobian=jac
            ).values
            forces.append(f)
        tool = np.einsum("kij,kj->ki", jac, delta)
        tool_rms = float(np.sqrt(np.mean(np.sum(tool**2, axis=1))))
        accel = tool_rms * (2.0 * np.pi * FREQ) ** 2
        bound = table4._rms(forces[0] - forces[1])
        print(f"| {amp:g} | {tool_rms * 1e3:.3f} | {accel:.2f} | {bound:.3f} |")


if __name__ == "__main__":
    main()
