"""One attack setting (plant, strategy, switching, budget) and its worst case over a window.

:class:`AttackSetting` is what ``swq-gym attack`` and the falsifier search over: the switching
signal is fixed (the scenario's, from its seed), the jams are the search's. :func:`worst_case`
runs the window ``[t_{k0}, t_{k0+H})`` after an attack-free prefix of ``k0`` periods (the budget
refills meanwhile) and replays the mask it finds on the reference simulator
(:func:`swq_gym.loop.simulate`), so what it reports is what one ``simulate`` call gives.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OptionError
from ..loop import Trace, simulate
from ..model import SwitchedSystem
from ..strategies.base import inf_norm
from ..systems import resolve
from ..timing import Budget, DoSSchedule, SwitchingSignal
from .exhaustive import SearchResult, check_objective, exhaustive
from .rollout import Rows, fresh_rows, periods_of


@dataclass(frozen=True)
class AttackSetting:
    """A closed loop (``system``, ``strategy``, ``N``, strategy ``options``, ``x0``, ``E0``), its
    switching signal and the attacker's budget (None: no budget)."""

    system: SwitchedSystem
    strategy: str
    N: int
    switching: SwitchingSignal
    budget: Budget | None
    options: dict[str, Any] = field(default_factory=dict)
    x0: Any = None
    E0: float | None = None
    description: str = ""

    @classmethod
    def make(cls, system: Any, strategy: str, N: int, switching: SwitchingSignal | None,
             budget: Budget | None, **kw: Any) -> AttackSetting:
        sysm = resolve(system)
        sw = switching or SwitchingSignal(0, np.empty(0), np.empty(0, dtype=np.int64))
        return cls(sysm, strategy, int(N), sw, budget, **kw)

    @property
    def tau_s(self) -> float:
        return self.system.tau_s

    def loop_kwargs(self) -> dict[str, Any]:
        return {"x0": self.x0, "E0": self.E0, **self.options}

    def root(self, engine: str = "auto") -> Rows:
        """One row at ``t_0`` on the fastest engine the strategy has."""
        return fresh_rows(self.system, self.strategy, self.N, self.switching.initial_mode,
                          engine=engine, **self.loop_kwargs())

    def prefix(self, lost: np.ndarray, engine: str = "auto") -> tuple[Rows, dict[str, np.ndarray],
                                                                     bool]:
        """The row after the periods ``0 .. len(lost) - 1`` with the given jams, and the
        budget's state and jamming flag then."""
        k0 = int(lost.size)
        row = self.root(engine)
        st = self.budget.init_state(1) if self.budget is not None else {}
        jamming = np.zeros(1, dtype=bool)
        for p in periods_of(self.switching, self.tau_s, 0, k0)[:k0]:
            jam = np.array([bool(lost[p.k])])
            if self.budget is not None:
                if not self.budget.allowed_with(st, jamming, self.tau_s)[0] and jam[0]:
                    raise OptionError(f"the prefix jams period {p.k}, which the budget forbids")
                self.budget.advance_with(st, jam, jamming, self.tau_s)
            row.step_period(jam, p)
            jamming = jam
        return row, st, bool(jamming[0])

    def replay(self, jam: np.ndarray) -> Trace:
        """``simulate`` over ``len(jam)`` periods with this mask (the reference engine)."""
        K = int(np.asarray(jam).size)
        lost = np.zeros(K + 1, dtype=bool)
        lost[:K] = np.asarray(jam, dtype=bool)
        return simulate(self.system, self.strategy, self.N, t_end=K * self.tau_s,
                        switching=self.switching, dos=lost, **self.loop_kwargs())

    def check_budget(self, jam: np.ndarray) -> None:
        """Raise :class:`~swq_gym.errors.BudgetViolation` if the mask breaks the budget (the
        whole-schedule check of Assumptions DoSF/DoSD, every window)."""
        if self.budget is not None:
            sched = DoSSchedule.from_mask(np.asarray(jam, dtype=bool), self.tau_s)
            self.budget.validate(sched, jam.size * self.tau_s, self.tau_s)


