"""Fidelity kept (issue 16, item 4): the same commands give the same trajectories, bit for bit.

``tests/data/fidelity`` holds reference traces of every engine (the reference simulator, the
``swq-gym simulate`` command, the batched engine exact and fast, the attacker envs scalar and
vector on every core, the defender envs) on the paper's (example, strategy) pairs, seeds 0-2,
written by ``scripts/save_traces.py`` (docs/fidelity.md). Each manifest entry is replayed here
with the same function of the same arguments (``save_traces.run_entry``) and every array must
have the recorded sha256 (dtype, shape and bytes): states, ranges, centres, flags, modes, cases,
observations, rewards, infos. An entry whose ``tolerance`` is set (only with a written reason,
where the order of arithmetic changed) compares its floating arrays within that relative
tolerance instead; everything else stays exact.

If the archive was saved under other numpy/scipy/numba versions than the running ones, the
tests still run (the bits normally match) and warn; a failure message names the versions.
"""

from __future__ import annotations

import fnmatch
import importlib.util
import json
import sys
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ARCHIVE = ROOT / "tests" / "data" / "fidelity"
SCRIPT = ROOT / "scripts" / "save_traces.py"


def _load_script() -> ModuleType:
    """``scripts/save_traces.py`` as a module: the replay runs its functions, not copies."""
    spec = importlib.util.spec_from_file_location("save_traces", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("save_traces", mod)
    spec.loader.exec_module(mod)
    return mod


st = _load_script()
MANIFEST: dict[str, Any] = json.loads((ARCHIVE / st.MANIFEST).read_text())
ENTRIES: list[dict[str, Any]] = MANIFEST["entries"]


def _version_changes(saved: dict[str, str]) -> dict[str, tuple[str, str]]:
    """``{package: (saved, running)}`` for the versions that differ."""
    now = st.library_versions()
    return {k: (v, now.get(k, "missing")) for k, v in saved.items() if now.get(k) != v}


def _version_note(entry: dict[str, Any]) -> str:
    changes = _version_changes(entry["versions"])
    if not changes:
        return ""
    return ("\nnote: the entry was saved under other versions than the running ones: "
            + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in changes.items()))


def expected_digests(entry: dict[str, Any]) -> dict[str, str]:
    """Every array key of an entry and its sha256 (a ``same_as`` key has its target's)."""
    out = dict(entry["sha256"])
    for key, how in entry["stored_as"].items():
        if "same_as" in how:
            out[key] = entry["sha256"][how["same_as"]]
    return out


def _first_difference(a: np.ndarray, b: np.ndarray) -> str:
    """Where and by how much two arrays of one shape differ (NaNs in the same place agree)."""
    if a.dtype.kind in "fc":
        same = (a == b) | (np.isnan(a) & np.isnan(b))
    else:
        same = a == b
    bad = np.argwhere(~np.asarray(same))
    if bad.size == 0:  # equal values, other bits (e.g. -0.0 and 0.0, NaN payloads)
        return "equal values with different bits (signed zeros or NaN payloads)"
    text = f"{len(bad)} of {a.size} elements differ, first at {tuple(int(i) for i in bad[0])}"
    if a.dtype.kind in "fc" and b.dtype.kind in "fc":
        with np.errstate(all="ignore"):
            diff = np.abs(a.astype(np.float64) - b.astype(np.float64))
            scale = np.maximum(np.abs(a), np.abs(b)).astype(np.float64)
            rel = np.where(scale > 0, diff / scale, 0.0)
        text += (f"; max |diff| {np.nanmax(np.where(same, 0.0, diff)):.3g}, max relative "
                 f"{np.nanmax(np.where(same, 0.0, rel)):.3g}")
    else:
        i = tuple(int(j) for j in bad[0])
        text += f": now {a[i]!r}, saved {b[i]!r}"
    return text


def describe(key: str, now: np.ndarray, saved: np.ndarray | None) -> str:
    """One line saying how a replayed array differs from the saved one."""
    if saved is None:
        return f"{key}: no stored value to compare with"
    if now.dtype != saved.dtype or now.shape != saved.shape:
        return (f"{key}: now {now.dtype}{list(now.shape)}, saved "
                f"{saved.dtype}{list(saved.shape)}")
    return f"{key}: {_first_difference(now, saved)}"


def within_tolerance(key: str, now: np.ndarray, saved: np.ndarray,
                     tol: dict[str, Any]) -> bool:
    """Whether ``now`` equals ``saved`` within an entry's documented tolerance.

    Floating arrays (of the keys matching the globs ``tol["keys"]``, default all) may differ by
    ``rtol`` relative (``rtol_float32`` for float32 arrays, default ``rtol``), NaNs in the same
    places: element by element (``tol["scale"] == "element"``, the default: ``|a - b| <= rtol
    max(|a|, |b|)``) or against the array's largest finite magnitude (``"array"``, for a
    trajectory that decays by orders of magnitude). Every other array (flags, modes, cases,
    strings) stays exact."""
    if now.dtype != saved.dtype or now.shape != saved.shape:
        return False
    if now.dtype.kind != "f" or not any(fnmatch.fnmatch(key, p) for p in tol.get("keys", ["*"])):
        return bool(now.tobytes() == saved.tobytes())
    rtol = float(tol.get("rtol_float32", tol["rtol"]) if now.dtype == np.float32 else tol["rtol"])
    nan_now, nan_saved = np.isnan(now), np.isnan(saved)
    if not np.array_equal(nan_now, nan_saved):
        return False
    a, b = now[~nan_now].astype(np.float64), saved[~nan_saved].astype(np.float64)
    if not np.array_equal(np.isinf(a), np.isinf(b)) or not np.array_equal(a[np.isinf(a)],
                                                                          b[np.isinf(b)]):
        return False
    fin = np.isfinite(a)
    a, b = a[fin], b[fin]
    if tol.get("scale", "element") == "array":
        bound = rtol * (float(np.max(np.abs(b))) if b.size else 0.0)
    else:
        bound = rtol * np.maximum(np.abs(a), np.abs(b))
    return bool(np.all(np.abs(a - b) <= bound))


