"""The fused engine's Strategy 4 (swq_gym/engines/kernels.py ``s4_period``) against the reference.

As tests/test_fused_origin.py does for S2 and S3: the reference is the batched engine with exact
products (whose rows are bit for bit the scalar ClosedLoop, tests/test_batch_s4.py). States and
ranges agree to rounding; every discrete event - the budget, jams, blocked jams, the TT
Scenario / ET case of each period (the ET zoom-outs), deliveries, saturation, uniformity, the
premise flag, terminations and their reasons - must be the same.

Example B (the paper's S4 example) is open-loop unstable: once the digits agree, the two cores'
states differ by their rounding, which the plant grows (about 1e-9 of the state after 20-40
periods, O(1) after 90). S4-TT's ranges follow the clock whatever the state does, so its events
and ranges are compared over the whole run and its states over a short horizon
(``close_for``). S4-ET's zoom-out reads the state (``||x(t_{k+1})|| > varphi^2 E_k``), so a
rounding-level difference can eventually flip a trigger: its runs are ones where every event
agrees (checked: no trigger lies within the states' difference of its threshold), and its states
are compared over the short horizon too. Examples A and C (stable under these attacks, no
zoom-outs) compare the states over the whole run (n = 4: the 4-wide product loops).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym.engines import kernels
from swq_gym.envs.attacker import attacker_setup
from swq_gym.envs.batched import BatchedAttackerRows
from swq_gym.envs.fused import FusedAttackerRows, fused_unsupported
from swq_gym.errors import OptionError
from swq_gym.features import log_norm
from swq_gym.strategies.s4 import tt_jumps
from swq_gym.timing import SwitchingSignal


def _run_pair(strategy: str, B: int = 12, steps: int = 150, seed: int = 1,
              p_jam: float = 0.5, close_for: int | None = None, lockstep: bool = False,
              **kw: Any) -> tuple[Any, Any, Counter]:
    """Step the fused and the reference engine with the same seeds and actions (``close_for``:
    compare states, rewards and observations free-running over the first that many periods,
    then in lockstep; ``lockstep``: from the start): in lockstep, after each period the states
    are compared and the reference's ``x(t_{k+1})`` handed to the fused rows, so that each
    period starts from the same state and the open-loop growth of rounding cannot flip a
    state-dependent event (an S4-ET trigger, a saturation): every other piece of row state -
    ranges, rings, zoom-out and delivery instants, the budget, the plan - stays the kernel's
    own); returns
    both and what the episodes reached: ``case<c>`` (TT: the Scenario 1-4; ET: 1, 2 = zoom-out,
    3), ``jump`` (TT periods with a varphi_5 jump), ``rebuild`` (S4-ET decoder rebuilds in the
    reference), ``inside`` / ``at`` (periods with a switch inside / at ``t_k``), ``blocked``,
    ``premise`` (rows whose premise broke), ``stop``."""
    cfg, opts = attacker_setup(strategy, **kw)
    ref, fu = BatchedAttackerRows(cfg, B, opts), FusedAttackerRows(cfg, B, opts)
    ref.reset_rows(list(range(B)), [np.random.default_rng(s) for s in range(B)])
    fu.reset_rows(list(range(B)), [np.random.default_rng(s) for s in range(B)])
    assert np.array_equal(ref.observe(), fu.observe())
    seen: Counter = Counter()
    loop = ref.loop
    if loop.et:
        rebuild = loop._et_rebuild

        def counting(R: np.ndarray, *args: Any) -> Any:  # the reference's rebuilds
            seen["rebuild"] += len(R)
            return rebuild(R, *args)

        loop._et_rebuild = counting
    rng = np.random.default_rng(seed)
    worst, K = 0.0, 0
    for k in range(steps):
        act = (rng.random(B) < p_jam).astype(np.int64)
        assert np.array_equal(ref.allowed_jam(), fu.allowed_jam()), k
        if not loop.et:
            seen["jump"] += int(np.count_nonzero(tt_jumps(loop.k, loop.tau, loop.c.tau_d) > 0))
        a, b = ref.step(act), fu.step(act)
        K = k + 1
        assert np.array_equal(a.applied, b.applied) and np.array_equal(a.blocked, b.blocked), k
        assert np.array_equal(np.array(a.terminated), b.terminated), k
        assert np.array_equal(loop.case, fu.I[:, kernels.CASE]), k
        for name, col in (("delivered", kernels.DELIVERED), ("saturated", kernels.SAT),
                          ("uniform", kernels.UNIFORM), ("premise_ok", kernels.PREMISE)):
            assert np.array_equal(getattr(loop, name), fu.I[:, col] == 1), (k, name)
        if loop.et:
            assert np.array_equal(loop.enc_zoom_at, fu.I[:, kernels.ENC_ZOOM_AT]), k
            assert np.array_equal(loop.dec_last_delivery, fu.I[:, kernels.DEC_LAST_DELIVERY]), k
            assert np.array_equal(loop.dec_last_switch, fu.I[:, kernels.DEC_LAST_SWITCH]), k
            np.testing.assert_allclose(fu.HIST[:, :, kernels.H_DEC_RANGE], loop.hist_range,
                                       rtol=1e-9)  # the rebuilt ring, not only E^d_k
        seen.update(f"case{c}" for c in fu.I[:, kernels.CASE].tolist())
        seen["blocked"] += int(np.count_nonzero(b.blocked))
        np.testing.assert_allclose(fu.enc_range, loop.enc_range, rtol=1e-9)
        np.testing.assert_allclose(fu.dec_range, loop.dec_range, rtol=1e-9)
        if close_for is None or k < close_for:
            x_ref, x = loop.x.T, fu.x
            scale = np.maximum(np.abs(x_ref).max(axis=1, keepdims=True), 1e-300)
            worst = max(worst, float((np.abs(x - x_ref) / scale).max()))
            np.testing.assert_allclose(b.reward, a.reward, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(fu.observe(), ref.observe(), rtol=1e-5, atol=1e-5)
        if lockstep or (close_for is not None and k + 1 >= close_for):
            x_ref = loop.x.T
            scale = np.maximum(np.abs(x_ref).max(axis=1, keepdims=True), 1e-300)
            assert float((np.abs(fu.x - x_ref) / scale).max()) < 1e-9, k
            fu.F[:, : loop.n] = x_ref
            base = kernels.env_base(loop.n)  # and the norm the next growth reward starts from
            fu.F[:, base + kernels.E_NORM] = loop.norm
            fu.F[:, base + kernels.E_LOGN] = [log_norm(v) for v in loop.norm.tolist()]
        if np.array(a.terminated).any():
            assert [ref.stop_reason[i] for i in np.flatnonzero(a.terminated)] == \
                [fu.stop_reason[i] for i in np.flatnonzero(b.terminated)]
            seen["stop"] += 1
            break
    assert worst < 1e-9
    seen["premise"] = int(np.count_nonzero(~loop.premise_ok))
    for i in range(B):
        for _, inside, at in fu.periods(i, K):
            seen["inside"] += bool(inside)
            seen["at"] += at
    return ref, fu, seen


#: strategy options that change the S4 laws' constants (strategies/__init__.py, s4.py);
#: ``tau_d = 0.05`` is two virtual switching instants per period (the jump loop runs twice)
S4_OPTIONS = [{}, {"constants": "paper"}, {"n_min": 6, "n_max": 3}, {"tau_d": 0.75},
              {"tau_d": 0.05}]


@pytest.mark.parametrize("options", S4_OPTIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in
                                                                        o.items()) or "default")
def test_s4_tt_rows_equal_the_reference(options: dict) -> None:
    """The paper's setting (Example B, the intermittent budget, Corollary 1 grid switching) and
    with no budget: every Scenario of thm_time, the varphi_5 jumps, blocked jams."""
    _, _, seen = _run_pair("S4-TT", steps=150, close_for=20, p_jam=0.7,
                           strategy_options=options)
    assert {"case1", "case2", "case3", "case4"} <= set(seen)
    assert seen["jump"] > 0 and seen["blocked"] > 0 and seen["at"] > 0
    _run_pair("S4-TT", steps=150, close_for=20, budget="none", strategy_options=options)


@pytest.mark.parametrize("options", S4_OPTIONS[:4], ids=lambda o: ",".join(
    f"{k}={v}" for k, v in o.items()) or "default")
def test_s4_et_rows_equal_the_reference(options: dict) -> None:
    """Zoom-outs (case 2), switching instants (case 1), the decoder's rebuilds from its ring,
    under the paper's budget and under none."""
    _, _, seen = _run_pair("S4-ET", steps=200, close_for=20, p_jam=0.8, lockstep=True,
                           strategy_options=options)
    assert seen["blocked"] > 0
    _, _, seen2 = _run_pair("S4-ET", steps=200, close_for=20, budget="none", p_jam=0.8,
                            lockstep=True, strategy_options=options)
    _run_pair("S4-ET", steps=60, close_for=20, p_jam=0.8, strategy_options=options)
    both = seen + seen2
    assert {"case1", "case2", "case3"} <= set(both)
    assert both["rebuild"] > 0


