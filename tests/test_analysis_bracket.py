"""The bracket (swq_gym.analysis.bracket, issue 26 item 4): the bound is at least the damage of
every schedule we can try in the certified settings (random admissible schedules, the greedy
attack, the yardstick at effort "quick") over several switching signals; it is the exact maximum
of the range law (brute force over every admissible mask of a short horizon, and the attack-free
run's range); S1-cor gets no bound and says why; bad input is named."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swq_gym.adversary.attack import AttackSetting
from swq_gym.adversary.falsify import random_masks, switching_signals
from swq_gym.adversary.yardstick import automaton_mask, score_masks, strongest
from swq_gym.analysis.bracket import NO_BOUND, damage_bound
from swq_gym.errors import OptionError, ScheduleError
from swq_gym.loop import simulate
from swq_gym.scenarios import make_budget
from swq_gym.strategies.base import inf_norm
from swq_gym.systems import get
from swq_gym.timing import SwitchingSignal

DESIGNS = Path(__file__).resolve().parents[1] / "docs" / "designs"
#: the certified settings of docs/design.md (study_design), on a shorter horizon
CERTIFIED: dict[str, dict[str, Any]] = {
    "B": {"N": 5, "tau_d": 2.0, "budget": make_budget(tau_D=1.4, T=3.5, n0=1.0, kappa=0.5),
          "K": 90},
    "B-intermittent": {"N": 5, "tau_d": 2.0, "budget": make_budget(n_min=10, n_max=4),
                       "K": 90},
    "C": {"N": 45, "tau_d": 20.0, "budget": make_budget(tau_D=20.0, T=20.0, n0=1.0,
                                                        kappa=0.5), "K": 260},
}


def _opts(example: str) -> dict[str, str]:
    return {"constants": str(DESIGNS / example[0] / "constants.json")}


@pytest.mark.parametrize("name", sorted(CERTIFIED))
def test_bound_is_above_every_schedule_we_can_try(name: str) -> None:
    cfg = CERTIFIED[name]
    ex, sysm = name[0], get(name[0])
    tau, K, budget = sysm.tau_s, cfg["K"], cfg["budget"]
    sigs = switching_signals(sysm, "S3", cfg["tau_d"], K * tau, 2, 1, seed=3)
    for sname, sw in sigs:
        assert sw.n_switches >= 1, sname
        b = damage_bound(sysm, "S3", K, sw, budget, N=cfg["N"], tau_d=cfg["tau_d"],
                         options=_opts(ex))
        assert b.value is not None and b.method == "dp", b.derivation
        setting = AttackSetting.make(sysm, "S3", cfg["N"], sw, budget, options=_opts(ex))
        masks = [m for _, m in random_masks(budget, tau, K, 24, seed=5)]
        masks.append(automaton_mask(budget, tau, K, lambda k, j: True))  # greedy
        y = strongest(setting, K, effort="quick")
        masks.append(y.jam)
        arg = b.extras["range_maximiser"]
        masks.append(arg)  # the DP's own maximiser: admissible, and it attains the bound
        tr = simulate(sysm, "S3", cfg["N"], t_end=K * tau, switching=sw,
                      dos=np.concatenate([arg, [False]]), **_opts(ex))
        assert math.log(tr.enc_range[K] / tr.enc_range[0]) == pytest.approx(b.value, abs=1e-9)
        sc = score_masks(setting, np.array(masks), engine="batched")
        assert sc.admissible.all()
        assert np.all(sc.growth <= b.value + 1e-9), (sname, float(sc.growth.max()), b.value)
        assert y.value <= b.value + 1e-9
        assert b.attack_free is not None and b.attack_free <= b.value + 1e-12


@pytest.mark.parametrize("name", ["B", "C"])
def test_attack_free_bound_is_the_range_the_simulator_reaches(name: str) -> None:
    """The DP run with every packet delivered is the simulator's log(E^e_K / E_0) (the law is
    the strategy's, not a copy), and is >= the attack-free damage (no saturation)."""
    cfg = CERTIFIED[name]
    sysm = get(name)
    K = cfg["K"]
    sw = switching_signals(sysm, "S3", cfg["tau_d"], K * sysm.tau_s, 1, 0, seed=0)[0][1]
    b = damage_bound(sysm, "S3", K, sw, cfg["budget"], N=cfg["N"], options=_opts(name))
    tr = simulate(sysm, "S3", cfg["N"], t_end=K * sysm.tau_s, switching=sw, **_opts(name))
    damage = math.log(inf_norm(tr.x[K]) / inf_norm(tr.x[0]))
    assert b.attack_free == pytest.approx(math.log(tr.enc_range[K] / tr.enc_range[0]),
                                          abs=1e-9)
    assert damage <= b.attack_free + 1e-12


