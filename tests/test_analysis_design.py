"""Design synthesis (swq_gym.analysis.design, `swq-gym design`): every answer is checked by
`check`, the next smaller N is not certified, the constants are valid bounds, bad input is named."""

from __future__ import annotations

import json
import math

import pytest

from swq_gym import bounds as bd
from swq_gym import systems
from swq_gym.analysis.conditions import check
from swq_gym.analysis.design import (
    _FAMILIES,
    _curves,
    budget_names,
    design,
    load_constants,
    optimise_constants,
    write_constants,
)
from swq_gym.cli import main
from swq_gym.errors import OptionError

FAMILY_KEYS = {"rho_lambda": ("rho", "lambda"), "xi_eta": ("xi", "eta"),
               "rho_hat_lambda_hat": ("rho_hat", "lambda_hat"),
               "xi_hat_eta_hat": ("xi_hat", "eta_hat")}


@pytest.mark.parametrize("example,strategy", [("A", "S1"), ("A", "S1-cor"), ("A", "S2"),
                                              ("A", "S3"), ("B", "S4-TT"), ("B", "S4-ET")])
def test_families_are_those_the_theorem_reads(example: str, strategy: str) -> None:
    """The design varies exactly the families whose constants the theorem reports."""
    res = check(example, strategy)
    theorem = res.theorem
    used = set()
    for fam, (c, r) in FAMILY_KEYS.items():
        if any(k.rsplit("_", 1)[0] in (c, r) and k.rsplit("_", 1)[1].isdigit()
               for k in res.constants):
            used.add(fam)
    assert used == set(_FAMILIES[theorem])


def test_every_candidate_is_a_valid_bound() -> None:
    """Each (c, r) the search may pick bounds its matrix for every k (bounds.check)."""
    sysC = systems.get("C")
    curves = _curves(sysC, _FAMILIES["thm1_zero"], "as-printed")
    mats = {fm.c_name: fm.M for fm in bd.family_matrices(sysC)}
    for cv in curves:
        assert cv.rates.size >= 10
        for i in range(0, cv.rates.size, 5):
            rep = bd.check(mats[cv.c_name], float(cv.cs[i]), float(cv.rates[i]))
            assert rep.holds and rep.certified_all_k, (cv.c_name, i, rep.message)
        # the least constant at each rate: a slightly smaller one fails
        i = cv.rates.size // 2
        assert not bd.check(mats[cv.c_name], float(cv.cs[i]) * (1 - 1e-6),
                            float(cv.rates[i])).holds


def test_optimised_never_worse_than_appendix() -> None:
    """The appendix rule's point is the start, so where it certifies the search does too."""
    sysC = systems.get("C")
    params = {"N": 155, "tau_d": 20.0, "tau_D": 20.0, "T": 20.0}
    app = optimise_constants(sysC, "S3", params, rule="appendix").result
    opt = optimise_constants(sysC, "S3", params).result
    assert app.passed and opt.passed
    assert opt.worst_margin <= app.worst_margin


@pytest.mark.parametrize("example,strategy", [("C", "S3"), ("B", "S3"), ("B", "S4-TT"),
                                              ("B", "S4-ET")])
def test_least_N_is_checked_and_N_minus_2_is_not_certified(example: str, strategy: str,
                                                           tmp_path: object) -> None:
    d = design(example, strategy, free="N")
    assert d.certified and math.isfinite(d.setting["N"])
    N = int(d.setting["N"])
    assert N % 2 == 1
    s = systems.get(example)
    path = write_constants(d, tmp_path / "constants.json", s)  # type: ignore[operator]
    params = {k: v for k, v in d.setting.items()}
    res = check(s, strategy, constants=str(path), fill_defaults=False, **params)
    assert res.passed, res.failed
    if N > 1:
        below = design(example, strategy, **{**params, "N": N - 2})
        assert not below.certified
        assert d.below == {"N": N - 2, "certified": False, "failed": list(below.result.failed)}


