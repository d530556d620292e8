"""Tests of baselines.checkpoint and commgrid._io: data-only checkpoints, checksums, atomic writes."""

import hashlib
import io
import json
import pickle
import re

import pytest
import torch
from conftest import assert_step_alike, stepped_through_a_synchronized_truncation

from baselines.checkpoint import MAGIC, CheckpointError, checkpoint_kind, load_checkpoint, save_checkpoint
from baselines.snapshot import capture_state, restore_state
from commgrid import GridVectorEnv, HiddenGoal
from commgrid._io import atomic_open, atomic_write_text

TENSORS = {"weights": torch.arange(6.0).reshape(2, 3), "optimizer": {"state": {0: {"step": torch.tensor(4.0)}},
                                                                     "param_groups": [{"lr": 1e-3, "params": [0]}]}}
META = {"config": {"seed": 2**64 - 1, "levels": 16}, "rng": [1, 2, 3]}


@pytest.fixture
def saved(tmp_path):
    return save_checkpoint(tmp_path / "model.pt", "Demo", META, TENSORS)


class Marker:
    """An object whose unpickling would leave a file behind: what a crafted checkpoint would smuggle in."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


def test_round_trip_keeps_meta_tensors_and_kind(saved):
    checkpoint = load_checkpoint(saved, "Demo")
    assert checkpoint.kind == "Demo" == checkpoint_kind(saved)
    assert checkpoint.meta == META
    torch.testing.assert_close(checkpoint.tensors["weights"], TENSORS["weights"])
    assert checkpoint.tensors["optimizer"]["param_groups"] == TENSORS["optimizer"]["param_groups"]


@pytest.mark.parametrize("where", ["header", "payload_start", "payload_end"])
def test_one_flipped_bit_anywhere_is_refused(saved, where):
    data = bytearray(saved.read_bytes())
    header_end = data.index(b"\n", len(MAGIC))
    index = {"header": len(MAGIC) + 3, "payload_start": header_end + 5, "payload_end": len(data) - 3}[where]
    data[index] ^= 0x10
    saved.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=re.escape(str(saved))):
        load_checkpoint(saved)


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 a zip", MAGIC, MAGIC + b"{not json\n", MAGIC + b"[]\n"],
                         ids=["empty", "zip", "magic only", "bad json", "not an object"])
def test_foreign_or_damaged_files_are_refused_naming_the_file(tmp_path, content):
    path = tmp_path / "foreign.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=r"foreign\.pt"):
        load_checkpoint(path)


def test_truncation_missing_file_and_wrong_kind_are_refused(saved, tmp_path):
    with pytest.raises(CheckpointError, match="expected a 'RCL' one"):
        load_checkpoint(saved, "RCL")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(tmp_path / "absent.pt")
    saved.write_bytes(saved.read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(saved)


def test_a_correctly_checksummed_pickled_object_executes_nothing(tmp_path):
    marker = tmp_path / "ran"
    payload = pickle.dumps({"weights": Marker(marker)}, protocol=2)  # what torch.save of an object would carry
    header = {"kind": "Demo", "meta": {}, "payload_bytes": len(payload)}
    canonical = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    digest = hashlib.sha256(canonical + b"\n" + payload).hexdigest()
    path = tmp_path / "crafted.pt"
    path.write_bytes(MAGIC + json.dumps({**header, "sha256": digest}).encode() + b"\n" + payload)
    with pytest.raises(CheckpointError, match="holds more than tensors"):
        load_checkpoint(path)
    assert not marker.exists()
    pickle.loads(payload)  # the same bytes do run when unpickled freely: the test's payload is live
    assert marker.exists()


def test_meta_that_is_not_json_is_refused_and_leaves_the_old_file(saved):
    before = saved.read_bytes()
    with pytest.raises(TypeError):
        save_checkpoint(saved, "Demo", {"bad": object()}, TENSORS)
    with pytest.raises(ValueError):
        save_checkpoint(saved, "Demo", {"bad": float("nan")}, TENSORS)
    assert saved.read_bytes() == before
    assert [path.name for path in saved.parent.iterdir()] == ["model.pt"]  # no temporary left behind


def test_atomic_open_keeps_the_old_file_when_the_writer_fails(tmp_path):
    target = tmp_path / "curve.csv"
    atomic_write_text(target, "old\n")
    with pytest.raises(RuntimeError), atomic_open(target) as handle:
        handle.write("half of the new")
        raise RuntimeError("disk full")
    assert target.read_text() == "old\n"
    assert sorted(path.name for path in tmp_path.iterdir()) == ["curve.csv"]
    with pytest.raises(ValueError, match="mode must be"), atomic_open(target, "a"):
        pass
    buffer = io.BytesIO()
    torch.save(TENSORS, buffer)  # binary mode writes bytes through the same path
    with atomic_open(target, "wb") as handle:
        handle.write(buffer.getvalue())
    assert target.read_bytes() == buffer.getvalue()


def test_env_snapshots_leave_the_reused_final_buffers_out():
    venv = stepped_through_a_synchronized_truncation()
    tree, arrays = capture_state(venv)
    # the world's observations once, not again as final observations and states
    assert sum(array.numel() for array in arrays.values()) < 2 * venv.world.obs.nbytes
    restored = GridVectorEnv(HiddenGoal, num_envs=64, size=12, max_cycles=3)
    restore_state(restored, tree, arrays)
    assert_step_alike([venv, restored])


def test_snapshots_keep_the_channels_generator_and_read_the_older_plain_states():
    """The channel's SFC64 keeps its state in an array: the snapshot stays JSON and resumes its draws; a state
    written as a plain dict (PCG64's, as older snapshots hold it) restores too."""
    import numpy as np

    from wrappers import BitFlip, VectorCommChannel

    def channel():
        return VectorCommChannel(GridVectorEnv(HiddenGoal, num_envs=4, size=5), 8, noise=BitFlip(0.1, 0.05))

    venv = channel()
    venv.reset(seed=3)
    tree, arrays = capture_state(venv)
    restored = channel()
    restore_state(restored, json.loads(json.dumps(tree)), arrays)
    assert type(restored._rng.bit_generator).__name__ == "SFC64"
    assert restored._rng.bit_generator.random_raw(4).tolist() == venv._rng.bit_generator.random_raw(4).tolist()
    older = np.random.Generator(np.random.PCG64(5))
    tree["state"]["_rng"]["$generator"] = older.bit_generator.state
    restore_state(restored, tree, arrays)
    assert restored._rng.bit_generator.random_raw(2).tolist() == older.bit_generator.random_raw(2).tolist()
