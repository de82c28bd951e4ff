"""Generic model-reduction linear algebra: POD, empirical interpolation (DEIM / Q-DEIM / gappy POD),
Grassmann-manifold interpolation of bases and weights and distances on a tensor grid of parameter points.

Only numpy, scipy and the standard library are used, and nothing here knows about the physics of the
model being reduced.
"""

from .deim import (
    SELECTION_METHODS,
    EmpiricalInterpolation,
    deim,
    oversample_gpode,
    qdeim,
    sampled_pseudoinverse,
)
from .grassmann import (
    DEFAULT_WARN_ANGLE,
    GrassmannWarning,
    grassmann_distance,
    grassmann_exp,
    grassmann_geodesic,
    grassmann_log,
    interpolate_subspace,
    principal_angles,
    procrustes_align,
    procrustes_rotation,
)
from .parameter_grid import axis_scales, normalized_distance, normalized_distance_outside, tensor_grid_weights
from .pod import PODResult, pod, thin_svd

__all__ = [
    "DEFAULT_WARN_ANGLE",
    "SELECTION_METHODS",
    "EmpiricalInterpolation",
    "GrassmannWarning",
    "PODResult",
    "axis_scales",
    "deim",
    "grassmann_distance",
    "grassmann_exp",
    "grassmann_geodesic",
    "grassmann_log",
    "interpolate_subspace",
    "normalized_distance",
    "normalized_distance_outside",
    "oversample_gpode",
    "pod",
    "principal_angles",
    "procrustes_align",
    "procrustes_rotation",
    "qdeim",
    "sampled_pseudoinverse",
    "tensor_grid_weights",
    "thin_svd",
]
