"""swq_gym.loop: the closed loop of Strategy 1 (Lemmas 1-2) and Corollary 1, measured.

The simulator measures "no saturation" (||x(t_k) - x^{e*}_k|| <= E^e_k, Lemma 1's bound1) and
"uniformity" (E^e = E^d and equal centres at delivered instants, Lemma 2) at every step; these
tests drive it over admissible attack/switching patterns and check the measurements, and
re-integrate the plant independently from a saved trace.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from swq_gym import loop, systems
from swq_gym.errors import OptionError, ScheduleError
from swq_gym.loop import TRACE_KEYS, ClosedLoop, load_trace, simulate
from swq_gym.model import SwitchedSystem
from swq_gym.timing import DoSSchedule, SwitchingSignal, corollary1_switching, random_switching

# one object per preset: the package caches the (costly) S1 constants per system object
SYS = {name: systems.get(name) for name in "ABC"}
TAU_D = 3.0  # dwell time, large next to the attacks below (at most ~12 periods)


# ------------------------------------------------------------------------------ patterns
def _interval(k1: int, k2: int, tau: float, rng: np.random.Generator) -> tuple[float, float]:
    """A real interval [h, h + L) that blocks exactly the instants k1..k2 (k tau, k1 <= k2)."""
    h = 0.0 if k1 == 0 else (k1 - rng.uniform(0.05, 0.9)) * tau
    end = (k2 + rng.uniform(0.1, 0.9)) * tau
    return h, end - h


def _schedule(blocks: list[tuple[int, int]], tau: float, rng) -> DoSSchedule:
    blocks = sorted(blocks)
    for (_, a2), (b1, _) in zip(blocks, blocks[1:]):
        assert b1 >= a2 + 2, "blocked runs must be separated by a delivered instant"
    iv = [_interval(k1, k2, tau, rng) for k1, k2 in blocks]
    return DoSSchedule(np.array([h for h, _ in iv]), np.array([L for _, L in iv]))


def _quiet_attacks(lo: int, hi: int, rng, max_len: int = 6) -> list[tuple[int, int]]:
    """Attacks on instants in [lo, hi) (synchronous periods: Case 2)."""
    out, k = [], lo + int(rng.integers(1, 8))
    while k + max_len + 1 < hi:
        length = int(rng.integers(1, max_len + 1))
        out.append((k, k + length - 1))
        k += length + int(rng.integers(2, 25))
    return out


def admissible_pattern(name: str, seed: int, kind: str, t_end: float, corollary: bool = False,
                       tau_d: float = TAU_D):
    """Switching + DoS satisfying the premises of Lemmas 1-2 (and of Corollary 1).

    * switches at least ``tau_d`` apart (dwell), so at most one switch per sampling period;
    * around each switch (probability 0.85) one attack blocking instants k1..k2 with
      k1 in [k_s - 3, k_s + 1] and k2 in [k_s, k_s + 8] (k_s: the period of the switch): the
      switch may fall inside the attack, the attack may last several periods and the
      asynchrony several periods (or none, Case 3);
    * further attacks only in synchronous stretches away from the switches;
    so that every asynchronous interval [t_s, first delivery after t_s) holds exactly one switch.
    ``kind``: "mixed", "attack-free" (switches only) or "no-switch" (attacks only).
    """
    system = SYS[name]
    tau = system.tau_s
    K = int(round(t_end / tau))
    rng = np.random.default_rng(seed)
    if kind == "no-switch":
        sw = SwitchingSignal(int(rng.integers(0, 2)), np.empty(0), np.empty(0, dtype=np.int64))
    elif corollary:
        sw = corollary1_switching(tau_d, t_end, tau, initial_mode=int(rng.integers(0, 2)))
    else:
        sw = random_switching(tau_d, t_end, rng, initial_mode=int(rng.integers(0, 2)))
    blocks: list[tuple[int, int]] = []
    if kind != "attack-free":
        busy_until = 0
        for ts in sw.times:
            ks = int(math.floor(ts / tau + 1e-9))
            blocks += _quiet_attacks(busy_until, ks - 6, rng)
            busy_until = ks + 12
            if rng.random() < 0.85:
                k1 = ks + 1 - int(rng.integers(0, 5))
                k2 = ks + int(rng.integers(0, 9))
                if k2 >= k1:
                    blocks.append((max(k1, 0), k2))
        blocks += _quiet_attacks(busy_until, K - 2, rng)
    return sw, _schedule(blocks, tau, rng)


def premises_hold(sw: SwitchingSignal, lost: np.ndarray, tau: float) -> bool:
    """Independent check of the lemmas' premises on a pattern.

    (i) at most one switch per sampling period [t_k, t_{k+1});
    (ii) every asynchronous interval [t_s, t_j) (t_j the first delivered instant at or after
    t_s; empty when a grid switch is delivered at once) contains no other switch.
    """
    times = np.asarray(sw.times)
    per = np.floor(times / tau + 1e-9).astype(int)
    if per.size and np.bincount(per).max() > 1:
        return False
    delivered = np.flatnonzero(~lost)
    for i, ts in enumerate(times):
        after = delivered[delivered * tau >= ts - 1e-9 * tau]
        t_end = after[0] * tau if after.size else math.inf
        if i + 1 < times.size and times[i + 1] < t_end:
            return False
    return True


def check_trace_invariants(tr, N: int) -> None:
    """Lemmas 1-2 recomputed from the trace arrays (not from the loop's own flags).

    * bound1: ||x(t_k) - x^{e*}_k|| <= E^e_k, wherever E^e_k is large enough next to ||x(t_k)||
      for the subtraction to be meaningful in floating point;
    * equ_error_bound2: ||x(t_k) - c_k|| <= E^e_k / N at delivered instants (same proviso);
    * uniformity: E^e_k = E^d_k and x^{e*}_k = x^{d*}_k bit for bit at delivered instants;
    * the controller adopts the transmitted plant mode at delivered instants.
    """
    K = tr.n_steps
    x, E, c = tr.x[:K], tr.enc_range[:K], tr.enc_centre[:K]
    xn = np.abs(x).max(axis=1)
    meaningful = E > 1e-6 * xn
    err = np.abs(x - c).max(axis=1)
    assert np.all(err[meaningful] <= E[meaningful] * (1 + 1e-7))
    d = tr.delivered[:K]
    dec_err = np.abs(x - tr.decoded[:K]).max(axis=1)
    ok = d & meaningful
    assert np.all(dec_err[ok] <= E[ok] / N * (1 + 1e-7))
    assert np.array_equal(tr.enc_range[:K][d], tr.dec_range[:K][d])
    assert np.array_equal(tr.enc_centre[:K][d], tr.dec_centre[:K][d])
    assert np.array_equal(tr.sigma_hat[:K][d], tr.sigma[:K][d])
    event(f"meaningful instants >= {10 * (int(meaningful.mean() * 10))}%")


def _run(name, strategy, sw, dos, t_end, **kw):
    return simulate(SYS[name], strategy, 3, t_end=t_end, switching=sw, dos=dos, **kw)


def _lost(tr) -> np.ndarray:
    return ~tr.delivered


# ------------------------------------------------------------------------------ invariants
KINDS = st.sampled_from(["mixed", "mixed", "mixed", "attack-free", "no-switch"])


@settings(max_examples=40)
@given(name=st.sampled_from(["A", "C"]), seed=st.integers(0, 2**32 - 1), kind=KINDS,
       N=st.sampled_from([3, 3, 5, 9]), factor=st.sampled_from(["lemma", "proof"]))
def test_s1_lemma_invariants(name, seed, kind, N, factor):
    """Lemma 1 (no saturation: ||x(t_k) - x^{e*}_k|| <= E^e_k) and Lemma 2 (E^e = E^d and
    x^{e*} = x^{d*} at every delivered instant) for Strategy 1.

    Premises (checked on the pattern before the run): dwell time tau_d = 3 s, at most one
    switch per sampling period, and each asynchronous interval [t_s, first delivery after t_s)
    contains exactly one switch (attacks around a switch last at most ~12 periods)."""
    t_end = 12.0
    sw, dos = admissible_pattern(name, seed, kind, t_end)
    tr = simulate(SYS[name], "S1", N, t_end=t_end, switching=sw, dos=dos, gamma1_factor=factor)
    assert premises_hold(sw, _lost(tr), SYS[name].tau_s)
    s = tr.summary()
    for c in np.unique(tr.case[:-1]):
        event(f"case {c}")
    assert s["stop_reason"] == "" and s["steps"] == int(round(t_end / SYS[name].tau_s))
    assert s["premise_ok"]
    assert s["saturations"] == 0
    assert s["uniformity_violations"] == 0
    check_trace_invariants(tr, N)
    assert s["packets_lost"] == int(np.sum(dos.lost_mask(SYS[name].tau_s, s["steps"])))
    assert s["n_switches"] == sw.n_switches


@settings(max_examples=40)
@given(name=st.sampled_from(["A", "C"]), seed=st.integers(0, 2**32 - 1),
       tau_d=st.floats(2.5, 4.0), kind=KINDS, N=st.sampled_from([3, 3, 5, 9]))
def test_s1_corollary_invariants(name, seed, tau_d, kind, N):
    """Corollary 1: switches only at sampling instants (t_{s+1} = first k tau_s > t_s + tau_d);
    same premises and the same measured invariants as Lemmas 1-2."""
    t_end = 12.0
    sw, dos = admissible_pattern(name, seed, kind, t_end, corollary=True, tau_d=tau_d)
    tr = simulate(SYS[name], "S1-cor", N, t_end=t_end, switching=sw, dos=dos)
    assert premises_hold(sw, _lost(tr), SYS[name].tau_s)
    s = tr.summary()
    for c in np.unique(tr.case[:-1]):
        event(f"case {c}")
    assert s["stop_reason"] == ""
    assert s["premise_ok"]
    assert s["saturations"] == 0
    assert s["uniformity_violations"] == 0
    check_trace_invariants(tr, N)
    assert not np.any(np.isin(tr.case, [3, 4, 5, 6]))  # Corollary 1: Cases 3-6 vanish


def test_pattern_family_reaches_every_case():
    """The generator is not vacuous: over a few seeds S1 visits Cases 1-8 of Table:case."""
    seen: set[int] = set()
    for seed in range(12):
        for name in ("A", "C"):
            sw, dos = admissible_pattern(name, seed, "mixed", 12.0)
            tr = _run(name, "S1", sw, dos, 12.0)
            seen |= set(np.unique(tr.case[:-1]).tolist())
    assert set(range(1, 9)) <= seen


def test_premise_checker_and_flag_detect_two_switches_in_one_asynchronous_interval():
    """Two switches inside one attack break the lemmas' premise; checker and loop both say so."""
    sw = SwitchingSignal(0, np.array([1.23, 1.38]), np.array([1, 0]))
    dos = DoSSchedule([1.15], [0.5])  # blocks t_12 .. t_16
    tr = _run("C", "S1", sw, dos, 4.0)
    assert not premises_hold(sw, _lost(tr), 0.1)
    assert not tr.summary()["premise_ok"]


# ------------------------------------------------------------------------------ as printed
def _switch_in_long_attack():
    # switch at 1.23 s inside period 12; packets 12..16 lost (asynchrony of 4+ periods)
    return SwitchingSignal(0, np.array([1.23]), np.array([1])), DoSSchedule([1.15], [0.5])


@pytest.mark.parametrize("name", ["A", "C"])
def test_decoder_centre_as_printed_breaks_uniformity(name):
    """(equ_xkd) Cases 6/8 print calA_{sigma-hat sigma}; with a switch inside a multi-period
    attack the decoder's centre then differs from the encoder's (the default reading agrees)."""
    sw, dos = _switch_in_long_attack()
    good = _run(name, "S1", sw, dos, 4.0)
    bad = _run(name, "S1", sw, dos, 4.0, decoder_centre="as-printed")
    assert good.summary()["uniformity_violations"] == 0
    assert bad.summary()["uniformity_violations"] > 0
    assert 8 in good.case.tolist()


@pytest.mark.parametrize("name", ["A", "C"])
def test_cor_n_as_printed_breaks_uniformity(name):
    """Corollary 1's decoder Case 8 with the printed n = (t_k - t_s)/tau_s is one factor of
    Gamma^3 short of the encoder: a grid switch inside a multi-period attack shows it."""
    tau = SYS[name].tau_s
    sw = SwitchingSignal(0, np.array([12 * tau]), np.array([1]))
    dos = DoSSchedule([11.5 * tau], [4.0 * tau])  # blocks t_12 .. t_15
    good = _run(name, "S1-cor", sw, dos, 40 * tau)
    bad = _run(name, "S1-cor", sw, dos, 40 * tau, cor_n="as-printed")
    assert good.summary()["uniformity_violations"] == 0
    assert bad.summary()["uniformity_violations"] > 0


# ------------------------------------------------------------------------------ Lemma 1 laws
def test_ranges_follow_cases_1_and_2():
    """Synchronous periods: E_{k+1} = Gamma_p/N E_k if packet k arrived (Case 1), Gamma_p E_k
    if it was lost (Case 2), with Gamma_p = ||e^{A_p tau_s}||_inf computed here."""
    s = SYS["C"]
    gam = [float(np.abs(expm(m.A * s.tau_s)).sum(axis=1).max()) for m in s.modes]
    sw = SwitchingSignal(1, np.empty(0), np.empty(0, dtype=np.int64))
    dos = DoSSchedule([0.35, 1.05], [0.3, 0.2])  # instants 4-6 and 11-12 lost
    tr = simulate(s, "S1", 3, t_end=2.0, switching=sw, dos=dos)
    E = tr.enc_range
    for k in range(tr.n_steps):
        want = gam[1] / 3 * E[k] if tr.delivered[k] else gam[1] * E[k]
        assert E[k + 1] == pytest.approx(want, rel=1e-13)
        assert tr.case[k] == (1 if tr.delivered[k] else 2)
    assert np.array_equal(tr.enc_range, tr.dec_range)


def test_summary_counts():
    sw, dos = _switch_in_long_attack()
    tr = _run("C", "S1", sw, dos, 4.0)
    s = tr.summary()
    assert (s["steps"], s["packets_sent"], s["packets_lost"]) == (40, 40, 5)
    assert s["n_switches"] == 1 and s["n_attacks"] == 1
    assert s["bits_sent"] == 40 * tr.bits_per_packet
    assert s["initial_norm"] == 2.0 and s["tau_s"] == 0.1
    assert tr.sigma[:13].tolist() == [0] * 13 and tr.sigma[13:].tolist() == [1] * 28
    # the controller learns the new mode at the first delivery after the attack (t_17)
    assert tr.sigma_hat[16] == 0 and tr.sigma_hat[17] == 1


# ------------------------------------------------------------------------------ determinism
def test_same_inputs_give_bit_identical_traces():
    sw, dos = admissible_pattern("C", 5, "mixed", 12.0)
    a = _run("C", "S1", sw, dos, 12.0)
    b = _run("C", "S1", sw, dos, 12.0)
    c = simulate(systems.get("C"), "S1", 3, t_end=12.0, switching=sw, dos=dos)  # fresh object
    for other in (b, c):
        for key in ("x", "enc_range", "dec_range", "enc_centre", "decoded", "u"):
            assert np.array_equal(getattr(a, key), getattr(other, key), equal_nan=True), key
        assert np.array_equal(a.case, other.case)


def test_closed_loop_stepping_matches_simulate():
    """The stepping API (envs, benchmarks) drives the same physics as simulate()."""
    s = SYS["A"]
    sw, dos = admissible_pattern("A", 11, "mixed", 8.0)
    ref = simulate(s, "S1", 3, t_end=8.0, switching=sw, dos=dos)
    K = ref.n_steps
    lost = dos.lost_mask(s.tau_s, K + 1)
    mode_at, inside = sw.periods(s.tau_s, K)
    cl = ClosedLoop(s, "S1", 3, initial_mode=sw.initial_mode)
    for k in range(K):
        cl.step(bool(lost[k]), int(mode_at[k]), inside[k], False)
    cl.finish(bool(lost[K]), int(mode_at[K]))
    tr = cl.trace(sw, dos)
    assert np.array_equal(tr.x, ref.x) and np.array_equal(tr.enc_range, ref.enc_range)


def test_boolean_mask_equals_schedule():
    sw, dos = admissible_pattern("C", 3, "mixed", 6.0)
    a = _run("C", "S1", sw, dos, 6.0)
    b = _run("C", "S1", sw, dos.lost_mask(0.1, 61), 6.0)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.delivered, b.delivered)


