"""Saving and loading with skops: identical predictions, sha256 checks, only trusted types."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import skops.io as sio
from segment_data import pipeline_params

from terrainlog.models.persist import (
    ModelIntegrityError,
    UntrustedModelError,
    file_sha256,
    load_model,
    save_model,
)
from terrainlog.models.torchfree import TensorArray, torch_free, with_torch


@pytest.mark.parametrize("name", pipeline_params())
def test_saved_and_loaded_models_predict_the_same(
    name: str,
    fitted: Any,
    train_test: tuple,
    tmp_path: Path,  # type: ignore[type-arg]
) -> None:
    model, x_test = fitted(name), train_test[3]
    path = tmp_path / f"{name}.skops"
    sha = save_model(model, path)
    assert sha == file_sha256(path)
    loaded = load_model(path, sha.upper())
    assert type(loaded) is type(model)
    np.testing.assert_array_equal(loaded.predict(x_test), model.predict(x_test))
    for method in ("predict_proba", "decision_function"):
        if hasattr(model, method):
            np.testing.assert_array_equal(
                getattr(loaded, method)(x_test), getattr(model, method)(x_test)
            )
    assert loaded.get_params() == model.get_params()


def test_a_changed_file_is_refused_before_it_is_read(fitted: Any, tmp_path: Path) -> None:
    path = tmp_path / "m.skops"
    sha = save_model(fitted("sailr-svm-puk"), path)
    with pytest.raises(ModelIntegrityError, match=f"sha256 is {sha}, expected 00ff"):
        load_model(path, "00ff")
    path.write_bytes(path.read_bytes() + b"\0")
    with pytest.raises(ModelIntegrityError, match="refusing to load it"):
        load_model(path, sha)


class Stranger:
    """A type no model of terrainlog holds."""

    def __init__(self) -> None:
        self.value = 1


def test_untrusted_types_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "odd.skops"
    sio.dump({"thing": Stranger()}, path)
    with pytest.raises(UntrustedModelError, match="test_models_persist.Stranger"):
        load_model(path, file_sha256(path))
    with pytest.raises(UntrustedModelError, match="cannot save"):
        save_model({"thing": Stranger()}, tmp_path / "never.skops")
    assert not (tmp_path / "never.skops").exists()


def test_torch_free_copies_leave_the_model_alone(fitted: Any, train_test: tuple) -> None:  # type: ignore[type-arg]
    import torch

    model = fitted("quant").model_
    free = torch_free(model)
    assert isinstance(free.transformer_.intervals_[0], TensorArray)
    assert isinstance(model.transformer_.intervals_[0], torch.Tensor)
    back = with_torch(free)
    assert torch.equal(back.transformer_.intervals_[0], model.transformer_.intervals_[0])
