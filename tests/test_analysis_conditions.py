"""swq_gym.analysis.conditions / feasibility / cli: the theorems' conditions on the paper's
settings, the interpretation choices pinned, bad input named, the solvers and the check CLI.

Values are asserted to the paper's printed digits where they reproduce (NOTES.md,
docs/reproduction.md) and to the code's own arithmetic elsewhere.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from swq_gym import paper, systems
from swq_gym.analysis import conditions as cond
from swq_gym.analysis import feasibility as feas
from swq_gym.analysis.conditions import Inequality, check
from swq_gym.cli import main as cli_main
from swq_gym.errors import OptionError
from swq_gym.strategies.s1 import s1_constants
from swq_gym.strategies.s2 import s2_constants
from swq_gym.strategies.s3 import s3_constants
from swq_gym.strategies.s4 import s4_constants


def r4(x: float) -> float:
    return round(float(x), 4)


# --------------------------------------------------------------------------- conventions
def test_margin_sign_convention() -> None:
    ok = Inequality("x", "1 <= 2", 1.0, 2.0)
    assert ok.margin == -1.0 and ok.holds
    bad = Inequality("x", "3 <= 2", 3.0, 2.0)
    assert bad.margin == 1.0 and not bad.holds
    assert Inequality("x", "2 <= 2", 2.0, 2.0).holds
    assert not Inequality("x", "2 < 2", 2.0, 2.0, strict=True).holds
    assert Inequality("x", "eq up to rounding", 1.0 + 1e-15, 1.0).holds
    assert not Inequality("x", "inf <= 5", math.inf, 5.0).holds


def test_option_defaults_pinned() -> None:
    assert cond.option_defaults("thm1") == {
        "gamma1_factor": "lemma", "gamma_bar_m_min": 0, "b": "lemma", "reading": "as-printed",
        "tilde_A_columns": "all", "tilde_B_columns": "e", "eta_pq": "p"}
    assert cond.option_defaults("coro1") == {"gamma_hat_pairs": "all", "eta_pq": "p"}
    assert cond.option_defaults("thm1_ori") == {
        "psi_l_min": 0, "lambda4": "physical", "lambda5_mode": "pre-switch",
        "lambda6_reading": "derived", "reading": "as-printed", "tilde_A_columns": "all",
        "eta_pq": "p"}
    assert cond.option_defaults("thm1_zero") == {
        "hat_A_pq": "derived", "upsilon3": "proof", "upsilon4": "proof",
        "upsilon_tilde_pairs": "all"}
    assert cond.option_defaults("thm_time") == {"switch_term": "as-printed"}
    assert cond.option_defaults("thm1_ET") == {"phi_l_max": "n_max"}


def test_default_params_from_paper_settings() -> None:
    A = systems.get("A")
    assert cond.default_params(A, "S1") == {"N": 3, "tau_d": 5.9, "tau_D": 1.2, "T": 1.5,
                                            "kappa": paper.KAPPA_DEFAULT,
                                            "n0": paper.N0_DEFAULT, "N_max": 2}
    r = check("A", "S2")
    assert (r.params["N"], r.params["tau_d"], r.params["tau_D"], r.params["T"],
            r.params["n_max"]) == (125, 9.0, 6.0, 12.0, 18)


def test_default_params_example_b() -> None:
    """Example B prints no tau_D, T: the intermittent budget's (n_min + n_max) tau_s and
    (n_min + n_max)/n_max."""
    p = cond.default_params(systems.get("B"), "S3")
    assert p["tau_D"] == pytest.approx(1.4) and p["T"] == pytest.approx(3.5)


# --------------------------------------------------------------------------- thm1
def test_thm1_gamma_reproduces() -> None:
    assert r4(check("A", "S1").constants["Gamma"]) == 1.1541
    assert r4(check("C", "S1").constants["Gamma"]) == 1.2393


def test_thm1_b_lemma_makes_equ_con1_an_equality() -> None:
    r = check("A", "S1", "paper")
    c = r.constants
    tau, N = 0.05, 3
    b = (c["Gamma_bar"] / c["Gamma"] ** 2) ** (tau / 5.9) * N ** (1 / 1.5 + tau / 1.2) \
        * c["Gamma"] / N
    assert c["b"] == pytest.approx(b, rel=1e-13) and c["b_lemma"] == c["b"]
    assert r4(c["b"]) == 0.8416  # the paper prints 0.2951: not reproducible
    e = r.inequality("equ_con1")
    assert e.holds and abs(e.margin) < 1e-12
    assert c["a"] == pytest.approx(3.0 ** 12)  # kappa_bar = 0.5 + 0.05 * 2 = 0.6 s
    assert c["b"] > c["Gamma"] / N  # why no reading can give the printed b


def test_thm1_printed_b_reproduces_mu() -> None:
    """NOTES.md: nu_1, nu-hat_1, mu^2, mu^3 reproduce with the printed b, tilde B's e-columns."""
    c = check("A", "S1", "paper", {"b": "printed"}).constants
    assert c["b"] == 0.2951
    assert r4(c["nu_1"]) == 0.9602
    assert abs(c["nu_hat_1"] - 3.7377) < 2e-4  # 3.73777: the printed inputs' rounding
    assert abs(c["mu2_12"] - 1.1940) < 2e-4 and r4(c["mu2_21"]) == 0.6281
    assert r4(c["mu3_12"]) == 1.0216 and r4(c["mu3_21"]) == 1.0922
    assert c["nu_2"] > 1.0  # rho_2 ||B_2^d|| = 1.1095 > 1: the printed 0.9609 cannot be
    with_x = check("A", "S1", "paper", {"b": "printed", "tilde_B_columns": "x"}).constants
    assert r4(with_x["mu3_12"]) != 1.0216