# ------------------------------------------------------------------------------ save / load
def test_trace_save_load_round_trip(tmp_path):
    sw, dos = admissible_pattern("A", 2, "mixed", 6.0)
    tr = _run("A", "S1", sw, dos, 6.0)
    path = tmp_path / "trace.npz"
    tr.save(path)
    d = load_trace(path)
    missing = set(TRACE_KEYS) - set(d)
    assert not missing
    assert np.array_equal(d["x"], tr.x)
    assert np.array_equal(d["enc_range"], tr.enc_range)
    assert np.array_equal(d["decoded"], tr.decoded, equal_nan=True)
    assert np.array_equal(d["delivered"], tr.delivered)
    assert np.array_equal(d["switch_times"], sw.times)
    assert np.array_equal(d["dos_start"], dos.starts) and np.array_equal(d["dos_end"], dos.ends)
    assert str(d["strategy"]) == "S1" and int(d["N"]) == 3 and float(d["tau_s"]) == 0.05
    assert int(d["initial_mode"]) == sw.initial_mode and float(d["E0"]) == tr.E0
    assert isinstance(d["system"], SwitchedSystem)
    for ma, mb in zip(d["system"].modes, SYS["A"].modes):
        assert np.array_equal(ma.K, mb.K)
    assert json.loads(str(d["system_json"]))["name"] == "A"


