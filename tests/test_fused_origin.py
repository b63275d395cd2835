"""The fused engine's Strategies 2 and 3 (swq_gym/engines/kernels.py ``origin_period``) against the reference.

As tests/test_fused.py does for S1: the reference is the batched engine with exact products, whose
rows are bit for bit the scalar ClosedLoop (tests/test_batch.py). The kernel's products are
plain loops and its split flows a table of scipy's expm times a Taylor series, so states and
ranges agree to rounding; every discrete event - the budget, jams, blocked jams, the encoder's
case, deliveries, saturation, uniformity, the premise flags, terminations and their reasons -
must be the same. The paper's pairs: S2 on Examples A and C, S3 on A, B and C
(docs/fidelity.md).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import swq_gym  # noqa: F401
from swq_gym.engines import kernels
from swq_gym.engines.batch import BatchLoop
from swq_gym.envs.attacker import attacker_setup
from swq_gym.envs.batched import BatchedAttackerRows, make_batch_loop
from swq_gym.envs.fused import FusedAttackerRows, fused_unsupported
from swq_gym.timing import SwitchingSignal


def _run_pair(strategy: str, B: int = 12, steps: int | None = None, seed: int = 1,
              p_jam: float = 0.5, close_for: int | None = None,
              **kw: Any) -> tuple[Any, Any, Counter]:
    """Step the fused and the reference engine with the same seeds and actions (``close_for``:
    compare the states, rewards and observations over the first that many periods only; the
    discrete events and the ranges always); returns both and
    what the episodes reached: ``enc<case>`` (the encoder's cases), ``dec8`` (decoder Case 8
    rebuilds in the reference), ``inside`` / ``at`` (periods with a switch inside / a switch at
    ``t_k``), ``blocked``, ``premise`` (rows whose premise broke), ``stop``."""
    cfg, opts = attacker_setup(strategy, **kw)
    ref, fu = BatchedAttackerRows(cfg, B, opts), FusedAttackerRows(cfg, B, opts)
    ref.reset_rows(list(range(B)), [np.random.default_rng(s) for s in range(B)])
    fu.reset_rows(list(range(B)), [np.random.default_rng(s) for s in range(B)])
    assert np.array_equal(ref.observe(), fu.observe())
    seen: Counter = Counter()
    dec_law = ref.loop._dec_law

    def counting(case: np.ndarray, *args: Any) -> Any:  # the reference's decoder laws
        seen["dec8"] += int(np.count_nonzero((case == 8) & (ref.loop.k > 0)))
        return dec_law(case, *args)

    ref.loop._dec_law = counting
    rng = np.random.default_rng(seed)
    worst, K = 0.0, 0
    for k in range(steps or cfg.horizon):
        act = (rng.random(B) < p_jam).astype(np.int64)
        assert np.array_equal(ref.allowed_jam(), fu.allowed_jam()), k
        a, b = ref.step(act), fu.step(act)
        K = k + 1
        loop = ref.loop
        assert np.array_equal(a.applied, b.applied) and np.array_equal(a.blocked, b.blocked), k
        assert np.array_equal(np.array(a.terminated), b.terminated), k
        assert np.array_equal(loop.case, fu.I[:, kernels.CASE]), k
        for name, col in (("delivered", kernels.DELIVERED), ("saturated", kernels.SAT),
                          ("uniform", kernels.UNIFORM), ("premise_ok", kernels.PREMISE)):
            assert np.array_equal(getattr(loop, name), fu.I[:, col] == 1), (k, name)
        seen.update(f"enc{c}" for c in fu.I[:, kernels.CASE].tolist())
        seen["blocked"] += int(np.count_nonzero(b.blocked))
        np.testing.assert_allclose(fu.enc_range, loop.enc_range, rtol=1e-9)
        np.testing.assert_allclose(fu.dec_range, loop.dec_range, rtol=1e-9)
        if close_for is None or k < close_for:
            x_ref, x = loop.x.T, fu.x
            scale = np.maximum(np.abs(x_ref).max(axis=1, keepdims=True), 1e-300)
            worst = max(worst, float((np.abs(x - x_ref) / scale).max()))
            np.testing.assert_allclose(b.reward, a.reward, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(fu.observe(), ref.observe(), rtol=1e-5, atol=1e-5)
        if np.array(a.terminated).any():
            assert [ref.stop_reason[i] for i in np.flatnonzero(a.terminated)] == \
                [fu.stop_reason[i] for i in np.flatnonzero(b.terminated)]
            seen["stop"] += 1
            break
    assert worst < 1e-9
    seen["premise"] = int(np.count_nonzero(~ref.loop.premise_ok))
    for i in range(B):
        for _, inside, at in fu.periods(i, K):
            seen["inside"] += bool(inside)
            seen["at"] += at
    return ref, fu, seen


#: strategy options that change the laws' constants (strategies/__init__.py, s2.py, s3.py)
S2_OPTIONS = [{}, {"lambda4": "calA_pp"}, {"lambda5_mode": "post-switch"},
              {"lambda6_reading": "as-printed"}, {"psi_l_min": 1}, {"n_max": 4}]
S3_OPTIONS = [{}, {"hat_A_pq": "as-printed"}, {"upsilon3": "table"}, {"upsilon4": "table"}]


@pytest.mark.parametrize("options", S2_OPTIONS, ids=lambda o: ",".join(o) or "default")
def test_s2_rows_equal_the_reference_on_example_a(options: dict) -> None:
    _, _, seen = _run_pair("S2", steps=300, tau_d=0.3, budget="none",
                           strategy_options=options)
    assert {"enc1", "enc2", "enc3", "enc5", "enc7"} <= set(seen)  # Lemma 4's encoder cases
    assert seen["dec8"] > 0 and seen["inside"] > 0
    if options.get("n_max") == 4:  # runs of more than n_max lost packets break the premise
        assert seen["premise"] > 0


@pytest.mark.parametrize("options", S3_OPTIONS, ids=lambda o: ",".join(o) or "default")
def test_s3_rows_equal_the_reference_on_example_a(options: dict) -> None:
    _, _, seen = _run_pair("S3", steps=300, tau_d=0.3, budget="none",
                           strategy_options=options)
    assert {"enc1", "enc2", "enc3", "enc5", "enc7"} <= set(seen)  # Lemma 5's encoder cases
    assert seen["dec8"] > 0 and seen["inside"] > 0


@pytest.mark.parametrize("strategy,kw", [
    # Examples B and C are open-loop unstable. Once the digits agree, the two cores' states
    # differ by their rounding, which the plant's open-loop flow carries and grows: on C about
    # 10x every 50 periods for S2 (under the paper's budget: 2e-10 of the state at 200 periods,
    # 1e-9 near 260) and every 30 for S3 (passive: 3e-11 at 120, 1e-9 near 170). So C runs
    # 200 periods (S2) and 130 (S3). On B the open-loop mode grows 1.5x a period: the states
    # agree to 1e-9 of their norm for about 20 periods (as the fidelity archive's batch-fast S3
    # entry on B documents, docs/fidelity.md), so they are compared over 20 periods, and the
    # discrete events and ranges (which do not depend on the state) over 150.
    ("S2", {"system": "C", "steps": 200}),
    ("S3", {"system": "C", "steps": 130}),
    ("S3", {"system": "B", "steps": 150, "close_for": 20}),
])
def test_rows_equal_the_reference_on_examples_b_and_c(strategy: str, kw: dict) -> None:
    """Other state dimensions and constants (C: n = 4, B: n = 2, the 4-wide and the generic
    product loops), with the paper's budget (the env default) and with none."""
    _, _, seen = _run_pair(strategy, **kw)
    assert seen["blocked"] > 0  # the budget blocks some jams
    _, _, seen = _run_pair(strategy, budget="none", tau_d=0.5, p_jam=0.6, **kw)
    assert seen["dec8"] > 0


