"""Save the fidelity archive: reference traces of every engine, strategy and example (issue 16,
item 4 "Fidelity kept").

Before an engine refactor, this records what the library's public code paths produce today on
the paper's pairs (A: S1, S1-cor, S2, S3; B: S3, S4-TT, S4-ET; C: S1, S1-cor, S2, S3), seeds
0, 1, 2, so that ``tests/test_fidelity.py`` can prove afterwards that the same commands give the
same trajectories, bit for bit (docs/fidelity.md). One entry (one ``.npz``) per pair and kind
(:data:`RUNNERS`):

* ``loop``: the closed-loop engines on the panel's seeded scenario
  (:func:`swq_gym.scenarios.paper_scenario`: a random DoS schedule within the panel's budget,
  the panel's switching signal): ``simulate.*``, the reference :func:`swq_gym.loop.simulate`
  as ``swq-gym reproduce`` calls it (every array of the :class:`~swq_gym.loop.Trace` and its
  summary); ``batch-exact.*`` and ``batch-fast.*``, :class:`swq_gym.engines.batch.BatchLoop` with
  ``exact=True`` / ``False`` and the three seeds' scenarios as its rows (S1, S1-cor, S2, S3,
  S4-TT, S4-ET: the strategies with a batched form, :data:`swq_gym.engines.batch.BATCHED`).
* ``cli``: ``swq-gym simulate --summary --out FILE.npz`` with the paper's defaults (its own
  scenario rule, :func:`swq_gym.cli.default_switching`): the written trace and the JSON line.
* ``attacker-env``: ``gym.make(<attacker id>, system=<example>, engine=...)`` with a seeded policy
  that respects ``action_masks()`` (and now and then tries a masked jam, so the budget's
  blocking path runs too); ``auto.*``, the default core (the compiled fused core of
  :mod:`swq_gym.engines.kernels` for S1 and S1-cor, the reference rows otherwise), and for S1 and
  S1-cor ``rows.*``. The S2, S3, S4-TT and S4-ET entries were recorded before their envs'
  default became the fused core: their ``auto.*`` arrays are pinned to the core ``"auto"``
  chose then (:data:`RECORDED_AUTO`, the entry's ``auto_core`` argument: ``rows``), and their
  ``fused.*`` arrays, added later (S2/S3 first, then S4-TT/S4-ET once ``kernels.s4_period``
  ran them), are the fused core's. The S4 entries run the envs' default options, so S4-ET's
  decoder is ``"replay"``: its ``"as-printed"`` decoder is not on the fused core
  (:func:`swq_gym.envs.fused.fused_unsupported`), and an entry using it would get no
  ``fused.*`` arrays.
* ``attacker-vec``: ``gym.make_vec(<attacker id>, num_envs=4, vectorization_mode=
  "vector_entry_point", engine=...)``, rows seeded 0..3, through an autoreset; ``auto.*`` (fused
  for S1/S1-cor; S2, S3 and S4 pinned to ``batched`` by ``auto_core``, as recorded)
  and for S1 and S1-cor ``batched.*``, for S2, S3, S4-TT and S4-ET ``fused.*``.
* ``defender-env``: ``gym.make(<defender id>, system=<example>, ...)`` with a seeded switching
  policy. Its defaults (``obs``, ``reward``, ``attacker``, ``mission``) are passed explicitly
  as they are today (:data:`DEFENDER_DEFAULTS`): if the defender env's defaults or their
  meaning change, these entries must be re-saved with that reason.

An entry's arrays are a pure function of its manifest arguments (:func:`run_entry`); the test
replays them with these same functions. The manifest records each entry's command, the
versions, and the sha256 of every array; the ``.npz`` stores exact duplicates once and some
arrays as a bitwise XOR with a near-equal one (:func:`pack`, lossless; :func:`load_entry` undoes
it), which keeps the archive small. Run::

    .venv/bin/python scripts/save_traces.py --reason "first archive, before the engine refactor"
    .venv/bin/python scripts/save_traces.py --only defender-env --reason "defender reward changed (#17)"
    .venv/bin/python scripts/save_traces.py --list

Writing over an existing archive needs ``--reason`` (recorded in the manifest's history):
re-saving is legitimate only with a documented reason (docs/fidelity.md).
"""

from __future__ import annotations

import os

# One BLAS thread, as the Makefile and tests/conftest.py pin it (and before numpy is imported):
# on a busy 2-core machine OpenBLAS' spinning threads slow the constants tables tenfold.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import fnmatch  # noqa: E402
import hashlib  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import zlib  # noqa: E402
from collections.abc import Callable, Mapping, Sequence  # noqa: E402
from importlib import metadata  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: Where the archive lives (one ``.npz`` per entry, and ``manifest.json``).
ARCHIVE = ROOT / "tests" / "data" / "fidelity"
MANIFEST = "manifest.json"
#: Format of the manifest (bump when the layout of an entry changes).
FORMAT = 1

