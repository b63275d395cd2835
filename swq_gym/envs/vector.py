"""Vector envs: ``num_envs`` rows of the cores the scalar envs use (one row there).

The attacker vector env runs on the fused engine (S1, S1-cor, S2, S3, S4-TT, S4-ET:
:mod:`swq_gym.envs.fused`), the batched engine (where the fused one does not apply, e.g. S4-ET's
as-printed decoder: :mod:`swq_gym.envs.batched`) or reference rows (one
:class:`~swq_gym.loop.ClosedLoop` per row); the defender vector env on the batched engine
(:mod:`swq_gym.envs.batched_defender`) or reference rows. The DoS budget is one set of
batched arrays; observations, masks and rewards are computed for all rows at once.
Autoreset is ``AutoresetMode.NEXT_STEP`` (Gymnasium 1.x's default): the step after a row ends
resets that row, ignores its action and returns its first observation with reward 0.
Truncation happens here (``max_episode_steps``, default ``t_end / tau_s``), as the scalar env's
TimeLimit would. Row ``i`` seeded with ``s_i`` follows exactly the trajectory of a scalar env
reset with seed ``s_i`` and given the same actions (tests/test_envs.py checks it).

:meth:`step_same_step` is the same step with SAME_STEP autoreset, which the SB3 adapter
(:mod:`swq_gym.envs.sb3`) uses.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..engines import engine_name
from ..engines.batch import BATCHED
from ..engines.threads import resolve_threads
from ..errors import OptionError
from ..strategies import law_family
from ._pickling import PicklableEnvMixin
from .attacker import RENDER_MODES, attacker_setup, check_render_mode, choose_fused
from .batched import BatchedAttackerRows
from .batched_defender import BatchedDefenderRows, batched_defender_unsupported
from .config import robustness_unsupported
from .defender import ModelAttacker, defender_setup
from .fused import FusedAttackerRows
from .fused_defender import FusedDefenderRows, fused_defender_unsupported
from .render import trace_rgb
from .rows import AttackerRows, DefenderRows, StepOut


class _SwqVectorEnv(PicklableEnvMixin, VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4,
                                "autoreset_mode": AutoresetMode.NEXT_STEP}
    _core: Any

    def _setup(self, core: Any, num_envs: int, max_episode_steps: int | None,
               render_mode: str | None) -> None:
        self.render_mode = check_render_mode(render_mode, ["rgb_array"])
        self.num_envs = num_envs
        feats = core.features
        self.feature_names: tuple[str, ...] = feats.names
        self.single_observation_space = spaces.Box(feats.low, feats.high, dtype=np.float32)
        self.single_action_space = spaces.Discrete(2)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        steps = core.cfg.horizon if max_episode_steps is None else max_episode_steps
        if isinstance(steps, bool) or int(steps) != steps or steps < 1:
            raise OptionError(f"max_episode_steps must be a positive integer, got {steps!r}")
        self.max_episode_steps = int(steps)
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._ready = False
        #: the mask of a step in which every row stepped (shared: it is read-only)
        self._all_stepped = np.ones(num_envs, dtype=bool)
        self._all_stepped.flags.writeable = False
        #: the core's StepOut arrays are fresh each step and held by nobody else (no copies)
        self._own = bool(getattr(core, "fresh_outputs", False))

    # ------------------------------------------------------------------ reset
    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise OptionError(f"reset got {len(seeds)} seeds for {n} envs")
        return [None if s is None else int(s) for s in seeds]

    def _reset_rows(self, rows: Sequence[int], seeds: Sequence[int | None]) -> None:
        """Reset ``rows`` (seed ``None``: continue the row's generator), in one core call."""
        rngs = []
        for i, seed in zip(rows, seeds):
            rng = self._rngs[i]
            if seed is not None or rng is None:
                rng, _ = seeding.np_random(seed)
                self._rngs[i] = rng
            rngs.append(rng)
        if hasattr(self._core, "reset_rows"):
            self._core.reset_rows(list(rows), rngs)
        else:
            for i, rng in zip(rows, rngs):
                self._core.reset_row(i, rng)
        idx = np.asarray(rows, dtype=np.int64)
        self._elapsed[idx] = 0
        self._autoreset[idx] = False

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every row (or the rows of ``options["reset_mask"]``); ``seed`` is an int
        (row ``i`` gets ``seed + i``) or one seed per row."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise OptionError(f"reset options: only 'reset_mask' is supported, got "
                              f"{sorted(options)}")
        seeds = self._seeds(seed)
        if mask is None:
            rows = np.arange(self.num_envs)
        else:
            m = np.asarray(mask, dtype=bool)
            if m.shape != (self.num_envs,):
                raise OptionError(f"reset_mask has shape {m.shape}, expected ({self.num_envs},)")
            if not self._ready and not m.all():
                raise OptionError("the first reset must reset every row")
            rows = np.flatnonzero(m)
        self._reset_rows([int(i) for i in rows], [seeds[i] for i in rows])
        self._ready = True
        return self._core.observe(), {}

    # ------------------------------------------------------------------ step
    def _actions(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            a = a.reshape(-1)
            if a.shape != (self.num_envs,):
                raise ValueError(f"actions have shape {np.shape(actions)}, expected "
                                 f"({self.num_envs},)")
        if a.dtype == np.int64:  # one pass: as unsigned, every value but 0 and 1 is > 1
            bad = bool((a.view(np.uint64) > 1).any())
        else:
            bad = not np.all((a == 0) | (a == 1))
        if bad:
            raise ValueError(f"actions must be 0 or 1, got {a[(a != 0) & (a != 1)][:5]}")
        return a.astype(np.int64, copy=False)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        a = self._actions(actions)
        resetting = self._autoreset
        if resetting.any():
            stepped = ~resetting  # before _reset_rows, which clears self._autoreset
            rows = np.flatnonzero(stepped)
            out = self._core.step(a, rows) if rows.size else None
            back = np.flatnonzero(resetting).tolist()
            self._reset_rows(back, [None] * len(back))
            self._elapsed += stepped
        else:  # every row steps (the common case: no mask to build or apply)
            out = self._core.step(a)
            stepped = self._all_stepped
            self._elapsed += 1
        obs = self._core.observe()
        if out is None:
            z = np.zeros(self.num_envs)
            f = np.zeros(self.num_envs, dtype=bool)
            return obs, z, f, f.copy(), {}
        own = self._own
        terminated = np.asarray(out.terminated, dtype=bool) if own else \
            np.array(out.terminated, dtype=bool)
        truncated = self._elapsed >= self.max_episode_steps
        if stepped is not self._all_stepped:
            terminated = terminated & stepped
            truncated &= stepped
        self._autoreset = terminated | truncated
        return (obs, out.reward if own else np.array(out.reward), terminated, truncated,
                self._infos(out, stepped, terminated))

    def step_same_step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                    np.ndarray, np.ndarray, dict[str, Any]]:
        """Step with SAME_STEP autoreset: rows that end are reset at once.

        Returns ``(obs, rewards, terminated, truncated, final_obs, infos)``; ``obs`` holds the
        first observation of the new episode in rows that ended, ``final_obs`` their last
        observation (other rows of ``final_obs`` are unspecified).
        """
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        if self._autoreset.any():  # left over from step(): finish those resets first
            back = np.flatnonzero(self._autoreset).tolist()
            self._reset_rows(back, [None] * len(back))
        a = self._actions(actions)
        out = self._core.step(a)
        self._elapsed += 1
        obs = self._core.observe()
        terminated = np.asarray(out.terminated, dtype=bool) if self._own else \
            np.array(out.terminated, dtype=bool)
        truncated = self._elapsed >= self.max_episode_steps
        done = terminated | truncated
        infos = self._infos(out, self._all_stepped, terminated)
        final = obs
        if done.any():
            final = obs.copy()
            back = np.flatnonzero(done).tolist()
            self._reset_rows(back, [None] * len(back))
            obs = self._core.observe()
        return (obs, out.reward if self._own else np.array(out.reward), terminated, truncated,
                final, infos)

    def _infos(self, out: StepOut, stepped: np.ndarray, terminated: np.ndarray) -> dict[str, Any]:
        c = self._core
        if stepped is self._all_stepped:
            m = stepped  # read-only already
        else:
            m = stepped.copy()
            m.flags.writeable = False  # one read-only mask for every key
        own = self._own  # the core's arrays are ours: no copies
        terms = np.asarray(out.terms)
        cols = [terms[:, j] if own else terms[:, j].copy() for j in range(terms.shape[1])]
        norm = c.norm if out.norm is None else out.norm
        infos: dict[str, Any] = {
            self._applied_key: out.applied if own else out.applied.copy(),
            f"_{self._applied_key}": m,
            self._blocked_key: out.blocked if own else out.blocked.copy(),
            f"_{self._blocked_key}": m,
            "norm": norm if own else np.array(norm), "_norm": m,
            "reward_terms": {**dict(zip(out.term_names, cols)),
                             **{f"_{k}": m for k in out.term_names}},
            "_reward_terms": m,
        }
        if terminated.any():
            reasons = np.full(self.num_envs, "", dtype=object)
            for i in np.flatnonzero(terminated).tolist():
                reasons[i] = c.stop_reason[i]
            infos["termination_reason"] = reasons
            infos["_termination_reason"] = terminated.copy()
        return infos

    _applied_key = "jammed"
    _blocked_key = "budget_violation_blocked"

    def action_masks(self) -> np.ndarray:
        """(num_envs, 2) bool: ``[True, action 1 allowed]`` per row."""
        allowed = self._allowed()
        return np.stack([np.ones_like(allowed), allowed], axis=1)

    def _allowed(self) -> np.ndarray:
        return self._core.allowed_jam().copy()  # type: ignore[no-any-return]

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` frame per row (keep ``num_envs`` small when rendering)."""
        if self.render_mode is None:
            return None
        return tuple(trace_rgb(self._core.trace(i), f"{self._core.cfg.strategy} row {i}")
                     for i in range(self.num_envs))

    @property
    def rows(self) -> Any:
        """The env's rows on their engine (``engine_kind`` says which)."""
        return self._core


#: Engines of the attacker vector env: "auto" (without rendering: compiled where it applies,
#: else batched where the strategy has a batched form, else the reference), "compiled"
#: (:class:`~swq_gym.envs.fused.FusedAttackerRows`: S1-S4, the scalar env's default),
#: "batched" (:class:`~swq_gym.envs.batched.BatchedAttackerRows`: S1-S4), "reference" (one
#: reference closed loop per row, the scalar env's ``engine="reference"``).
VECTOR_ENGINES = ("auto", "compiled", "batched", "reference")


class SwqAttackerVectorEnv(_SwqVectorEnv):
    """``num_envs`` attacker envs (:class:`~swq_gym.envs.attacker.SwqAttackerEnv`) in one
    batch; the same keyword arguments, plus ``max_episode_steps``, ``engine`` (:data:`VECTOR_ENGINES`; a
    row of the default, the fused engine for S1-S4, is bit for bit the scalar env with the
    same seed, whose default core is the same) and ``exact`` (``engine="batched"`` only: BLAS-exact
    products, default True, trajectories bit for bit those of ``engine="reference"`` scalar envs;
    False:
    grouped products, equal to rounding) and ``threads`` (the fused engine only: ``"auto"``, the
    default, steps contiguous row ranges on the usable CPUs, at least
    :data:`~swq_gym.engines.threads.MIN_ROWS_PER_THREAD` rows each, so one thread below 1024 rows;
    or a number; rows are independent, so trajectories do not depend on it, bit for bit).
    Infos are Gymnasium vector
    infos (arrays with ``_key`` masks): ``jammed``, ``budget_violation_blocked``, ``norm``,
    ``reward_terms``, ``termination_reason``. :meth:`action_masks` is ``(num_envs, 2)``.

    >>> import gymnasium as gym, swq_gym
    >>> envs = gym.make_vec("SwqDoS-Strategy1-v0", num_envs=8,
    ...                     vectorization_mode="vector_entry_point")
    >>> obs, info = envs.reset(seed=0)
    >>> obs.shape
    (8, 17)
    """

    def __init__(self, num_envs: int = 1, strategy: str = "S1",
                 max_episode_steps: int | None = None, render_mode: str | None = None,
                 engine: str = "auto", exact: bool = True, threads: int | str = "auto",
                 **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise OptionError(f"num_envs must be a positive integer, got {num_envs!r}")
        core = engine_name(engine, VECTOR_ENGINES)
        n_threads = resolve_threads(threads, int(num_envs))
        if not isinstance(exact, bool):
            raise OptionError(f"exact must be True or False, got {exact!r}")
        kwargs.pop("render_path", None)
        kwargs.pop("verbose_info", None)
        self.cfg, self.opts = attacker_setup(strategy, **kwargs)
        batched = law_family(self.cfg.strategy) in BATCHED and not self.cfg.engine_fallback
        if core == "batched" and not batched:
            why = self.cfg.engine_fallback or \
                f"strategy {self.cfg.strategy} has no batched core"
            raise OptionError(f"engine='batched': {why} (batched: {BATCHED}); use "
                              "engine='reference' or 'auto'")
        if core == "batched" and render_mode is not None:
            raise OptionError("engine='batched' keeps no per-instant history, so it cannot "
                              "render; use engine='reference' (or 'auto') with render_mode")
        kind = choose_fused(self.cfg, core, render_mode) if core in ("auto", "compiled") \
            else ""
        if not kind:  # robustness options run on the rows engine only (batched: an error)
            use_batch = batched and render_mode is None and core != "reference" and \
                (core == "batched" or not robustness_unsupported(self.cfg))
            kind = "batched" if use_batch else "reference"
        self.engine_kind = kind
        B = int(num_envs)
        if kind != "compiled" and n_threads > 1 and threads != "auto":
            raise OptionError(f"threads={threads}: only the fused engine (S1-S4, without "
                              f"rendering) steps rows on several threads; this env runs the "
                              f"{kind} core, so use threads=1 or 'auto'")
        self._core: Any = FusedAttackerRows(self.cfg, B, self.opts, n_threads) \
            if kind == "compiled" else \
            BatchedAttackerRows(self.cfg, B, self.opts, exact=exact) if kind == "batched" else \
            AttackerRows(self.cfg, B, self.opts)
        self._setup(self._core, int(num_envs), max_episode_steps, render_mode)


#: Engines of the defender vector env: "auto" (the compiled engine where it applies, else the
#: batched one where it applies, else the reference), "compiled"
#: (:class:`~swq_gym.envs.fused_defender.FusedDefenderRows`: every strategy and budget of the
#: fused attacker, the scripted attackers but "search", no robustness options, no rendering; the
#: scalar env's default), "batched" (:class:`~swq_gym.envs.batched_defender.BatchedDefenderRows`:
#: every strategy, the scripted attackers but "search", no robustness options, no rendering),
#: "reference" (one reference closed loop and its twin per row, the scalar env's
#: ``engine="reference"``).
DEFENDER_ENGINES = ("auto", "compiled", "batched", "reference")


class SwqDefenderVectorEnv(_SwqVectorEnv):
    """``num_envs`` defender envs (:class:`~swq_gym.envs.defender.SwqDefenderEnv`) in one
    batch; the same keyword arguments, plus ``max_episode_steps``, ``engine``
    (:data:`DEFENDER_ENGINES`; the default ``"auto"`` runs the fused engine,
    :mod:`swq_gym.envs.fused_defender`, and where it does not apply the batched one,
    :mod:`swq_gym.envs.batched_defender`, unless the env has a robustness option, renders, or
    faces the ``"search"`` attacker, a trained model or an opponent object without
    ``batchable = True``: those run on the rows engine; ``engine_kind`` says which), ``exact``
    (the batched engine: BLAS-exact products, default True, trajectories and observations bit
    for bit those of the rows engine, rewards too but ``reward="quadratic"``'s, to 1e-12; False:
    grouped products, equal to rounding) and ``threads`` (the fused engine only, as the attacker
    vector env's). A row of the fused engine is bit for bit the scalar env with the same seed,
    whose default engine is the same. Infos: ``switched``, ``switch_blocked``, ``norm``,
    ``reward_terms``, ``termination_reason``.

    >>> import gymnasium as gym, swq_gym
    >>> envs = gym.make_vec("SwqDoSDefender-Strategy1-v0", num_envs=8,
    ...                     vectorization_mode="vector_entry_point")
    >>> envs.unwrapped.engine_kind
    'compiled'
    """

    _applied_key = "switched"
    _blocked_key = "switch_blocked"

    def __init__(self, num_envs: int = 1, strategy: str = "S1",
                 max_episode_steps: int | None = None, render_mode: str | None = None,
                 engine: str = "auto", exact: bool = True, threads: int | str = "auto",
                 **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise OptionError(f"num_envs must be a positive integer, got {num_envs!r}")
        core = engine_name(engine, DEFENDER_ENGINES)
        n_threads = resolve_threads(threads, int(num_envs))
        if not isinstance(exact, bool):
            raise OptionError(f"exact must be True or False, got {exact!r}")
        kwargs.pop("render_path", None)
        kwargs.pop("verbose_info", None)
        self.cfg, self.opts, self.opponent = defender_setup(strategy, **kwargs)
        why_fused = fused_defender_unsupported(self.cfg, self.opponent, render_mode)
        if core == "compiled" and why_fused:
            raise OptionError(f"engine='compiled' cannot run {why_fused}; use engine='batched', "
                              "'reference' or 'auto'")
        why = batched_defender_unsupported(self.cfg, self.opponent, render_mode)
        if core == "batched" and why:
            raise OptionError(f"engine='batched' cannot run {why}; use engine='reference' or "
                              "'auto'")
        kind = "compiled" if core in ("auto", "compiled") and not why_fused else \
            "batched" if core in ("auto", "batched") and not why else "reference"
        self.engine_kind = kind
        B = int(num_envs)
        if kind != "compiled" and n_threads > 1 and threads != "auto":
            raise OptionError(f"threads={threads}: only the fused engine steps rows on several "
                              f"threads; this env runs the {kind} engine, so use threads=1 or "
                              "'auto'")
        self._core: Any = FusedDefenderRows(self.cfg, B, self.opts, self.opponent, n_threads) \
            if kind == "compiled" else \
            BatchedDefenderRows(self.cfg, B, self.opts, self.opponent, exact=exact) \
            if kind == "batched" else DefenderRows(self.cfg, B, self.opts, self.opponent)
        if isinstance(self.opponent, ModelAttacker):
            self.opponent.bind(self._core)
        self._setup(self._core, int(num_envs), max_episode_steps, render_mode)

    def _allowed(self) -> np.ndarray:
        return self._core.switch_allowed().copy()  # type: ignore[no-any-return]


__all__ = ["DEFENDER_ENGINES", "RENDER_MODES", "SwqAttackerVectorEnv", "SwqDefenderVectorEnv"]