def _mode_at(times, modes, initial, t):
    i = int(np.searchsorted(times, t, side="right"))
    return initial if i == 0 else int(modes[i - 1])


def reintegrate(d: dict) -> np.ndarray:
    """x(t_k) from a saved trace by solve_ivp: plant in sigma(t) (split at every switch), the
    predictor xhat' = (A_q + B_q K_q) xhat in q = sigma-hat, u = K_q xhat, xhat reset to the
    decoded c_k at delivered instants and 0 before the first reception (equ_pre_state)."""
    s = SwitchedSystem.from_dict(json.loads(str(d["system_json"])))
    tau, n = float(d["tau_s"]), s.n_x
    times, modes, init = d["switch_times"], d["switch_modes"], int(d["initial_mode"])
    x, xhat = d["x"][0].astype(float), np.zeros(n)
    out = [x.copy()]
    for k in range(d["x"].shape[0] - 1):
        if d["delivered"][k]:
            xhat = d["decoded"][k].astype(float)
        q = int(d["sigma_hat"][k])
        mq = s.modes[q]
        breaks = [k * tau, *[t for t in times if k * tau < t < (k + 1) * tau], (k + 1) * tau]
        z = np.concatenate([x, xhat])
        for a, b in zip(breaks, breaks[1:]):
            mp = s.modes[_mode_at(times, modes, init, 0.5 * (a + b))]

            def f(_t, z, mp=mp, mq=mq):
                xx, xh = z[:n], z[n:]
                return np.concatenate([mp.A @ xx + mp.B @ (mq.K @ xh),
                                       (mq.A + mq.B @ mq.K) @ xh])

            sol = solve_ivp(f, (a, b), z, method="DOP853", rtol=1e-11, atol=1e-14)
            assert sol.success
            z = sol.y[:, -1]
        x, xhat = z[:n], z[n:]
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize(("name", "t_end", "attack_at_0"), [("A", 6.0, False), ("C", 6.0, True)])
def test_independent_reintegration_of_saved_trace(tmp_path, name, t_end, attack_at_0):
    tau = SYS[name].tau_s
    sw = random_switching(1.7, t_end, np.random.default_rng(4))
    rng = np.random.default_rng(9)
    blocks = [(0, 2)] if attack_at_0 else []
    for ts in sw.times:
        ks = int(ts / tau)
        blocks.append((ks - 1, ks + 4))
    dos = _schedule(blocks, tau, rng)
    tr = _run(name, "S1", sw, dos, t_end)
    assert tr.summary()["n_switches"] >= 2 and (~tr.delivered).sum() >= 10
    tr.save(tmp_path / "t.npz")
    d = load_trace(tmp_path / "t.npz")
    ref = reintegrate(d)
    x = d["x"]
    scale = np.maximum(np.abs(x).max(axis=1), 1e-3 * np.abs(x[0]).max())
    rel = np.abs(ref - x).max(axis=1) / scale
    assert rel.max() <= 1e-7


