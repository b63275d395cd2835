"""The defender env: switch the plant toward a demanded mode while a DoS attacker jams."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..engines import engine_name
from ..errors import OptionError, check_kwargs
from ..model import SwitchedSystem
from ..timing import Budget
from ._pickling import PicklableEnvMixin
from .attacker import RENDER_MODES, SCALAR_ENGINES, check_action, check_render_mode, row_info
from .config import DIVERGENCE_THRESHOLD, LoopConfig, resolve_loop_config
from .fused_defender import FusedDefenderRows, fused_defender_unsupported
from .opponents import SCRIPTED_ATTACKERS, Opponent
from .options import OBS_PRESETS, DefenderOptions, defender_options
from .render import HumanRenderer, RenderedEnvMixin
from .rows import DefenderRows, attacker_obs

#: Algorithms a trained attacker model may be loaded with (``attacker_algo``).
MODEL_ALGOS = ("MaskablePPO", "PPO", "A2C", "DQN")


class ModelAttacker:
    """A trained SB3 attacker, loaded from the one ``path`` the user names.

    **Security:** SB3 ``.zip`` files contain pickles; loading one runs code from it. Load only
    files you trust. The model must have been trained on the attacker env of the same strategy
    and system with observation preset ``obs`` (checked by shape). It acts deterministically on
    the attacker's observation at ``t_k`` (before the defender's switch at ``t_k``); the budget
    is enforced on its actions like on any other attacker's.
    """

    def __init__(self, path: str | Path, algo: str = "MaskablePPO", obs: str = "channel",
                 state_scale: float = 1e-3) -> None:
        if algo not in MODEL_ALGOS:
            raise OptionError(f"attacker_algo must be one of {MODEL_ALGOS}, got {algo!r}")
        if obs not in OBS_PRESETS:
            raise OptionError(f"attacker_obs must be one of {OBS_PRESETS}, got {obs!r}")
        self.path = Path(path)
        if not self.path.is_file():
            raise OptionError(f"attacker model file {str(self.path)!r} does not exist")
        self.algo, self.obs, self.state_scale = algo, obs, state_scale
        self._model: Any = None
        self._features: Any = None
        self._core_id = -1

    def _load(self) -> Any:
        algo: Any
        if self.algo == "MaskablePPO":
            from sb3_contrib import MaskablePPO

            algo = MaskablePPO
        else:
            import stable_baselines3

            algo = getattr(stable_baselines3, self.algo)
        return algo.load(str(self.path), device="cpu")

    def bind(self, core: Any) -> None:
        """Load the model and check its observation space against this core's features."""
        if self._model is None:
            self._model = self._load()
        fn = attacker_obs(core, self.obs, self.state_scale)
        feats = fn.features
        shape = getattr(self._model.observation_space, "shape", None)
        if shape != (feats.size,):
            raise OptionError(
                f"attacker model {str(self.path)!r} expects observations of shape {shape}; the "
                f"{self.obs!r} attacker observation of strategy {core.cfg.strategy} on system "
                f"{core.cfg.system.name} has shape ({feats.size},)"
            )
        self._features, self._core_id = fn, id(core)

    def act(self, core: DefenderRows, rows: np.ndarray) -> np.ndarray:
        if self._model is None or self._core_id != id(core):
            self.bind(core)
        obs = np.array([self._features(i) for i in range(core.B)], dtype=np.float32)
        if self.algo == "MaskablePPO":
            allowed = core.allowed_jam()
            masks = np.stack([np.ones_like(allowed), allowed], axis=1)
            action, _ = self._model.predict(obs, action_masks=masks, deterministic=True)
        else:
            action, _ = self._model.predict(obs, deterministic=True)
        return np.asarray(action).reshape(-1) == 1

    def __getstate__(self) -> dict[str, Any]:
        return {"path": self.path, "algo": self.algo, "obs": self.obs,
                "state_scale": self.state_scale, "_model": None, "_features": None,
                "_core_id": -1}