@pytest.mark.parametrize("system", ["A", "C"])
@pytest.mark.parametrize("strategy", ["S4-TT", "S4-ET"])
def test_rows_equal_the_reference_on_examples_a_and_c(strategy: str, system: str) -> None:
    """Other state dimensions (C: n = 4) and stable plants: the states over the whole run."""
    _, _, seen = _run_pair(strategy, system=system, N=5, tau_d=1.0, budget="none", steps=200)
    assert seen["at"] > 0


def test_switches_at_sampling_instants() -> None:
    """A given signal on the grid (S4's envs accept no other: Assumption "Switching instants
    constraint"): S4-ET's case 1 at switching instants, its switch ring; S4-TT ignores them."""
    tau = 0.1
    sig = SwitchingSignal(0, tau * np.array([3.0, 4.0, 9.0, 20.0, 21.0, 31.0, 45.0, 60.0]),
                          np.array([1, 0, 1, 0, 1, 0, 1, 0]))
    for strategy in ("S4-TT", "S4-ET"):
        _, _, seen = _run_pair(strategy, B=8, steps=80, close_for=20, switching=sig,
                               budget="none", p_jam=0.6, lockstep=True)
        assert seen["at"] > 0 and seen["inside"] == 0
        if strategy == "S4-ET":
            assert seen["case1"] > 8  # k = 0 and the switching instants


