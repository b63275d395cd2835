"""Finding strategy plug-ins, by Python's conventions (docs/plugins.md).

A plug-in is a module (an importable name, ``my_pkg.my_strategy``) or a Python file
(``path/to/my_strategy.py``) that calls :func:`swq_gym.strategies.register` when imported. Three
routes load them:

* the entry-point group :data:`GROUP` (``swq_gym.strategies``) of installed packages
  (``[project.entry-points."swq_gym.strategies"] my_strategy = "my_pkg.my_strategy"`` in their
  ``pyproject.toml``): :func:`load_entry_points`;
* ``swq-gym --plugin MODULE_OR_FILE`` on the command line, before or after the subcommand;
* the environment variable :data:`ENV_VAR` (``SWQ_GYM_PLUGINS``), modules or files separated by
  ``os.pathsep`` or commas, for scripts and RL Zoo (``import swq_gym`` reads it).

Each plug-in is loaded once per process (:func:`load` again is a no-op; a file is known by its
resolved path), and a plug-in that fails to load is a :class:`~swq_gym.errors.PluginError`
naming it and why (the original exception chained).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import os
import sys
import zlib
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType

from ..errors import PluginError

#: The entry-point group of installed strategy plug-ins.
GROUP = "swq_gym.strategies"
#: The environment variable listing plug-ins (modules or files).
ENV_VAR = "SWQ_GYM_PLUGINS"

_LOADED: dict[str, ModuleType] = {}
_SCANNED = False


def _is_file(ref: str) -> bool:
    return ref.endswith(".py") or os.sep in ref or "/" in ref


def _key(ref: str) -> str:
    return str(Path(ref).expanduser().resolve()) if _is_file(ref) else ref


def load(ref: str, origin: str = "") -> ModuleType:
    """Import the plug-in ``ref`` (a module name or a ``.py`` file) once and return its module;
    ``origin`` says where the name came from (``--plugin``, ``SWQ_GYM_PLUGINS``, an entry
    point) in the error when it fails."""
    from . import _LOADING

    if not isinstance(ref, str) or not ref.strip():
        raise PluginError(f"plug-in{origin and ' (' + origin + ')'}: expected a module name or "
                          f"a .py file, got {ref!r}")
    ref = ref.strip()
    key = _key(ref)
    if key in _LOADED:
        return _LOADED[key]
    where = f"plug-in {ref!r}" + (f" ({origin})" if origin else "")
    _LOADING.append(ref)
    try:
        if _is_file(ref):
            path = Path(key)
            if not path.is_file():
                raise PluginError(f"{where}: no such file {path}")
            # a name stable across processes (str hashes are salted per process), so that
            # the plug-in's objects pickled in one process load in another
            name = f"swq_gym_plugin_{path.stem}_{zlib.crc32(key.encode()):08x}"
            spec = importlib.util.spec_from_file_location(name, path)
            if spec is None or spec.loader is None:
                raise PluginError(f"{where}: {path} is not a Python module")
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module  # dataclasses and pickling look modules up here
            try:
                spec.loader.exec_module(module)
            except BaseException:
                sys.modules.pop(name, None)
                raise
        else:
            module = importlib.import_module(ref)
    except PluginError as exc:
        if str(exc).startswith(where):
            raise
        raise PluginError(f"{where} failed to load: {exc}") from exc
    except Exception as exc:
        raise PluginError(f"{where} failed to load: {type(exc).__name__}: {exc}") from exc
    finally:
        _LOADING.pop()
    _LOADED[key] = module
    return module


def load_all(refs: Iterable[str], origin: str = "") -> list[ModuleType]:
    """:func:`load` each of ``refs``."""
    return [load(r, origin) for r in refs]


def load_exported(refs: Iterable[str], origin: str) -> list[ModuleType]:
    """:func:`load` each of ``refs`` and add them to :data:`ENV_VAR` in this process's
    environment (files by their absolute path), so that the processes it starts (the sweep's
    workers, vectorised envs' subprocesses) load them too (``swq-gym --plugin``)."""
    refs = list(refs)
    out = load_all(refs, origin)
    have = split(os.environ.get(ENV_VAR, ""))
    new = [_key(r) for r in refs if _key(r) not in {_key(h) for h in have}]
    if new:
        os.environ[ENV_VAR] = os.pathsep.join(have + new)
    return out


def split(value: str) -> list[str]:
    """The plug-ins of a :data:`ENV_VAR`-style list (``os.pathsep`` or comma separated)."""
    return [p.strip() for p in value.replace(os.pathsep, ",").split(",") if p.strip()]


def load_env() -> list[ModuleType]:
    """The plug-ins named by :data:`ENV_VAR` (none when unset)."""
    return load_all(split(os.environ.get(ENV_VAR, "")), ENV_VAR)


def load_entry_points() -> list[ModuleType]:
    """Every entry point of :data:`GROUP` (its value a module, or ``module:attr``; the module
    is imported, the attribute, if any, called when callable); scanned once per process."""
    global _SCANNED
    if _SCANNED:
        return []
    _SCANNED = True
    out = []
    for ep in importlib.metadata.entry_points(group=GROUP):
        module, _, attr = ep.value.partition(":")
        origin = f"entry point {ep.name!r} of group {GROUP}"
        mod = load(module.strip(), origin)
        if attr:
            try:
                obj = getattr(mod, attr.strip())
                if callable(obj):
                    obj()
            except Exception as exc:
                raise PluginError(f"plug-in {ep.value!r} ({origin}) failed to load: "
                                  f"{type(exc).__name__}: {exc}") from exc
        out.append(mod)
    return out


def discover() -> list[ModuleType]:
    """The installed plug-ins (:func:`load_entry_points`) and those of :data:`ENV_VAR`
    (``import swq_gym`` calls this)."""
    return load_entry_points() + load_env()


def loaded() -> list[str]:
    """The plug-ins loaded so far (module names and resolved file paths)."""
    return list(_LOADED)
