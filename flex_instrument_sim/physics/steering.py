"""The steerable bending section as a model holds it (MODEL.md §10), shared by the planar and the
spatial model: its angle and bending plane (rad) and their rates (rad/s), the checks of a new
angle, and the Tube at the current angle and plane, built only when asked for. Steering writes the
angle, plane and rates into the model's parameter vector (slots of the model's kernels). The
planar model's kernels repack the segment table at the start of the next solve, only where the
angle changed since it was packed (a set_bend is a few scalar writes); the spatial model repacks
it at once in set_bend and set_bend_plane.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .segments import BendingSection
from .tube import Tube, TubeError

#: The fast check of a new angle is |theta| < L_b / b less this fraction; beyond it the exact one
#: (radius L_b / |theta| > b) decides, so that both agree at the limit.
_FAST_CHECK_MARGIN = 1e-9


class SteerableTube:
    """A model's tube with its bending section (None: a tube that does not move). Subclasses set
    it up with _init_steering, hold their parameter vector in _prm and name its slots."""

    bending: Optional[BendingSection]
    _prm: np.ndarray
    #: the slots of _prm for the angle (rad) and its rate (rad/s), then the plane and its rate
    #: (None: the section keeps the plane it is given in, as in the planar model)
    BEND_SLOTS: tuple[int, int, Optional[int], Optional[int]] = (-1, -1, None, None)

    @classmethod
    def turns_bend_plane(cls) -> bool:
        """Whether the model turns its section's plane at run time (set_bend_plane to other planes)."""
        return cls.BEND_SLOTS[2] is not None

    def _init_steering(self, tube: Optional[Tube], bending: Optional[BendingSection]) -> None:
        self._tube = tube
        #: the tube's steerable bending section (segment bending.segment_index of tube), if it has one
        self.bending = bending if tube is not None else None
        self._bend = (bending.angle_rad, 0.0) if self.bending is not None else (0.0, 0.0)  # angle (rad), rate (rad/s)
        self._bend_plane = (bending.plane_rad, 0.0) if self.bending is not None else (0.0, 0.0)  # plane, rate
        #: the (angle, plane) _tube is built at
        self._tube_shape = (self._bend[0], self._bend_plane[0])
        self._fast_bend_limit_rad = (bending.length_m / tube.outer_offset_m * (1.0 - _FAST_CHECK_MARGIN)
                                     if self.bending is not None else -1.0)

    @property
    def tube(self) -> Optional[Tube]:
        """The tube, at the bending section's current angle and plane."""
        shape = (self._bend[0], self._bend_plane[0])
        if self.bending is not None and shape != self._tube_shape:
            self._tube = self._tube.bent(self.bending, *shape)
            self._tube_shape = shape
        return self._tube

    @property
    def bend_angle_rad(self) -> float:
        """The bending section's angle (rad; 0 without one)."""
        return self._bend[0]

    @property
    def bend_rate_rad_s(self) -> float:
        """How fast the bending section is being steered (rad/s) over the last step."""
        return self._bend[1]

    @property
    def bend_plane_rad(self) -> float:
        """The plane the section bends in (rad, about the tangent at its start, as Arc.plane_rad)."""
        return self._bend_plane[0]

    @property
    def bend_plane_rate_rad_s(self) -> float:
        """How fast that plane turns (rad/s) over the last step."""
        return self._bend_plane[1]

    def set_bend(self, angle_rad: float, rate_rad_s: float = 0.0) -> None:
        """Steer the bending section: the tube at angle_rad (rad) at the end of the next step,
        its wall moving at rate_rad_s (rad/s) over it (contact damping and friction act on the
        velocity relative to the wall). TubeError if the section's radius would not exceed b."""
        if not abs(angle_rad) < self._fast_bend_limit_rad:  # also NaN
            self._check_bend(angle_rad)
        if not math.isfinite(rate_rad_s):
            raise ValueError(f"set_bend: the rate must be finite (rad/s), got {rate_rad_s}")
        self._bend = bend = (float(angle_rad), float(rate_rad_s))
        prm, slots = self._prm, self.BEND_SLOTS
        prm[slots[0]], prm[slots[1]] = bend

    def set_bend_plane(self, plane_rad: float, rate_rad_s: float = 0.0) -> None:
        """Turn the plane the section bends in to plane_rad (rad, about the tangent at its start)
        at the end of the next step, turning at rate_rad_s (rad/s) over it: the section and every
        segment after it turn about that tangent."""
        if self.bending is None:
            raise ValueError("set_bend_plane: this model's tube has no bending section")
        if not (math.isfinite(plane_rad) and math.isfinite(rate_rad_s)):
            raise ValueError(f"set_bend_plane: the plane and its rate must be finite (rad, rad/s), got {plane_rad}, "
                             f"{rate_rad_s}")
        slots = self.BEND_SLOTS
        if slots[2] is None:
            if plane_rad == self._bend_plane[0] and rate_rad_s == 0.0:
                return
            raise ValueError(f"set_bend_plane: this model bends the section in plane {self._bend_plane[0]:g} rad "
                             f"only, got {plane_rad:g} rad (the spatial model turns it)")
        self._bend_plane = plane = (float(plane_rad), float(rate_rad_s))
        self._prm[slots[2]], self._prm[slots[3]] = plane

    def _check_bend(self, angle_rad: float) -> None:
        """The exact check of a new angle: ValueError without a section, TubeError where its
        radius would not exceed b."""
        if self.bending is None:
            raise ValueError("set_bend: this model's tube has no bending section")
        if not math.isfinite(angle_rad):
            raise ValueError(f"set_bend: the angle must be finite (rad), got {angle_rad}")
        radius = self.bending.length_m / abs(angle_rad) if angle_rad else math.inf
        if not radius > self._tube.outer_offset_m:
            raise TubeError(f"bending section: at {angle_rad:g} rad its radius {radius:g} m does not exceed the outer "
                            f"offset b = {self._tube.outer_offset_m:g} m")
