"""argparse value types shared by every `vt` subcommand: errors name the bad value and what is allowed."""

from __future__ import annotations

import argparse
import math
from typing import Any, Callable


def bounded(convert: Callable, low: float, strict: bool, what: str) -> Callable[[str], Any]:
    """An argparse type: `convert` the text and require value > low (strict) or >= low."""

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(value) or value < low or (strict and value == low):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return value

    return parse


def number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


positive_int = bounded(int, 1, False, "a whole number >= 1")
non_negative_int = bounded(int, 0, False, "a whole number >= 0")
positive_float = bounded(float, 0.0, True, "a finite number > 0")
non_negative_float = bounded(float, 0.0, False, "a finite number >= 0")