def test_thm1_verdicts_on_paper_settings() -> None:
    for ex in ("A", "C"):
        for src in ("paper", "computed"):
            r = check(ex, "S1", src)
            assert not r.passed
            assert "rho||B^d||+b<1" in r.failed and "equ_con2" in r.failed
            assert r.inequality("N > Gamma").holds
            assert math.isinf(r.derived["tau_d_min_equ_con2"])  # some nu_p >= 1


def test_gamma1_rebuilt_for_any_N() -> None:
    s = systems.get("C")
    for N, factor in ((5, "lemma"), (7, "proof")):
        ref = s1_constants(s, N, factor).Gamma1
        got = check(s, "S1", N=N, options={"gamma1_factor": factor}).constants
        for p in range(2):
            for q in range(2):
                assert got[f"Gamma1_{p + 1}{q + 1}"] == pytest.approx(ref[p, q], rel=1e-13)


def test_eta_pq_option() -> None:
    a = check("A", "S1", "paper").constants
    b = check("A", "S1", "paper", {"eta_pq": "q"}).constants
    assert a["eta_12"] == 1.0216 and b["eta_12"] == 1.0922
    assert check("A", "S1", "computed", {"eta_pq": "q"}).constants["eta_12"] == \
        check("A", "S1", "computed").constants["eta_12"]


# --------------------------------------------------------------------------- coro1
def test_coro1_example_c_dwell_reproduces() -> None:
    r = check("C", "S1-cor", "paper")
    assert r4(r.derived["tau_d_min_equ_con2_1"]) == 2.8382
    assert r.inequality("equ_con2_1").holds


def test_coro1_constant_is_positive() -> None:
    """The printed -0.8910 cannot come from equ_con1_1: both terms are >= 0."""
    r = check("A", "S1-cor")
    c0 = r.derived["equ_con1_1_constant"]
    G, Gh = r.constants["Gamma"], r.constants["Gamma_hat"]
    assert c0 == pytest.approx(2 * 0.05 / 5.9 * math.log(Gh / G) + math.log(G), rel=1e-12)
    assert r4(c0) == 0.1471 and r4(r.derived["equ_con1_1_log_N"]) == 1.0986
    assert math.isinf(r.derived["tau_D_min"]) and not r.inequality("equ_con1_1").holds
    assert check("A", "S1-cor", options={"gamma_hat_pairs": "p!=q"}).constants["Gamma_hat"] < Gh


