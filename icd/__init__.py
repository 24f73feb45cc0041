"""The rig interface control document as code: the one wire-protocol package.

Shared by the host (``drivers/``) and the simulated rig (``sim_hw/``), which never import each
other. :mod:`icd.frames` (re-exported here) holds the CAN identifiers, layouts and codecs,
:mod:`icd.calibration` the default calibration, :mod:`icd.mavlink` the platform's MAVLink
conventions, and ``rig.dbc`` the CAN part as a DBC file for third-party tools.
"""

from importlib.resources import files

from icd.frames import *  # noqa: F403
from icd.frames import __all__ as _frames_all

__all__ = [*_frames_all, "DBC_PATH"]

#: The CAN part of the ICD as a DBC database (decode a capture with cantools, SavvyCAN …).
DBC_PATH = files("icd") / "rig.dbc"
