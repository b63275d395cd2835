"""Analysis: the paper's discrete-time matrices and decay bounds ``||M^k|| <= c r^k``.

:mod:`.matrices` builds ``A_p^d``, ``B_p^d``, ``A_pq^d(tbar)`` ... (Tables ``table12``,
``table121``) in the ``"as-printed"`` or ``"derived"`` reading; :mod:`.bounds` certifies, fits
and checks the decay constants ``(rho, lambda)``, ``(xi, eta)``, ``(hat rho, hat lambda)``,
``(hat xi, hat eta)`` in the induced infinity norm.
"""

from __future__ import annotations

from .. import matrices
from ..matrices import READINGS, AnalysisError, inf_norm, spectral_radius
from . import bounds
from .bounds import (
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