@pytest.mark.parametrize("strategy", ["S4-TT", "S4-ET"])
def test_switches_inside_periods_break_the_premise(strategy: str) -> None:
    """Switches inside periods (the envs refuse them for S4; handed to both cores' plans here
    past that check): the split passive flows and the premise flag, as the reference's."""
    import dataclasses

    tau = 0.1
    sig = SwitchingSignal(0, np.array([tau * 7 + 0.013, tau * 7 + 0.031, tau * 9, tau * 19 + 0.04,
                                       tau * 20, tau * 31 + 0.02, tau * 45, tau * 60 + 1e-12]),
                          np.array([1, 0, 1, 0, 1, 0, 1, 0]))
    cfg, opts = attacker_setup(strategy, budget="none")
    opts = dataclasses.replace(opts, switching=sig)
    B = 6
    ref, fu = BatchedAttackerRows(cfg, B, opts), FusedAttackerRows(cfg, B, opts)
    ref.reset_rows(list(range(B)), [np.random.default_rng(s) for s in range(B)])
    fu.reset_rows(list(range(B)), [np.random.default_rng(s) for s in range(B)])
    rng = np.random.default_rng(2)
    for k in range(70):
        act = (rng.random(B) < 0.5).astype(np.int64)
        a, b = ref.step(act), fu.step(act)
        loop = ref.loop
        assert np.array_equal(a.applied, b.applied) and np.array_equal(loop.case,
                                                                      fu.I[:, kernels.CASE])
        assert np.array_equal(loop.premise_ok, fu.I[:, kernels.PREMISE] == 1), k
        np.testing.assert_allclose(fu.x, loop.x.T, rtol=1e-9, atol=1e-300)
        fu.F[:, : loop.n] = loop.x.T  # lockstep (see _run_pair)
        if np.array(a.terminated).any():
            break
    assert not loop.premise_ok.any()
    assert sum(bool(ins) for _, ins, _ in fu.periods(0, k + 1)) == 3  # periods 7, 19, 31


@pytest.mark.parametrize("strategy", ["S4-TT", "S4-ET"])
def test_channel_obs_quadratic_reward_and_terminations(strategy: str) -> None:
    _run_pair(strategy, steps=150, close_for=20, obs="channel", reward="quadratic", p_jam=0.8)
    _, fu, seen = _run_pair(strategy, budget="none", divergence_threshold=1.5, p_jam=0.9)
    assert seen["stop"] and any(r.startswith("diverged") for r in fu.stop_reason)
    _, fu, seen = _run_pair(strategy, budget="none", steps=200, close_for=20)  # the default
    assert seen["stop"] and any(r.startswith("diverged") for r in fu.stop_reason)  # threshold


@pytest.mark.parametrize("strategy", ["S4-TT", "S4-ET"])
def test_rows_do_not_depend_on_the_batch(strategy: str) -> None:
    """Row i of a batch of 6 is bit for bit a batch of one with the same seed and actions."""
    cfg, opts = attacker_setup(strategy, budget="none")
    big = FusedAttackerRows(cfg, 6, opts)
    big.reset_rows(list(range(6)), [np.random.default_rng(s) for s in range(6)])
    one = FusedAttackerRows(cfg, 1, opts)
    one.reset_rows([0], [np.random.default_rng(4)])
    acts = np.random.default_rng(0).integers(0, 2, size=(150, 6))
    for t in range(150):
        big.step(acts[t])
        one.step(acts[t, 4:5])
        assert np.array_equal(big.F[4], one.F[0]) and np.array_equal(big.obs[4], one.obs[0])
        assert np.array_equal(big.HIST[:, 4], one.HIST[:, 0], equal_nan=True)
        if big.stopped.any():
            break


