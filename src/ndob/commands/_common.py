"""Argument helpers shared by the subcommands."""

from __future__ import annotations

import argparse

from ..errors import InputError, UnknownNameError
from ..models import available_models


def floats(text: str) -> list[float]:
    """Parse "7" or "7,7" or "2pi,pi,4pi" style lists of floats (pi allowed: "2pi", "2*pi",
    "-pi", "pi*2"; products with "*")."""
    import math

    def factor(f: str) -> float:
        if not f.endswith("pi"):
            return float(f)
        head = f[:-2]  # "2pi" -> "2"; "pi2" is not accepted (float("pi2") fails)
        return math.pi * (float(head + "1") if head in ("", "+", "-") else float(head))

    out = []
    for part in text.replace(" ", "").split(","):
        if not part:
            continue
        try:
            value = 1.0
            for f in part.split("*"):
                value *= factor(f)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated numbers, got {text!r}"
            ) from None
        out.append(value)
    if not out:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
    return out


def add_model_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "model",
        metavar="MODEL",
        help="built-in model name (see `ndob tune --list-models`) or path to a URDF file",
    )


def load_cli_model(spec: str, **kwargs: object):
    from ..models import load_model

    try:
        return load_model(spec, **kwargs)
    except UnknownNameError:
        raise
    except FileNotFoundError as exc:
        raise UnknownNameError(f"model: {exc}") from exc


def model_names() -> list[str]:
    return available_models()


def named_gains(items: list[str] | None) -> dict[str, object] | None:
    """``["t1=20", "s1=1,2,3"]`` -> ``{"t1": 20.0, "s1": [1.0, 2.0, 3.0]}`` (None for None)."""
    if items is None:
        return None
    out: dict[str, object] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise InputError(
                f"--gains: expected NAME=VALUES (e.g. y=41 or y=40,40,30), got {item!r}"
            )
        out[name.strip()] = one_or_many(floats(text))
    return out


def one_or_many(values: list[float] | None):
    """A parsed comma list as one number when it holds one (None stays None)."""
    if values is None:
        return None
    return values[0] if len(values) == 1 else values


def gain_options(args) -> dict[str, object]:
    """The observer-gain options shared by `ndob replay` and `ndob detect` (--gains, --y,
    --a-v, --gain, --beta, --alpha-v) as keywords of :func:`ndob.replay`."""
    return {
        "gains": named_gains(args.gains),
        "y": one_or_many(args.y),
        "a_v": one_or_many(args.a_v),
        "gain": one_or_many(args.gain),
        "beta": args.beta,
        "alpha_v": args.alpha_v,
    }