def test_switches_at_sampling_instants_and_inside_periods() -> None:
    """A given signal with every kind of switch (two inside one period, inside then exactly on
    the next instant, on the grid, near it): ``at`` feeds the encoder's premise (Cases 7/8) and
    the decoder's last switch period."""
    tau = 0.05
    sig = SwitchingSignal(0, np.array([tau * 7 + 0.013, tau * 7 + 0.031, tau * 9, tau * 19 + 0.04,
                                       tau * 20, tau * 31 + 0.02, tau * 45, tau * 60 + 1e-12,
                                       tau * 77 + 0.02]),
                          np.array([1, 0, 1, 0, 1, 0, 1, 0, 1]))
    for strategy in ("S2", "S3"):
        _, _, seen = _run_pair(strategy, B=8, steps=120, switching=sig, budget="none",
                               p_jam=0.6)
        assert seen["inside"] > 0 and seen["at"] > 0
        assert seen["premise"] > 0  # two switches inside period 7 break Lemma 4/5's premise
    for strategy in ("S2", "S3"):  # random switching on the grid (no spread)
        _, _, seen = _run_pair(strategy, B=8, steps=200, switching_spread=0.0, tau_d=0.3,
                               budget="none")
        assert seen["at"] > 0


@pytest.mark.parametrize("strategy", ["S2", "S3"])
def test_channel_obs_quadratic_reward_and_terminations(strategy: str) -> None:
    _run_pair(strategy, steps=200, obs="channel", reward="quadratic")
    ref, fu, seen = _run_pair(strategy, budget="none", divergence_threshold=1.05, p_jam=0.9)
    assert seen["stop"] and any(r.startswith("diverged") for r in fu.stop_reason)


