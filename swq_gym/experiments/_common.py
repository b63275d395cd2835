"""Shared helpers of the experiments: strategy/env-id resolution, the ``agents`` import, JSON."""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write_text
from ..envs.registration import ATTACKER_IDS, DEFENDER_IDS

#: Short strategy names accepted on the command line (S1 == "S1", "S4TT" == "S4-TT", ...).
ALIASES = {"S1COR": "S1-cor", "S4TT": "S4-TT", "S4ET": "S4-ET"}


def strategy_name(s: str) -> str:
    """``"S1"``, ``"s1-cor"``, ``"S4TT"`` or an env id -> the strategy name."""
    for table in (ATTACKER_IDS, DEFENDER_IDS):
        for k, v in table.items():
            if s == v:
                return k
    key = s.upper().replace("-", "").replace("_", "")
    if key in ALIASES:
        return ALIASES[key]
    from .. import strategies

    if s in strategies.names():
        return s
    for k in strategies.names():
        if k.upper().replace("-", "").replace("_", "") == key:
            return k
    strategies.spec(s)  # raises: an unknown strategy, named with the registered ones
    raise AssertionError(s)  # pragma: no cover


def env_id(strategy: str, side: str = "attacker") -> str:
    st = strategy_name(strategy)
    table = ATTACKER_IDS if side == "attacker" else DEFENDER_IDS
    return table[st]


def agents_module() -> Any:
    """Import the top-level ``agents`` package (a sibling of ``swq_gym`` in the source tree).

    ``pyproject.toml`` should list ``agents*`` in ``[tool.setuptools.packages.find] include``;
    until it does, an editable install does not expose it, so fall back to the source root.
    """
    try:
        import agents
    except ImportError:
        root = str(Path(__file__).resolve().parents[2])
        if root not in sys.path:
            sys.path.insert(0, root)
        import agents
    return agents


def jsonable(v: Any) -> Any:
    """Plain JSON types (NaN/inf -> None)."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, Path):
        return str(v)
    return v


def write_json(path: Path, obj: Any) -> Path:
    """``obj`` as JSON (NaN/inf as null), written atomically."""
    return atomic_write_text(Path(path), json.dumps(jsonable(obj), indent=2))


def progress_default(progress: bool | None) -> bool:
    """tqdm's ``disable`` for a ``progress`` flag (:func:`swq_gym._io.show_progress`: True
    shows bars, False hides them, None, the commands' default, shows them only on a terminal);
    new code calls :func:`swq_gym._io.progress_bar`."""
    from .._io import show_progress

    return not show_progress(progress)


#: The model files :func:`pickle_warning` has warned about in this process.
_WARNED: set[str] = set()


def pickle_warning(path: Path) -> None:
    """Say once per process and file that an SB3 zip holds pickles (a demo that evaluates one
    model on two seed sets loads it twice and says it once)."""
    key = str(Path(path).resolve())
    if key in _WARNED:
        return
    _WARNED.add(key)
    print(f"note: loading {path}: SB3 .zip files contain pickles, and loading one can run code "
          "from it. Only the path you named is loaded; load only files you trust.",
          file=sys.stderr)


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The checkpoint with the most steps in ``run_dir/checkpoints`` (None if none). Here, not
    in ``train``, so that ``evaluate`` and ``train`` import it without importing each other."""
    best: tuple[int, Path] | None = None
    for p in (Path(run_dir) / "checkpoints").glob("*_steps.zip"):
        m = re.search(r"_(\d+)_steps\.zip$", p.name)
        if m and (best is None or int(m.group(1)) > best[0]):
            best = (int(m.group(1)), p)
    return None if best is None else best[1]