#: The pairs the paper runs (its figures and Table "Allowable DoS"), example by example.
PAIRS: dict[str, tuple[str, ...]] = {
    "A": ("S1", "S1-cor", "S2", "S3"),
    "B": ("S3", "S4-TT", "S4-ET"),
    "C": ("S1", "S1-cor", "S2", "S3"),
}
SEEDS: tuple[int, ...] = (0, 1, 2)
#: Sampling periods of a ``loop`` run (A: 7.5 s; B and C: 15 s), and of a ``cli`` run.
PERIODS = 150
CLI_PERIODS = 25
#: Env steps per scalar run, and the episode length (``max_episode_steps``): every scalar run
#: goes through one truncation and a reset without a seed (the episode generator continues).
ENV_STEPS = 100
ENV_EPISODE = 80
#: Vector runs: ``num_envs`` rows seeded ``0 .. num_envs - 1``, steps past one autoreset.
VEC_ENVS = 4
VEC_STEPS = 72
VEC_EPISODE = 56
#: The policies: each step draws one uniform number ``u`` per row (a fixed stream, whatever the
#: trajectory); the attacker jams when ``u < JAM_P`` and the mask allows it, or when ``u <
#: TRY_P`` even though it does not (the env must block and flag it); the defender likewise.
JAM_P, JAM_TRY_P = 0.4, 0.05
SWITCH_P, SWITCH_TRY_P = 0.3, 0.03
#: The defender env's defaults today, passed explicitly (see the module docstring). The dwell
#: clock starts free (``dwell_from_start=False``), so short runs of Example A switch at all.
DEFENDER_DEFAULTS: dict[str, Any] = {
    "obs": "realistic", "reward": "excess", "attacker": "random", "mission": "random",
    "dwell_from_start": False,
}

Arrays = dict[str, np.ndarray]


# ----------------------------------------------------------------------------- helpers
def _period_inputs(switching: Any, dos: Any, tau: float, K: int) -> tuple[
        np.ndarray, list[list[tuple[float, int]]], np.ndarray, np.ndarray]:
    """``(mode_at, inside, on_grid, lost)`` of a scenario, as :func:`swq_gym.loop.simulate`
    derives them (``lost`` has ``K + 1`` instants)."""
    mode_at, inside = switching.periods(tau, K)
    on_grid = switching.on_grid(tau, K)
    lost = dos.lost_mask(tau, K + 1)
    return mode_at, inside, on_grid, lost


def _trace_arrays(tr: Any, prefix: str) -> Arrays:
    """Every array of a :class:`swq_gym.loop.Trace` (the keys of ``Trace.save``) and its
    summary as a JSON string."""
    out: Arrays = {
        "t": tr.t, "x": tr.x, "sigma": tr.sigma, "sigma_hat": tr.sigma_hat,
        "delivered": tr.delivered, "decoded": tr.decoded, "u": tr.u,
        "enc_range": tr.enc_range, "dec_range": tr.dec_range, "enc_centre": tr.enc_centre,
        "dec_centre": tr.dec_centre, "saturated": tr.saturated, "uniform": tr.uniform,
        "case": tr.case, "switch_times": tr.switching.times, "switch_modes": tr.switching.modes,
        "initial_mode": np.asarray(tr.switching.initial_mode, dtype=np.int64),
        "dos_start": tr.dos.starts, "dos_end": tr.dos.ends,
        "premise_ok": np.asarray(tr.premise_ok), "stop_reason": np.asarray(tr.stop_reason),
        "bits_per_packet": np.asarray(tr.bits_per_packet, dtype=np.int64),
        "summary_json": np.asarray(json.dumps(tr.summary(), sort_keys=True)),
    }  # fmt: skip
    return {f"{prefix}{k}": np.asarray(v) for k, v in out.items()}


def _flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested info dict as ``{"a.b": value}``."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _stack_records(records: Sequence[Mapping[str, Any]], prefix: str) -> Arrays:
    """Per-step records (dicts of scalars or equal-shaped arrays) as one array per key, over the
    steps. A key absent from some steps gets a ``<key>.present`` mask and a filler (NaN, 0,
    False or "") where absent; strings are unicode arrays (no pickles in the archive)."""
    keys: list[str] = []
    for r in records:
        keys.extend(k for k in r if k not in keys)
    out: Arrays = {}
    for key in sorted(keys):
        vals = [r.get(key) for r in records]
        present = np.array([v is not None for v in vals])
        sample = np.asarray(next(v for v in vals if v is not None))
        if sample.dtype == object or sample.dtype.kind in "US":
            filled = [np.asarray(v if v is not None else np.full(sample.shape, ""), dtype=str)
                      for v in vals]
            out[prefix + key] = np.stack(filled).astype(str)
        else:
            kind = sample.dtype.kind
            fill: Any = np.nan if kind == "f" else (False if kind == "b" else 0)
            filled = [np.asarray(v) if v is not None else np.full(sample.shape, fill,
                                                                  dtype=sample.dtype)
                      for v in vals]
            out[prefix + key] = np.stack(filled)
        if not present.all():
            out[f"{prefix}{key}.present"] = present
    return out


