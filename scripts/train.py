"""Train a policy with Algorithm 1 (see ``nullspace_rl.training.loop``).

    python scripts/train.py env=panda_reach algo=naf safety=nullspace seed=1
    python scripts/train.py -m algo=ddpg,naf,reinforce safety=nullspace,baseline seed=0,1,2 hydra/launcher=parallel

Each run's outputs stay in its Hydra run directory: ``episodes.jsonl``, ``logs/`` (CSV or
TensorBoard), ``checkpoint.pt`` + ``replay-<episodes>/`` (for ``resume=true``), ``policy.pt`` and
``summary.json``, ``run_info.json`` (the code each start of the run used); the last line of
stdout is the summary as JSON.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from nullspace_rl.training import check_shadowed, train
from nullspace_rl.training.provenance import override_keys


CONF = Path(__file__).resolve().parents[1] / "conf"


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    hydra_cfg = HydraConfig.get()
    algo_defaults = OmegaConf.load(CONF / "algo" / f"{hydra_cfg.runtime.choices['algo']}.yaml")
    overridden = [k.removeprefix("algo.") for k in override_keys(hydra_cfg.overrides.task) if k.startswith("algo.")]
    check_shadowed(cfg.algo, algo_defaults, cfg.train, overridden)
    summary = train(cfg, Path(HydraConfig.get().runtime.output_dir))
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()
