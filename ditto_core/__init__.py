"""DITTO core: pure algorithms on numpy arrays (no database, HTTP or weight downloads)."""

from ditto_core.camera import Intrinsics
from ditto_core.errors import DittoError
from ditto_core.io import load_recording
from ditto_core.recording import MaskKind, Recording, TimeSteps
from ditto_core.rigid import RigidFit, fit_rigid_ransac
from ditto_core.trajectory import ExtractConfig, extract_trajectory
from ditto_core.warp import WarpConfig, warp_trajectory

__all__ = ["DittoError", "Intrinsics", "MaskKind", "Recording", "TimeSteps"]
__all__ += ["load_recording", "RigidFit", "fit_rigid_ransac"]
__all__ += ["ExtractConfig", "extract_trajectory", "WarpConfig", "warp_trajectory"]
__version__ = "0.1.0"
