"""What a sweep runs: the parameter sets (grid or Latin hypercube), the stop rule, run ids.

Pure functions, no Dask and no ROS, so that the parsing is unit-testable and the
command line can refuse bad input before a cluster is started.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from esail_ros.model.parameters import ModelParameters, load_parameter_file

__all__ = [
    "SweepInputError",
    "RunSpec",
    "StopRule",
    "WRAP_CAP_LENGTH_M",
    "parse_set",
    "parse_range",
    "parse_until",
    "grid_points",
    "latin_hypercube",
    "build_runs",
    "run_id",
]

#: ModelParameters fields a sweep may vary: the scalar ones (not the vectors, not "case")
_TYPE_NAMES = {"float": float, "int": int, "bool": bool, "str": str}
# the module has postponed annotations: field types are strings there
_FIELD_TYPES: dict[str, type | None] = {
    f.name: f.type if isinstance(f.type, type) else _TYPE_NAMES.get(str(f.type))
    for f in dataclasses.fields(ModelParameters) if f.name != "extra"
}
SWEEPABLE: dict[str, type] = {n: t for n, t in _FIELD_TYPES.items()
                              if t in (float, int, bool, str) and n != "case"}


class SweepInputError(ValueError):
    """Bad sweep input; the message is one line naming the option and the value."""


#: Default cap of ``--until wrap``: the time the reel takes to pay out this much tether (m)
WRAP_CAP_LENGTH_M = 20_000.0


def _time_to_length_s(params: ModelParameters, length_m: float, option: str) -> float:
    """Time (s) at which the prescribed reel-out reaches length_m, rounded up to a whole
    control period plus one period of margin (the batch runner has no length callback:
    the reel pays out at ``deploy_speed_m_s``, so L is reached at (L − L₀)/v)."""
    v = params.deploy_speed_m_s
    if v <= 0.0:
        raise ValueError(f"{option}={length_m:g}: deploy_speed_m_s is {v:g}, "
                         "the length is never reached")
    t = max(0.0, (float(length_m) - params.initial_length_m) / v)
    period = params.control_period_s
    return (math.ceil(t / period - 1e-9) + 1) * period


@dataclass(frozen=True)
class StopRule:
    """When a run stops: ``wrap`` (at the wrap or a cap), ``length`` (L m) or ``time`` (T s).

    The cap of ``wrap`` is ``max_time_s`` if given, else the time to deploy
    ``max_length_m`` (default :data:`WRAP_CAP_LENGTH_M`, 20 km); a case that does not
    deploy (``deploy_speed_m_s`` 0) keeps its own end time.
    """

    kind: str
    value: float | None = None

    def end_time_s(self, params: ModelParameters, max_time_s: float | None = None,
                   max_length_m: float | None = None) -> float:
        """Simulated end time of one run under this rule (s)."""
        if self.kind == "time":
            return float(self.value)
        if self.kind == "wrap":
            if max_time_s is not None:
                return float(max_time_s)
            if params.deploy_speed_m_s <= 0.0:
                return params.end_time_s
            return _time_to_length_s(params, max_length_m or WRAP_CAP_LENGTH_M,
                                     "--max-length")
        return _time_to_length_s(params, float(self.value), "--until length")

    def label(self) -> str:
        return self.kind if self.value is None else f"{self.kind}={self.value:g}"


def _convert(option: str, name: str, text: str) -> Any:
    kind = SWEEPABLE[name]
    try:
        if kind is bool:
            low = text.strip().lower()
            if low not in ("true", "false", "1", "0"):
                raise ValueError
            return low in ("true", "1")
        if kind is int:
            return int(text)
        if kind is float:
            value = float(text)
            if not math.isfinite(value):
                raise ValueError
            return value
        return text.strip()
    except ValueError:
        raise SweepInputError(
            f"{option}: {name}={text!r} is not a {kind.__name__}") from None


def _name(option: str, name: str) -> str:
    name = name.strip()
    if name not in SWEEPABLE:
        hint = ("not sweepable (vectors and the case are fixed)" if name in _FIELD_TYPES
                else "unknown parameter")
        raise SweepInputError(f"{option}: {name!r}: {hint}; e.g. thrust_n, deploy_speed_m_s")
    return name


def parse_set(text: str) -> tuple[str, list[Any]]:
    """``name=v1,v2,...`` -> (name, values) with the field's type.

    Raises
    ------
    SweepInputError
        Malformed text, unknown or unsweepable field, value of the wrong type, repeats.
    """
    name, sep, values = text.partition("=")
    if not sep or not name.strip() or not values.strip():
        raise SweepInputError(f"--set: {text!r}: expected name=v1,v2,...")
    name = _name("--set", name)
    parsed = [_convert("--set", name, v) for v in values.split(",") if v.strip()]
    if not parsed:
        raise SweepInputError(f"--set: {text!r}: no values")
    if len(set(map(repr, parsed))) != len(parsed):
        raise SweepInputError(f"--set: {text!r}: repeated value")
    return name, parsed


def parse_range(text: str) -> tuple[str, float, float]:
    """``name=lo:hi`` -> (name, lo, hi) for a numeric field, lo < hi."""
    name, sep, span = text.partition("=")
    lo_text, colon, hi_text = span.partition(":")
    if not sep or not colon:
        raise SweepInputError(f"--range: {text!r}: expected name=lo:hi")
    name = _name("--range", name)
    if SWEEPABLE[name] not in (float, int):
        raise SweepInputError(f"--range: {name!r} is not numeric")
    lo, hi = (_convert("--range", name, t) for t in (lo_text, hi_text))
    if not lo < hi:
        raise SweepInputError(f"--range: {text!r}: need lo < hi")
    return name, float(lo), float(hi)


def parse_until(text: str) -> StopRule:
    """``wrap`` | ``length=L`` | ``time=T`` (L, T > 0)."""
    if text == "wrap":
        return StopRule("wrap")
    kind, sep, value = text.partition("=")
    if kind in ("length", "time") and sep:
        try:
            v = float(value)
        except ValueError:
            v = math.nan
        if math.isfinite(v) and v > 0:
            return StopRule(kind, v)
    raise SweepInputError(f"--until: {text!r}: expected wrap, length=L (m) or time=T (s), > 0")


def grid_points(sets: list[tuple[str, list[Any]]]) -> list[dict[str, Any]]:
    """Cartesian product of the ``--set`` lists (the last varies fastest)."""
    names = [n for n, _ in sets]
    if len(set(names)) != len(names):
        raise SweepInputError(f"--set: a parameter given twice: {names}")
    return [dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(v for _, v in sets))]


def latin_hypercube(ranges: list[tuple[str, float, float]], n: int,
                    seed: int = 0) -> list[dict[str, Any]]:
    """n Latin-hypercube points over the ranges: one sample in each of n strata per axis.

    Integer fields are rounded (their strata then need not stay distinct).
    """
    if n < 1:
        raise SweepInputError(f"--sample: {n}: need at least 1")
    rng = np.random.default_rng(seed)
    points: list[dict[str, Any]] = [{} for _ in range(n)]
    for name, lo, hi in ranges:
        u = (rng.permutation(n) + rng.random(n)) / n
        for k in range(n):
            value = lo + float(u[k]) * (hi - lo)
            points[k][name] = int(round(value)) if SWEEPABLE[name] is int else value
    return points


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything run_case needs, plus its stable id."""

    run_id: str
    case: str
    overrides: dict
    end_time_s: float | None
    dt_s: float | None
    control: str | None
    until: str
    error: str | None = None  # set when the parameter set is refused before running


