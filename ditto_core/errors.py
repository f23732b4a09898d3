"""Typed errors of DITTO Studio, all under one root.

Every message says what was expected and what was found, and names the file when one is involved,
so the CLI can print it and the API can return it unchanged as ``detail``.
"""

from __future__ import annotations

__all__ = [
    "DittoError",
    "InvalidRecording",
    "InvalidConfig",
    "MissingWeights",
    "TrackingFailed",
    "WarpFailed",
    "SegmentationFailed",
    "NoReachableGrasp",
    "IKFailed",
    "SimulationError",
]


class DittoError(Exception):
    """Root of every error DITTO Studio raises on purpose."""


class InvalidRecording(DittoError):
    """A recording (episode directory, archive or arrays) is malformed or incomplete."""


class InvalidConfig(DittoError):
    """An option has a value outside its valid set (the message lists the valid options)."""


class MissingWeights(DittoError):
    """A weight-dependent model was selected but no local weight file is configured or readable."""


class TrackingFailed(DittoError):
    """Too few correspondences or inliers to estimate a rigid motion."""


class WarpFailed(DittoError):
    """The demonstration could not be transferred to the live observation."""


class SegmentationFailed(DittoError):
    """No usable mask could be produced for a needed frame."""


class NoReachableGrasp(DittoError):
    """No grasp candidate survived the mask, collision and reachability filters."""


class IKFailed(DittoError):
    """Inverse kinematics did not converge for a required end-effector pose."""


class SimulationError(DittoError):
    """The simulated scene or execution could not be set up or run."""
