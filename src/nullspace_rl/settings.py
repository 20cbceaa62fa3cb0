"""Checks of a script's settings at start-up: each returns the value or raises ``ValueError`` naming the key.

Hydra hands a script plain values from its config and the command line, where ``mp4=no`` is the string
``"no"`` and ``chunk=2.7`` a float: read as they are, the first is true and the second becomes 2.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def integer(key: str, value, low: int | None = None) -> int:
    """``value`` if it is an integer (not a bool) ``>= low``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or (low is not None and value < low):
        bound = "" if low is None else f" >= {low}"
        raise ValueError(f"{key} must be an integer{bound}, got {value!r}")
    return int(value)


def rng_seed(key: str, value) -> int:
    """``value`` if it is an integer in ``[0, 2**32)``: numpy's seeds, which an env's is."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < 2**32:
        raise ValueError(f"{key} must be an integer in [0, 2**32), got {value!r}")
    return int(value)


def known(group: str, settings, names) -> None:
    """Refuse a setting of ``settings`` (a mapping; ``group`` its name, ``""`` for the top level) that
    is not one of ``names``: Hydra's ``+key=value`` adds any key, and a misspelt one would be ignored."""
    unknown = sorted(set(settings) - set(names), key=str)
    if unknown:
        raise ValueError(f"{group + ': ' if group else ''}unknown settings {unknown}; known: {list(names)}")


def file_settings(path) -> tuple[str, ...]:
    """The top-level settings a script's own Hydra config file declares: its keys but ``defaults``
    and ``hydra``, the config groups its defaults list names (not Hydra's own, ``override hydra/...``),
    and those of another config of its directory that its defaults list by name (``- bench_controller``)."""
    from omegaconf import OmegaConf

    path = Path(path)
    cfg = OmegaConf.to_container(OmegaConf.load(path))
    defaults = cfg.get("defaults", [])
    groups = [_group_key(key) for entry in defaults if isinstance(entry, dict) for key in entry
              if not key.split()[-1].startswith("hydra/")]
    inherited = [key for entry in defaults if isinstance(entry, str) and entry != "_self_"
                 for key in file_settings(path.parent / f"{entry}.yaml")]
    own = groups + [key for key in cfg if key not in ("defaults", "hydra")]
    return tuple(dict.fromkeys(inherited + own))


def _group_key(entry: str) -> str:
    """The top-level key a defaults-list group fills: ``env`` for ``env``, ``planar`` for
    ``stack@planar.stack`` (the group placed at another package)."""
    name = entry.split()[-1]
    return name.split("@", 1)[1].split(".")[0] if "@" in name else name


def real(key: str, value, low: float | None = None, positive: bool = False) -> float:
    """``value`` as a float if it is a finite number (not a bool), ``>= low``, or ``> 0`` with ``positive``."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
    ok = ok and math.isfinite(value) and (low is None or value >= low) and (not positive or value > 0)
    if not ok:
        bound = " > 0" if positive else ("" if low is None else f" >= {low}")
        raise ValueError(f"{key} must be a finite number{bound}, got {value!r}")
    return float(value)


def choices(key: str, value, known) -> list:
    """``value`` as a list if it is a non-empty list of entries of ``known`` (a string is not a list
    here: ``qp_solvers=piqp`` would be read as its letters)."""
    entries = None if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__") else list(value)
    if not entries or any(e not in known for e in entries):
        raise ValueError(f"{key}: give a list of one or more of {list(known)}, e.g. [{known[0]}], got {value!r}")
    return entries


def flag(key: str, value) -> bool:
    """``value`` if it is ``True`` or ``False``."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{key} must be true or false, got {value!r}")
    return bool(value)


def vector(key: str, value, size: int | None = None) -> np.ndarray:
    """``value`` as a float vector of finite numbers (of ``size`` entries if given)."""
    message = f"{key} must be a list of finite numbers, got {value!r}"
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ValueError(message)
    try:
        out = np.asarray(list(value), dtype=float)
    except (TypeError, ValueError):
        raise ValueError(message) from None
    if out.ndim != 1 or not np.isfinite(out).all():
        raise ValueError(message)
    if size is not None and out.size != size:
        raise ValueError(f"{key} must have {size} entries, got {out.size}: {out.tolist()}")
    return out
