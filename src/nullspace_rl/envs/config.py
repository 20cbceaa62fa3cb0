"""Environment configurations: where they live, how they are loaded, merged and checked.

**One source of truth.** Every number of an environment is in ``conf/env/<name>.yaml`` at the
repository root (plain YAML, loadable with OmegaConf, usable as the Hydra config group ``env``).
:func:`load_env_config` finds that directory as follows:

1. the directory named by the environment variable ``NULLSPACE_RL_CONF_DIR`` (holding ``env/``), if set;
2. ``<repo>/conf`` found relative to this package's source (``src/nullspace_rl/../../conf``), which is
   where it is in a checkout or an editable install (``pip install -e .``).

A non-editable install does not ship ``conf/``: there, set ``NULLSPACE_RL_CONF_DIR`` or pass the
configuration mapping itself (e.g. the ``env`` node of a Hydra config) as ``cfg``.

A configuration passed as ``cfg`` is used as given (it is not merged onto the file); ``overrides``
are merged on top of either (nested mappings merge key by key, lists are replaced). Interpolations
(``${...}``, e.g. the posture task's ``nominal_q: ${.......start_q}``, relative so that it works at the
root of the file and nested under ``env`` in a Hydra config alike) are resolved after merging; a
``DictConfig`` node whose interpolations reach outside it is resolved where it sits in its root
config (the overrides merged into a copy of the node, the root left unchanged). The result is a
plain ``dict``.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from nullspace_rl.envs.errors import EnvConfigError

#: Environment variable naming a directory that holds ``env/<name>.yaml``.
CONF_DIR_ENV = "NULLSPACE_RL_CONF_DIR"

#: Schema wildcard: any key, each value checked against the schema given for ``ANY``.
ANY = "*"
#: Schema leaf: any value.
LEAF = None


def default_conf_dir() -> Path:
    """The directory holding ``env/<name>.yaml`` (see the module docstring for the search order)."""
    env = os.environ.get(CONF_DIR_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3] / "conf"


def env_config_path(name: str) -> Path:
    """Path of the default configuration file of environment ``name``."""
    return default_conf_dir() / "env" / f"{name}.yaml"


def load_env_config(name: str, cfg: Any = None, overrides: Mapping | None = None) -> dict:
    """The configuration of environment ``name`` as a plain, resolved ``dict``.

    ``cfg``: ``None`` (read ``conf/env/<name>.yaml``), a mapping / ``DictConfig``, or a path to a YAML
    file. ``overrides``: a mapping merged on top.
    """
    if cfg is None:
        path = env_config_path(name)
        if not path.is_file():
            raise EnvConfigError(
                f"no configuration file for environment {name!r} at {path}; pass cfg=<mapping> or set "
                f"{CONF_DIR_ENV} to a directory holding env/{name}.yaml"
            )
        base = _load_yaml(path)
    elif isinstance(cfg, (str, os.PathLike)):
        path = Path(cfg)
        if not path.is_file():
            raise EnvConfigError(f"cfg: no such configuration file {str(path)!r}")
        base = _load_yaml(path)
    elif isinstance(cfg, DictConfig):
        base = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    elif isinstance(cfg, Mapping):
        base = _create(cfg, "cfg")
    else:
        raise EnvConfigError(f"cfg must be None, a mapping or a path to a YAML file, got {type(cfg).__name__}")
    extra = _create(dict(overrides or {}), "an override")
    try:
        merged = OmegaConf.merge(base, extra)
    except OmegaConfBaseException as exc:
        where = _merge_conflict(OmegaConf.to_container(base), OmegaConf.to_container(extra)) or "?"
        raise EnvConfigError(
            f"{where}: the override cannot replace the configured value (a mapping by a list or the other "
            f"way round): {str(exc).splitlines()[0]}"
        ) from None
    try:
        out = OmegaConf.to_container(merged, resolve=True)
    except OmegaConfBaseException as exc:
        if not isinstance(cfg, DictConfig):
            raise EnvConfigError(f"configuration of {name!r}: cannot resolve an interpolation: {exc}") from None
        # A node of a larger (e.g. Hydra) config whose interpolations reach outside it: a copy of a
        # node keeps its parent, so the merged copy resolves where the node sits.
        try:
            node = copy.deepcopy(cfg)
            OmegaConf.set_readonly(node, False)
            OmegaConf.set_struct(node, False)
            node.merge_with(extra)
            out = OmegaConf.to_container(node, resolve=True)
        except OmegaConfBaseException as exc2:
            raise EnvConfigError(f"configuration of {name!r}: cannot resolve an interpolation: {exc2}") from None
    if not isinstance(out, dict):
        raise EnvConfigError(f"configuration of {name!r} must be a mapping, got {type(out).__name__}")
    return out


def _load_yaml(path: Path) -> DictConfig:
    """The mapping of the YAML file at ``path``; ``EnvConfigError`` naming the file if it does not
    parse or holds anything but a mapping."""
    try:
        loaded = OmegaConf.load(path)
    except Exception as exc:  # noqa: BLE001  (yaml's and OmegaConf's parse errors alike)
        raise EnvConfigError(f"{path}: not a readable YAML configuration: {str(exc).splitlines()[0]}") from None
    if not isinstance(loaded, DictConfig):
        raise EnvConfigError(f"{path}: an environment configuration is a mapping, got a {type(loaded).__name__}")
    return loaded


def check_keys(cfg: Any, schema: Any, path: str = "") -> None:
    """Refuse keys that ``schema`` does not list, recursively.

    ``schema`` is a dict of key → sub-schema; a sub-schema ``LEAF`` (``None``) accepts any value; the
    key :data:`ANY` accepts any key and checks its value against ``schema[ANY]``.
    """
    if schema is LEAF:
        return
    if not isinstance(cfg, Mapping):
        raise EnvConfigError(f"{path or 'config'}: expected a mapping, got {cfg!r}")
    for key, value in cfg.items():
        sub_path = f"{path}.{key}" if path else str(key)
        if key in schema:
            check_keys(value, schema[key], sub_path)
        elif ANY in schema:
            check_keys(value, schema[ANY], sub_path)
        else:
            known = sorted(k for k in schema if k != ANY)
            raise EnvConfigError(f"unknown config key {sub_path!r}; known keys here: {known}")


def require(cfg: Mapping, dotted: str) -> Any:
    """``cfg[a][b]...`` for ``dotted = "a.b..."``, or an :class:`EnvConfigError` naming the missing key."""
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node or node[part] is None:
            raise EnvConfigError(f"missing config key {dotted!r}")
        node = node[part]
    return node


def _merge_conflict(base: Any, extra: Any, path: str = "") -> str | None:
    """Dotted path of the first key where ``extra`` puts a mapping over a non-mapping or vice versa."""
    if isinstance(base, Mapping) and isinstance(extra, Mapping):
        for key, value in extra.items():
            if key in base:
                found = _merge_conflict(base[key], value, f"{path}.{key}" if path else str(key))
                if found:
                    return found
        return None
    if isinstance(base, Mapping) != isinstance(extra, Mapping) and base is not None and extra is not None:
        return path
    return None


def _create(value: Mapping, what: str) -> DictConfig:
    """``value`` as an OmegaConf config, numpy and torch values as their plain ones; EnvConfigError for
    a value a config cannot hold."""
    try:
        return OmegaConf.create(_plain(value, resolve=False))
    except OmegaConfBaseException as exc:
        raise EnvConfigError(f"{what}: {str(exc).splitlines()[0]} (a config holds numbers, strings, "
                             "lists and mappings)") from None


def _plain(value: Any, resolve: bool) -> Any:
    """Plain Python containers and values: a numpy array or scalar and a torch tensor as their
    ``tolist()`` (``solve_site_ik``'s ``q`` can be given as a ``start_q`` as it is)."""
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=resolve)
    if isinstance(value, Mapping):
        return {k: _plain(v, resolve) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, resolve) for v in value]
    if not isinstance(value, (str, bytes)) and callable(getattr(value, "tolist", None)):
        return _plain(value.tolist(), resolve)
    return value
