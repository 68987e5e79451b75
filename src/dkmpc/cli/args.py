"""Argument types of the ``dkmpc`` command: each checks its value and names what it expected.

argparse reports a failed type as ``argument --flag: <message>``, so every
message here names the flag through argparse and says what was expected.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from typing import Any

#: Largest MPC horizon the command accepts [steps]: beyond it the condensed QP takes minutes to build.
MAX_HORIZON = 200


def _number(s: str, kind: type) -> float:
    try:
        v = kind(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not {'an integer' if kind is int else 'a number'}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{s!r} is not a finite number")
    return v


def _bounded(parse: Callable[[str], float], lo: float, hi: float) -> Callable[[str], float]:
    """Tag a parser with its bounds (``tests/test_cli_bounds.py`` checks every numeric flag has both)."""
    parse.bounds = (lo, hi)  # type: ignore[attr-defined]
    return parse


def int_at_least(lo: int, hi: int, unit: str = "") -> Callable[[str], int]:
    """An integer in ``[lo, hi]`` (``unit`` for the message)."""
    tail = f" {unit}" if unit else ""

    def parse(s: str) -> int:
        v = int(_number(s, int))
        if v < lo or v > hi:
            raise argparse.ArgumentTypeError(f"{v} is out of range; expected an integer in [{lo}, {hi}]{tail}")
        return v

    return _bounded(parse, lo, hi)  # type: ignore[return-value]


def float_above(lo: float, hi: float, inclusive: bool = False, unit: str = "") -> Callable[[str], float]:
    """A finite number above ``lo`` (or at least ``lo``), at most ``hi`` (``unit`` for the message)."""
    tail = f" {unit}" if unit else ""

    def parse(s: str) -> float:
        v = float(_number(s, float))
        if (v < lo if inclusive else v <= lo) or v > hi:
            bound = f"{'>=' if inclusive else '>'} {lo:g} and <= {hi:g}"
            raise argparse.ArgumentTypeError(f"{v:g} is out of range; expected a number {bound}{tail}")
        return v

    return _bounded(parse, lo, hi)


def float_in(lo: float, hi: float, unit: str = "") -> Callable[[str], float]:
    """A finite number in ``[lo, hi]``."""
    return float_above(lo, hi, inclusive=True, unit=unit)


def number_list(item: Callable[[str], float], n: int | None = None, max_items: int = 64) -> Callable[[str], list]:
    """Comma-separated values of ``item`` (exactly ``n`` of them if given, else 1 to ``max_items``)."""

    def parse(s: str) -> list:
        parts = [p.strip() for p in s.split(",")]
        if not s.strip() or any(not p for p in parts):
            raise argparse.ArgumentTypeError(f"{s!r} is not a comma-separated list of numbers")
        if n is not None and len(parts) != n:
            raise argparse.ArgumentTypeError(f"{s!r} has {len(parts)} values; expected {n}")
        if len(parts) > max_items:
            raise argparse.ArgumentTypeError(f"{s!r} has {len(parts)} values; expected at most {max_items}")
        return [item(p) for p in parts]

    parse.bounds = getattr(item, "bounds", None)  # type: ignore[attr-defined]
    return parse


def name_list(choices: Sequence[str]) -> Callable[[str], list[str]]:
    """A non-empty comma-separated subset of ``choices`` (no repeats)."""

    def parse(s: str) -> list[str]:
        names = [p.strip() for p in s.split(",")]
        if not s.strip() or any(not p for p in names):
            raise argparse.ArgumentTypeError(f"{s!r} is empty; expected some of {','.join(choices)}")
        bad = [p for p in names if p not in choices]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown {','.join(bad)}; expected some of {','.join(choices)}")
        if len(set(names)) != len(names):
            raise argparse.ArgumentTypeError(f"{s!r} names one more than once")
        return names

    return parse


#: Most worker processes or Ray CPUs a command starts.
MAX_WORKERS = 1024
#: Longest run or flight a command simulates [s] (360 000 steps at 100 Hz).
MAX_DURATION_S = 3600.0

horizon = int_at_least(1, MAX_HORIZON, "steps")
seed = int_at_least(0, 2**32 - 1)  # NumPy and PyTorch both take it (TrainConfig's MAX_SEED)
workers = int_at_least(1, MAX_WORKERS, "processes")
duration_s = float_above(0.0, MAX_DURATION_S, unit="s")
dpi = int_at_least(20, 1200, "dots per inch")


def setting_value(text: str) -> Any:
    """A ``--set`` value: a TOML value (``true``, ``3``, ``1e-3``, ``[128, 128]``, ``"text"``), else a
    comma-separated list of them (``128,128``), else the text itself (``cpu``)."""
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    if "," in text:
        parts = text.split(",")
        return [setting_value(part.strip()) for part in (parts[:-1] if not parts[-1].strip() else parts)]
    return text.strip()


def setting(s: str) -> tuple[str, Any]:
    """``--set KEY=VALUE``: the key and its value (:func:`setting_value`)."""
    key, sep, value = s.partition("=")
    key = key.strip()
    if not sep or not key or not value.strip():
        raise argparse.ArgumentTypeError(f"{s!r}: expected KEY=VALUE (for example epochs=5 or hidden=128,128)")
    return key, setting_value(value.strip())


def settings(pairs: Sequence[tuple[str, Any]] | None, flag: str = "--set") -> dict[str, Any]:
    """The ``--set`` pairs as a mapping; a key given twice is refused.

    Raises:
        ConfigError: a key set twice.
    """
    from dkmpc.errors import ConfigError

    out: dict[str, Any] = {}
    for key, value in pairs or ():
        if key in out:
            raise ConfigError(f"{flag} {key} is given twice")
        out[key] = value
    return out