# --------------------------------------------------------------------------- thm1_ori
def test_thm1_ori_example_c_printed_form() -> None:
    d = check("C", "S2", "paper", {"psi_l_min": 1}, tau_d=4.6).derived
    assert r4(d["equ_con1_origin_coef_tau_D"]) == 0.1071
    assert r4(d["equ_con1_origin_coef_T"]) == 0.3208
    d0 = check("C", "S2", "paper", tau_d=4.6).derived
    assert r4(d0["equ_con1_origin_coef_tau_D"]) == 0.1087  # psi_l_min = 0 (default)
    assert d0["equ_con1_origin_rhs"] > 0  # printed -0.1600 ("infeasible"): not reproduced
    alt = check("C", "S2", "paper", {"lambda6_reading": "as-printed"}, tau_d=4.6).derived
    assert alt["equ_con1_origin_rhs"] < 0


def test_thm1_ori_dwell_and_verdicts() -> None:
    r = check("C", "S2", "paper")
    assert abs(r.derived["tau_d_min_equ_con2_origin"] - 4.5123) < 1e-3  # all columns
    x = check("C", "S2", "paper", {"tilde_A_columns": "x"})
    assert x.derived["tau_d_min_equ_con2_origin"] < 4.0
    assert r.passed and check("A", "S2", "paper").passed
    rc = check("A", "S2", "computed")
    assert not rc.passed and "N >= N_bound" in rc.failed


def test_s2_values_match_strategy() -> None:
    s = systems.get("C")
    opts = cond.option_defaults("thm1_ori")
    d = cond.resolve_decay(s, "paper")
    got = cond.s2_values(s, 105, 18, d, opts)
    ref = s2_constants(s, 105, 18, "paper")
    for k in ("L1", "L2", "L3", "L4", "L5", "Psi_bar", "Psi_under"):
        assert np.allclose(got[k], getattr(ref, k), rtol=1e-12), k
    off = ~np.eye(2, dtype=bool)
    assert np.allclose(got["L6"][off], ref.L6[off], rtol=1e-12)


# --------------------------------------------------------------------------- thm1_zero
def test_thm1_zero_N_bounds() -> None:
    assert abs(check("A", "S3", "paper").constants["N_bound"] - 29.2091) < 0.04
    assert abs(check("B", "S3", "paper").constants["N_bound"] - 2.1153) < 2e-3
    assert abs(check("C", "S3", "paper").constants["N_bound"] - 20.6266) < 0.03


def test_thm1_zero_verdicts() -> None:
    assert check("C", "S3", "paper").passed and check("C", "S3", "computed").passed
    a = check("A", "S3", "paper")
    assert a.failed == ("equ_con1_zero",)
    assert 0 < a.inequality("equ_con1_zero").margin < 0.01
    assert check("A", "S3", "paper", {"upsilon_tilde_pairs": "p!=q"}).passed
    assert not check("B", "S3", "paper").passed


def test_s3_values_match_strategy() -> None:
    s = systems.get("B")
    d = cond.resolve_decay(s, "paper")
    for opts in (cond.option_defaults("thm1_zero"),
                 {"hat_A_pq": "as-printed", "upsilon3": "table", "upsilon4": "table",
                  "upsilon_tilde_pairs": "all"}):
        got = cond.s3_values(s, 3, d, opts)
        ref = s3_constants(s, 3, "paper", hat_A_pq=opts["hat_A_pq"],
                           upsilon3=opts["upsilon3"], upsilon4=opts["upsilon4"])
        for k, a in (("U1", "U1"), ("U2", "U2"), ("U3", "U3"), ("U4", "U4"),
                     ("xi_tilde", "xi_tilde")):
            assert np.allclose(got[k], getattr(ref, a), rtol=1e-12), k


# --------------------------------------------------------------------------- Strategy 4
def test_thm_time_example_b() -> None:
    for src in ("paper", "computed"):
        r = check("B", "S4-TT", src)
        assert r.passed and r.inequality("equ_DoS").strict
    v = check("B", "S4-TT", "paper").constants
    ref = s4_constants(systems.get("B"), 3, 10, 4, 2.0, "paper").varphi
    assert [v[f"varphi_{i}"] for i in range(1, 6)] == pytest.approx(list(ref), rel=1e-13)
    per = check("B", "S4-TT", "paper", {"switch_term": "per-period"})
    assert per.inequality("equ_DoS").lhs > check("B", "S4-TT", "paper").inequality(
        "equ_DoS").lhs


