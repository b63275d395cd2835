"""The DoS attacker env: jam the channel, period by period, within a budget."""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..engines import engine_name
from ..errors import OptionError, check_kwargs
from ..model import SwitchedSystem
from ..timing import Budget, SwitchingSignal
from ._pickling import PicklableEnvMixin
from .config import DIVERGENCE_THRESHOLD, LoopConfig, resolve_loop_config
from .fused import FusedAttackerRows, fused_unsupported
from .options import AttackerOptions, attacker_options
from .render import HumanRenderer, RenderedEnvMixin
from .rows import AttackerRows, StepOut

RENDER_MODES = ["rgb_array", "human"]


def attacker_setup(
    strategy: str = "S1",
    *,
    system: str | SwitchedSystem | None = None,
    N: int | None = None,
    tau_d: float | None = None,
    t_end: float | None = None,
    switching: str | SwitchingSignal | None = None,
    switching_spread: float = 0.5,
    budget: str | Budget | None = "paper",
    tau_D: float | None = None,
    T: float | None = None,
    n0: float | None = None,
    kappa: float | None = None,
    n_min: int | None = None,
    n_max: int | None = None,
    max_length: int | None = None,
    obs: str = "full",
    reward: str = "growth",
    saturation_bonus: float = 0.0,
    desync_bonus: float = 0.0,
    jam_cost: float = 0.0,
    divergence_bonus: float = 0.0,
    Q: Any = None,
    quadratic_clip: float = 1e6,
    state_scale: float = 1e-3,
    channel_history: int = 8,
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
) -> tuple[LoopConfig, AttackerOptions]:
    """Resolve and validate the attacker env's keyword arguments (see :class:`SwqAttackerEnv`)."""
    check_kwargs("SwqAttackerEnv", unknown, set(ATTACKER_KWARGS))
    cfg = resolve_loop_config(
        strategy, system, N, tau_d, t_end, budget,
        {"tau_D": tau_D, "T": T, "n0": n0, "kappa": kappa, "n_min": n_min, "n_max": n_max,
         "max_length": max_length},
        x0, E0, divergence_threshold, initial_mode, strategy_options,
        mismatch=mismatch, disturbance=disturbance, noise=noise, range_floor=range_floor)
    opts = attacker_options(cfg, switching, switching_spread, obs, reward, saturation_bonus,
                            desync_bonus, jam_cost, divergence_bonus, Q, quadratic_clip,
                            state_scale, channel_history)
    return cfg, opts


ATTACKER_KWARGS = frozenset(p for p in inspect.signature(attacker_setup).parameters
                            if p != "unknown") | {"render_mode", "render_path", "verbose_info",
                                                  "engine"}


def check_action(action: Any) -> int:
    """An action of Discrete(2) as a Python int, or a ValueError naming it."""
    try:
        a = int(action)
        ok = a == action and a in (0, 1)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"action must be 0 or 1 (Discrete(2)), got {action!r}")
    return a


def check_render_mode(render_mode: str | None, modes: list[str]) -> str | None:
    if render_mode is not None and render_mode not in modes:
        raise OptionError(f"render_mode must be None or one of {modes}, got {render_mode!r}")
    return render_mode


#: Engines of the scalar attacker env: "auto" (compiled where it applies, else the reference),
#: "compiled"
#: (:class:`~swq_gym.envs.fused.FusedAttackerRows`), "reference" (the reference
#: :class:`~swq_gym.loop.ClosedLoop`, bit for bit ``swq-gym simulate``).
SCALAR_ENGINES = ("auto", "compiled", "reference")


def choose_fused(cfg: Any, engine: str, render_mode: str | None) -> str:
    """``"compiled"`` or the fallback for ``engine="auto"``; an error for ``engine="compiled"``
    where it
    cannot run (:func:`~swq_gym.envs.fused.fused_unsupported`: other budgets, S4-ET's
    as-printed decoder, the robustness options, rendering)."""
    why = fused_unsupported(cfg)
    if engine == "compiled":
        if why:
            raise OptionError(f"engine='compiled' cannot run {why}; use engine='auto'")
        if render_mode is not None:
            raise OptionError("engine='compiled' keeps no per-instant history, so it cannot "
                              "render; "
                              "use engine='reference' (or 'auto') with render_mode")
        return "compiled"
    if engine == "auto" and not why and render_mode is None:
        return "compiled"
    return ""


