"""Sweep files: YAML in, a validated `SweepSpec` of cases out.

    base: fine_arc_mu02              # a scenario: a path relative to this file, or a packaged name
    grid:                            # the cartesian product of these values ...
      friction.mu: [0.1, 0.3]
      instrument.material: [stainless_steel, nylon]
    cases:                           # ... or (instead of grid) the cases one by one
      - {friction.mu: 0.1, instrument.material: nylon}
    until_s: 20.0                    # optional: cut every run short (simulated s)

Validation happens once, here: an unknown key, both or neither of grid and cases, an empty list,
a repeated value or case, and any override the scenario loader refuses (every case's scenario is
loaded, before anything runs) raise `SpecError` naming the file, the key or case, the value and
what is allowed.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Union

from ..core.config import (
    ConfigError,
    load_scenario,
    merge,
    nest,
    packaged_config_dir,
    parse_mapping,
    resolve_config,
    show_value,
    value_text,
)
from .sweep import Case, case_id_for

#: What a sweep file holds, for the messages that refuse anything else.
SWEEP_SHAPE = "a sweep is a mapping of keys (base:, grid: or cases:, until_s:)"
TOP_KEYS = ("base", "grid", "cases", "until_s")
_DOTTED = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


class SpecError(ConfigError):
    """A sweep file that cannot be used; the message names the file, the key and the value."""


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file: where it is, its base scenario's path, the swept keys in the
    file's order, its cases (each scenario loaded and validated) and until_s (simulated s)."""

    source: Path
    base: Path
    keys: tuple[str, ...]
    cases: tuple[Case, ...]
    until_s: Optional[float]


def resolve_spec(path: Union[str, Path]) -> Path:
    """A sweep file as given, or else the packaged sweep (config/sweeps/) of that name."""
    given = Path(path)
    if given.is_file():
        return given
    folder = packaged_config_dir() / "sweeps"
    if given.parent == Path("."):
        for candidate in (folder / given.name, folder / f"{given.name}.yaml"):
            if candidate.is_file():
                return candidate
    raise SpecError(f"{path}: no such sweep file (nor a packaged one of that name in {folder})")


def load_spec(path: Union[str, Path]) -> SweepSpec:
    """Read and validate a sweep file (a path, or a packaged sweep's name)."""
    source = resolve_spec(path)
    try:
        data = parse_mapping(source, SWEEP_SHAPE)
    except ConfigError as error:  # not YAML, or not a mapping
        raise SpecError(str(error)) from None
    unknown = [key for key in data if key not in TOP_KEYS]
    if unknown:
        raise SpecError(f"{source}: unknown key {show_value(unknown[0])} (allowed here: {', '.join(TOP_KEYS)})")
    base = _base(data.get("base"), source)
    until_s = _until(data.get("until_s"), source)
    if ("grid" in data) == ("cases" in data):
        given = "both grid: and cases: are given" if "grid" in data else "neither grid: nor cases: is given"
        raise SpecError(f"{source}: {given}; give one: grid: (lists of values per key, their cartesian product, "
                        "e.g. friction.mu: [0.1, 0.3]) or cases: (a list of mappings of keys to values)")
    points = _grid(data["grid"], source) if "grid" in data else _cases(data["cases"], source)
    keys = tuple(dict.fromkeys(key for _, _, overrides in points for key in overrides))
    cases = []
    for case_id, where, overrides in points:
        nested: dict = {}
        for key, value in overrides.items():
            nested = merge(nested, nest(key, value))
        try:
            scenario = load_scenario(base, nested)
        except ConfigError as error:
            raise SpecError(f"{source}: {where}: {error}") from None
        cases.append(Case(case_id, scenario, overrides, until_s))
    return SweepSpec(source, base, keys, tuple(cases), until_s)


def _base(value: Any, source: Path) -> Path:
    if value is None:
        raise SpecError(f"{source}: base is missing: the scenario every case starts from (a path relative to this "
                        "file, or a packaged name such as fine_arc_mu02)")
    if not isinstance(value, str) or not value:
        raise SpecError(f"{source}: base = {show_value(value)} must be a scenario path or a packaged name")
    relative = source.parent / value
    if relative.is_file():
        return relative
    try:
        return resolve_config(value)
    except ConfigError:
        raise SpecError(f"{source}: base = {value!r} is neither a file relative to it ({relative}) nor a packaged "
                        f"scenario (in {packaged_config_dir()})") from None


def _until(value: Any, source: Path) -> Optional[float]:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise SpecError(f"{source}: until_s = {show_value(value)} must be a positive number of simulated seconds")
    return float(value)


def _key(key: Any, where: str, source: Path) -> str:
    if not isinstance(key, str) or not _DOTTED.match(key):
        raise SpecError(f"{source}: {where} key {show_value(key)} must be a dotted scenario key such as friction.mu")
    return key


def _grid(grid: Any, source: Path) -> list[tuple[str, str, dict]]:
    """(case id, where in the file, overrides) of each grid point, the first key varying slowest."""
    if not isinstance(grid, dict) or not grid:
        raise SpecError(f"{source}: grid = {show_value(grid)} must be a mapping of dotted keys to lists of values, "
                        "e.g. friction.mu: [0.1, 0.3]")
    for key, values in grid.items():
        _key(key, "grid", source)
        if not isinstance(values, list) or not values:
            raise SpecError(f"{source}: grid.{key} = {show_value(values)} must be a non-empty list of values")
        texts = [value_text(value) for value in values]
        repeated = next((text for i, text in enumerate(texts) if text in texts[:i]), None)
        if repeated is not None:
            raise SpecError(f"{source}: grid.{key} lists {repeated} twice")
    points = [dict(zip(grid, point)) for point in itertools.product(*grid.values())]
    return [(case_id_for(overrides), f"grid case {case_id_for(overrides)}", overrides) for overrides in points]


def _cases(cases: Any, source: Path) -> list[tuple[str, str, dict]]:
    """(case id, where in the file, overrides) of each case."""
    if not isinstance(cases, list) or not cases:
        raise SpecError(f"{source}: cases = {show_value(cases)} must be a non-empty list of mappings of dotted keys "
                        "to values, e.g. - {friction.mu: 0.3}")
    points: list[tuple[str, str, dict]] = []
    first: dict[str, int] = {}
    for index, overrides in enumerate(cases):
        where = f"cases[{index}]"
        if not isinstance(overrides, dict) or not overrides:
            raise SpecError(f"{source}: {where} = {show_value(overrides)} must be a non-empty mapping of dotted keys "
                            "to values, e.g. {friction.mu: 0.3}")
        for key in overrides:
            _key(key, where, source)
        case_id = case_id_for(overrides)
        if case_id in first:
            raise SpecError(f"{source}: {where} repeats cases[{first[case_id]}] ({case_id})")
        first[case_id] = index
        points.append((case_id, f"{where} ({case_id})", dict(overrides)))
    return points
