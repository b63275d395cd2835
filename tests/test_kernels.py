"""The compiled pieces of :mod:`swq_gym.engines.kernels` and the fused engine's feature helpers, against
independent references: the split flows against scipy's ``expm`` through the reference
:class:`~swq_gym.flows.Flows`, the ``log1p`` identity against libm's ``log1p``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swq_gym import systems
from swq_gym.engines import kernels
from swq_gym.flows import Flows, active_generator_xe, segments_of


def _tables(name: str) -> tuple[object, np.ndarray, np.ndarray, float, int, int]:
    system = systems.get(name)
    m = system.n_modes
    G = np.array([[active_generator_xe(system, p, q) for q in range(m)] for p in range(m)])
    FT, h, deg = kernels.flow_tables(G, system.tau_s)
    return system, G, FT, h, FT.shape[2] - 1, deg


@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_split_flows_equal_scipy_expm_products(name: str) -> None:
    """Random periods with one to three switches inside: the kernel's table-times-Taylor flow
    equals the reference product of scipy ``expm`` segments (Flows.active) to 1e-14."""
    system, G, FT, h, L, deg = _tables(name)
    ref = Flows(system)
    rng = np.random.default_rng(7)
    tau, m, n = system.tau_s, system.n_modes, system.n_x
    worst = 0.0
    for _ in range(200):
        count = int(rng.integers(1, 4))
        offs = np.sort(rng.uniform(0.0, tau, size=count))
        modes = rng.integers(0, m, size=count)
        mode, q = int(rng.integers(0, m)), int(rng.integers(0, m))
        z = rng.normal(size=2 * n) * 10.0 ** rng.uniform(-3, 3)
        got = kernels.flow_split(z, mode, q, offs, modes, tau, G, FT, h, L, deg)
        inside = [(float(o), int(p)) for o, p in zip(offs, modes)]
        want = ref.active(segments_of(mode, inside, tau), q) @ z
        worst = max(worst, float(np.max(np.abs(got - want)) / np.max(np.abs(want))))
    assert worst < 1e-14, worst


def test_flow_table_degree_bounds_the_taylor_remainder() -> None:
    """The degree chosen by flow_tables makes the remainder bound of exp(G delta), delta <= h,
    fall below FLOW_TOL, and a smaller degree would not."""
    _, G, _, h, _, deg = _tables("A")
    r = 1.01 * float(np.abs(G).sum(axis=-2).max()) * h

    def bound(d: int) -> float:
        return r ** (d + 1) / math.factorial(d + 1) * math.exp(r)

    assert bound(deg) <= kernels.FLOW_TOL < bound(deg - 1)


def test_split_flow_keeps_e_decoupled_when_modes_agree() -> None:
    """With plant and controller in the same mode, e' = A_p e exactly: e(t_{k+1}) does not
    depend on x, bit for bit (the exact zero block of Flows.active)."""
    system, G, FT, h, L, deg = _tables("A")
    n, tau = system.n_x, system.tau_s
    z1 = np.arange(1.0, 2 * n + 1)
    z2 = z1.copy()
    z2[:n] = -7.5
    offs, modes = np.array([0.3 * tau]), np.array([0])
    a = kernels.flow_split(z1, 0, 0, offs, modes, tau, G, FT, h, L, deg)
    b = kernels.flow_split(z2, 0, 0, offs, modes, tau, G, FT, h, L, deg)
    assert np.array_equal(a[n:], b[n:])


@given(st.floats(min_value=0.0, max_value=1e300, allow_nan=False))
def test_log1p_identity_is_within_a_few_ulps_of_libm(u: float) -> None:
    from swq_gym.features import log1p_pos

    got, want = log1p_pos(u), math.log1p(u)
    assert abs(got - want) <= 4 * math.ulp(want) + 1e-300


def test_all_compiled_code_lives_in_the_kernel_sources() -> None:
    """numba's disk cache checks only the source file of the function it compiles, so a kernel
    inlining code from another file would keep a stale copy of it after an edit there, unless
    the file is in swq_gym._numba_cache.KERNEL_SOURCES (whose stamp covers every file of the
    set): every numba function of the package is defined in one of those files."""
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    import swq_gym

    found = []
    for info in pkgutil.walk_packages(swq_gym.__path__, "swq_gym."):
        mod = importlib.import_module(info.name)
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher):
                found.append((info.name, name, obj.py_func.__module__))
    from swq_gym._numba_cache import KERNEL_SOURCES

    found = [f for f in found if not f[2].startswith("numba")]
    files = {importlib.import_module(src).__file__ for _, _, src in found}
    assert found and all(f in KERNEL_SOURCES for f in files), (files, KERNEL_SOURCES.files)
    assert {"swq_gym.engines.periods", "swq_gym.engines.env_steps", "swq_gym.engines.layout",
            "swq_gym.engines.kernel_flows", "swq_gym.features"} <= {src for _, _, src in found}


def test_flow_tables_reject_non_finite_generators() -> None:
    G = np.zeros((1, 1, 2, 2))
    G[0, 0, 0, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        kernels.flow_tables(G, 0.05)
    with pytest.raises(ValueError, match="tau_s"):
        kernels.flow_tables(np.zeros((1, 1, 2, 2)), -1.0)
