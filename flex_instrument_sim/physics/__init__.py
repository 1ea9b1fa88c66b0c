"""The physics of the instrument in the tube (MODEL.md). Imports no ROS."""

from .beam import Instrument
from .contact import ContactLaw, FrictionLaw, FrictionModel
from .drive import (
    ConstantForceProfile,
    ConstantTipForce,
    ConstantVelocityProfile,
    DriveMode,
    DriveSetpoint,
    HoldProfile,
    InsertionProfile,
    ProfileSequence,
    RotationMode,
    RotationProfile,
    RotationSetpoint,
    RotationSineProfile,
    SampledProfile,
    SineProfile,
    TipSpring,
    TorqueProfile,
)
from .materials import PAPER_MATERIALS, Material, WireSection
from .model import InitialShape, InitialState, InstrumentInTube, SolverSettings, StepFailure, StepOutput
from .tube import Arc, Bezier, Helix, Line, Tube, TubeError

__all__ = [
    "Arc", "Bezier", "ConstantForceProfile", "ConstantTipForce", "ConstantVelocityProfile",
    "ContactLaw", "DriveMode", "DriveSetpoint", "FrictionLaw", "FrictionModel", "Helix", "HoldProfile",
    "InitialShape", "InitialState", "InsertionProfile", "Instrument", "InstrumentInTube", "Line",
    "Material", "PAPER_MATERIALS", "ProfileSequence", "RotationMode", "RotationProfile",
    "RotationSetpoint", "RotationSineProfile", "SampledProfile", "SineProfile", "SolverSettings",
    "StepFailure", "StepOutput", "TipSpring", "TorqueProfile", "Tube", "TubeError", "WireSection",
]