def trace_objectives(tr: Trace, k0: int, H: int) -> dict[str, float]:
    """The search's objectives recomputed from a reference trace (an independent check):
    growth over ``[t_{k0}, t_{k0+H}]``, the largest quantizer margin at ``t_{k0+1} ..
    t_{k0+H}`` and the desynchronised deliveries at ``t_{k0+1} .. t_{k0+H}`` (the instants the
    window's jams can change; :mod:`~swq_gym.adversary.exhaustive`)."""
    x = tr.x
    # a run that stopped early (divergence, range overflow) ends at its last instant, where
    # the searches' stopped rows keep their state too
    last = min(k0 + H, tr.n_steps)
    n0, nH = inf_norm(x[k0]), inf_norm(x[last])
    margin = max((inf_norm(x[k] - tr.enc_centre[k]) / tr.enc_range[k]
                  for k in range(k0 + 1, last + 1)), default=math.nan)
    sl = slice(k0 + 1, last + 1)
    desync = int(np.sum(tr.delivered[sl] & ~tr.uniform[sl]))
    growth = math.log(nH / n0) if nH > 0 else -math.inf
    return {"growth": growth, "margin": float(margin), "desync": float(desync)}


def worst_case(setting: AttackSetting, horizon: int, start: int = 0,
               objective: str = "growth", engine: str = "auto",
               beam: int | None = None) -> tuple[SearchResult, Trace]:
    """The exact worst case over periods ``start .. start + horizon - 1`` (attack-free before),
    and the reference trace of the mask it finds (over ``start + horizon`` periods). With
    ``beam`` the search keeps that many prefixes a period (not exact)."""
    check_objective(objective)
    if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
        raise OptionError(f"horizon must be a positive integer of periods, got {horizon!r}")
    if isinstance(start, bool) or int(start) != start or start < 0:
        raise OptionError(f"start must be an integer >= 0 (a period index), got {start!r}")
    row, st, jamming = setting.prefix(np.zeros(int(start), dtype=bool), engine)
    pers = periods_of(setting.switching, setting.tau_s, int(start), int(horizon))
    res = exhaustive(row, pers, setting.budget, setting.tau_s, objective, st, jamming,
                     beam=beam)
    full = np.zeros(int(start) + int(horizon), dtype=bool)
    full[int(start):] = np.asarray(res.jam, dtype=bool)
    setting.check_budget(full)
    tr = setting.replay(full)
    res.extras["engine"] = row.name
    res.extras["replayed"] = trace_objectives(tr, int(start), int(horizon))
    return res, tr


def write_counterexample(out: Path, setting: AttackSetting, jam: np.ndarray, tr: Trace,
                         meta: dict[str, Any], title: str) -> dict[str, str]:
    """``schedule.json`` (the mask, its DoS intervals and the switching signal), ``trace.npz``
    and ``trace.png`` into ``out``."""
    from ..plotting import save_panels

    write_schedule(out, setting, jam, meta)
    tr.save(out / "trace.npz")
    save_panels(tr, out / "trace.png", title=title, note=setting.description)
    return {"schedule": str(out / "schedule.json"), "trace": str(out / "trace.npz"),
            "plot": str(out / "trace.png")}


def write_schedule(out: Path, setting: AttackSetting, jam: np.ndarray,
                   meta: dict[str, Any]) -> Path:
    """``out/schedule.json``: the mask, its DoS intervals, the switching signal and the
    setting, enough for ``swq-gym falsify --replay`` (``meta`` added as it is)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sched = DoSSchedule.from_mask(np.asarray(jam, dtype=bool), setting.tau_s)
    body = {
        **meta, "system": setting.system.name, "strategy": setting.strategy, "N": setting.N,
        "tau_s": setting.tau_s, "jam": [int(v) for v in jam],
        "dos_start": sched.starts.tolist(), "dos_end": sched.ends.tolist(),
        "switch_times": setting.switching.times.tolist(),
        "switch_modes": setting.switching.modes.tolist(),
        "initial_mode": int(setting.switching.initial_mode), "options": setting.options,
    }
    from .._io import atomic_write_text

    atomic_write_text(out / "schedule.json", json.dumps(body, indent=2, default=float))
    return out / "schedule.json"
