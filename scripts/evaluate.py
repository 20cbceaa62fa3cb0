"""Run a policy for N episodes on a task and report violations and successes.

    python scripts/evaluate.py env=panda_reach safety=baseline policy=random episodes=20
    python scripts/evaluate.py env=planar_reach policy=/path/to/policy.pt
    python scripts/evaluate.py env=planar_reach policy=constant command=[-1.0,-0.5] episodes=1
    python scripts/evaluate.py env=planar_reach policy=toward_goal episodes=1
    python scripts/evaluate.py run=multirun/table3/panda_book/naf/nullspace_0.05/seed0 episodes=3

``run=<training run directory>`` evaluates that run's ``policy.pt`` on the run's own env, safety
and episode settings (as its accepted starts recorded them in ``run_info.json``, for older runs
its ``.hydra/config.yaml``: its phases, its threshold), whatever ``conf/`` says today; ``env``,
``safety``, ``episode``, ``policy`` and ``command`` are then not to be given. A run that has not
finished (no ``summary.json``: stopped, or resumed and not yet done) is refused: its ``policy.pt``
is of an earlier finish. A setting that neither ``conf/evaluate.yaml`` nor its groups have
(``+episdoes=5``) is refused by name.

Writes ``episodes.jsonl`` (one line per episode) and Hydra's record of the job (``.hydra/``, its
``config.yaml`` with the run's settings and policy file when ``run=`` gives them) into the Hydra
run directory, refusing a directory that already holds an ``episodes.jsonl`` before it
writes anything there (but Hydra's ``evaluate.log``), and prints, as its
last line, JSON ``{"env", "safety", "episodes", "violation_rate", "max_error", "success_rate", ...}``.
``violation_rate`` is the fraction of episodes in which any constraint's error exceeded the
threshold (``safety.threshold``), measured at every controller step.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from nullspace_rl.evaluation import run_episode, summarize
from nullspace_rl.experiment import make_experiment_env
from nullspace_rl.policies import load_policy
from nullspace_rl.settings import file_settings, integer, known, rng_seed
from nullspace_rl.training.loop import EPISODE_SETTINGS
from nullspace_rl.training.provenance import output_subdir, run_path, run_setup, save_hydra_record

log = logging.getLogger(__name__)


#: What ``run=`` takes from the run: settings that must not be given with it.
RUN_SETTINGS = ("env", "safety", "episode", "policy", "command")
#: The settings of conf/evaluate.yaml and its groups; a misspelt ``+key=...`` is refused, not ignored.
SETTINGS = file_settings(Path(__file__).resolve().parents[1] / "conf" / "evaluate.yaml")
_TAKEN = "evaluate: {} already exists (another evaluation's or a training run's episodes); give another hydra.run.dir"


# <env>/<safety> of the output directory (conf/evaluate.yaml's hydra.run.dir): with run=, the run's own.
OmegaConf.register_new_resolver("evaluate_subdir", output_subdir)


def evaluation_setup(run: Path) -> tuple[DictConfig, str]:
    """The run's own configuration and its ``policy.pt``; ``ValueError`` naming an override of
    :data:`RUN_SETTINGS` given with ``run=``, ``FileNotFoundError`` for a run without a policy file
    or a configuration."""
    setup, policy = run_setup(run, HydraConfig.get().overrides.task, RUN_SETTINGS)
    return setup, str(policy)


def check_settings(cfg: DictConfig) -> tuple[int, int]:
    """``(episodes, seed)``; a setting that is not one of :data:`SETTINGS` or of ``episode``'s is
    refused by name, as are episodes and seeds of the wrong kind."""
    known("", cfg, SETTINGS)
    known("episode", cfg.episode, EPISODE_SETTINGS)
    return integer("episodes", cfg.episodes, 1), rng_seed("seed", cfg.seed)


def evaluated_config(cfg: DictConfig, setup: DictConfig, policy: str) -> DictConfig:
    """``cfg`` with the settings ``run=`` takes from the run (its env, safety and episode settings,
    its policy file) in place of the ones Hydra composed from ``conf/``, which did not run."""
    evaluated = cfg.copy()
    for key in ("env", "safety", "episode"):
        evaluated[key] = setup[key]
    evaluated.policy = policy
    return evaluated


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    episodes, env_seed = check_settings(cfg)
    out = Path(HydraConfig.get().runtime.output_dir)
    results = out / "episodes.jsonl"
    if results.exists():  # another evaluation wrote here (the same second's directory, or hydra.run.dir given twice)
        raise SystemExit(_TAKEN.format(results))
    torch.manual_seed(env_seed)
    setup, policy_spec = (cfg, cfg.policy) if cfg.run is None else evaluation_setup(run_path(cfg.run))
    env = make_experiment_env(setup.env, setup.safety, **setup.episode)
    env.set_seed(env_seed)
    policy = load_policy(policy_spec, env, command=cfg.command)
    stats = []
    try:
        f = open(results, "x")  # never over another evaluation's file, even one started at the same moment
    except FileExistsError:
        raise SystemExit(_TAKEN.format(results)) from None
    # only now: the directory is this evaluation's (conf/evaluate.yaml); with run=, the run's settings
    save_hydra_record(out, cfg if cfg.run is None else evaluated_config(cfg, setup, policy_spec))
    with f:
        for i in range(episodes):
            _, s = run_episode(env, policy, int(setup.episode.max_policy_steps))
            stats.append(s)
            f.write(json.dumps({"episode": i, **s.as_dict()}, allow_nan=False) + "\n")
            f.flush()
            log.info("episode %d: return %.1f, %d steps, success %s, violated %s, max error %s",
                     i, s.episode_return, s.steps, s.success, s.violated, s.max_error)
    summary = {"env": setup.env.name, "safety": setup.safety.mode, **summarize(stats), "policy": str(policy_spec)}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