def test_cli_design_then_check_strict(tmp_path: object, capsys: pytest.CaptureFixture) -> None:
    """`design --json --out DIR` then `check ... --constants DIR/constants.json --strict`."""
    out = tmp_path / "d"  # type: ignore[operator]
    assert main(["design", "--system", "C", "--strategy", "S3", "--free", "N", "--json",
                 "--out", str(out)]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["certified"] is True
    for k in ("N", "tau_d", "tau_D", "T", "margins", "constants"):
        assert k in got
    assert (out / "design.png").is_file() and (out / "design.json").is_file()
    args = ["check", "--system", "C", "--strategy", "S3", "--constants",
            str(out / "constants.json"), "--strict", "--no-paper-defaults"]
    for k in ("N", "tau_d", "tau_D", "T"):
        args += ["--" + k.replace("_", "-"), str(got[k])]
    assert main(args) == 0
    assert "verdict: PASS" in capsys.readouterr().out
    # one N fewer (odd): design says not certified; check with the same constants fails too
    args_below = [a if a != str(got["N"]) else str(got["N"] - 2) for a in args]
    assert main(args_below) == 1
    assert "verdict: FAIL" in capsys.readouterr().out
    assert main(["design", "--system", "C", "--strategy", "S3", "--N", str(got["N"] - 2),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["certified"] is False


def test_strategy_runs_with_the_designed_constants(tmp_path: object) -> None:
    """The strategies read the same file: S3's laws use its hat constants."""
    from swq_gym.strategies.s3 import s3_constants

    s = systems.get("C")
    d = design(s, "S3", free="N")
    path = str(write_constants(d, tmp_path / "c.json", s))  # type: ignore[operator]
    got = s3_constants(s, int(d.setting["N"]), constants=path)
    assert got.as_dict()["constants"].startswith("file:")
    dec = load_constants(path, s)
    assert dec.rho_hat[0] == pytest.approx(d.constants["rho_hat_1"], rel=0, abs=0)


def test_budget_front_points_are_certified_and_tight() -> None:
    d = design("B", "S4-TT", free="budget", points=3)
    assert d.certified and len(d.front) == 3
    for fp in d.front:
        p = {k: int(v) for k, v in fp.params.items()}
        assert design("B", "S4-TT", **p).certified
        if p["n_min"] > 1:
            assert not design("B", "S4-TT", **{**p, "n_min": p["n_min"] - 1}).certified
    assert budget_names("S4-TT") == ("n_min", "n_max")
    assert budget_names("S2") == ("tau_D", "T")


def test_blocking_condition_is_named() -> None:
    """Example A, S1-cor at the paper's dwell: equ_con2_1 fails at every N (it is a dwell
    condition); the design names it and says N does not move it."""
    d = design("A", "S1-cor", free="N", N_limit=2001)
    assert not d.certified and d.setting["N"] == math.inf
    labels = {b["label"]: b["why"] for b in d.blocking}
    assert "equ_con2_1" in labels
    assert "does not depend on N" in labels["equ_con2_1"]
    assert "dwell-time condition" in labels["equ_con2_1"]


def test_least_dwell_is_certified_and_tight() -> None:
    d = design("C", "S2", free="tau_d", N=1001)
    assert d.certified and math.isfinite(d.setting["tau_d"])
    assert d.below is not None and d.below["certified"] is False
    assert d.below["tau_d"] < d.setting["tau_d"] <= d.below["tau_d"] * (1 + 2e-4)


def test_errors_name_the_culprit(tmp_path: object, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(OptionError, match="free"):
        design("A", "S1", free="everything")
    with pytest.raises(OptionError, match="rule"):
        design("A", "S1", rule="best")
    with pytest.raises(OptionError, match="points"):
        design("A", "S1", free="budget", points=1)
    with pytest.raises(OptionError, match="N_limit"):
        design("A", "S1", free="N", N_limit=1000)
    assert main(["design", "--system", "C", "--strategy", "S3", "--free", "N", "--N", "5"]) == 2
    assert "--free N searches N" in capsys.readouterr().err
    # a constants file of another system, and a tampered one
    s = systems.get("C")
    d = design(s, "S3")
    path = write_constants(d, tmp_path / "c.json", s)  # type: ignore[operator]
    with pytest.raises(OptionError, match="computed for system 'C'"):
        load_constants(path, systems.get("A"))
    data = json.loads(path.read_text())
    data["constants"]["rho_hat_1"] = 0.5  # below ||M^0|| = 1: no valid bound
    bad = tmp_path / "bad.json"  # type: ignore[operator]
    bad.write_text(json.dumps(data))
    with pytest.raises(OptionError, match="rho_hat_1/lambda_hat_1"):
        load_constants(bad, s)
    with pytest.raises(OptionError, match="does not exist"):
        load_constants(tmp_path / "none.json", s)  # type: ignore[operator]
    with pytest.raises(SystemExit):
        main(["check", "--system", "C", "--strategy", "S3", "--constants", "nope"])


def test_design_report_generates(tmp_path: object) -> None:
    from swq_gym.analysis.design_report import generate

    path = tmp_path / "design.md"  # type: ignore[operator]
    res = generate(path, cases=[("B", "S4-TT")], examples=(), points=2)
    text = path.read_text()
    assert "| B | S4-TT | thm_time | 3 |" in text
    assert res["least_N"]["B/S4-TT"]["optimised"] == 3.0


def test_study_design_is_certified_and_its_file_checks(tmp_path: object) -> None:
    """The setting the demo's certified sweep and the falsifier use on Example B."""
    from swq_gym.analysis.design import study_design

    sd = study_design("B", tmp_path)
    assert sd["strategy"] == "S3" and sd["design"]["certified"] is True
    d = sd["design"]
    res = check("B", "S3", constants=sd["constants"], fill_defaults=False,
                **{k: d[k] for k in ("N", "tau_d", "tau_D", "T")})
    assert res.passed


@pytest.mark.parametrize("argv, suggests", [
    (["--system", "C", "--strategy", "S3", "--free", "N"], "--strict"),  # certified
    (["--system", "A", "--strategy", "S1"], "check"),  # not certified: check shows why
    (["--system", "A", "--strategy", "S1", "--free", "N", "--N-limit", "5"], None),  # N = inf
])
def test_design_suggests_only_commands_that_succeed(argv: list[str], suggests: str | None,
                                                    tmp_path: object,
                                                    capsys: pytest.CaptureFixture) -> None:
    """`design --out DIR` prints a `swq-gym check` command that exits 0, or none (issue 27:
    it used to suggest `check --N inf`, which check rejects, and `--strict` on a failing
    setting)."""
    import re
    import shlex

    out = tmp_path / "d"  # type: ignore[operator]
    assert main(["design", *argv, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    m = re.search(r"check with `(swq-gym check [^`]*)`", text)
    if suggests is None:
        assert m is None and "no setting to check" in text and "N = inf" in text
        return
    assert m is not None, text
    cmd = shlex.split(m.group(1))
    assert ("--strict" in cmd) == (suggests == "--strict")
    assert main(cmd[1:]) == 0
