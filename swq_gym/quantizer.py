"""The box quantizer (equ_bound, equ_error_bound): pure encode / decode.

The hypercube ``{x : ||x - centre||_inf <= E}`` is cut into ``N^n`` equal boxes, ``N`` (odd) per
axis. Encoding works on the *offset* ``d = x - centre``; on axis ``j`` the segment index is
``i_j = floor((d_j + E) / (2E/N))`` in ``0..N-1`` and the transmitted label is

    q = 1 + sum_j i_j N^j            (axis 0 is the least significant digit; q in 1..N^n)

Decoding returns the box centre offset ``delta_j = E (2 i_j + 1 - N) / N``, so
``||d - delta|| <= E/N`` whenever ``||d|| <= E`` (equ_error_bound). Outside the box a real
quantizer clips the index to the nearest edge box; :func:`encode` does so and reports it as a
saturation, it never hides it.

The laws of one axis, :func:`quantize` (equ_bound), :func:`box_centre` (equ_error_bound) and
:func:`saturated`, are written once (``@law``, :mod:`swq_gym.elementwise`): :func:`encode` and
:func:`decode_digits` call them on one row's numbers, the batched engine on arrays over rows and
the compiled kernels compiled (tests/test_quantizer.py runs them all three ways).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._types import FloatArray, IntArray
from .elementwise import Elementwise, at_most, clip, floor, law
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


@law
def quantize(d: Elementwise, E: Elementwise, N: Elementwise) -> Elementwise:
    """(equ_bound) on one axis: the segment index ``i = floor((clip(d) + E) N / (2E))`` of the
    offset ``d = x_j - x^*_j``, with ``clip(d)`` into ``[-E, E]`` and ``i`` capped at ``N - 1``
    (a real quantizer's edge boxes: outside the range the index is the nearest edge box's;
    :func:`saturated` reports it). An int for one row, a float array (integer values) over
    rows."""
    return at_most(floor((clip(d, -E, E) + E) * (N / (2.0 * E))), N - 1)


@law
def box_centre(i: Elementwise, E: Elementwise, N: Elementwise) -> Elementwise:
    """(equ_error_bound) on one axis: the centre offset of box ``i``, ``E (2 i + 1 - N) / N``
    (within ``E / N`` of every offset of the box)."""
    return E * (2.0 * i + 1.0 - N) / N


@law
def saturated(offset_norm: Elementwise, E: Elementwise) -> Elementwise:
    """Whether the offset left the quantizer's range: ``||d||_inf > E`` (the box of
    (equ_bound) does not hold it; :func:`quantize` clipped it)."""
    return offset_norm > E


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
    """Quantize ``offset = x - centre`` with range ``E``: :func:`quantize` per axis (clipped
    outside the box), the label, and :func:`saturated`. Plain-float arithmetic per axis (state
    vectors are short; numpy's per-call overhead would dominate)."""
    if not (E > 0.0 and E < math.inf):
        raise OptionError(f"quantizer range E must be a positive finite number, got {E}")
    vals = offset.tolist() if isinstance(offset, np.ndarray) else [float(v) for v in offset]
    digits = []
    label, power, dmax = 1, 1, 0.0
    for v in vals:
        a = abs(v)
        if not a < math.inf:  # also catches NaN
            raise OptionError(f"quantizer input has a non-finite entry: {vals}")
        if a > dmax:
            dmax = a
        i = quantize(v, E, N)
        digits.append(i)
        label += i * power
        power *= N
    return Encoded(np.array(digits, dtype=np.int64), label, bool(saturated(dmax, E)))


def decode_digits(digits: IntArray, E: float, N: int) -> FloatArray:
    """Box-centre offset for the digits: :func:`box_centre` per axis."""
    if isinstance(digits, np.ndarray):
        return np.array([box_centre(i, E, N) for i in digits.tolist()])
    return box_centre(np.asarray(digits, dtype=np.float64), E, N)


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
