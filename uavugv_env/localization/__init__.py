"""Relative localization of identical UGVs from one UAV's anonymous detections.

See :mod:`.filter` for the model, the likelihood, the assignment and the recovery rules.
"""

from .filter import LocalizationEstimate, RelativeLocalizer
from .params import LocalizerParams
from .tagged import KnownIdentityEstimator, tagged_detections

__all__ = [
    "KnownIdentityEstimator",
    "LocalizationEstimate",
    "LocalizerParams",
    "RelativeLocalizer",
    "tagged_detections",
]