@pytest.mark.parametrize("strategy", ["S2", "S3"])
def test_rows_do_not_depend_on_the_batch(strategy: str) -> None:
    """Row i of a batch of 6 is bit for bit a batch of one with the same seed and actions."""
    cfg, opts = attacker_setup(strategy, budget="none", tau_d=0.3)
    big = FusedAttackerRows(cfg, 6, opts)
    big.reset_rows(list(range(6)), [np.random.default_rng(s) for s in range(6)])
    one = FusedAttackerRows(cfg, 1, opts)
    one.reset_rows([0], [np.random.default_rng(4)])
    acts = np.random.default_rng(0).integers(0, 2, size=(150, 6))
    for t in range(150):
        big.step(acts[t])
        one.step(acts[t, 4:5])
        assert np.array_equal(big.F[4], one.F[0]) and np.array_equal(big.obs[4], one.obs[0])
        if big.stopped[4]:
            break


@pytest.mark.parametrize("env_id", ["SwqDoS-Strategy2-v0", "SwqDoS-Strategy3-v0"])
def test_envs_default_to_the_fused_core(env_id: str) -> None:
    """Scalar and vector: "auto" is the compiled engine; "reference" / "batched" still select the
    others;
    the scalar fused env follows the reference rows env (same seed and actions) to rounding,
    and its trace replays the episode on the reference engine."""
    assert fused_unsupported(attacker_setup("S2")[0]) == ""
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
    for t in range(150):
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


@pytest.mark.parametrize("strategy,kw", [
    ("S2", {"budget": "given", "max_length": 3}),  # a maximum DoS length alone
    ("S1", {"budget": "given", "max_length": 2, "tau_D": 1.2, "T": 1.5}),  # DoSF/DoSD + length
    ("S2", {"obs": "channel"}),  # the paper's S2 budget (DoSF/DoSD + n_max) in channel obs
    ("S3", {"system": "B", "steps": 150, "close_for": 20}),  # B's intermittent DoS (n_min, n_max)
    ("S3", {"system": "B", "steps": 150, "close_for": 20, "obs": "channel"}),
])
def test_maximum_length_budgets(strategy: str, kw: dict) -> None:
    """The maximum-length budget (MaxLengthBudget, alone or after DoSF/DoSD in a
    CombinedBudget: the S2 envs' default) and the intermittent one (IntermittentBudget: S3 on
    Example B) in the kernel: masks, blocked jams, the budget features and infos as the
    reference's."""
    kw = {"steps": 200, **kw}
    ref, fu, seen = _run_pair(strategy, p_jam=0.8, **kw)
    assert seen["blocked"] > 0
    assert ref.budget_keys == fu.budget_keys and "run_left" in fu.budget_keys
    for i in range(fu.B):
        assert fu.budget_row(i) == pytest.approx(ref.budget_row(i), abs=1e-12)