def test_reintegration_detects_a_wrong_controller_mode(tmp_path):
    """The re-integration is sensitive: a wrong sigma-hat in the trace is seen."""
    sw, dos = _switch_in_long_attack()
    tr = _run("C", "S1", sw, dos, 3.0)
    tr.save(tmp_path / "t.npz")
    d = load_trace(tmp_path / "t.npz")
    d["sigma_hat"] = d["sigma"].copy()  # as if the controller knew the plant mode at once
    ref = reintegrate(d)
    assert np.abs(ref - d["x"]).max() > 1e-6


# ------------------------------------------------------------------------------ errors
_ERRORS = [
    (dict(colour="red"), OptionError, "colour"),
    (dict(cor_n="as-printed"), OptionError, "cor_n"),  # S1 has no cor_n
    (dict(decoder_centre="sideways"), OptionError, "decoder_centre"),
    (dict(gamma1_factor="paper"), OptionError, "gamma1_factor"),
    (dict(strategy="S9"), OptionError, "S9"),
    (dict(N=4), OptionError, "N = 4"),
    (dict(N=2.5), OptionError, "2.5"),
    (dict(t_end=-1.0), OptionError, "t_end"),
    (dict(t_end=0.0), OptionError, "t_end"),
    (dict(t_end=float("nan")), OptionError, "t_end"),
    (dict(E0=0.5), OptionError, "E0 = 0.5 < ||x0|| = 1.0"),
    (dict(E0=-1.0), OptionError, "E0"),
    (dict(x0=[1.0, 2.0]), OptionError, "x0 has shape (2,)"),
    (dict(switching=SwitchingSignal(0, np.array([1.0]), np.array([2]))), ScheduleError, "mode 2"),
    (dict(dos=np.zeros(5, dtype=bool)), ScheduleError, "5 entries"),
    (dict(strategy="S1-cor", switching=SwitchingSignal(0, np.array([1.23]), np.array([1]))),
     ScheduleError, "S1-cor"),
    (dict(system="Z"), OptionError, "'Z'"),
]