def make_opponent(attacker: str | Path | Opponent, attacker_kwargs: dict[str, Any] | None,
                  attacker_algo: str, attacker_obs: str) -> Opponent:
    """A scripted attacker by name (``SCRIPTED_ATTACKERS``), a model path, or an object with
    ``act(core, rows)``."""
    kw = dict(attacker_kwargs or {})
    if isinstance(attacker, str) and attacker in SCRIPTED_ATTACKERS:
        try:
            return SCRIPTED_ATTACKERS[attacker](**kw)  # type: ignore[no-any-return]
        except (TypeError, OptionError) as e:
            raise OptionError(f"attacker {attacker!r}: bad attacker_kwargs {kw}: {e}") from None
    if isinstance(attacker, (str, Path)):
        if kw:
            raise OptionError(f"attacker_kwargs {sorted(kw)} apply to scripted attackers only")
        if not str(attacker).endswith(".zip") and not Path(attacker).is_file():
            raise OptionError(f"attacker must be one of {sorted(SCRIPTED_ATTACKERS)} or the path "
                              f"of a trained SB3 model (.zip), got {str(attacker)!r}")
        return ModelAttacker(attacker, attacker_algo, attacker_obs)
    if hasattr(attacker, "act"):
        return attacker
    raise OptionError(f"attacker must be a name in {sorted(SCRIPTED_ATTACKERS)}, a model path or "
                      f"an object with act(core, rows), got {attacker!r}")


def defender_setup(
    strategy: str = "S1",
    *,
    system: str | SwitchedSystem | None = None,
    N: int | None = None,
    tau_d: float | None = None,
    t_end: float | None = None,
    budget: str | Budget | None = "paper",
    tau_D: float | None = None,
    T: float | None = None,
    n0: float | None = None,
    kappa: float | None = None,
    n_min: int | None = None,
    n_max: int | None = None,
    max_length: int | None = None,
    mission: Any = "random",
    mission_gap: Any = None,
    dwell_from_start: bool = True,
    attacker: Any = "random",
    attacker_kwargs: dict[str, Any] | None = None,
    attacker_algo: str = "MaskablePPO",
    attacker_obs: str = "channel",
    obs: str = "realistic",
    ack_history: int = 8,
    reward: str = "excess",
    state_weight: float = 2.0,
    lag_weight: float = 1.0,
    switch_cost: float = 0.0,
    saturation_penalty: float = 1.0,
    divergence_penalty: float = 100.0,
    Q: Any = None,
    cost_clip: float = 1e4,
    state_scale: float = 1e-3,
    x0: Any = None,
    E0: float | None = None,
    divergence_threshold: float = DIVERGENCE_THRESHOLD,
    initial_mode: int = 0,
    strategy_options: dict[str, Any] | None = None,
    mismatch: float = 0.0,
    disturbance: float = 0.0,
    noise: float = 0.0,
    range_floor: float = 0.0,
    **unknown: Any,
) -> tuple[LoopConfig, DefenderOptions, Opponent]:
    """Resolve and validate the defender env's keyword arguments (see :class:`SwqDefenderEnv`)."""
    check_kwargs("SwqDefenderEnv", unknown, set(DEFENDER_KWARGS))
    cfg = resolve_loop_config(
        strategy, system, N, tau_d, t_end, budget,
        {"tau_D": tau_D, "T": T, "n0": n0, "kappa": kappa, "n_min": n_min, "n_max": n_max,
         "max_length": max_length},
        x0, E0, divergence_threshold, initial_mode, strategy_options,
        mismatch=mismatch, disturbance=disturbance, noise=noise, range_floor=range_floor)
    opts = defender_options(cfg, mission, mission_gap, dwell_from_start, state_weight,
                            lag_weight, switch_cost, divergence_penalty, Q, cost_clip,
                            state_scale, obs=obs, ack_history=ack_history, reward=reward,
                            saturation_penalty=saturation_penalty)
    opponent = make_opponent(attacker, attacker_kwargs, attacker_algo, attacker_obs)
    return cfg, opts, opponent