def test_bound_is_the_exact_maximum_of_the_range_over_every_admissible_mask() -> None:
    """Brute force over all 2^K masks of a short horizon with a switch inside a period and a
    permissive budget: the DP's maximum equals the largest simulated range at t_K, and the DP's
    maximiser is admissible and reaches it."""
    sysm = get("B")
    K, N = 11, 5
    sw = SwitchingSignal(0, np.array([0.43]), np.array([1]))
    budget = make_budget(tau_D=0.25, T=1.6, n0=1.0, kappa=0.35)
    opts = _opts("B")
    b = damage_bound(sysm, "S3", K, sw, budget, N=N, options=opts)
    setting = AttackSetting.make(sysm, "S3", N, sw, budget, options=opts)
    masks = np.array(list(itertools.product([False, True], repeat=K)))
    ok = score_masks(setting, masks, engine="batched").admissible
    assert 20 < ok.sum() < masks.shape[0]  # the budget both allows and forbids
    best = -math.inf
    for m in masks[ok]:
        lost = np.concatenate([m, [False]])
        tr = simulate(sysm, "S3", N, t_end=K * sysm.tau_s, switching=sw, dos=lost, **opts)
        best = max(best, math.log(tr.enc_range[K] / tr.enc_range[0]))
    assert b.value == pytest.approx(best, abs=1e-9)
    arg = b.extras["range_maximiser"]
    assert score_masks(setting, arg[None, :], engine="batched").admissible[0]
    tr = simulate(sysm, "S3", N, t_end=K * sysm.tau_s, switching=sw,
                  dos=np.concatenate([arg, [False]]), **opts)
    assert math.log(tr.enc_range[K] / tr.enc_range[0]) == pytest.approx(best, abs=1e-9)


def test_unrestricted_budget_bounds_more_and_e0_shifts_the_bound() -> None:
    sysm = get("B")
    sw = SwitchingSignal(0, np.array([0.43]), np.array([1]))
    kw = {"N": 5, "options": _opts("B")}
    tight = damage_bound(sysm, "S3", 30, sw, CERTIFIED["B"]["budget"], **kw)
    loose = damage_bound(sysm, "S3", 30, sw, None, **kw)
    assert loose.value is not None and tight.value is not None
    assert loose.value >= tight.value
    x0n = inf_norm(sysm.x0)
    shifted = damage_bound(sysm, "S3", 30, sw, CERTIFIED["B"]["budget"], E0=3 * x0n, **kw)
    assert shifted.value == pytest.approx(tight.value + math.log(3.0), abs=1e-9)


@pytest.mark.parametrize("strategy", ["S1-cor", "S1", "S2", "S4-TT", "S4-ET"])
def test_no_bound_says_why(strategy: str) -> None:
    b = damage_bound("A", strategy, 20, None, CERTIFIED["B"]["budget"], N=3)
    assert b.value is None and b.method is None
    assert b.derivation == NO_BOUND[strategy]
    if strategy == "S1-cor":
        assert "prediction" in b.derivation and "coro1" in b.derivation


SW = SwitchingSignal(0, np.array([0.43, 0.9]), np.array([1, 0]))


@pytest.mark.parametrize(("args", "kwargs", "exc", "msg"), [
    (("B", "S3", 10, SW, None), {"N": 5, "colour": 1}, OptionError, "colour"),
    (("B", "S3", 10, SW, None), {}, OptionError, "needs N"),
    (("B", "S3", 0, SW, None), {"N": 5}, OptionError, "K must be a positive integer"),
    (("B", "S3", True, SW, None), {"N": 5}, OptionError, "K must be a positive integer"),
    (("B", "S3", 10, SW, "budget"), {"N": 5}, OptionError, "budget must be"),
    (("B", "S3", 10, "sw", None), {"N": 5}, OptionError, "switching must be"),
    (("B", "S9", 10, SW, None), {"N": 5}, OptionError, "unknown strategy"),
    (("B", "S3", 10, SW, None), {"N": 5, "E0": 1e-6}, OptionError, "Assumption initial"),
    (("B", "S3", 10, SW, None), {"N": 5, "x0": [1.0]}, OptionError, "x0 has shape"),
    (("B", "S3", 10, SW, None), {"N": 5, "x0": [0.0, 0.0]}, OptionError, "x0 = 0"),
    (("B", "S3", 10, SW, None), {"N": 5, "tau_d": 1.0}, ScheduleError, "dwell time broken"),
    (("B", "S3", 40, SW, None), {"N": 5, "max_states": 3}, OptionError, "max_states"),
])
def test_errors(args: tuple, kwargs: dict, exc: type, msg: str) -> None:
    with pytest.raises(exc, match=msg):
        damage_bound(*args, **kwargs)