@pytest.mark.parametrize("strategy", ["S2", "S3"])
@pytest.mark.parametrize("ring", [4, 7, 8])
def test_case8_rebuild_past_the_ring_stops_the_row(strategy: str, ring: int) -> None:
    """The decoder's ring (``ring`` instants, ``BatchLoop(history=...)``): a switch inside
    period 5 while packets 3-11 are jammed makes packet 12 reveal it, a Case 8 rebuild from
    period 5 that reaches back 6 periods. A ring of 4 or 7 does not hold that far (the rebuild
    needs ``n < H - 1``): the fused row stops at t_12 with BatchLoop's reason (code
    STOP_HISTORY, the same message, the same instant), run on the same lost packets and
    switches; a ring of 8 holds it, and both rebuild the same range and run on."""
    tau, K = 0.05, 30
    sig = SwitchingSignal(0, np.array([tau * 5 + 0.013]), np.array([1]))
    cfg, opts = attacker_setup(strategy, switching=sig, budget="none")
    assert cfg.tau_s == tau
    fu = FusedAttackerRows(cfg, 1, opts, ring=ring)
    fu.reset_rows([0], [np.random.default_rng(0)])
    ref = make_batch_loop(cfg, 1, exact=True, history=ring)
    assert isinstance(ref, BatchLoop) and ref.exact and fu.H == ref.H == ring
    dec_cases: list[int] = []
    dec_law = ref._dec_law

    def noting(case: np.ndarray, *args: Any) -> Any:  # the reference decoder's cases
        dec_cases.append(int(case[0]))
        return dec_law(case, *args)

    ref._dec_law = noting  # type: ignore[method-assign, assignment]
    mode_at, inside = sig.periods(tau, K)
    at = sig.on_grid(tau, K)
    jam = np.array([3 <= k < 12 for k in range(K)])
    stops: dict[str, int] = {}
    for k in range(K):
        out = fu.step(jam[k : k + 1].astype(np.int64))
        ref.step(jam[k : k + 1], mode_at[k : k + 1], at[k : k + 1],
                 {0: inside[k]} if inside[k] else None)
        assert bool(out.applied[0]) == jam[k] and not out.blocked[0], k
        assert fu.I[0, kernels.DELIVERED] == int(not jam[k]), k
        assert fu.I[0, kernels.CASE] == ref.case[0], k
        if k == 12:  # the delivery that reveals the switch: Case 8 on the decoder's side
            assert dec_cases[-1] == 8 and 8 not in dec_cases[:-1]
        if fu.stopped[0]:
            stops.setdefault("fused", k)
        if ref.stopped[0]:
            stops.setdefault("batch", k)
        if stops:
            break
        np.testing.assert_allclose(fu.dec_range, ref.dec_range, rtol=1e-9)
        np.testing.assert_allclose(fu.enc_range, ref.enc_range, rtol=1e-9)
    if ring == 8:
        assert not stops and fu.stop_reason == [""]
        return
    assert stops == {"fused": 12, "batch": 12}
    assert bool(out.terminated[0]) and fu.I[0, kernels.STOP] == kernels.STOP_HISTORY
    assert fu.I[0, kernels.STOP_K] == 12 and fu.I[0, kernels.EXHAUST] == 6
    message = (f"decoder history exhausted at t_12: a Case 8 rebuild reaches back 6 periods, "
               f"the ring holds {ring} (BatchLoop(history=...))")
    assert fu.stop_reason == ref.stop_reason == [message]
