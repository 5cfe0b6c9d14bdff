"""`ndob tune MODEL --beta B --alpha-v A`: the paper's gain design (Sec. 2.2, 3.3)."""

from __future__ import annotations

import argparse
import sys

from .._json import dumps
from ..tuning import tune
from ._common import floats, load_cli_model, model_names


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune",
        help="observer gains from the model's bounds (sigma_M, zeta, Y_optimal, k_a, a_v)",
        description="Compute the paper's observer gains: Y_optimal (eq. 53), a_v (Sec. 3.3.1).",
    )
    p.add_argument("model", metavar="MODEL", nargs="?", help="built-in model name or URDF path")
    p.add_argument("--beta", type=float, help="desired convergence rate beta (1/s), e.g. 8")
    p.add_argument("--alpha-v", type=float, help="velocity-filter factor alpha_v (> 1), e.g. 20")
    p.add_argument("--qd-max", type=floats, help="per-joint speed limits (rad/s), comma-separated")
    p.add_argument("--qdd-max", type=floats, help="per-joint acceleration limits (rad/s^2)")
    p.add_argument("--ee-frame", help="end-effector frame (URDF models)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--list-models", action="store_true", help="list built-in model names")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.list_models:
        print("\n".join(model_names()))
        return 0
    from ..errors import InputError

    missing = [
        n
        for n, v in (("MODEL", args.model), ("--beta", args.beta), ("--alpha-v", args.alpha_v))
        if v is None
    ]
    if missing:
        raise InputError(
            f"expected {', '.join(missing)} (e.g. `ndob tune paper-arm3 --beta 8 --alpha-v 20`)"
        )
    kwargs = {"ee_frame": args.ee_frame} if args.ee_frame else {}
    model = load_cli_model(args.model, **kwargs)
    res = tune(model, args.beta, args.alpha_v, qd_max=args.qd_max, qdd_max=args.qdd_max)
    if args.json:
        print(dumps(res.summary()))
        for c in res.conditions:  # the JSON keeps its keys; a failed condition is exit 1
            if not c.ok:
                print(
                    f"ndob tune: condition fails: {c.name}: {c.lhs:.6g} vs {c.rhs:.6g} "
                    f"({c.source})",
                    file=sys.stderr,
                )
        return 0 if res.ok else 1
    print(f"ndob tune {model.name}: beta = {res.beta:g} 1/s, alpha_v = {res.alpha_v:g}")
    rows = [
        ("sigma_M", res.sigma_M, "kg m^2", "max eigenvalue of M(q) (eq. 11)"),
        ("sigma_m", res.sigma_m, "kg m^2", "min eigenvalue of M(q)"),
        ("gamma", res.gamma, "kg m^2/rad", "3/2 sum ||dM/dq_i|| (eq. 7)"),
        ("zeta", res.zeta, "kg m^2/s", "bound of ||Mdot|| = 2 gamma ||qd_max|| (eq. 12)"),
        ("y", res.y, "kg m^2/s", "Y_optimal = y I (eq. 53)"),
        ("gamma_o", res.gamma_o, "1/s", "= beta (eq. 51)"),
        ("k_a", res.k_a, "1/s", "||qdd_max|| / (2 ||qd_max||) (Sec. 3.3.1)"),
        ("a_v", res.a_v, "1/s", "A_v = a_v I = alpha_v (gamma_o + k_a) I"),
        ("rate", res.rate, "1/s", "guaranteed rate of ||e_d||: (2y - zeta)/(2 sigma_M)"),
    ]
    for name, value, unit, what in rows:
        print(f"  {name:<8} = {value:14.6f} {unit:<11} {what}")
    print("  stability conditions:")
    for c in res.conditions:
        mark = "ok " if c.ok else "FAIL"
        print(f"    [{mark}] {c.name}: {c.lhs:.6g} vs {c.rhs:.6g} ({c.source})")
    return 0 if res.ok else 1
