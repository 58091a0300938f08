"""--vary and --target: what a study varies and how (a list, or N evenly spaced values), how a value is written (as
TOML for the override, and in the variant's directory name), and the metric a calibration aims at.

    parse_vary("fragmentation.overlap_factor_alpha=1.2,1.4")  -> Vary(key, (1.2, 1.4))
    parse_vary("material.youngs_modulus=5e9:30e9:6")          -> six evenly spaced values
    parse_range("KEY=LO:HI"), parse_target("METRIC=VALUE"), value_text(value), variant_name({key: value})

Bad input raises UsageError naming the flag (--vary, --zip, --target), the text and the forms allowed.
"""
from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from demspec.errors import UsageError
from demspec.generator.scenario import parse_override
from demspec.pipeline import METRIC_STAGE

VARY_FORMS = "KEY=V1,V2,... (a list) or KEY=LO:HI:N (N evenly spaced values, N >= 2)"


@dataclass(frozen=True)
class Vary:
    key: str                        # the full key as given, e.g. "fragmentation.overlap_factor_alpha"
    values: tuple                   # parsed values (TOML), in order


def _split_top_level(text: str) -> list[str]:
    """Split 'a,b,[1,2,3]' at commas outside brackets."""
    parts, depth, current = [], 0, ""
    for c in text:
        if c in "[(":
            depth += 1
        elif c in "])":
            depth -= 1
        if c == "," and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += c
    parts.append(current)
    return [p.strip() for p in parts]


def _number(text: str, option: str, whole: str, what: str, forms: str = VARY_FORMS) -> float:
    try:
        value = float(text)
    except ValueError:
        raise UsageError(option, whole, f"{what} {text!r} is not a number; written {forms}") from None
    if not math.isfinite(value):
        raise UsageError(option, whole, f"{what} must be finite")
    return value


def rounded(value: float) -> float:
    """A value as it is named and run: 12 significant digits (linspace and root finders give 1.2000000000000002)."""
    return float(f"{value:.12g}")


RANGE_RULE = "LO < HI, both finite (one rule for every range: sweep --vary LO:HI:N, calibrate --vary LO:HI, " \
             "post --e-window; a descending sweep is a list, KEY=V1,V2,...)"