DEFENDER_KWARGS = frozenset(p for p in inspect.signature(defender_setup).parameters
                            if p != "unknown") | {"render_mode", "render_path", "verbose_info",
                                                  "engine"}


class SwqDefenderEnv(PicklableEnvMixin, RenderedEnvMixin, gym.Env[np.ndarray, np.int64]):
    """
    ## Description

    The plant operator's side of the networked switched system of
    :class:`~swq_gym.envs.attacker.SwqAttackerEnv`. A mission profile demands a plant mode
    over time (seeded piecewise-constant demands, or given). At every sampling instant ``t_k``
    the agent either holds the current mode or switches the plant to the demanded mode (a switch
    exactly at ``t_k``, ``switch_at_tk=True`` in the core, so Corollary 1 and Strategy 4 hold
    by construction). Switches must keep the dwell time ``tau_d``. Meanwhile a DoS attacker
    (scripted, or a trained SB3 model) jams packets within the budget: a switch during an attack
    leaves the controller in the old mode (asynchrony; in Example A one cross-mode loop is
    unstable), so switching at the wrong time costs state, and holding costs lag.

    ## Action Space

    ``Discrete(2)``:

    | Num | Action |
    |-----|--------|
    | 0   | hold the current plant mode |
    | 1   | switch the plant to the demanded mode at ``t_k`` |

    :meth:`action_masks` returns ``[True, switch_allowed]``: switching is allowed when the
    dwell time since the last switch has passed (``t_k - t_s >= tau_d``; ``t = 0`` counts as a
    switch when ``dwell_from_start``) and the demanded mode differs from the plant's. A masked
    switch is replaced by "hold" and flagged: ``info["switch_blocked"] = True``.

    ## Observation Space

    ``Box(float32)``, fixed at construction (``env.unwrapped.feature_names``). ``obs=
    "realistic"`` (the default) holds only what the plant operator can see: its own channel's
    ACKs, the modes it set and is asked for, its dwell clock and the time (no plant state, no
    controller internals, no attacker state; ``H = ack_history``, default 8):

    | Index | Observation | Range |
    |-------|-------------|-------|
    | 0..H-1 | ``ack_t-H .. ack_t-1``: 1 if the packet of ``t_{k-j}`` was acknowledged (S1-S3 only) | {0, 1} |
    | next 1 | ``since_loss``: ``log1p(periods since the last lost packet) / log1p(K)``, 1 before any (S1-S3 only) | [0, 1] |
    | next 1 | ``since_ack``: the same for the last acknowledged packet (S1-S3 only) | [0, 1] |
    | next 1 | ``informed``: a packet was acknowledged since the last switch (S1-S3 only) | {0, 1} |
    | next m | plant mode one-hot (the mode the operator set) | {0, 1} |
    | next m | demanded mode one-hot | {0, 1} |
    | next 1 | ``since_switch``: time since the last switch / ``tau_d`` | [0, 10] |
    | next 1 | ``dwell_ok``: the dwell time has passed | {0, 1} |
    | last | ``time``: ``t_k / t_end`` (the mission's deadline is the horizon) | [0, 1] |

    Without ACK (S4, Network ii) the operator learns nothing of the channel and the first four
    rows are absent. ``obs="full"`` (the layout of swq-gym 0.1) adds what only a simulator
    knows:

    | Index | Observation | Range |
    |-------|-------------|-------|
    | 0..n-1 | ``sign(x_j) log1p(abs(x_j) / state_scale)`` at ``t_k`` | [-40, 40] |
    | next m | plant mode one-hot | {0, 1} |
    | next m | demanded mode one-hot | {0, 1} |
    | next m | controller mode one-hot (strategies with ACK only: S1-S3) | {0, 1} |
    | next 1 | time since the last switch / ``tau_d`` | [0, 10] |
    | next 1 | dwell time passed (a switch would be allowed by dwell) | {0, 1} |
    | next 1 | ACK: the last packet arrived (strategies with ACK only) | {0, 1} |
    | next 1 | ``log10(E^e_k) / 100`` (encoder range) | [-3.2, 3.2] |
    | last | ``t_k / t_end`` | [0, 1] |

    ## Rewards

    The sum of five terms per period ``[t_k, t_{k+1})`` (``info["reward_terms"]``):

    | term | value |
    |------|-------|
    | ``state`` | ``reward="excess"`` (default): ``-state_weight (g_k - g'_k)`` with ``g_k = log ||x(t_{k+1})|| - log ||x(t_k)||`` and ``g'_k`` the same growth of an attack-free twin of the loop, switched exactly like it (every packet delivered); ``"growth"``: ``-state_weight g_k``; ``"quadratic"``: ``-state_weight tau_s min(x(t_{k+1})' Q x(t_{k+1}), cost_clip)`` |
    | ``lag`` | ``-lag_weight tau_s`` if the plant's mode over the period differs from the mode demanded at ``t_k`` |
    | ``switch`` | ``-switch_cost`` if the plant switched at ``t_k`` |
    | ``saturation`` | ``-saturation_penalty`` if the quantizer saturated at the period's instant |
    | ``divergence`` | ``-divergence_penalty`` when the loop stops (termination) |

    Defaults: ``state_weight = 2`` (one e-fold of excess growth costs as much as 2 s of lag),
    ``lag_weight = 1`` (per second), ``switch_cost = 0``, ``saturation_penalty = 1``,
    ``divergence_penalty = 100``. Over an episode the excess state terms sum to ``-state_weight``
    times the damage ``log(||x(t_K)|| / ||x(t_0)||)`` in excess of the twin's: what the attack
    did given the operator's switches. The twin removes what the switches do to the attack-free
    loop (modes decay at different rates; the time of a switch shifts the transient), which the
    operator is not asked to optimise; the attack-free return is ``-lag_weight`` times the
    seconds of lag. Switching while the channel is jammed costs through ``state`` (the
    controller and the decoder stay in the old mode until a packet arrives, and the encoder
    widens its range), holding costs through ``lag``: neither "never switch" nor
    "switch as soon as allowed" is optimal against a jammer that targets switches
    (docs/defender.md).

    ## Starting State

    As the attacker env; the demand starts in ``initial_mode``.

    ## Episode End

    Terminated when the closed loop stops (divergence past ``divergence_threshold``, default
    1e8, or a quantizer range over/underflow), with ``info["termination_reason"]``; truncated by
    the ids' TimeLimit of ``t_end / tau_s`` steps (the entry point's, so ``t_end`` and ``system``
    set it; docs/guide/envs.md).

    ## Arguments

    The loop and budget arguments of the attacker env (``strategy``, ``system``, ``N``,
    ``tau_d``, ``t_end``, ``budget``, ``tau_D``, ``T``, ``n0``, ``kappa``, ``n_min``, ``n_max``,
    ``max_length``, ``x0``, ``E0``, ``divergence_threshold``, ``initial_mode``,
    ``strategy_options``, and the robustness options ``mismatch``, ``disturbance``, ``noise``,
    ``range_floor``: :mod:`swq_gym.robustness`, not in the paper), and:

    * ``mission``: ``"random"`` (demand changes after gaps uniform in ``mission_gap``,
      default ``(0.5 tau_d, 2 tau_d)`` seconds, to a random other mode), a ``SwitchingSignal``
      of demanded modes, or a per-instant integer sequence (held after its end).
    * ``dwell_from_start`` (True): the first switch also waits ``tau_d``.
    * ``attacker``: a scripted attacker of :data:`swq_gym.attackers.SCRIPTED`, with its
      defaults there (``attacker_kwargs`` override them): ``"random"`` (default; ``p_start``
      0.1, ``p_continue`` 0.8, drawn from the env's ``np_random``), ``"periodic"``
      (``period``, ``duration``, ``offset`` in periods; by default the budget's cycle),
      ``"max-duration-first"`` (alias ``"greedy"``: jam whenever allowed), ``"switch-aware"`` (``lead``: jam during asynchrony and the ``lead`` periods
      before the earliest next switch), ``"none"``, ``"search"``
      (the omniscient receding-horizon search, ``horizon`` (6), ``objective``, ``beam``:
      :class:`~swq_gym.envs.opponents.SearchAttack`; slow: it clones the loop at every
      decision), or the path of a
      trained SB3 model (``attacker_algo``: MaskablePPO, PPO, A2C, DQN; ``attacker_obs``: the
      preset it was trained with). **SB3 zip files contain pickles: load only files you trust.**
    * ``obs``: ``"realistic"`` (default) or ``"full"``; ``ack_history`` (8): the ACKs in the
      realistic observation.
    * ``reward``: the state term, ``"excess"`` (default), ``"growth"`` or ``"quadratic"``;
      ``state_weight``, ``lag_weight``, ``switch_cost``, ``saturation_penalty``,
      ``divergence_penalty`` (each >= 0), ``Q``, ``cost_clip`` (quadratic only),
      ``state_scale`` (the full observation's state scaling), ``render_mode``, ``render_path``.
    * ``engine``: ``"auto"`` (default: ``"compiled"`` where it applies, else ``"reference"``),
      ``"compiled"`` (switch, opponent, budget, the period of the loop and of its twin, reward and
      observation in one compiled call, equal to the reference to rounding: every strategy and
      budget of the attacker env's fused engine, the scripted attackers but ``"search"``, no
      robustness options, no rendering; :mod:`swq_gym.envs.fused_defender`), ``"reference"`` (the
      reference :class:`~swq_gym.loop.ClosedLoop` and its twin). ``env.unwrapped.engine_kind``
      says which one runs.
    * ``verbose_info`` (False): infos hold ``switched``, ``switch_blocked``, ``jammed``,
      ``reward_terms`` (and ``termination_reason``); True adds the loop's state as in the
      attacker env, and ``demanded_mode``.

    An unknown keyword is an ``OptionError`` naming it.

    ## Version History

    * v0: initial version (swq-gym 0.1); the realistic observation, the ``excess`` reward and
      the ``saturation`` term became the defaults later in v0 (``obs="full"``,
      ``reward="quadratic"``, ``state_weight=1``, ``saturation_penalty=0`` restore the old
      env).

    ## Example

    >>> import gymnasium as gym
    >>> import swq_gym
    >>> env = gym.make("SwqDoSDefender-Strategy1-v0", attacker="greedy")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(0)
    >>> sorted(info["reward_terms"])
    ['divergence', 'lag', 'saturation', 'state', 'switch']
    """

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 4}
    _role = "defender"

    def __init__(self, strategy: str = "S1", render_mode: str | None = None,
                 render_path: str | None = None, verbose_info: bool = False,
                 engine: str = "auto", **kwargs: Any) -> None:
        self.render_mode = check_render_mode(render_mode, RENDER_MODES)
        self.verbose_info = bool(verbose_info)
        engine = engine_name(engine, SCALAR_ENGINES)
        self.cfg, self.opts, self.opponent = defender_setup(strategy, **kwargs)
        why = fused_defender_unsupported(self.cfg, self.opponent, render_mode)
        if engine == "compiled" and why:
            raise OptionError(f"engine='compiled' cannot run {why}; use engine='auto' or "
                              "'reference'")
        self.engine_kind = "compiled" if engine in ("auto", "compiled") and not why else "reference"
        self._core: Any = FusedDefenderRows(self.cfg, 1, self.opts, self.opponent) \
            if self.engine_kind == "compiled" else \
            DefenderRows(self.cfg, 1, self.opts, self.opponent)
        if isinstance(self.opponent, ModelAttacker):
            self.opponent.bind(self._core)
        f = self._core.features
        self.feature_names: tuple[str, ...] = f.names
        self.observation_space = spaces.Box(f.low, f.high, dtype=np.float32)
        self.action_space = spaces.Discrete(2)
        self._act = np.zeros(1, dtype=np.int64)
        self._human = HumanRenderer(render_path) if render_mode == "human" else None

    @property
    def rows(self) -> Any:
        """The env's one row on its engine: :class:`~swq_gym.envs.fused_defender.FusedDefenderRows`
        (``engine_kind == "compiled"``) or :class:`~swq_gym.envs.rows.DefenderRows`
        (``"reference"``)."""
        return self._core

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise OptionError(f"reset options are not supported, got {sorted(options)}")
        self._core.reset_row(0, self.np_random)
        info = self._info(None)
        if self.render_mode == "human":
            self.render()
        return self._core.observe()[0], info

    def _info(self, out: Any) -> dict[str, Any]:
        c = self._core
        info = row_info(c, out, 0, self.verbose_info)
        if self.verbose_info:
            info["demanded_mode"] = c.demand[0]
        if out is not None:
            info["switched"] = bool(out.applied[0])
            info["switch_blocked"] = bool(out.blocked[0])
            info["jammed"] = not c.delivered[0]
        return info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = check_action(action)
        if self.engine_kind == "compiled":  # the fast path: Python scalars, no arrays
            c = self._core
            reward, terms, term, blocked, switched, jam = c.step_one(a)
            info: dict[str, Any] = {"reward_terms": dict(zip(c.term_names, terms))}
            if term:
                info["termination_reason"] = c.stop_reason[0]
            if self.verbose_info:
                info.update(row_info(c, None, 0, True))
                info["demanded_mode"] = int(c.demand[0])
            info["switched"] = switched
            info["switch_blocked"] = blocked
            info["jammed"] = jam
            return c.obs[0].copy(), reward, term, False, info
        self._act[0] = a
        out = self._core.step(self._act)
        info = self._info(out)
        if self.render_mode == "human":
            self.render()
        return self._core.observe()[0], out.reward[0], out.terminated[0], False, info

    def action_masks(self) -> np.ndarray:
        """``[True, switch_allowed]`` (dwell time kept and a different mode demanded)."""
        return np.array([True, bool(self._core.switch_allowed()[0])])


