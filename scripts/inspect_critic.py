"""How well a finished DDPG or NAF run's critic fits its own replay buffer.

    python scripts/inspect_critic.py run=multirun/bn/panda_reach/naf/nullspace/seed0 [greedy_episode=true]

Loads the run's last checkpoint and replay and prints, as its last line, JSON: for the terminal
transitions (the goal reached; in a baseline run made with ``algo.store_violating=true`` also a
violation, which the default leaves out of the replay) and for the others, their count,
mean reward, mean ``Q(s, a)``, mean TD target ``r + γ (1 - terminated) V_target(s')`` and the
root-mean-square TD error, and quantiles of ``Q(s, a)`` over all transitions
(``nullspace_rl.training.critic_fit``). With ``greedy_episode=true`` it also plays one episode of
the run's greedy policy and adds, under ``greedy_episode``, the critic's ``Q(s_t, a_t)`` there
against the discounted return ``G_t`` the episode collected (``greedy_episode_values``). A
setting that ``conf/inspect_critic.yaml`` does not have is refused by name.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig

from nullspace_rl.settings import file_settings, flag, integer, known
from nullspace_rl.training.critic_fit import critic_fit, greedy_episode_values
from nullspace_rl.training.provenance import run_path


#: The settings of conf/inspect_critic.yaml; a misspelt ``+key=...`` is refused, not ignored.
SETTINGS = file_settings(Path(__file__).resolve().parents[1] / "conf" / "inspect_critic.yaml")


@hydra.main(config_path="../conf", config_name="inspect_critic", version_base="1.3")
def main(cfg: DictConfig) -> None:
    known("", cfg, SETTINGS)
    greedy = flag("greedy_episode", cfg.greedy_episode)
    run = run_path(cfg.run)
    out = {"run": str(run), **critic_fit(run, chunk=integer("chunk", cfg.chunk, 1))}
    if greedy:
        out["greedy_episode"] = greedy_episode_values(run)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