def row_info(core: Any, out: StepOut | None, i: int, verbose: bool) -> dict[str, Any]:
    """Info of row ``i`` after a step (or a reset when ``out`` is None), Python-typed.

    Lean by default (SB3's DummyVecEnv deep-copies every info dict, every step): the reward
    terms and, at the end, the termination reason. ``verbose`` adds the loop's state.
    """
    info: dict[str, Any] = {}
    if out is not None:
        terms = out.terms[i]
        info["reward_terms"] = dict(zip(out.term_names, terms.tolist() if
                                        isinstance(terms, np.ndarray) else terms))
        if out.terminated[i]:
            info["termination_reason"] = core.stop_reason[i]
    if verbose:
        k = int(core.k[i])
        info.update({
            "k": k, "t": k * core.tau_s, "norm": float(core.norm[i]),
            "plant_mode": int(core.plant[i]), "controller_mode": int(core.ctrl[i]),
            "enc_range": float(core.enc_range[i]), "dec_range": float(core.dec_range[i]),
            "saturated": bool(core.saturated[i]), "desync": bool(core.desync[i]),
        })
        if core.budget_keys:
            info["budget"] = dict(zip(core.budget_keys, core.budget_row(i)))
    return info


class SwqAttackerEnv(PicklableEnvMixin, RenderedEnvMixin, gym.Env[np.ndarray, np.int64]):
    """
    ## Description

    A DoS attacker against a networked switched system with quantized feedback (R. Zhao et
    al., "Resilient Control for Networked Switched Systems With/Without ACK: An Active Quantized
    Framework"). A sampled switched linear plant (``swq_gym.systems``: Example A, the VTOL
    helicopter, by default) sends its quantized state every ``tau_s`` seconds through a network;
    the encoder and decoder zoom in and out by the chosen strategy's laws (S1, S1-cor, S2, S3,
    S4-TT, S4-ET). At every sampling instant ``t_k`` the agent decides whether to jam the period
    ``[t_k, t_{k+1})``: a jammed period loses the packet sent at ``t_k`` (and its ACK). The
    attacker must stay within a DoS budget (the paper's Assumptions DoSF/DoSD, the intermittent
    budget of Strategy 4, or Strategy 2's maximum DoS length), enforced with the budget's token
    buckets. The plant switches by a seeded law with dwell time ``tau_d`` (random instants for
    S1-S3, Corollary 1's sampling-instant rule for S1-cor and S4). One env step is one sampling
    period; the physics is :class:`swq_gym.loop.ClosedLoop` (exact matrix exponentials, no ODE
    solver).

    ## Action Space

    ``Discrete(2)``:

    | Num | Action |
    |-----|--------|
    | 0   | let packet ``k`` through |
    | 1   | jam period ``[t_k, t_{k+1})`` (packet ``k`` is lost) |

    :meth:`action_masks` returns ``[True, jam_allowed]`` (sb3-contrib's convention, for
    ``MaskablePPO``). A jam the budget does not allow is replaced by 0 and flagged:
    ``info["budget_violation_blocked"] = True``. It is never silently accepted.

    ## Observation Space

    ``Box(float32)``, fixed at construction; ``env.unwrapped.feature_names`` names the entries.
    ``obs="full"`` (omniscient, default), with ``n`` states and ``m`` modes:

    | Index | Observation | Range |
    |-------|-------------|-------|
    | 0..n-1 | ``sign(x_j) log1p(abs(x_j) / state_scale)`` at ``t_k`` | [-40, 40] |
    | next m | plant mode ``sigma(t_k)`` one-hot | {0, 1} |
    | next m | controller mode ``sigma-hat`` one-hot | {0, 1} |
    | next 2 | ``log10(E^e_k) / 100``, ``log10(E^d) / 100`` (encoder, decoder ranges) | [-3.2, 3.2] |
    | next b | remaining budget (``Budget.observe``: tokens / depth) | [0, 1] |
    | next 1 | time since the last switch / ``tau_d`` | [0, 10] |
    | next 4 | last period jammed; saturation and encoder/decoder desync at the last instant; ``t_k / t_end`` | [0, 1] |

    ``obs="channel"`` (an eavesdropper on the network; no state, no modes):

    | Index | Observation | Range |
    |-------|-------------|-------|
    | 0..H-1 | packet ``k-H+j`` delivered (1) or lost (0); 1 before ``t_0`` | {0, 1} |
    | H | ``log1p(periods since the last attack start) / log1p(K)``; 1 if none yet | [0, 1] |
    | next b | remaining budget | [0, 1] |
    | last | ``t_k / t_end`` | [0, 1] |

    ``H = channel_history``, ``K = t_end / tau_s``. Budget entries (``b`` of them):
    ``frequency_tokens``, ``duration_tokens`` (DoSF/DoSD), ``run_left``, ``sleep_left``
    (intermittent / maximum length). Every feature is clipped to its range and checked finite.

    ## Rewards

    ``reward="growth"`` (default): ``log ||x(t_{k+1})|| - log ||x(t_k)||`` (infinity norm), so
    the return is the log growth of the state over the episode. ``reward="quadratic"``:
    ``tau_s * min(x(t_{k+1})' Q x(t_{k+1}), quadratic_clip)`` (``Q`` defaults to the identity).
    Added to either: ``saturation_bonus`` when the quantizer saturated at the last instant,
    ``desync_bonus`` when encoder and decoder disagreed (range or centre) at a delivered instant
    (both genuine failures of a design), ``-jam_cost`` per jammed period, ``divergence_bonus``
    on a divergence. The terms are in ``info["reward_terms"]``.

    ## Starting State

    ``x0`` of the system (Example A: ``[-0.5, -1, 1, -0.5]``), ``E0 = ||x0||``, plant and
    controller in ``initial_mode``; a fresh switching signal is drawn from the reset seed.

    ## Episode End

    Terminated when the closed loop stops (``ClosedLoop.stop_reason``): ``||x(t_k)||`` beyond
    ``divergence_threshold`` (default 1e8) or non-finite, or the quantizer range over- or
    underflowing (``E > 1e300`` or ``E < 1e-290``, a numerical floor); the reason is in
    ``info["termination_reason"]``. Truncated by the ids' ``TimeLimit`` of ``t_end / tau_s``
    steps (600 for Example A, 200 for Example B), which the entry point sets from the env's own
    horizon: ``gym.make(..., t_end=20)`` or ``system=...`` set it; a ``max_episode_steps`` given
    to ``gym.make`` can only shorten it. The class itself has no limit: stepped past ``t_end``,
    the switching signal goes on chunk by chunk.

    ## Arguments

    ```python
    gym.make("SwqDoS-Strategy1-v0", obs="full", reward="growth", ...)
    ```

    * ``strategy``: ``"S1"``, ``"S1-cor"``, ``"S2"``, ``"S3"``, ``"S4-TT"``, ``"S4-ET"``.
    * ``system``: ``"A" | "B" | "C"`` or a ``SwitchedSystem`` (default: A for S1-S3, B for S4).
    * ``N``, ``tau_d``: quantization levels and dwell time (default: the paper's setting,
      ``swq_gym.paper.SETTINGS``); ``t_end`` (s): horizon for the normalised time.
    * ``switching``: ``"random"``, ``"corollary"``, ``"periodic"``, ``"none"`` or a
      ``SwitchingSignal``; ``switching_spread``: random gaps are ``tau_d (1 + U[0, spread])``.
    * ``budget="paper"`` (the paper's parameters, overridden or extended by the given ones),
      ``"given"`` (only the given ones), ``"none"`` (unconstrained) or a ``Budget``; parameters
      ``tau_D``, ``T``, ``n0``, ``kappa`` (DoSF/DoSD), ``n_min``, ``n_max`` (intermittent),
      ``max_length`` (Strategy 2, in periods).
    * ``obs``: ``"full"`` or ``"channel"``; ``channel_history``; ``state_scale`` (1e-3).
    * ``reward``: ``"growth"`` or ``"quadratic"``; ``Q``, ``quadratic_clip``,
      ``saturation_bonus``, ``desync_bonus``, ``jam_cost``, ``divergence_bonus``.
    * ``x0``, ``E0``, ``divergence_threshold``, ``initial_mode``, ``strategy_options`` (e.g.
      ``{"gamma1_factor": "proof"}``), ``render_mode``, ``render_path``.
    * ``mismatch``, ``disturbance``, ``noise``, ``range_floor`` (0: off): robustness options,
      not in the paper (:mod:`swq_gym.robustness`: a seeded relative perturbation of the
      plant's ``A_i``, ``B_i`` that the strategies do not know, a bounded jump of the state
      after each period, bounded noise on what the encoder measures, a floor under every
      quantizer range), drawn from children of the episode's generator. Any of them on: the
      env runs the reference rows engine (``engine="compiled"`` is then an error).
    * ``engine``: ``"auto"`` (default: ``"compiled"`` where it applies, else ``"reference"``),
      ``"compiled"`` (S1, S1-cor, S2, S3, S4-TT and S4-ET with the budgets of
      :func:`~swq_gym.envs.fused.budget_parts` or none, no rendering: budget,
      period, observation and reward in one compiled call, equal to the reference to rounding;
      :mod:`swq_gym.envs.fused`), ``"reference"`` (the reference :class:`~swq_gym.loop.ClosedLoop`,
      bit for bit ``swq-gym simulate``). ``env.unwrapped.engine_kind`` says which one runs.
    * ``verbose_info`` (False): infos hold ``jammed``, ``budget_violation_blocked``,
      ``reward_terms`` (and ``termination_reason``); True adds ``k``, ``t``, ``norm``, the
      modes, ``enc_range``, ``dec_range``, ``saturated``, ``desync`` and ``budget``. (Lean by
      default: SB3's DummyVecEnv deep-copies every info, every step.)

    An unknown keyword is an ``OptionError`` naming it.

    ## Version History

    * v0: initial version (swq-gym 0.1).

    ## Example

    >>> import gymnasium as gym
    >>> import swq_gym  # registers the ids
    >>> env = gym.make("SwqDoS-Strategy1-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype
    ((17,), dtype('float32'))
    >>> obs, reward, terminated, truncated, info = env.step(1)
    >>> info["jammed"], type(reward).__name__
    (True, 'float')
    """

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 4}
    _role = "attacker"

    def __init__(self, strategy: str = "S1", render_mode: str | None = None,
                 render_path: str | None = None, verbose_info: bool = False,
                 engine: str = "auto", **kwargs: Any) -> None:
        self.render_mode = check_render_mode(render_mode, RENDER_MODES)
        self.verbose_info = bool(verbose_info)
        engine = engine_name(engine, SCALAR_ENGINES)
        self.cfg, self.opts = attacker_setup(strategy, **kwargs)
        self.engine_kind = choose_fused(self.cfg, engine, render_mode) or "reference"
        self._core: Any = FusedAttackerRows(self.cfg, 1, self.opts) \
            if self.engine_kind == "compiled" else AttackerRows(self.cfg, 1, self.opts)
        f = self._core.features
        self.feature_names: tuple[str, ...] = f.names
        self.observation_space = spaces.Box(f.low, f.high, dtype=np.float32)
        self.action_space = spaces.Discrete(2)
        self._act = np.zeros(1, dtype=bool)
        self._human = HumanRenderer(render_path) if render_mode == "human" else None

    @property
    def rows(self) -> Any:
        """The env's one row on its engine: :class:`~swq_gym.envs.fused.FusedAttackerRows`
        (``engine_kind == "compiled"``) or :class:`~swq_gym.envs.rows.AttackerRows`
        (``"reference"``;
        its ``loops[0]`` is the :class:`ClosedLoop`)."""
        return self._core

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise OptionError(f"reset options are not supported, got {sorted(options)}")
        self._core.reset_row(0, self.np_random)
        info = row_info(self._core, None, 0, self.verbose_info)
        if self.render_mode == "human":
            self.render()
        return self._core.observe()[0], info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = check_action(action)
        if self.engine_kind == "compiled":  # the fast path: Python scalars, no arrays
            core = self._core
            reward, terms, term, blocked, jam = core.step_one(a)
            info: dict[str, Any] = {"reward_terms": dict(zip(core.term_names, terms))}
            if term:
                info["termination_reason"] = core.stop_reason[0]
            if self.verbose_info:
                info.update(row_info(core, None, 0, True))
            info["jammed"] = jam
            info["budget_violation_blocked"] = blocked
            return core.obs[0].copy(), reward, term, False, info
        self._act[0] = a == 1
        out = self._core.step(self._act)
        info = row_info(self._core, out, 0, self.verbose_info)
        info["jammed"] = bool(out.applied[0])
        info["budget_violation_blocked"] = bool(out.blocked[0])
        if self.render_mode == "human":
            self.render()
        return (self._core.observe()[0], float(out.reward[0]), bool(out.terminated[0]), False,
                info)

    def action_masks(self) -> np.ndarray:
        """``[True, jam_allowed]``: which actions keep the DoS budget (sb3-contrib convention)."""
        return np.array([True, bool(self._core.allowed_jam()[0])])
