"""conf/experiment/fig2.yaml: the runs of Fig. 2's panels, each the run of table2 or table3 in its directory."""

from __future__ import annotations

import itertools
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from nullspace_rl.training.provenance import run_settings

ROOT = Path(__file__).resolve().parents[1]


def _job(*overrides: str):
    """The composed config of one job (inside ``initialize_config_dir``), with its run directory
    (sweep dir / subdir) resolved."""
    cfg = compose(config_name="config", overrides=list(overrides), return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    return cfg, Path(cfg.hydra.sweep.dir) / cfg.hydra.sweep.subdir


def _sweep(experiment: str) -> list[list[str]]:
    """Every job's overrides of an experiment's sweep (its sweeper params' product)."""
    params = OmegaConf.load(ROOT / "conf" / "experiment" / f"{experiment}.yaml").hydra.sweeper.params
    values = [[f"{k}={v}" for v in str(vs).split(",")] for k, vs in params.items()]
    return [[f"+experiment={experiment}", *job] for job in itertools.product(*values)]


def test_fig2_runs_the_panels_runs_each_as_its_table_would(report, monkeypatch):
    monkeypatch.setattr(HydraConfig.instance(), "cfg", None)  # _job sets the singleton; restored after the test
    expected = {(env, algo, safety or mode, seed)
                for env, safety, algos, _ in report.PANELS.values() for algo in algos
                for mode in (("nullspace", "baseline") if safety is None else (safety,)) for seed in (0, 1, 2)}
    threshold = OmegaConf.load(ROOT / "conf" / "report.yaml").table2_threshold  # Fig. 2's runs are at it
    runs = {}
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for overrides in _sweep("fig2"):
            cfg, directory = _job(*overrides)
            assert cfg.safety.threshold == threshold
            runs[(cfg.env.name, cfg.algo.name, cfg.safety.mode, cfg.seed)] = (cfg, directory)
        assert set(runs) == expected and len(_sweep("fig2")) == len(expected) == 33
        for (env, algo, safety, seed), (cfg, directory) in runs.items():
            table = "table3" if env == "panda_book" else "table2"
            table_cfg, table_directory = _job(f"+experiment={table}", f"env={env}", f"algo={algo}", f"safety={safety}",
                                              f"safety.threshold={threshold}", f"seed={seed}")
            assert directory == table_directory  # the table's multirun finds the run where it would write it
            assert run_settings(cfg) == run_settings(table_cfg)  # ... and may resume it (resume=true)