def library_versions() -> dict[str, str]:
    """The versions that produced (or replay) an archive."""
    import scipy

    out = {"python": platform.python_version(), "numpy": np.__version__,
           "scipy": scipy.__version__}
    for dist in ("numba", "gymnasium", "swq-gym"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:  # pragma: no cover - a broken install
            out[dist] = "missing"
    return out


def array_sha256(a: np.ndarray) -> str:
    """sha256 of an array's dtype, shape and bytes (C order): equal digests, equal bits."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256()
    h.update(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


# ----------------------------------------------------------------------------- engines
def _simulate_seed(example: str, strategy: str, seed: int, periods: int) -> Arrays:
    """One ``simulate`` run: the panel's seeded scenario, then :func:`swq_gym.loop.simulate`
    with the panel's settings (the path of ``swq-gym reproduce``)."""
    from swq_gym import paper, systems
    from swq_gym.loop import simulate
    from swq_gym.scenarios import paper_scenario

    t_end = periods * systems.get(example).tau_s
    system, st, sc = paper_scenario(example, strategy, seed, t_end)
    tr = simulate(system, strategy, st["N"], t_end, sc.switching, sc.dos,
                  **paper.strategy_options(strategy, st))
    out = _trace_arrays(tr, "")
    out["scenario"] = np.asarray(sc.description)
    return out


#: What a :class:`~swq_gym.engines.batch.BatchLoop` row records: its state at every instant ``t_0 ..
#: t_K`` (the initial state, then after each step), and the records of each instant ``t_0 ..
#: t_K`` that a step leaves (the decoder's range and centre after its update at ``t_k``, the
#: flags and the case), in the layout of a :class:`~swq_gym.loop.Trace`.
BATCH_STATE = ("x", "e", "u", "q", "k", "enc_range", "enc_centre", "stopped", "premise_ok")
BATCH_RECORDS = ("dec_range", "dec_centre", "saturated", "uniform", "delivered", "case",
                 "sent_range")


def _batch(example: str, strategy: str, seeds: Sequence[int], periods: int,
           exact: bool) -> Arrays:
    """:class:`swq_gym.engines.batch.BatchLoop` (``exact``) with one row per seed, each row fed its
    seed's ``simulate`` scenario (lost packets, modes, switches at and inside periods).

    Arrays are seed-major, as a :class:`~swq_gym.loop.Trace`'s (``x``: (seeds, K + 1, n)). The
    loop takes one step past the horizon, so that the records of ``t_K`` exist (what
    ``simulate`` records at ``t_K`` with ``ClosedLoop.finish``); the state after that step is
    not recorded."""
    from swq_gym import paper, systems
    from swq_gym.engines.batch import BatchLoop
    from swq_gym.scenarios import paper_scenario

    system = systems.get(example)
    tau, K = system.tau_s, periods
    scen = [paper_scenario(example, strategy, s, K * tau) for s in seeds]
    st = scen[0][1]
    inputs = [_period_inputs(sc.switching, sc.dos, tau, K) for _, _, sc in scen]
    loop = BatchLoop(system, strategy, st["N"], batch=len(seeds), exact=exact,
                     initial_mode=[sc.switching.initial_mode for _, _, sc in scen],
                     **paper.strategy_options(strategy, st))
    state: dict[str, list[np.ndarray]] = {f: [np.array(getattr(loop, f))] for f in BATCH_STATE}
    rec: dict[str, list[np.ndarray]] = {f: [] for f in BATCH_RECORDS}
    for k in range(K + 1):
        lost = np.array([inp[3][k] for inp in inputs])
        mode = np.array([inp[0][k] for inp in inputs])
        at = np.array([inp[2][k] for inp in inputs])
        ins = {i: inp[1][k] for i, inp in enumerate(inputs) if k < K and inp[1][k]}
        loop.step(lost, mode, at, ins)
        if k < K:
            for f in BATCH_STATE:
                state[f].append(np.array(getattr(loop, f)))
        for f in BATCH_RECORDS:
            rec[f].append(np.array(getattr(loop, f)))
    out: Arrays = {f: np.moveaxis(np.stack(v), -1, 0).copy() for f, v in
                   (*state.items(), *rec.items())}  # rows are BatchLoop's last axis
    out["stop_reason"] = np.asarray(list(loop.stop_reason), dtype=str)
    return out


def run_loop(example: str, strategy: str, seeds: Sequence[int], periods: int,
             engines: Sequence[str]) -> Arrays:
    """The closed-loop engines on the panel's seeded scenarios: ``simulate`` (the reference,
    one run per seed) and ``batch-exact`` / ``batch-fast`` (one
    :class:`~swq_gym.engines.batch.BatchLoop` whose rows are the seeds), keys ``<engine>.<name>``."""
    out: Arrays = {}
    for engine in engines:
        if engine == "simulate":
            arrays = stack_seeds({f"seed{s}.{k}": v for s in seeds
                                  for k, v in _simulate_seed(example, strategy, s,
                                                             periods).items()})
        elif engine in ("batch-exact", "batch-fast"):
            arrays = _batch(example, strategy, seeds, periods, exact=engine == "batch-exact")
        else:
            raise ValueError(f"unknown loop engine {engine!r}")
        out.update({f"{engine}.{k}": v for k, v in arrays.items()})
    return out


def cli_argv(example: str, strategy: str, seed: int, periods: int, out: str) -> list[str]:
    """The ``swq-gym simulate`` command line of a ``cli`` run (``out``: the trace file)."""
    from swq_gym import systems

    t_end = periods * systems.get(example).tau_s
    return ["simulate", "--system", example, "--strategy", strategy, "--seed", str(seed),
            "--t-end", repr(t_end), "--summary", "--out", out]


def run_cli(example: str, strategy: str, seeds: Sequence[int], periods: int) -> Arrays:
    """``swq-gym simulate --summary --out FILE.npz`` in this process (:func:`swq_gym.cli.main`):
    the trace file's arrays (:func:`swq_gym.loop.load_trace`) and the printed JSON line."""
    from swq_gym.cli import main
    from swq_gym.loop import load_trace

    out: Arrays = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            argv = cli_argv(example, strategy, seed, periods, str(Path(tmp) / f"t{seed}.npz"))
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                rc = main(argv)
            if rc != 0:
                raise RuntimeError(f"swq-gym {' '.join(argv)} exited with status {rc}")
            for k, v in load_trace(argv[-1]).items():
                if k != "system":  # system_json holds it
                    out[f"seed{seed}.file.{k}"] = np.asarray(v)
            summary = json.loads(buf.getvalue())
            out[f"seed{seed}.summary_json"] = np.asarray(json.dumps(summary, sort_keys=True))
    return stack_seeds(out)


def _attacker_policy(u: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Jam where ``u < JAM_P`` and allowed, or ``u < JAM_TRY_P`` regardless (blocked path)."""
    return np.asarray(((u < JAM_P) & allowed) | (u < JAM_TRY_P), dtype=bool)


def _defender_policy(u: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Switch where ``u < SWITCH_P`` and allowed, or ``u < SWITCH_TRY_P`` regardless."""
    return np.asarray(((u < SWITCH_P) & allowed) | (u < SWITCH_TRY_P), dtype=bool)


def _scalar_run(env: Any, seed: int, steps: int,
                policy: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Arrays:
    """``steps`` steps of a scalar env: reset with ``seed``, then without a seed after each
    episode end; the policy reads one uniform number per step from ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    resets_obs, resets_info = [obs], [_flat(info)]
    rows: list[dict[str, Any]] = []
    for _ in range(steps):
        mask = np.asarray(env.unwrapped.action_masks())
        action = int(policy(rng.random(1), mask[1:2])[0])
        obs, reward, terminated, truncated, info = env.step(action)
        rows.append({"mask": mask, "action": np.int64(action), "obs": obs,
                     "reward": np.float64(reward), "terminated": bool(terminated),
                     "truncated": bool(truncated),
                     **{f"info.{k}": v for k, v in _flat(info).items()}})
        if terminated or truncated:
            obs, info = env.reset()
            resets_obs.append(obs)
            resets_info.append(_flat(info))
    out = _stack_records(rows, "step.")
    out["reset.obs"] = np.stack(resets_obs)
    out.update(_stack_records(resets_info, "reset.info."))
    return out


def run_attacker_env(env_id: str, example: str, seeds: Sequence[int], steps: int,
                     max_episode_steps: int, cores: Sequence[str],
                     auto_core: str | None = None) -> Arrays:
    """``gym.make(env_id, system=example, engine=core, verbose_info=True)``, one run per seed
    and core; keys ``<core>.<name>``. ``auto_core``: the core that ``"auto"`` chose when the
    entry was recorded, pinned (:data:`RECORDED_AUTO`): the ``auto.*`` arrays are made with it."""
    import gymnasium as gym

    import swq_gym  # noqa: F401 - registers the ids

    out: Arrays = {}
    for core in cores:
        per: Arrays = {}
        for seed in seeds:
            env = gym.make(env_id, system=example, engine=_pinned(core, auto_core),
                           verbose_info=True, max_episode_steps=max_episode_steps)
            per[f"seed{seed}.core_kind"] = np.asarray(env.unwrapped.engine_kind)  # type: ignore[attr-defined]
            per.update({f"seed{seed}.{k}": v for k, v in
                        _scalar_run(env, seed, steps, _attacker_policy).items()})
            env.close()
        out.update({f"{core}.{k}": v for k, v in stack_seeds(per).items()})
    return out


#: The core that ``engine="auto"`` chose when an attacker entry was recorded, where ``"auto"``
#: chooses another today, by (kind, strategy): the replay pins it, so that a change of default
#: engine (not of laws) leaves the archive as it was. Since the fused kernel runs S2 and S3
#: (#16, branch fused), their envs' default is the fused core; their entries were recorded on
#: the rows core (scalar) and the batched core (vector). The fused core's S2/S3 parity with the
#: batched core is tests/test_fused_origin.py.
RECORDED_AUTO: dict[tuple[str, str], str] = {
    ("attacker-env", "S2"): "rows", ("attacker-env", "S3"): "rows",
    ("attacker-vec", "S2"): "batched", ("attacker-vec", "S3"): "batched",
    # S4-TT and S4-ET joined the fused core later still (branch s4fused)
    ("attacker-env", "S4-TT"): "rows", ("attacker-env", "S4-ET"): "rows",
    ("attacker-vec", "S4-TT"): "batched", ("attacker-vec", "S4-ET"): "batched",
}


#: The archive's engine labels (the manifest's ``cores``, ``auto_core`` and the defender's
#: ``engine``, and the prefixes of the arrays) are the envs' engine names when it was recorded,
#: before issue 28 renamed them (``rows`` is now ``reference``, ``fused`` is ``compiled``): the
#: replay runs each label's engine by today's name, and the labels stay as recorded (the manifest
#: is the plan). tests/test_fidelity.py compares the recorded ``core_kind`` through the same map.
ARCHIVE_ENGINE_NAMES: dict[str, str] = {"rows": "reference", "fused": "compiled"}


def _pinned(core: str, auto_core: str | None) -> str:
    """The engine to run for the label ``core`` (``auto_core`` pins ``"auto"``), by today's
    name (:data:`ARCHIVE_ENGINE_NAMES`)."""
    label = auto_core if core == "auto" and auto_core else core
    return ARCHIVE_ENGINE_NAMES.get(label, label)


#: The engine the defender-env entries were recorded on: the scalar defender env's only one
#: then, the reference rows. Its default became the compiled fused engine later (#16, 2026-12-17;
#: equal to the reference to rounding, tests/test_fused_defender.py), so the replay pins it.
DEFENDER_RECORDED_ENGINE = "rows"


def run_defender_env(env_id: str, example: str, seeds: Sequence[int], steps: int,
                     max_episode_steps: int, options: Mapping[str, Any]) -> Arrays:
    """``gym.make(env_id, system=example, verbose_info=True, **options)``, one run per seed, on
    the rows engine (:data:`DEFENDER_RECORDED_ENGINE`) unless ``options`` names another."""
    import gymnasium as gym

    import swq_gym  # noqa: F401 - registers the ids

    per: Arrays = {}
    opts = {"engine": DEFENDER_RECORDED_ENGINE, **dict(options)}
    opts["engine"] = ARCHIVE_ENGINE_NAMES.get(opts["engine"], opts["engine"])
    for seed in seeds:
        env = gym.make(env_id, system=example, verbose_info=True,
                       max_episode_steps=max_episode_steps, **opts)
        per.update({f"seed{seed}.{k}": v for k, v in
                    _scalar_run(env, seed, steps, _defender_policy).items()})
        env.close()
    return stack_seeds(per)


def run_attacker_vec(env_id: str, example: str, seed: int, num_envs: int, steps: int,
                     max_episode_steps: int, cores: Sequence[str],
                     auto_core: str | None = None) -> Arrays:
    """``gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point", engine=core)``
    reset with ``seed`` (row ``i``: seed ``seed + i``; its policy draws from
    ``default_rng(seed + i)``, as a scalar run of that seed), stepped past an autoreset; keys
    ``<core>.<name>``, rows on the second axis of the step arrays; ``auto_core`` as
    :func:`run_attacker_env`'s."""
    import gymnasium as gym

    import swq_gym  # noqa: F401 - registers the ids

    out: Arrays = {}
    for core in cores:
        envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            system=example, engine=_pinned(core, auto_core),
                            max_episode_steps=max_episode_steps)
        rngs = [np.random.default_rng(seed + i) for i in range(num_envs)]
        obs, _ = envs.reset(seed=seed)
        first = np.array(obs)
        rows: list[dict[str, Any]] = []
        for _ in range(steps):
            mask = np.asarray(envs.action_masks())  # type: ignore[attr-defined]
            u = np.array([r.random() for r in rngs])
            actions = _attacker_policy(u, mask[:, 1]).astype(np.int64)
            obs, reward, terminated, truncated, info = envs.step(actions)
            rows.append({"mask": mask, "action": actions, "obs": obs,
                         "reward": np.asarray(reward, dtype=np.float64),
                         "terminated": np.asarray(terminated),
                         "truncated": np.asarray(truncated),
                         **{f"info.{k}": np.asarray(v) for k, v in _flat(info).items()}})
        arrays = _stack_records(rows, "step.")
        arrays["reset.obs"] = first
        arrays["core_kind"] = np.asarray(envs.unwrapped.engine_kind)  # type: ignore[attr-defined]
        envs.close()
        out.update({f"{core}.{k}": v for k, v in arrays.items()})
    return out


#: Entry kind -> runner; a manifest entry's arrays are ``RUNNERS[kind](**args)``.
RUNNERS: dict[str, Callable[..., Arrays]] = {
    "loop": run_loop,
    "cli": run_cli,
    "attacker-env": run_attacker_env,
    "attacker-vec": run_attacker_vec,
    "defender-env": run_defender_env,
}

#: The public code path of each kind, in words (copied into the manifest).
CODE_PATHS: dict[str, str] = {
    "loop": "simulate: swq_gym.scenarios.paper_scenario + swq_gym.loop.simulate (ClosedLoop); "
            "batch-exact / batch-fast: swq_gym.engines.batch.BatchLoop(exact=True / False), one row per "
            "seed fed that seed's simulate scenario",
    "cli": "swq_gym.cli.main(['simulate', ..., '--summary', '--out', FILE]) + "
           "swq_gym.loop.load_trace (the swq-gym simulate command)",
    "attacker-env": "gym.make(attacker id, system=..., engine=..., verbose_info=True), scalar, "
                    "seeded masked policy; core 'auto' is the compiled fused core "
                    "(swq_gym.engines.kernels) for S1/S1-cor and the reference rows otherwise (S2/S3, "
                    "S4: pinned by auto_core, recorded before their fused core)",
    "attacker-vec": "gym.make_vec(attacker id, num_envs=4, vectorization_mode="
                    "'vector_entry_point', engine=...), seeded masked policy, through an "
                    "autoreset; core 'auto' is fused (S1/S1-cor), batched (S2/S3 and S4, "
                    "pinned by auto_core, recorded before their fused core)",
    "defender-env": "gym.make(defender id, system=..., verbose_info=True, defaults passed "
                    "explicitly), scalar, seeded masked policy",
}


# ----------------------------------------------------------------------------- the plan
def plan() -> list[dict[str, Any]]:
    """Every entry of the archive: ``{"name", "kind", "example", "strategy", "args"}``."""
    from swq_gym.engines.batch import BATCHED
    from swq_gym.envs.registration import ATTACKER_IDS, DEFENDER_IDS

    entries: list[dict[str, Any]] = []
    seeds = list(SEEDS)
    for example, strategies in PAIRS.items():
        for s in strategies:
            fused = s in ("S1", "S1-cor")
            # S2 and S3 got a fused core after their entries were first saved: its traces were
            # added beside the pinned ``auto.*`` ones (2026-12-17); S4-TT and S4-ET later still
            # (kernels.s4_period, branch s4fused). The entries run the envs' default options:
            # S4-ET's et_decoder="replay", which the fused core runs (its "as-printed" decoder
            # is not on it, envs.fused.fused_unsupported: an entry with it must get no fused.*;
            # engine="fused" raises an OptionError there)
            late_fused = s in ("S2", "S3", "S4-TT", "S4-ET")
            base = {"example": example, "strategy": s, "seeds": seeds}
            env = {"example": example, "seeds": seeds, "steps": ENV_STEPS,
                   "max_episode_steps": ENV_EPISODE}
            args: dict[str, dict[str, Any]] = {
                "loop": {**base, "periods": PERIODS, "engines": ["simulate"] + (
                    ["batch-exact", "batch-fast"] if s in BATCHED else [])},
                "cli": {**base, "periods": CLI_PERIODS},
                "attacker-env": {"env_id": ATTACKER_IDS[s], **env,
                                 "cores": ["auto", "rows"] if fused else
                                 ["auto", "fused"] if late_fused else ["auto"]},
                "attacker-vec": {"env_id": ATTACKER_IDS[s], "example": example, "seed": 0,
                                 "num_envs": VEC_ENVS, "steps": VEC_STEPS,
                                 "max_episode_steps": VEC_EPISODE,
                                 "cores": ["auto", "batched"] if fused else
                                 ["auto", "fused"] if late_fused else ["auto"]},
                "defender-env": {"env_id": DEFENDER_IDS[s], **env,
                                 "options": dict(DEFENDER_DEFAULTS)},
            }
            for kind, a in args.items():
                if (kind, s) in RECORDED_AUTO:
                    a["auto_core"] = RECORDED_AUTO[kind, s]
                entries.append({"name": f"{example}_{s}_{kind}", "kind": kind,
                                "example": example, "strategy": s, "args": a})
    return entries


def command_of(entry: Mapping[str, Any]) -> str:
    """The call that recomputes an entry (the manifest's ``command``)."""
    args = ", ".join(f"{k}={v!r}" for k, v in entry["args"].items())
    return f"scripts/save_traces.py::{RUNNERS[entry['kind']].__name__}({args})"


def stack_seeds(arrays: Mapping[str, np.ndarray]) -> Arrays:
    """``seed<k>.<key>`` arrays of every seed stacked into one ``<key>`` with a leading seed
    axis (in seed order) where they share a shape and kind, so an entry has few members (each
    member of an ``.npz`` is a file of its own); the others keep their per-seed keys."""
    groups: dict[str, dict[int, np.ndarray]] = {}
    out: Arrays = {}
    for key, v in arrays.items():
        head, _, rest = key.partition(".")
        if head.startswith("seed") and head[4:].isdigit() and rest:
            groups.setdefault(rest, {})[int(head[4:])] = v
        else:
            out[key] = v
    seeds = sorted({s for g in groups.values() for s in g})
    for rest, per in groups.items():
        vals = [per[s] for s in seeds if s in per]
        if len(vals) == len(seeds) and len({(v.shape, v.dtype.kind) for v in vals}) == 1:
            out[rest] = np.stack(vals)
        else:
            out.update({f"seed{s}.{rest}": v for s, v in per.items()})
    if seeds:
        out["seeds"] = np.asarray(seeds, dtype=np.int64)
    return dict(sorted(out.items()))


def run_entry(entry: Mapping[str, Any]) -> Arrays:
    """The arrays of a manifest entry, recomputed (the replay's code path)."""
    return RUNNERS[entry["kind"]](**entry["args"])


# ----------------------------------------------------------------------------- storage
def _zsize(b: bytes) -> int:
    return len(zlib.compress(b, 6))


def _bits(a: np.ndarray) -> np.ndarray:
    """The array's bits as unsigned integers of its item size."""
    return np.ascontiguousarray(a).view(f"u{a.dtype.itemsize}")


def pack(arrays: Mapping[str, np.ndarray]) -> tuple[Arrays, dict[str, dict[str, str]]]:
    """The members to store, and how each array is stored when not as itself: ``same_as`` an
    earlier array with the same bits, or ``xor`` with an earlier array of the same shape and
    dtype (bitwise, lossless) when that compresses far better (encoder and decoder ranges and
    centres agree at most instants; the fast and exact cores agree to rounding). Stored
    members of an XOR are named ``<key>^<base>``; :func:`unpack` restores the arrays."""
    store: Arrays = {}
    how: dict[str, dict[str, str]] = {}
    by_digest: dict[str, str] = {}
    seen: dict[tuple[Any, ...], list[str]] = {}  # (shape, dtype) -> earlier distinct arrays
    for key, v in arrays.items():
        digest = array_sha256(v)
        if digest in by_digest:
            how[key] = {"same_as": by_digest[digest]}
            continue
        by_digest[digest] = key
        group = (v.shape, v.dtype.str)
        best: tuple[int, str] | None = None
        if v.dtype.kind in "fiu" and v.nbytes >= 256:
            plain = _zsize(v.tobytes())
            for base in seen.get(group, []):
                size = _zsize((_bits(v) ^ _bits(arrays[base])).tobytes())
                if size < 0.6 * plain and (best is None or size < best[0]):
                    best = (size, base)
        seen.setdefault(group, []).append(key)
        if best is None:
            store[key] = v
        else:
            store[f"{key}^{best[1]}"] = (_bits(v) ^ _bits(arrays[best[1]])).view(v.dtype)
            how[key] = {"xor": best[1]}
    return store, how


def unpack(stored: Mapping[str, np.ndarray], how: Mapping[str, Mapping[str, str]]) -> Arrays:
    """The arrays :func:`pack` stored (``how``: the manifest's ``stored_as`` per key)."""
    out: Arrays = {k: v for k, v in stored.items() if "^" not in k}

    def get(key: str) -> np.ndarray:
        if key not in out:
            h = how[key]
            if "same_as" in h:
                out[key] = get(h["same_as"])
            else:
                base = get(h["xor"])
                out[key] = (_bits(stored[f"{key}^{h['xor']}"]) ^ _bits(base)).view(base.dtype)
        return out[key]

    for key in how:
        get(key)
    return out


def load_entry(out_dir: Path, entry: Mapping[str, Any]) -> Arrays:
    """The stored arrays of a manifest entry, as :func:`run_entry` made them."""
    with np.load(out_dir / entry["file"], allow_pickle=False) as f:
        stored = {k: f[k] for k in f.files}
    return unpack(stored, entry["stored_as"])


def dumps_json(obj: Any, indent: int = 0, width: int = 120) -> str:
    """JSON with every list or dict that fits in ``width`` characters on one line and the
    others one item per line (a readable manifest without a line per list element)."""
    flat = json.dumps(obj)
    if not isinstance(obj, (dict, list)) or len(flat) + indent <= width or not obj:
        return flat
    pad = " " * (indent + 1)
    if isinstance(obj, dict):
        items = [f"{pad}{json.dumps(k)}: {dumps_json(v, indent + 1, width)}"
                 for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}"
    items = [pad + dumps_json(v, indent + 1, width) for v in obj]
    return "[\n" + ",\n".join(items) + "\n" + " " * indent + "]"


def _git_state() -> dict[str, Any]:
    """HEAD and the files of the package that differ from it (provenance of a save)."""
    def git(*a: str) -> str:
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True,
                                  check=True).stdout.rstrip("\n")
        except (OSError, subprocess.CalledProcessError):
            return ""
    dirty = [ln[3:] for ln in git("status", "--porcelain", "--", "swq_gym").splitlines()]
    return {"head": git("rev-parse", "HEAD"), "swq_gym_changes": dirty}


def save(out_dir: Path, only: Sequence[str], reason: str, verbose: bool = True) -> dict[str, Any]:
    """Run the plan's entries (those matching a pattern of ``only``, default all) and write them
    and the manifest; other entries of an existing manifest are kept as they were."""
    out_dir.mkdir(parents=True, exist_ok=True)
    mpath = out_dir / MANIFEST
    old: dict[str, Any] = json.loads(mpath.read_text()) if mpath.exists() else {}
    kept = {e["name"]: e for e in old.get("entries", [])}
    entries = plan()
    chosen = [e for e in entries if not only or any(
        fnmatch.fnmatch(e["name"], p) or p in e["name"] for p in only)]
    if not chosen:
        raise SystemExit(f"save_traces: no entry matches {list(only)}")
    versions = library_versions()
    t_all = time.perf_counter()
    for e in chosen:
        t0 = time.perf_counter()
        arrays = run_entry(e)
        store, how = pack(arrays)
        path = out_dir / f"{e['name']}.npz"
        np.savez_compressed(path, **store)  # type: ignore[arg-type]  # numpy stubs: allow_pickle
        rec: dict[str, Any] = {
            **e, "file": path.name, "code_path": CODE_PATHS[e["kind"]],
            "command": command_of(e),
        }
        if e["kind"] == "cli":
            rec["cli"] = [["swq-gym", *cli_argv(e["example"], e["strategy"], s,
                                                e["args"]["periods"], "FILE.npz")]
                          for s in e["args"]["seeds"]]
        rec.update({
            "tolerance": None, "versions": versions, "reason": reason,
            "stored_as": how,  # a "same_as" key has its target's digest: not repeated
            "sha256": {k: array_sha256(v) for k, v in arrays.items()
                       if "same_as" not in how.get(k, {})},
        })
        kept[e["name"]] = rec
        if verbose:
            print(f"{e['name']:<28} {path.stat().st_size / 1024:7.1f} KiB "
                  f"{time.perf_counter() - t0:6.2f} s", flush=True)
    order = [e["name"] for e in entries]
    stale = sorted(set(kept) - set(order))
    for name in stale:  # an entry the plan no longer makes: drop it and its file
        (out_dir / kept.pop(name)["file"]).unlink(missing_ok=True)
    history = list(old.get("history", []))
    history.append({"reason": reason, "entries": [e["name"] for e in chosen]
                    if only else "all", "versions": versions, "git": _git_state(),
                    "date": time.strftime("%Y-%m-%d", time.gmtime())})
    manifest = {
        "format": FORMAT,
        "about": "Reference traces of every engine (docs/fidelity.md); replayed bit for bit by "
                 "tests/test_fidelity.py. Re-save only with a documented reason.",
        "command": ".venv/bin/python scripts/save_traces.py --reason TEXT [--only PATTERN ...]",
        "blas_threads": {v: os.environ.get(v, "") for v in
                         ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")},
        "platform": f"{platform.system()} {platform.machine()}",
        "versions": versions,
        "tolerance_policy": "default exact: every array equal in dtype, shape and bytes "
                            "(sha256). An entry's 'tolerance' may be set by hand to {'rtol': "
                            "1e-12, 'why': ..., optional 'keys': [globs], 'scale': 'element' "
                            "| 'array', 'rtol_float32'} only where the order of arithmetic "
                            "changed, with the reason (docs/fidelity.md); flags, modes, cases "
                            "and strings stay exact.",
        "history": history,
        "entries": [kept[n] for n in order if n in kept],
    }
    mpath.write_text(dumps_json(manifest) + "\n")
    if verbose:
        size = sum(p.stat().st_size for p in out_dir.glob("*.npz"))
        print(f"{len(chosen)} entries in {time.perf_counter() - t_all:.1f} s; archive "
              f"{size / 1024:.0f} KiB of .npz + {mpath.stat().st_size / 1024:.0f} KiB of "
              f"manifest in {out_dir}")
    return manifest


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ARCHIVE, help=f"archive folder ({ARCHIVE})")
    ap.add_argument("--only", nargs="*", default=[], metavar="PATTERN",
                    help="re-save only the entries whose name matches (glob or substring), "
                         "e.g. defender-env or 'A_S1_*'")
    ap.add_argument("--reason", default="",
                    help="why the archive is (re)saved; required when it exists already")
    ap.add_argument("--list", action="store_true", help="list the entries and exit")
    args = ap.parse_args(argv)
    if args.list:
        for e in plan():
            print(e["name"], "|", command_of(e))
        return 0
    if (args.out / MANIFEST).exists() and not args.reason.strip():
        print("save_traces: the archive exists; re-saving it needs --reason TEXT (a documented "
              "reason, docs/fidelity.md)", file=sys.stderr)
        return 2
    save(args.out, args.only, args.reason.strip() or "first archive")
    return 0


if __name__ == "__main__":
    sys.exit(main())