def test_thm1_ET_phi_range_decides_example_b() -> None:
    """NOTES.md: the range of l in phi decides whether equ_DoS2 holds for Example B."""
    r = check("B", "S4-ET", "paper")
    assert r.failed == ("equ_DoS2",)
    assert r.constants["phi"] == pytest.approx(s4_constants(systems.get("B"), 3).phi)
    assert check("B", "S4-ET", "paper", {"phi_l_max": "n_max-1"}).passed
    assert check("B", "S4-ET", "computed").passed
    assert not check("B", "S4-ET", n_min=4, n_max=4).inequality("n_max < n_min").holds


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("args, kwargs, message", [
    (("A", "S1"), {"tau_d": -1.0}, "tau_d must be a positive number"),
    (("A", "S1"), {"N": 4}, "N must be an odd integer"),
    (("A", "S1"), {"N": 2.5}, "N must be an odd integer"),
    (("A", "S1"), {"T": 0.0}, "T must be a positive number"),
    (("A", "S1"), {"kappa": -0.1}, "kappa must be a non-negative"),
    (("A", "S1"), {"N_max": 0}, "N_max must be an integer >= 1"),
    (("A", "S1"), {"options": {"foo": 1}}, "unknown option(s) ['foo']"),
    (("A", "S1"), {"options": {"b": "blah"}}, "unknown value 'blah' for option 'b'"),
    (("A", "S2"), {"options": {"gamma1_factor": "lemma"}}, "thm1_ori: unknown option"),
    (("A", "S3"), {"options": {"upsilon3": "both"}}, "option 'upsilon3'"),
    (("B", "S1"), {"options": {"b": "printed"}, "N": 3, "tau_d": 2.0, "tau_D": 1.4,
                   "T": 3.5}, "prints no b for system 'B'"),
    (("B", "S2"), {"constants": "paper", "N": 3, "tau_d": 2.0, "tau_D": 1.4, "T": 3.5},
     "prints no rho"),
    (("A", "S4-TT"), {}, "parameter(s) N, tau_d, n_min, n_max required"),
    (("A", "S9"), {}, "unknown strategy 'S9'"),
    (("A", "S1"), {"constants": "bogus"}, "constants must be one of"),
    (("B", "S4-ET"), {"n_min": 2.5}, "n_min must be an integer >= 1"),
    (("A", "S1"), {"tau": 1.0}, "unknown parameter(s) ['tau']"),
])
def test_bad_input_names_the_culprit(args, kwargs, message) -> None:
    with pytest.raises(OptionError) as exc:
        check(*args, **kwargs)
    assert message in str(exc.value)


def test_result_serialises() -> None:
    r = check("A", "S1")
    d = json.loads(json.dumps(r.as_dict()))
    assert d["theorem"] == "thm1" and d["passed"] is False
    assert {i["label"] for i in d["inequalities"]} >= {"equ_con1", "equ_con2"}
    assert "margin = lhs - rhs" in d["margin_convention"]
    assert "verdict: FAIL" in r.table()


# --------------------------------------------------------------------------- feasibility
def test_least_dwell_time_and_explicit_bound() -> None:
    res = feas.least_dwell_time("C", "S2", "paper")
    assert res.explicit == pytest.approx(check("C", "S2", "paper").derived[
        "tau_d_min_equ_con2_origin"])
    expect = check("C", "S2", "paper").derived["tau_d_min_equ_con1_origin"]
    assert res.value == pytest.approx(expect, rel=1e-8)  # equ_con1_origin binds here
    assert check("C", "S2", "paper", tau_d=res.value).passed
    assert not check("C", "S2", "paper", tau_d=res.value * (1 - 1e-6)).passed
    assert math.isinf(feas.least_dwell_time("A", "S1").value)


def test_least_N_is_least() -> None:
    res = feas.least_N("C", "S3", "paper")
    N = int(res.value)
    assert N % 2 == 1 and check("C", "S3", "paper", N=N).passed
    assert not check("C", "S3", "paper", N=N - 2).passed


