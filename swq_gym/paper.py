"""Numbers printed in the paper's simulation section, as data (one place, cited).

``SETTINGS[(example, strategy)]`` holds the design parameters the paper uses for a panel;
``KAPPA_DEFAULT`` and ``N0_DEFAULT`` fill in what the paper never prints (kappa and n0 of
Assumptions DoSF/DoSD), and say so.
"""

from __future__ import annotations

from typing import Any

#: The paper never prints kappa or n0. n0 = 1 is the smallest value that admits any attack under
#: the literal Assumption DoSF (docs/paper-mapping.md); kappa = 0.5 s is our choice.
N0_DEFAULT = 1.0
KAPPA_DEFAULT = 0.5

#: Horizon of the reproduction runs (the paper does not print one; its zooms reach 18.5 s).
T_END_DEFAULT = {"A": 30.0, "B": 20.0, "C": 20.0}

#: Table "Allowable DoS Attack and Switching Signal Parameters" (Example A), Example B and C text.
SETTINGS: dict[tuple[str, str], dict[str, Any]] = {
    ("A", "S1"): {"N": 3, "tau_d": 5.9, "tau_D": 1.2, "T": 1.5, "N_max": 2},
    ("A", "S1-cor"): {"N": 3, "tau_d": 5.9, "tau_D": 1.2, "T": 1.1, "N_max": 2},
    ("A", "S2"): {"N": 125, "tau_d": 9.0, "tau_D": 6.0, "T": 12.0, "n_max": 18, "N_max": 2},
    ("A", "S3"): {"N": 175, "tau_d": 12.0, "tau_D": 20.0, "T": 20.0, "N_max": 2},
    ("B", "S3"): {"N": 3, "tau_d": 2.0, "n_min": 10, "n_max": 4},
    ("B", "S4-TT"): {"N": 3, "tau_d": 2.0, "n_min": 10, "n_max": 4},
    ("B", "S4-ET"): {"N": 3, "tau_d": 2.0, "n_min": 10, "n_max": 4},
    ("C", "S1"): {"N": 3, "tau_d": 5.9, "tau_D": 1.2, "T": 1.5, "N_max": 2},
    ("C", "S1-cor"): {"N": 3, "tau_d": 5.9, "tau_D": 1.2, "T": 1.1, "N_max": 2},
    ("C", "S2"): {"N": 105, "tau_d": 9.0, "tau_D": 5.0, "T": 10.0, "n_max": 18, "N_max": 2},
    ("C", "S3"): {"N": 155, "tau_d": 20.0, "tau_D": 20.0, "T": 20.0, "N_max": 2},
}


def settings(example: str, strategy: str) -> dict[str, Any]:
    """The paper's settings for a panel; raises ``OptionError`` if the paper has none."""
    from .errors import OptionError

    try:
        return dict(SETTINGS[(example, strategy)])
    except KeyError:
        have = sorted(f"{e}/{s}" for e, s in SETTINGS)
        raise OptionError(f"the paper has no panel for example {example!r} with strategy "
                          f"{strategy!r}; it has {have}") from None


def strategy_options(strategy: str, st: dict[str, Any]) -> dict[str, Any]:
    """The strategy options a panel's settings imply (S2: n_max; S4: n_min, n_max, tau_d)."""
    if strategy == "S2" and "n_max" in st:
        return {"n_max": st["n_max"]}
    if strategy in ("S4-TT", "S4-ET"):
        return {k: st[k] for k in ("n_min", "n_max", "tau_d") if k in st}
    return {}


#: The figures of the paper's simulation section: (example, strategies drawn together).
FIGURES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("A", ("S1",)), ("A", ("S2",)), ("A", ("S3",)),
    ("B", ("S3", "S4-TT", "S4-ET")),
    ("C", ("S1",)), ("C", ("S2",)), ("C", ("S3",)),
)