def test_as_printed_et_decoder_stays_on_the_batched_core() -> None:
    """et_decoder='as-printed' (per row, the C library's powers) is not fused: named by
    fused_unsupported, an error for engine='compiled', and 'auto' falls back."""
    cfg, _ = attacker_setup("S4-ET", strategy_options={"et_decoder": "as-printed"})
    assert "as-printed" in fused_unsupported(cfg)
    env_id = "SwqDoS-Strategy4ET-v0"
    kw = {"strategy_options": {"et_decoder": "as-printed"}}
    assert gym.make(env_id, **kw).unwrapped.engine_kind == "reference"
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", **kw)
    assert vec.unwrapped.engine_kind == "batched"
    with pytest.raises(OptionError, match="as-printed"):
        gym.make(env_id, engine="compiled", **kw)


@pytest.mark.parametrize("env_id", ["SwqDoS-Strategy4TT-v0", "SwqDoS-Strategy4ET-v0"])
def test_envs_default_to_the_fused_core(env_id: str) -> None:
    """Scalar and vector: "auto" is the compiled engine; "reference" / "batched" still select the
    others;
    the scalar fused env follows the reference rows env (same seed and actions) to rounding,
    and its trace replays the episode on the reference engine."""
    fused, rows = gym.make(env_id), gym.make(env_id, engine="reference")
    assert fused.unwrapped.engine_kind == "compiled" and rows.unwrapped.engine_kind == "reference"

    def vec(**kw: Any) -> Any:
        return gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", **kw)

    assert vec().unwrapped.engine_kind == "compiled"
    assert vec(engine="batched").unwrapped.engine_kind == "batched"
    assert vec(engine="reference").unwrapped.engine_kind == "reference"
    o1, _ = fused.reset(seed=3)
    o2, _ = rows.reset(seed=3)
    np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-5)
    rng = np.random.default_rng(0)
    for t in range(20):  # Example B: the states agree to 1e-9 for about 20 periods
        a = int(rng.random() < 0.5)
        o1, r1, te1, tr1, i1 = fused.step(a)
        o2, r2, te2, tr2, i2 = rows.step(a)
        assert (te1, tr1, i1["jammed"], i1["budget_violation_blocked"]) == \
            (te2, tr2, i2["jammed"], i2["budget_violation_blocked"]), t
        np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(r1, r2, rtol=1e-9, atol=1e-9)
        if te1 or tr1:
            break
    tr = fused.unwrapped.trace()
    assert tr.n_steps == t + 1
    np.testing.assert_allclose(tr.enc_range[: t + 1], rows.unwrapped.trace().enc_range[: t + 1],
                               rtol=1e-9)


def test_s4_et_rebuild_past_the_ring_stops_the_row(monkeypatch: pytest.MonkeyPatch) -> None:
    """A rebuild reaching back more than the ring holds stops the row, with BatchLoop's reason
    (both cores made with a ring of 16 instants; long runs of lost packets after a zoom-out)."""
    import swq_gym.envs.batched as batched_mod
    import swq_gym.envs.fused as fused_mod

    made = batched_mod.make_batch_loop

    def short_ring(cfg: Any, rows: int, exact: bool) -> Any:
        from swq_gym.engines.batch import BatchLoop

        loop = made(cfg, rows, exact)
        return BatchLoop(cfg.system, cfg.strategy, cfg.N, batch=rows, x0=cfg.x0, E0=cfg.E0,
                         divergence_threshold=cfg.divergence_threshold,
                         initial_mode=cfg.initial_mode, exact=loop.exact, history=16,
                         **cfg.strategy_options)

    monkeypatch.setattr(batched_mod, "make_batch_loop", short_ring)
    monkeypatch.setattr(fused_mod, "make_batch_loop", short_ring)
    _, fu, seen = _run_pair("S4-ET", B=16, steps=150, close_for=20, budget="none", p_jam=0.9)
    assert fu.H == 16 and seen["stop"] and seen["rebuild"] > 0
    assert any(r.startswith("decoder history exhausted") and "S4-ET zoom-out rebuild" in r
               for r in fu.stop_reason)