def test_least_tau_D_corollary_matches_closed_form() -> None:
    res = feas.least_tau_D("C", "S1-cor", "paper", T=1.5)
    assert res.value == pytest.approx(res.explicit, rel=1e-8)
    with pytest.raises(OptionError, match="no tau_D"):
        feas.least_tau_D("B", "S4-TT")


def test_certified_region_overlay_form() -> None:
    tD = np.geomspace(0.5, 50, 7)
    T = np.geomspace(1.5, 60, 5)
    reg = feas.certified_region("C", "S2", N=105, tau_d=9.0, tau_D_grid=tD, T_grid=T,
                                constants="paper")
    assert reg.mask.shape == (5, 7) and reg.margin.shape == (5, 7)
    for i in (0, 4):
        for j in (0, 3, 6):
            assert reg.mask[i, j] == check("C", "S2", "paper", tau_D=tD[j], T=T[i]).passed
    arrays = reg.as_arrays()
    assert set(arrays) == {"tau_D", "T", "mask", "margin", "boundary"}
    j = int(np.nonzero(np.isfinite(reg.boundary))[0][0])
    if reg.boundary[j] > T[0]:
        b = reg.boundary[j]
        assert check("C", "S2", "paper", tau_D=tD[j], T=b).passed
        assert not check("C", "S2", "paper", tau_D=tD[j], T=b * (1 - 1e-6)).passed
    with pytest.raises(OptionError, match="intermittent_region"):
        feas.certified_region("B", "S4-TT")


def test_intermittent_region_example_b() -> None:
    reg = feas.intermittent_region("B", "S4-TT", n_min_grid=[8, 10, 12], n_max_grid=[2, 4, 8])
    assert reg.mask[1, 1]  # the paper's (n_min, n_max) = (10, 4)
    assert reg.mask.shape == (3, 3)


def test_allowable_table_structure() -> None:
    tab = feas.allowable_table("C", "paper")
    assert tab.strategies == ("S1", "S1-cor", "S2", "S3")
    assert tab.certified == {"S1": False, "S1-cor": False, "S2": True, "S3": True}
    md = tab.to_markdown()
    assert md.splitlines()[0] == "| parameter | S1 | S1-cor | S2 | S3 |"
    assert tab.least["S2"]["tau_d"].value <= 9.0
    with pytest.raises(OptionError):
        feas.allowable_table("B")


def test_plot_regions_writes_png(tmp_path) -> None:
    out = feas.plot_regions("B", tmp_path / "regions_B.png", n_grid=8)
    assert out.exists() and out.stat().st_size > 1000


# --------------------------------------------------------------------------- CLI
@pytest.mark.parametrize("system, strategy", [
    ("A", "S1"), ("A", "S1-cor"), ("C", "S2"), ("C", "S3"), ("B", "S4-TT"), ("B", "S4-ET")])
def test_check_cli_json_every_strategy(system, strategy, capsys) -> None:
    rc = cli_main(["check", "--system", system, "--strategy", strategy, "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["strategy"] == strategy and d["theorem"] == cond.THEOREMS[strategy]
    assert d["passed"] == check(system, strategy).passed


def test_check_cli_table_and_flags(capsys) -> None:
    rc = cli_main(["check", "--system", "A", "--strategy", "S1", "--N", "3", "--tau-d", "5.9",
                   "--tau-D", "1.2", "--T", "1.5", "--constants", "paper",
                   "--option", "b=printed", "--kappa", "0", "--n0", "0", "--N-max", "2"])
    out = capsys.readouterr().out
    assert rc == 0 and "Theorem thm1" in out and "PASS" in out and "FAIL" in out
    assert "b = printed" in out
    cli_main(["check", "--system", "A", "--strategy", "S1", "--kappa", "0", "--n0", "0",
              "--json"])
    assert json.loads(capsys.readouterr().out)["constants"]["a"] == pytest.approx(3.0)
    rc = cli_main(["check", "--system", "B", "--strategy", "S4-ET", "--n-min", "10",
                   "--n-max", "4", "--json", "--strict"])
    assert rc == 0


def test_check_cli_errors(capsys) -> None:
    assert cli_main(["check", "--N", "4"]) == 2
    assert "N must be an odd integer" in capsys.readouterr().err
    assert cli_main(["check", "--option", "nonsense"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert cli_main(["check", "--strategy", "S1", "--strict"]) == 1