@pytest.mark.parametrize(("kw", "exc", "fragment"), _ERRORS,
                         ids=[f"err{i}" for i in range(len(_ERRORS))])
def test_simulate_errors(kw, exc, fragment):
    args = dict(system=SYS["A"], strategy="S1", N=3, t_end=3.0) | kw
    with pytest.raises(exc) as info:
        simulate(**args)
    assert fragment in str(info.value)


def test_s1_cor_accepts_grid_switches_that_s1_cor_rejects_off_grid():
    """The S1-cor error above is about the instant, not the switch: on the grid it runs."""
    sw = SwitchingSignal(0, np.array([24 * 0.05]), np.array([1]))
    tr = simulate(SYS["A"], "S1-cor", 3, t_end=3.0, switching=sw)
    assert tr.summary()["stop_reason"] == "" and tr.sigma[24] == 1


def test_flows_cache_is_per_system_object():
    assert loop.flows_for(SYS["A"]) is loop.flows_for(SYS["A"])
    assert loop.flows_for(SYS["A"]) is not loop.flows_for(SYS["C"])


@pytest.mark.parametrize("core", ["compiled", "reference"])
def test_a_finished_episode_trace_ends_in_its_final_state(core):
    """The last instant of an env's trace (never encoded: the episode ended) holds x(t_K)."""
    import gymnasium as gym

    import swq_gym  # noqa: F401

    env = gym.make("SwqDoS-Strategy1-v0", engine=core)
    env.reset(seed=0)
    while True:
        *_, te, tr, _ = env.step(0)
        if te or tr:
            break
    trace = env.unwrapped.trace()
    final = trace.summary()["final_norm"]
    assert np.isfinite(trace.x[-1]).all() and np.isfinite(final)
    assert final == pytest.approx(float(env.unwrapped.rows.norm[0]), rel=1e-9)
    assert np.isfinite(trace.enc_range[-1])


