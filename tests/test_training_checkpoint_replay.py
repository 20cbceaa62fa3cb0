"""A checkpoint's replay directory: what saving leaves in the run directory, and what loading refuses
or restores (``checkpoint.pt`` beside ``replay-<episodes>/``, see :mod:`nullspace_rl.training.checkpoint`)."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from nullspace_rl.training.checkpoint import CheckpointError, load_checkpoint, remove_stale_replays, save_checkpoint


class _ReplayAgent:
    """The parts of an agent a checkpoint holds: one module and a replay buffer."""

    def __init__(self, capacity=5):
        self.replay = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=2)
        self.net = torch.nn.Linear(2, 1)

    def modules(self):
        return {"net": self.net}


class _NoReplayAgent:
    """An agent without a replay buffer (REINFORCE's kind)."""

    def __init__(self):
        self.net = torch.nn.Linear(2, 1)

    def modules(self):
        return {"net": self.net}


def _filled(n, capacity=5):
    agent = _ReplayAgent(capacity)
    agent.replay.extend(TensorDict({"x": torch.arange(n, dtype=torch.float64)}, [n]))
    return agent


def test_a_save_replaces_a_replay_directory_left_half_written_by_a_stopped_save(tmp_path):
    """A save stopped after creating ``replay-<n>.tmp`` leaves it behind; saving episode ``n`` again
    writes it anew (no error, no stale file inside) and the checkpoint loads."""
    stale = tmp_path / "replay-2.tmp"
    (stale / "transitions").mkdir(parents=True)
    (stale / "junk.bin").write_bytes(b"0" * 10)
    agent = _filled(3)
    save_checkpoint(tmp_path, agent, 2)
    assert not stale.exists()
    assert not (tmp_path / "replay-2" / "junk.bin").exists()
    fresh = _ReplayAgent()
    assert load_checkpoint(tmp_path, fresh) == 2
    torch.testing.assert_close(fresh.replay.storage[:3]["x"], agent.replay.storage[:3]["x"], atol=0, rtol=0)


def test_a_save_removes_the_replay_directories_of_earlier_checkpoints_and_of_the_old_layout(tmp_path):
    """After saving episode 2, only ``replay-2`` is left: ``replay-1`` of the previous checkpoint and a
    ``replay`` directory of runs saved before ``replay-<n>`` are removed; other files stay."""
    agent = _filled(2)
    save_checkpoint(tmp_path, agent, 1)
    (tmp_path / "replay").mkdir()
    (tmp_path / "replay-notes.txt").write_text("kept")  # not a directory: not a replay
    agent.replay.extend(TensorDict({"x": torch.tensor([9.0], dtype=torch.float64)}, [1]))
    save_checkpoint(tmp_path, agent, 2)
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == ["replay-2"]
    assert (tmp_path / "replay-notes.txt").read_text() == "kept"


def test_a_replay_file_that_went_missing_is_refused_naming_it(tmp_path):
    """A file of the replay that the checkpoint recorded and that is gone is named by CheckpointError."""
    save_checkpoint(tmp_path, _filled(3), 1)
    victim = next(p for p in sorted((tmp_path / "replay-1").rglob("*.memmap")))
    name = victim.relative_to(tmp_path / "replay-1").as_posix()
    victim.unlink()
    with pytest.raises(CheckpointError, match=rf"replay-1: damaged, .*'{name}'"):
        load_checkpoint(tmp_path, _ReplayAgent())


def test_a_replay_directory_without_its_transitions_is_refused_naming_the_files(tmp_path):
    """Before, a replay directory without ``transitions/`` was read as the whole-buffer layout of
    earlier versions, and torchrl's loader failed on a file of that layout."""
    import shutil

    save_checkpoint(tmp_path, _filled(3), 1)
    shutil.rmtree(tmp_path / "replay-1" / "transitions")
    with pytest.raises(CheckpointError, match=r"replay-1: damaged, these files do not have the sizes the checkpoint "
                                              r"recorded: \['transitions/"):
        load_checkpoint(tmp_path, _ReplayAgent())


def test_the_replay_directories_a_checkpoint_does_not_name_are_removed_after_loading_it(tmp_path):
    """A run stopped after writing checkpoint 2 and before removing ``replay-1``: the resume removes it
    (with no episode left to train, no later save would)."""
    import shutil

    agent = _filled(2)
    save_checkpoint(tmp_path, agent, 1)
    shutil.copytree(tmp_path / "replay-1", tmp_path / "kept")
    save_checkpoint(tmp_path, agent, 2)
    (tmp_path / "kept").rename(tmp_path / "replay-1")  # as the stopped save left it
    assert load_checkpoint(tmp_path, _ReplayAgent()) == 2
    remove_stale_replays(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == ["replay-2"]
    assert load_checkpoint(tmp_path, _ReplayAgent()) == 2


def test_a_checkpoint_naming_a_missing_replay_directory_is_refused(tmp_path):
    """The checkpoint names ``replay-1``; with that directory gone, loading is refused by name."""
    import shutil

    save_checkpoint(tmp_path, _filled(3), 1)
    shutil.rmtree(tmp_path / "replay-1")
    with pytest.raises(CheckpointError, match=r"names the replay buffer .*replay-1, which is missing"):
        load_checkpoint(tmp_path, _ReplayAgent())


def test_a_replay_holding_other_transitions_than_the_checkpoint_counted_is_refused(tmp_path):
    """A replay directory of 4 transitions beside a checkpoint that recorded 3 is refused, the counts named."""
    save_checkpoint(tmp_path, _filled(3), 1)
    other = tmp_path / "other"
    other.mkdir()
    save_checkpoint(other, _filled(4), 1)
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    state["replay_files"] = None  # a checkpoint from before sizes were recorded
    torch.save(state, tmp_path / "checkpoint.pt")
    import shutil

    shutil.rmtree(tmp_path / "replay-1")
    shutil.copytree(other / "replay-1", tmp_path / "replay-1")
    with pytest.raises(CheckpointError, match=r"holds 4 transitions, the checkpoint 3"):
        load_checkpoint(tmp_path, _ReplayAgent())


def test_loading_restores_the_torch_random_state_of_the_save(tmp_path):
    """The random numbers drawn after loading are those drawn after the save."""
    agent = _NoReplayAgent()
    torch.manual_seed(123)
    save_checkpoint(tmp_path, agent, 4)
    expected = torch.rand(5)
    torch.manual_seed(999)
    assert load_checkpoint(tmp_path, _NoReplayAgent()) == 4
    torch.testing.assert_close(torch.rand(5), expected, atol=0, rtol=0)


def test_an_agent_without_replay_saves_no_replay_directory_and_loads_its_modules(tmp_path):
    """No replay: nothing but the checkpoint is written, and the module's weights come back."""
    agent = _NoReplayAgent()
    save_checkpoint(tmp_path, agent, 3)
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]
    fresh = _NoReplayAgent()
    assert load_checkpoint(tmp_path, fresh) == 3
    for a, b in zip(agent.net.parameters(), fresh.net.parameters(), strict=True):
        torch.testing.assert_close(a, b, atol=0, rtol=0)


def test_a_file_of_another_format_is_refused_as_a_checkpoint(tmp_path):
    """A loadable ``checkpoint.pt`` whose format is not the checkpoint format is refused by name."""
    torch.save({"format": "something/else"}, tmp_path / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"not a nullspace_rl.checkpoint/1 checkpoint"):
        load_checkpoint(tmp_path, _NoReplayAgent())


def test_a_run_directory_without_a_checkpoint_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match=r"no checkpoint at .*checkpoint.pt"):
        load_checkpoint(tmp_path, _NoReplayAgent())


class _Opaque:
    """An object that is neither a tensor nor a plain container."""


def test_a_checkpoint_holding_arbitrary_objects_is_refused_as_unreadable(tmp_path):
    """Checkpoints are loaded with ``weights_only=True``: a pickled object of another class is not
    unpickled but refused, naming the file."""
    torch.save({"format": "nullspace_rl.checkpoint/1", "extra": _Opaque()}, tmp_path / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"checkpoint.pt: unreadable"):
        load_checkpoint(tmp_path, _NoReplayAgent())
