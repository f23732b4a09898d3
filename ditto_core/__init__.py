"""DITTO core: pure algorithms on numpy arrays (no database, HTTP or weight downloads)."""

from ditto_core.camera import Intrinsics
from ditto_core.errors import DittoError
from ditto_core.recording import MaskKind, Recording, TimeSteps

__all__ = ["DittoError", "Intrinsics", "MaskKind", "Recording", "TimeSteps"]
__version__ = "0.1.0"