def _streamed_peak(K: int) -> tuple[float, dict]:
    import tracemalloc

    from swq_gym.systems import get
    from swq_gym.timing import periodic_dos

    A = get("A")
    tau = A.tau_s
    simulate(A, "S1", 3, 1.0, summary_only=True)  # constants and caches outside the count
    dos = periodic_dos(23 * tau, 20 * tau - 1e-9, K * tau, offset=3 * tau)
    tracemalloc.start()
    try:
        s = simulate(A, "S1", 3, K * tau, None, dos, summary_only=True)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert s["steps"] == K and not s["stop_reason"]  # 20 lost of 23: the range stays finite
    return peak / 1e6, s


def test_streamed_summary_memory_does_not_grow_with_the_horizon():
    # the peak settles by 25k periods (0.91 MB at 2.5k, 2.47 at 10k, 2.92 at 25k and at 100k,
    # measured 2026-12-23), so 25k against 75k sees any growth of 10 bytes a period or more
    # (10k against 100k with a 1 MB margin saw 11; this runs in 4/5 of the time)
    small, _ = _streamed_peak(25_000)
    large, _ = _streamed_peak(75_000)
    assert large < small + 0.5, (small, large)  # MB; the schedule's own arrays aside


@pytest.mark.slow
def test_streamed_summary_over_a_million_periods():
    peak, s = _streamed_peak(1_000_000)
    assert peak < 20.0 and s["steps"] == 1_000_000


