"""DQN's ``device``: a checkpoint is read onto the host whatever device wrote it.

No GPU here: a checkpoint "written on a GPU" is one whose storages torch.save tagged
``cuda:0`` (through torch's public ``register_package``), exactly the tag a CUDA run's
checkpoint carries; reading it without a map to the host fails on a machine without CUDA.
Training on cuda or mps itself is not exercised by these tests.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pandas as pd
import torch
from torch.serialization import register_package

from agents.dqn import DQNTrainer, curve_frame
from lander.config import make_config

from .test_dqn import SMALL

ENV = make_config("nominal", max_steps=60)
_tag_as_cuda = [False]


def _tag(storage: Any) -> str | None:
    return "cuda:0" if _tag_as_cuda[0] and storage.device.type == "cpu" else None


def _no_deserializer(obj: Any, location: str) -> None:
    return None  # torch's own deserializers read every location


register_package(0, _tag, _no_deserializer)


@contextmanager
def saved_as_if_on_cuda() -> Iterator[None]:
    _tag_as_cuda[0] = True
    try:
        yield
    finally:
        _tag_as_cuda[0] = False


def test_a_checkpoint_written_on_a_gpu_resumes_on_the_cpu_bit_for_bit(tmp_path):
    straight = DQNTrainer(SMALL, ENV, [3, 4], 2)
    straight.run()
    interrupted = DQNTrainer(SMALL, ENV, [3, 4], 2)
    interrupted.run(max_steps=70)
    with saved_as_if_on_cuda():
        interrupted.save_checkpoint(tmp_path)
    locations: list[str] = []

    def note(storage: Any, location: str) -> Any:
        locations.append(location)
        return storage

    torch.load(tmp_path / "checkpoint.pt", weights_only=True, map_location=note)
    assert set(locations) == {"cuda:0"}  # the file says its tensors live on a GPU

    resumed = DQNTrainer.load_checkpoint(tmp_path, device="cpu")
    assert resumed.device == torch.device("cpu")
    assert {p.device.type for p in [*resumed.params, *resumed.target]} == {"cpu"}
    assert resumed.run()
    pd.testing.assert_frame_equal(
        curve_frame(straight.rows), curve_frame(resumed.rows), check_exact=True
    )
    for a, b in zip(straight.params, resumed.params, strict=True):
        assert torch.equal(a, b)
