"""The box quantizer (equ_bound, equ_error_bound): pure encode / decode.

The hypercube ``{x : ||x - centre||_inf <= E}`` is cut into ``N^n`` equal boxes, ``N`` (odd) per
axis. Encoding works on the *offset* ``d = x - centre``; on axis ``j`` the segment index is
``i_j = floor((d_j + E) / (2E/N))`` in ``0..N-1`` and the transmitted label is

    q = 1 + sum_j i_j N^j            (axis 0 is the least significant digit; q in 1..N^n)

Decoding returns the box centre offset ``delta_j = E (2 i_j + 1 - N) / N``, so
``||d - delta|| <= E/N`` whenever ``||d|| <= E`` (equ_error_bound). Outside the box a real
quantizer clips the index to the nearest edge box; :func:`encode` does so and reports it as a
saturation, it never hides it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._types import FloatArray, IntArray
from .errors import OptionError

#: How a run's stop at the numerical floor of the quantizer range begins (``E < 1e-290``; every
#: engine writes it: ``loop.ClosedLoop``, ``batch.BatchLoop``, ``kernels.stop_message``). A limit
#: of floating point, not of the loop: the falsifier and the sweeps judge such a run at the
#: instant it stopped instead of counting the stop as divergence.
FLOOR_STOP = "quantizer range underflow"


def check_levels(N: int) -> int:
    """Validate the number of levels: an odd integer >= 1 (Sec. Quantizers: N odd)."""
    if isinstance(N, bool) or int(N) != N:
        raise OptionError(f"N must be an odd integer, got {N!r}")
    N = int(N)
    if N < 1 or N % 2 == 0:
        raise OptionError(f"N must be an odd integer >= 1 (the paper's quantizer), got N = {N}")
    return N


@dataclass(frozen=True)
class Encoded:
    digits: IntArray  # i_j, one per axis, in 0..N-1
    label: int  # q in 1..N^n
    saturated: bool  # ||d||_inf > E: the state left the quantizer's range


@lru_cache(maxsize=64)
def _powers(N: int, n: int) -> IntArray:
    p = N ** np.arange(n, dtype=np.int64)
    p.setflags(write=False)
    return p


def encode(offset: FloatArray, E: float, N: int) -> Encoded:
    """Quantize ``offset = x - centre`` with range ``E``; clip and flag outside the box.

    Plain-float arithmetic per axis (state vectors are short; numpy's per-call overhead would
    dominate), the same operations as the vectorised formula in the module docstring.
    """
    if not (E > 0.0 and E < math.inf):
        raise OptionError(f"quantizer range E must be a positive finite number, got {E}")
    vals = offset.tolist() if isinstance(offset, np.ndarray) else [float(v) for v in offset]
    scale = N / (2.0 * E)
    digits = []
    label, power, dmax = 1, 1, 0.0
    for v in vals:
        a = abs(v)
        if not a < math.inf:  # also catches NaN
            raise OptionError(f"quantizer input has a non-finite entry: {vals}")
        if a > dmax:
            dmax = a
        # clip to the box first (a real quantizer's edge boxes; no overflow far outside)
        c = E if v > E else (-E if v < -E else v)
        i = math.floor((c + E) * scale)
        if i > N - 1:
            i = N - 1
        digits.append(i)
        label += i * power
        power *= N
    return Encoded(np.array(digits, dtype=np.int64), label, dmax > E)


def decode_digits(digits: IntArray, E: float, N: int) -> FloatArray:
    """Box-centre offset for the digits: ``E (2 i + 1 - N) / N``."""
    return np.array([E * (2.0 * i + 1.0 - N) / N for i in digits.tolist()]) \
        if isinstance(digits, np.ndarray) else \
        E * (2.0 * np.asarray(digits, dtype=np.float64) + 1.0 - N) / N


def label_to_digits(label: int, N: int, n: int) -> IntArray:
    """Invert ``q = 1 + sum_j i_j N^j``."""
    if not 1 <= label <= N**n:
        raise OptionError(f"quantizer label {label} outside 1..N^n = 1..{N**n}")
    r, out = label - 1, []
    for _ in range(n):
        r, i = divmod(r, N)
        out.append(i)
    return np.array(out, dtype=np.int64)


def decode(label: int, E: float, N: int, n: int) -> FloatArray:
    """Decode a transmitted label to the box-centre offset from the quantizer centre."""
    return decode_digits(label_to_digits(label, N, n), E, N)


def label_bits(N: int, n: int) -> int:
    """Bits needed for a label in ``1..N^n``."""
    return max(1, math.ceil(n * math.log2(N))) if N > 1 else 0