def test_streamed_summary_equals_the_trace_summary():
    from swq_gym.scenarios import attacks_around_switches
    from swq_gym.systems import get

    rng = np.random.default_rng(3)
    A = get("A")
    sw = random_switching(2.0, 20.0, rng)
    dos = attacks_around_switches(sw, A.tau_s, rng)
    for strategy, N in (("S1", 3), ("S3", 175)):
        full = simulate(A, strategy, N, 20.0, sw, dos).summary()
        streamed = simulate(A, strategy, N, 20.0, sw, dos, summary_only=True)
        for key, v in full.items():
            if isinstance(v, float):
                assert streamed[key] == pytest.approx(v, rel=1e-9, nan_ok=True), key
            else:
                assert streamed[key] == v, key


def test_horizons_beyond_the_limits_are_refused_up_front():
    with pytest.raises(OptionError, match="limit of 10000000 periods"):
        simulate("A", "S1", 3, 1e9, summary_only=True)
    with pytest.raises(OptionError, match="a summary streams"):
        simulate("A", "S1", 3, 1e6)
    with pytest.raises(RuntimeError, match="ring"):
        ClosedLoop("A", "S1", 3, ring=True).trace(None, None)  # type: ignore[arg-type]


@pytest.mark.parametrize(("kw", "message"), [
    ({"switching": "none"}, "switching must be a SwitchingSignal or None"),
    ({"dos": "none"}, "dos must be a DoSSchedule, a boolean mask"),
])
def test_simulate_names_a_wrong_switching_or_dos(kw: dict, message: str) -> None:
    from swq_gym.errors import OptionError

    with pytest.raises(OptionError, match=message):
        simulate("A", "S1", 3, 1.0, **kw)