def _case_identity(case: str) -> str:
    # a file is identified by its content, so editing it gives new run ids
    path = Path(case)
    if path.is_file():
        return "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()
    return case.upper()


def run_id(case_identity: str, overrides: dict, end_time_s: float | None,
           dt_s: float | None, control: str | None) -> str:
    """Stable 16-hex-digit id of a parameter set (same inputs -> same id, on any machine)."""
    blob = json.dumps({"case": case_identity, "overrides": overrides, "end_time_s": end_time_s,
                       "dt_s": dt_s, "control": control}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def build_runs(case: str, points: list[dict[str, Any]], until: StopRule,
               max_time_s: float | None = None, dt_s: float | None = None,
               control: str | None = None,
               max_length_m: float | None = None) -> list[RunSpec]:
    """The runs of a sweep, in order, with their end times and ids.

    A parameter set the model refuses (ParameterError) becomes a RunSpec with ``error``
    set: it is recorded as a failed run, the others still run.

    Raises
    ------
    esail_ros.model.parameters.ParameterError
        The case itself cannot be loaded.
    """
    base = load_parameter_file(case)
    identity = _case_identity(case)
    case_label = case.upper() if len(case) == 1 else case
    runs: list[RunSpec] = []
    seen: set[str] = set()
    for point in points or [{}]:
        error = None
        end_time: float | None = None
        try:
            params = base.replace(**point)
            end_time = until.end_time_s(params, max_time_s, max_length_m)
        except ValueError as exc:  # ParameterError is a ValueError
            error = str(exc)
        rid = run_id(identity, point, end_time, dt_s, control)
        if rid in seen:
            continue
        seen.add(rid)
        runs.append(RunSpec(rid, case_label, dict(point), end_time, dt_s, control,
                            until.label(), error))
    return runs