class DecisionPoints(gym.Wrapper[np.ndarray, np.int64, np.ndarray, np.int64]):
    """The defender env seen only at its decisions (a semi-Markov view for training).

    Between two instants where a switch is allowed (``action_masks()[1]``) the operator has
    nothing to decide: this wrapper holds the plant there and sums the rewards of those
    periods into the step that led to them, so an agent acts only where its action matters.
    ``reset`` holds until the first decision; the rewards before it are in
    ``info["reward_before_first_decision"]`` (no action could change them). A policy trained
    on the wrapped env is played on the env itself: where no switch is allowed the mask
    forces "hold" anyway, and where one is the observation is the same. Each wrapped step
    has ``info["periods"]``, the env periods it covered. Returns are undiscounted inside a
    step (the periods of one step share the agent's discount).
    """

    def _advance(self, obs: np.ndarray, reward: float, term: bool, trunc: bool,
                 info: dict[str, Any]) -> tuple[np.ndarray, float, bool, bool, dict[str, Any],
                                                int]:
        u = self.env.unwrapped
        periods = 0
        while not (term or trunc) and not u.action_masks()[1]:  # type: ignore[attr-defined]
            obs, r, term, trunc, info = self.env.step(np.int64(0))
            reward += float(r)
            periods += 1
        return obs, reward, term, trunc, info, periods

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        obs, before, term, trunc, info, _ = self._advance(obs, 0.0, False, False, info)
        while term or trunc:  # no decision in the whole episode (rare): the next episode
            obs, info = self.env.reset()
            obs, before, term, trunc, info, _ = self._advance(obs, 0.0, False, False, info)
        return obs, {**info, "reward_before_first_decision": before}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, r, term, trunc, info = self.env.step(action)
        obs, reward, term, trunc, info, periods = self._advance(obs, float(r), term, trunc,
                                                                info)
        return obs, reward, term, trunc, {**info, "periods": periods + 1}

    def action_masks(self) -> np.ndarray:
        """Both actions are allowed at a decision (MaskablePPO may drive the wrapper)."""
        return np.array([True, bool(self.env.unwrapped.action_masks()[1])])  # type: ignore
