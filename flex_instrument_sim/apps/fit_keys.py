"""The config keys `identify` fits, each over its bounds: the default ones of the keys known here,
or those given (`KEY=LO,HI`), on a linear or a logarithmic scale. Everything is checked against
the base scenario before anything runs: a key with no bounds, bounds that are not a range, and a
key or bound the scenario loader refuses raise `IdentifyError` naming the key and the value."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

from ..core.config import ConfigError, Scenario, key_parts, load_scenario, nest
from .errors import IdentifyError


@dataclass(frozen=True)
class Bounds:
    """The range a key is fitted over (in the key's unit), searched evenly in its logarithm if log."""

    low: float
    high: float
    log: bool = False


#: Default bounds of the keys known here (tube.inner_diameter_m's depend on the base: `default_bounds`).
DEFAULT_BOUNDS = {
    "friction.mu": Bounds(0.0, 1.5),
    "friction.mu_c": Bounds(0.0, 1.5),
    "friction.mu_s": Bounds(0.0, 1.5),
    "friction.stribeck_speed_m_s": Bounds(1e-4, 0.1, log=True),
    "contact.stiffness_n_m": Bounds(1e4, 1e7, log=True),
    "contact.damping_n_s_m": Bounds(0.1, 1e3, log=True),
    "instrument.stiffness_scale": Bounds(0.1, 10.0, log=True),
}
#: Every key with default bounds.
KNOWN_KEYS = (*DEFAULT_BOUNDS, "tube.inner_diameter_m")
#: How far inside the instrument's and the tube's outer diameter tube.inner_diameter_m's default stays.
DIAMETER_MARGIN = 0.01


@dataclass(frozen=True)
class FitKey:
    """A key fitted over its bounds; the search sees it as a unit coordinate u in [0, 1]."""

    key: str
    bounds: Bounds

    def value(self, unit: float) -> float:
        """The key's value at unit coordinate u."""
        low, high = self.bounds.low, self.bounds.high
        if self.bounds.log:
            return math.exp(math.log(low) + unit * (math.log(high) - math.log(low)))
        return low + unit * (high - low)

    def unit(self, value: float) -> float:
        """The unit coordinate of a value."""
        low, high = self.bounds.low, self.bounds.high
        if self.bounds.log:
            return (math.log(value) - math.log(low)) / (math.log(high) - math.log(low))
        return (value - low) / (high - low)


def default_bounds(key: str, base: Scenario) -> Optional[Bounds]:
    """The default bounds of key (None: it has none); tube.inner_diameter_m's lie between the base's
    instrument diameter and its tube's outer diameter, DIAMETER_MARGIN inside both."""
    if key == "tube.inner_diameter_m":
        return Bounds(base.instrument.section.diameter_m * (1.0 + DIAMETER_MARGIN),
                      2.0 * base.tube.outer_offset_m * (1.0 - DIAMETER_MARGIN))
    return DEFAULT_BOUNDS.get(key)


def parse_bounds(texts: Sequence[str]) -> dict[str, tuple[float, float]]:
    """`KEY=LO,HI` texts as key -> (lo, hi); IdentifyError naming the text that is not that, or
    whose LO is not below HI."""
    given: dict[str, tuple[float, float]] = {}
    for text in texts:
        key, _, rest = text.partition("=")
        parts = rest.split(",")
        try:
            low, high = (float(part) for part in parts) if len(parts) == 2 else (math.nan, math.nan)
        except ValueError:
            low = high = math.nan
        if not key.strip() or not (math.isfinite(low) and math.isfinite(high)):
            raise IdentifyError(f"--bounds {text!r} must look like KEY=LO,HI with two numbers, e.g. friction.mu=0,1.5")
        if not low < high:
            raise IdentifyError(f"--bounds {text!r}: LO = {low:g} must be below HI = {high:g}")
        if key.strip() in given:
            raise IdentifyError(f"--bounds {key.strip()} is given twice")
        given[key.strip()] = (low, high)
    return given


def fit_keys(base_path: Path, base: Scenario, keys: Sequence[str], given: Mapping[str, tuple[float, float]]
             ) -> tuple[FitKey, ...]:
    """The keys to fit, each with its bounds (given, else its default; the default's scale either
    way), checked by loading the base (base_path, loaded as base) with each key at both bounds."""
    repeated = next((key for i, key in enumerate(keys) if key in keys[:i]), None)
    if repeated is not None:
        raise IdentifyError(f"--fit {repeated} is given twice")
    stray = next((key for key in given if key not in keys), None)
    if stray is not None:
        raise IdentifyError(f"--bounds {stray}: not one of the keys to fit (--fit {' '.join(keys)})")
    chosen = []
    for key in keys:
        default = default_bounds(key, base)
        if key in given:
            bounds = Bounds(*given[key], log=default is not None and default.log)
        elif default is not None:
            bounds = default
        elif _has_number(base.data, key):
            raise IdentifyError(f"--fit {key} has no default bounds; give them: --bounds {key}=LO,HI (keys with "
                                f"default bounds: {', '.join(KNOWN_KEYS)})")
        else:
            raise IdentifyError(f"--fit {key}: unknown key: {base_path} has no number {key}, and it is none of the "
                                f"keys with default bounds ({', '.join(KNOWN_KEYS)})")
        if bounds.log and not bounds.low > 0.0:
            raise IdentifyError(f"--bounds {key}={bounds.low:g},{bounds.high:g}: {key} is searched on a log scale: "
                                "LO must be above 0")
        for value in (bounds.low, bounds.high):
            try:
                load_scenario(base_path, nest(key, value))
            except ConfigError as error:
                raise IdentifyError(f"--fit {key} over [{bounds.low:g}, {bounds.high:g}]: {error}") from None
        chosen.append(FitKey(key, bounds))
    return tuple(chosen)


def _has_number(data: Mapping[str, Any], key: str) -> bool:
    """Whether the dotted key names a number in the scenario's mapping."""
    value: Any = data
    for part in key_parts(key):
        if isinstance(part, int) and isinstance(value, list) and 0 <= part < len(value):
            value = value[part]
            continue
        if not isinstance(value, Mapping) or part not in value:
            return False
        value = value[part]
    return isinstance(value, (int, float)) and not isinstance(value, bool)