@pytest.fixture(scope="module", autouse=True)
def _warn_on_versions() -> None:
    """The archive may come from other versions: the replay runs anyway, and says so."""
    changes = _version_changes(MANIFEST["versions"])
    if changes:
        warnings.warn("fidelity archive saved under " + ", ".join(
            f"{k} {a} (running {b})" for k, (a, b) in changes.items())
            + "; replaying anyway, bits normally match", stacklevel=1)


def test_archive_is_intact() -> None:
    """Every stored array is there and has the manifest's digest (the archive is not
    corrupted, and a hand-edited array is caught even before any replay)."""
    problems = []
    for entry in ENTRIES:
        stored = st.load_entry(ARCHIVE, entry)
        want = expected_digests(entry)
        if set(stored) != set(want):
            problems.append(f"{entry['name']}: keys missing {sorted(set(want) - set(stored))}, "
                            f"extra {sorted(set(stored) - set(want))}")
            continue
        problems += [f"{entry['name']}: {k} does not match its sha256" for k, v in
                     stored.items() if st.array_sha256(v) != want[k]]
        tol = entry.get("tolerance")
        if tol is not None and not (isinstance(tol, dict) and tol.get("why") and "rtol" in tol):
            problems.append(f"{entry['name']}: a tolerance needs 'rtol' and a written 'why'")
    assert not problems, "\n".join(problems)


def test_manifest_is_the_plan() -> None:
    """The archive holds what ``save_traces.py`` would save now (same entries, same
    arguments): changing the plan without re-saving is caught."""
    saved = {e["name"]: (e["kind"], e["args"]) for e in ENTRIES}
    plan = {e["name"]: (e["kind"], json.loads(json.dumps(e["args"]))) for e in st.plan()}
    assert saved == plan, ("the fidelity plan changed: re-save with .venv/bin/python "
                           "scripts/save_traces.py --reason TEXT (docs/fidelity.md)")


def test_every_engine_and_id_is_covered() -> None:
    """Every paper pair has its loop, CLI, attacker (scalar, vector) and defender entries, and
    every registered env id (and every core the envs offer for it) is replayed."""
    from swq_gym.envs.registration import ENTRIES as ID_ENTRIES

    kinds = {(e["example"], e["strategy"], e["kind"]) for e in ENTRIES}
    for example, strategies in st.PAIRS.items():
        for s in strategies:
            for kind in st.RUNNERS:
                assert (example, s, kind) in kinds, f"no {kind} entry for {example}/{s}"
    ids = {e["args"].get("env_id") for e in ENTRIES}
    # the built-in ids (a plug-in registered by another test in this process has its own
    # tests, tests/test_plugins.py, and no trace here)
    builtin = {i for e in ID_ENTRIES for i in (e.attacker_id, e.defender_id)}
    missing = sorted(builtin - ids)
    assert not missing, f"registered ids without fidelity traces: {missing}"
    cores = {(e["kind"], c) for e in ENTRIES for c in e["args"].get("cores", [])}
    assert {("attacker-env", "auto"), ("attacker-env", "rows"), ("attacker-vec", "auto"),
            ("attacker-vec", "batched")} <= cores
    engines = {g for e in ENTRIES for g in e["args"].get("engines", [])}
    assert engines == {"simulate", "batch-exact", "batch-fast"}


@pytest.mark.parametrize("entry", ENTRIES, ids=[e["name"] for e in ENTRIES])
def test_replays_bit_for_bit(entry: dict[str, Any]) -> None:
    """The entry's command, run again, gives every array with the recorded digest."""
    now = st.run_entry(entry)
    want = expected_digests(entry)
    head = f"{entry['name']} ({entry['command']})"
    assert set(now) == set(want), (
        f"{head}: arrays missing {sorted(set(want) - set(now))}, new "
        f"{sorted(set(now) - set(want))}" + _version_note(entry))
    changed = [k for k, v in now.items() if st.array_sha256(v) != want[k]]
    if not changed:
        return
    stored = st.load_entry(ARCHIVE, entry)
    # ``core_kind`` (env.unwrapped.engine_kind) was recorded under the engine names before issue
    # 28 (rows, fused); today's are reference and compiled: compare through the renaming
    # (save_traces.ARCHIVE_ENGINE_NAMES) rather than re-save the archive
    changed = [k for k in changed if not (
        k.endswith("core_kind") and k in stored and np.array_equal(
            np.vectorize(lambda v: st.ARCHIVE_ENGINE_NAMES.get(v, v), otypes=[str])(stored[k]),
            now[k]))]
    if not changed:
        return
    tol = entry.get("tolerance")
    if tol is not None:
        changed = [k for k in changed
                   if not within_tolerance(k, now[k], stored[k], tol)]
        if not changed:
            return
    lines = [describe(k, now[k], stored.get(k)) for k in changed]
    pytest.fail(f"{head}: {len(changed)} of {len(now)} arrays changed"
                + (f" beyond the documented tolerance {tol}" if tol else "") + ":\n  "
                + "\n  ".join(lines) + _version_note(entry)
                + "\n(docs/fidelity.md: traces must replay identically; re-save only with a "
                  "documented reason)")
