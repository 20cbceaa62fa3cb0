"""Render one episode of a task with its constraint geometry drawn (planes, cylinders, cuboids, goal).

MuJoCo's offscreen renderer works without a display or GPU through OSMesa (``MUJOCO_GL=osmesa``,
Debian's ``libosmesa6``; ``scripts/setup_env.sh`` sets both up).

    python scripts/render.py env=panda_book frames=[0,50,299] mp4=true
    python scripts/render.py run=<run directory>     # its policy.pt on its own env, safety and episode settings

``run=`` refuses a run that has not finished (no ``summary.json``: its ``policy.pt`` is of an earlier
finish), and a setting that neither ``conf/render.yaml`` nor its groups have is refused by name.

Writes ``<env>_step<k>.png`` for each requested policy step (and ``<env>.mp4``) and prints their
paths, the last line as JSON.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")

import hydra  # noqa: E402
import matplotlib  # noqa: E402
import torch  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, ListConfig, OmegaConf  # noqa: E402

matplotlib.use("Agg")
from matplotlib import image as mpimg  # noqa: E402

from nullspace_rl.experiment import make_experiment_env  # noqa: E402
from nullspace_rl.policies import load_policy  # noqa: E402
from nullspace_rl.settings import file_settings, flag, integer, known, real, rng_seed  # noqa: E402
from nullspace_rl.training.loop import EPISODE_SETTINGS  # noqa: E402
from nullspace_rl.training.provenance import output_subdir, run_path, run_setup  # noqa: E402

#: What ``run=`` takes from the run: settings that must not be given with it.
RUN_SETTINGS = ("env", "safety", "episode", "policy", "command")
#: The settings of conf/render.yaml and its groups; a misspelt ``+key=...`` is refused, not ignored.
SETTINGS = file_settings(Path(__file__).resolve().parents[1] / "conf" / "render.yaml")

# <env> of the output directory (conf/render.yaml's hydra.run.dir): with run=, the run's own.
OmegaConf.register_new_resolver("render_subdir", output_subdir)


def render_episode(env, policy, max_steps: int, width: int, height: int, camera: str):
    """Frames of one episode: after the reset, then after every policy step."""
    physics = env.base_env.physics
    # The offscreen framebuffer is sized from the model's visual settings when the first frame is
    # rendered (the scenes' OFFSCREEN_SIZE): enlarged here for a larger frame.
    visual = physics.model.vis.global_
    visual.offwidth, visual.offheight = max(visual.offwidth, width), max(visual.offheight, height)
    frames = []

    def grab(*_):
        frames.append(physics.render(height=height, width=width, camera_id=camera).copy())

    start = env.reset()
    grab()
    rollout = env.rollout(max_steps, policy=policy, break_when_any_done=True, auto_reset=False, tensordict=start,
                          callback=grab)
    if len(frames) == rollout.shape[0]:  # rollout calls back between steps, not after the last one
        grab()
    return frames


def check_settings(cfg: DictConfig) -> tuple[int, int, int, bool, float | None]:
    """The settings refused by name before anything is built or rendered (a misspelt one, ``mp4=no``,
    which would be a true string, ``fps=0``, a bad video): ``(seed, width, height, mp4, fps)``."""
    known("", cfg, SETTINGS)
    known("episode", cfg.episode, EPISODE_SETTINGS)
    if not isinstance(cfg.frames, ListConfig):
        raise ValueError(f"frames: a list of policy steps (0 = after reset), e.g. [0, 25, 100], got {cfg.frames!r}")
    bad = [k for k in cfg.frames if isinstance(k, bool) or not isinstance(k, int) or k < 0]
    if bad:
        raise ValueError(f"frames: policy steps are integers >= 0 (0 = after reset), got {bad}")
    mp4 = flag("mp4", cfg.mp4)
    return (rng_seed("seed", cfg.seed), integer("width", cfg.width, 1), integer("height", cfg.height, 1), mp4,
            real("fps", cfg.fps, positive=True) if mp4 else None)


@hydra.main(config_path="../conf", config_name="render", version_base="1.3")
def main(cfg: DictConfig) -> None:
    seed, width, height, mp4, fps = check_settings(cfg)
    torch.manual_seed(seed)
    setup, policy_spec = (cfg, cfg.policy) if cfg.run is None else run_setup(run_path(cfg.run), HydraConfig.get().overrides.task,
                                                                            RUN_SETTINGS)
    out = Path(str(cfg.out_dir)) if cfg.out_dir else Path(HydraConfig.get().runtime.output_dir)
    out.mkdir(parents=True, exist_ok=True)  # before the episode: an out_dir that cannot be made fails at once
    env = make_experiment_env(setup.env, setup.safety, **setup.episode)
    try:
        env.set_seed(seed)
        policy = load_policy(str(policy_spec), env, command=cfg.command)
        frames = render_episode(env, policy, int(setup.episode.max_policy_steps), width, height, cfg.camera)
    finally:
        env.base_env.physics.free()  # release the GL context now rather than at interpreter exit
    written = []
    for k in dict.fromkeys(min(k, len(frames) - 1) for k in cfg.frames):  # past the episode's end: its last frame, once
        path = out / f"{setup.env.name}_step{k:03d}.png"
        mpimg.imsave(path, frames[k])
        written.append(str(path))
    if mp4:
        import imageio.v2 as imageio

        path = out / f"{setup.env.name}.mp4"
        imageio.mimsave(path, frames, fps=fps)
        written.append(str(path))
    print(json.dumps({"env": setup.env.name, "safety": setup.safety.mode, "policy_steps": len(frames) - 1, "files": written}))


if __name__ == "__main__":
    main()