def check_range(option: str, lo, hi, low: float | None = None, text: str | None = None) -> tuple[float, float]:
    """THE rule of a range argument: two finite numbers with LO < HI (not swapped, not equal), LO >= low when given.
    UsageError naming the option and the range as written otherwise."""
    shown = text if text is not None else f"{lo} {hi}"
    try:
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise UsageError(option, shown, f"must be two numbers, {RANGE_RULE}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise UsageError(option, shown, f"must be finite (no nan or inf): {RANGE_RULE}")
    if not lo < hi:
        raise UsageError(option, shown, f"needs {RANGE_RULE}; got LO = {lo:g} >= HI = {hi:g}")
    if low is not None and lo < low:
        raise UsageError(option, shown, f"LO = {lo:g} must be >= {low:g}")
    return lo, hi


def parse_range(text: str, option: str = "--vary") -> tuple[str, float, float]:
    """'KEY=LO:HI' (calibrate) -> (key, lo, hi)."""
    key, sep, rest = text.partition("=")
    parts = rest.split(":")
    if not sep or not key.strip() or len(parts) != 2:
        raise UsageError(option, text, "is written KEY=LO:HI (the interval to search)")
    lo, hi = (_number(p.strip(), option, text, w, "KEY=LO:HI") for p, w in zip(parts, ("LO", "HI")))
    lo, hi = check_range(option, lo, hi, text=text)
    return key.strip(), lo, hi


def parse_vary(text: str, option: str = "--vary", repeats: bool = False) -> Vary:
    """'KEY=V1,V2,...' or 'KEY=LO:HI:N' -> Vary (values read as TOML, like --set). A value may repeat only with
    ``repeats`` (zipped lists: one factor at a time; :func:`combinations` then refuses repeated rows)."""
    key, sep, rest = text.partition("=")
    key, rest = key.strip(), rest.strip()
    if not sep or not key or not rest:
        raise UsageError(option, text, f"is written {VARY_FORMS}")
    if ":" in rest and not rest.startswith(("[", '"', "'")):
        parts = rest.split(":")
        if len(parts) != 3:
            raise UsageError(option, text, f"a range is written KEY=LO:HI:N; {VARY_FORMS}")
        lo, hi = (_number(p.strip(), option, text, w) for p, w in zip(parts[:2], ("LO", "HI")))
        check_range(option, lo, hi, text=text)
        try:
            n = int(parts[2])
        except ValueError:
            n = 0
        if n < 2:
            raise UsageError(option, text, f"N = {parts[2].strip()!r} must be an integer >= 2 (values from LO to HI)")
        grid = np.linspace(lo, hi, n)
        integral = all(re.fullmatch(r"\s*-?\d+\s*", p) for p in parts[:2]) and np.allclose(grid, np.round(grid))
        values = tuple(int(round(v)) for v in grid) if integral else tuple(rounded(v) for v in grid)
    else:
        values = tuple(parse_override(f"{key}={piece}")[2] for piece in _split_top_level(rest))
        if any(piece == "" for piece in _split_top_level(rest)):
            raise UsageError(option, text, f"has an empty value; {VARY_FORMS}")
    if not repeats and len(set(map(repr, values))) != len(values):
        raise UsageError(option, text, "lists a value twice")
    return Vary(key, values)


def value_text(value: Any) -> str:
    """A value as TOML text (for the override) and in directory names."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.12g}" if ("e" in f"{value:.12g}" or "." in f"{value:.12g}") else f"{value:.12g}.0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, list):
        return "[" + ",".join(value_text(v) for v in value) + "]"
    return '"' + str(value).replace('"', '\\"') + '"'


def _name_text(value: Any) -> str:
    text = value_text(value)
    if isinstance(value, float) and text.endswith(".0"):
        text = text[:-2]
    return re.sub(r"[^A-Za-z0-9.,+\-_\[\]=]", "_", text.strip('"'))


def short_keys(keys: list[str]) -> dict[str, str]:
    """The last component of each key, or the full key when two keys share their last component."""
    last = [k.rpartition(".")[2] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def variant_name(values: dict[str, Any]) -> str:
    """'overlap_factor_alpha=1.2' (several keys: joined by ',')."""
    short = short_keys(list(values))
    return ",".join(f"{short[k]}={_name_text(v)}" for k, v in values.items())


def combinations(varies: list[Vary], zipped: bool) -> list[dict]:
    """The cartesian product of the value lists (zipped: element by element)."""
    if zipped:
        lengths = {v.key: len(v.values) for v in varies}
        if len(set(lengths.values())) > 1:
            raise UsageError("--zip", ", ".join(f"{k}: {n}" for k, n in lengths.items()),
                                "pairs the --vary lists element by element: they need the same length")
        rows = list(zip(*(v.values for v in varies)))
        seen = [repr(r) for r in rows]
        twice = next((r for r, t in zip(rows, seen) if seen.count(t) > 1), None)
        if twice is not None:
            raise UsageError("--zip", ", ".join(f"{v.key}={value_text(x)}" for v, x in zip(varies, twice)),
                                "appears twice among the zipped rows (each row is one variant)")
    else:
        rows = itertools.product(*(v.values for v in varies))
    return [dict(zip([v.key for v in varies], row)) for row in rows]


def parse_target(text: str) -> tuple[str, float]:
    metric, sep, value = text.partition("=")
    metric = metric.strip()
    if not sep or not metric:
        raise UsageError("--target", text, "is written METRIC=VALUE, e.g. Z_after_bonding=10.3")
    if metric not in METRIC_STAGE:
        raise UsageError("--target", metric, "must be a scalar metric of summary.json: "
                            + ", ".join(sorted(METRIC_STAGE)))
    target = _number(value.strip(), "--target", text, "VALUE", "METRIC=VALUE")
    return metric, check_target(metric, target, "--target", text)


def check_target(metric: str, target: float, option: str = "--target", text: str | None = None) -> float:
    """A calibration target that can be met: non-zero (the tolerance is relative), and not one that physics rules
    out or a unit slip gives: a packing density (D_*) in (0, the densest packing of spheres,
    plausibility.PACKING_LIMIT_POLY], nu in (-1, 0.5) (an isotropic elastic solid), E_r2 in (0, 1], E_macro_Pa not
    below plausibility.YOUNGS_MIN_PA (GPa typed as Pa)."""
    from demspec.generator import plausibility

    shown = text if text is not None else f"{metric}={target:g}"
    if target == 0:
        raise UsageError(option, shown, "VALUE must be non-zero (the tolerance is relative)")
    if metric.startswith("D_") and not 0 < target <= plausibility.PACKING_LIMIT_POLY:
        raise UsageError(option, shown, f"a packing density; no packing of spheres reaches it (must be in (0, "
                                        f"{plausibility.PACKING_LIMIT_POLY:.3f}], docs/scenario.md)")
    if metric == "nu_macro" and not -1 < target < 0.5:
        raise UsageError(option, shown, "Poisson's ratio of an isotropic elastic solid is in (-1, 0.5)")
    if metric == "E_r2" and not 0 < target <= 1:
        raise UsageError(option, shown, "R^2 is in (0, 1]")
    if metric == "E_macro_Pa" and target < plausibility.YOUNGS_MIN_PA:
        raise UsageError(option, shown, f"E is in Pa: {target:g} Pa is below {plausibility.YOUNGS_MIN_PA:g} Pa "
                                        f"(likely GPa meant: {target:g} GPa = {target * 1e9:g} Pa)")
    return float(target)
