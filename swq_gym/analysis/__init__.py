"""Analysis: the paper's discrete-time matrices and decay bounds ``||M^k|| <= c r^k``.

Both live below the strategies, which read them (:mod:`swq_gym.matrices`, :mod:`swq_gym.bounds`);
``swq_gym.analysis.matrices`` and ``swq_gym.analysis.bounds`` are the same modules under their
old names. :mod:`~swq_gym.matrices` builds ``A_p^d``, ``B_p^d``, ``A_pq^d(tbar)`` ... (Tables ``table12``,
``table121``) in the ``"as-printed"`` or ``"derived"`` reading; :mod:`~swq_gym.bounds` certifies, fits
and checks the decay constants ``(rho, lambda)``, ``(xi, eta)``, ``(hat rho, hat lambda)``,
``(hat xi, hat eta)`` in the induced infinity norm.
"""

from __future__ import annotations

import sys

from .. import bounds, matrices
from ..bounds import (
    DEFAULT_C_MAX,
    DEFAULT_K_CAP,
    DEFAULT_K_MAX,
    FAMILIES,
    BoundError,
    CheckReport,
    DecayBound,
    FamilyBound,
    FamilyMatrix,
    SystemBounds,
    certify,
    check,
    family_matrices,
    fit,
    system_bounds,
)
from ..matrices import READINGS, AnalysisError, inf_norm, spectral_radius

# the old import paths (swq_gym.analysis.bounds, swq_gym.analysis.matrices): the same modules
sys.modules[__name__ + ".bounds"] = bounds
sys.modules[__name__ + ".matrices"] = matrices

__all__ = [
    "bounds",
    "matrices",
    "AnalysisError",
    "BoundError",
    "CheckReport",
    "DecayBound",
    "FamilyBound",
    "FamilyMatrix",
    "family_matrices",
    "SystemBounds",
    "certify",
    "check",
    "fit",
    "system_bounds",
    "inf_norm",
    "spectral_radius",
    "READINGS",
    "FAMILIES",
    "DEFAULT_C_MAX",
    "DEFAULT_K_CAP",
    "DEFAULT_K_MAX",
]
