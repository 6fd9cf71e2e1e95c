"""The torch pipelines (sailr-cnn and its variants, resnet1d) on small synthetic segments:
they learn, both heads of sailr-cnn learn, fits are deterministic for a seed, early stopping
holds out whole runs, and the safetensors + JSON model files load to identical predictions
while untrusted, damaged and changed files are refused."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from segment_data import CHANNELS, make_segments

from terrainlog.features.channels import MissingChannelsError
from terrainlog.features.steps import StepFeatures
from terrainlog.models.persist import (
    ModelFileError,
    ModelIntegrityError,
    UntrustedModelError,
    file_sha256,
    load_model,
    save_model,
)
from terrainlog.models.registry import make_pipeline

TERRAINS = np.array(["asphalt", "ice", "sand"])  # classes high_friction, low_friction, granular
QUICK = {"max_epochs": 60, "patience": 60, "lr": 3e-3}


@pytest.fixture(scope="module")
def data() -> tuple[Any, ...]:
    x, y, groups = make_segments(per_class=24, seed=3)
    x_test, y_test, _g = make_segments(per_class=12, seed=11)
    codes = lambda labels: TERRAINS[[int(v[1]) for v in labels]]  # noqa: E731
    return x, codes(y), groups, x_test, codes(y_test)


@pytest.fixture(scope="module")
def fitted_cnn(data: tuple[Any, ...]) -> Any:
    x, y, groups, _xt, _yt = data
    return make_pipeline("sailr-cnn", CHANNELS, **QUICK).fit(x, y, groups=groups)


def test_both_heads_learn(fitted_cnn: Any, data: tuple[Any, ...]) -> None:
    _x, _y, _g, x_test, y_test = data
    assert fitted_cnn.class_classes_ == ["granular", "high_friction", "low_friction"]
    assert fitted_cnn.score(x_test, y_test) > 0.8  # chance: 1/3
    expected = {"asphalt": "high_friction", "ice": "low_friction", "sand": "granular"}
    truth = np.array([expected[t] for t in y_test])
    assert (fitted_cnn.predict_class(x_test) == truth).mean() > 0.8


def test_training_curves_and_the_epoch_kept(fitted_cnn: Any) -> None:
    (curves,) = fitted_cnn.curves_
    assert len(curves["train_loss"]) == len(curves["val_loss"]) == QUICK["max_epochs"]
    best = curves["best_epoch"]
    assert curves["val_loss"][best - 1] <= min(curves["val_loss"]) + 1e-6  # the improvement step
    assert curves["train_loss"][-1] < curves["train_loss"][0]
    accuracy = curves["train_accuracy"]
    assert len(accuracy) == len(curves["val_accuracy"]) == QUICK["max_epochs"]
    assert accuracy[-1] > accuracy[0] and all(0.0 <= v <= 1.0 for v in accuracy)
    assert curves["max_epochs"] == QUICK["max_epochs"]


def test_a_fit_is_deterministic_for_a_seed(fitted_cnn: Any, data: tuple[Any, ...]) -> None:
    x, y, groups, x_test, _yt = data
    again = make_pipeline("sailr-cnn", CHANNELS, **QUICK).fit(x, y, groups=groups)
    np.testing.assert_array_equal(again.predict_proba(x_test), fitted_cnn.predict_proba(x_test))
    other = make_pipeline("sailr-cnn", CHANNELS, **QUICK, random_state=5)
    other.fit(x, y, groups=groups)
    assert not np.array_equal(other.predict_proba(x_test), fitted_cnn.predict_proba(x_test))


def test_early_stopping_holds_out_whole_runs(data: tuple[Any, ...]) -> None:
    from terrainlog.models.torchnet import inner_split

    _x, y, groups, _xt, _yt = data
    codes = np.searchsorted(np.unique(y), y)
    train, val = inner_split(codes, groups, 0.2, seed=0)
    assert not set(groups[train]) & set(groups[val])
    assert set(codes[train]) == set(codes) == set(codes[val])
    assert 0.1 < len(val) / len(y) < 0.4
    train2, val2 = inner_split(codes, None, 0.2, seed=0)  # no runs: stratified at random
    assert len(train2) + len(val2) == len(y) and set(codes[val2]) == set(codes)


def test_hand_feature_variants(data: tuple[Any, ...]) -> None:
    x, y, groups, x_test, y_test = data
    everything = make_pipeline("sailr-cnn-all", CHANNELS, **QUICK).fit(x, y, groups=groups)
    names = StepFeatures(CHANNELS).fit(x).get_feature_names_out().tolist()
    assert everything.feature_names_ == names
    control = make_pipeline("sailr-cnn-control", CHANNELS, **QUICK).fit(x, y, groups=groups)
    assert control.feature_names_ and all(
        ".rpm." in n or ".current." in n for n in control.feature_names_
    )
    assert set(control.feature_names_) < set(names)
    for model in (everything, control):
        assert model.score(x_test, y_test) > 0.8


def test_control_inputs_need_a_motor() -> None:
    x, y, groups = make_segments(per_class=6, seed=0)
    taxels = [i for i, n in enumerate(CHANNELS) if n.startswith("taxels/")]
    model = make_pipeline("sailr-cnn-control", tuple(CHANNELS[i] for i in taxels))
    with pytest.raises(MissingChannelsError, match=r"control-input features needs .*velocity"):
        model.fit(x[:, taxels], y, groups=groups)


def test_a_leg_of_several_joints_gets_the_drive_joint_to_give() -> None:
    x, y, groups = make_segments(per_class=6, seed=0)
    # the motors renamed as a hexapod's are: joints/<foot>_<joint>.<field>
    names = tuple(n.replace(".", "_femur.", 1) if n.startswith("joints/") else n for n in CHANNELS)
    assert any(n.startswith("joints/") and "_femur." in n for n in names)
    model = make_pipeline("sailr-cnn-control", names, **QUICK)
    with pytest.raises(MissingChannelsError, match=r"give --param drive_joint=SUFFIX \(_femur\)"):
        model.fit(x, y, groups=groups)
    told = make_pipeline("sailr-cnn-control", names, drive_joint="_femur", **QUICK)
    assert told.fit(x, y, groups=groups).feature_names_  # trains with what it was told


def test_resnet_ensemble_learns_and_is_deterministic(data: tuple[Any, ...]) -> None:
    x, y, groups, x_test, y_test = data
    params = {"max_epochs": 40, "patience": 40, "n_models": 2, "width": 8}
    model = make_pipeline("resnet1d", CHANNELS, **params).fit(x, y, groups=groups)
    assert len(model.curves_) == 2 and len(model.model_.nets) == 2
    assert model.score(x_test, y_test) > 0.8
    again = make_pipeline("resnet1d", CHANNELS, **params).fit(x, y, groups=groups)
    np.testing.assert_array_equal(again.predict_proba(x_test), model.predict_proba(x_test))


def _header(path: Path) -> dict[str, Any]:
    data = path.read_bytes()
    (size,) = struct.unpack("<Q", data[:8])
    header: dict[str, Any] = json.loads(data[8 : 8 + size])
    return header


def test_saved_as_safetensors_and_json(
    fitted_cnn: Any, data: tuple[Any, ...], tmp_path: Path
) -> None:
    x_test = data[3]
    path = tmp_path / "cnn.model"
    sha = save_model(fitted_cnn, path)
    assert sha == file_sha256(path)
    header = _header(path)
    description = json.loads(header["__metadata__"]["terrainlog"])
    assert description["format"] == "terrainlog-network"
    assert description["estimator"] == "sailr-cnn"
    assert description["model"]["net_config"]["kind"] == "sailr"
    assert any(k.startswith("net0.features.0.weight") for k in header)
    loaded = load_model(path, sha)
    assert type(loaded) is type(fitted_cnn)
    np.testing.assert_array_equal(loaded.predict_proba(x_test), fitted_cnn.predict_proba(x_test))
    np.testing.assert_array_equal(loaded.predict_class(x_test), fitted_cnn.predict_class(x_test))
    assert loaded.curves_ == fitted_cnn.curves_
    assert save_model(loaded, tmp_path / "again.model") == sha  # content-addressable


def _rewritten(path: Path, out: Path, change: Any) -> Path:
    """A copy of network file `path` whose description `change` edits."""
    from safetensors.numpy import load, save

    header = _header(path)
    description = json.loads(header["__metadata__"]["terrainlog"])
    change(description)
    data = save(load(path.read_bytes()), metadata={"terrainlog": json.dumps(description)})
    out.write_bytes(data)
    return out


def test_untrusted_network_files_are_refused(fitted_cnn: Any, tmp_path: Path) -> None:
    good = tmp_path / "good.model"
    sha = save_model(fitted_cnn, good)
    with pytest.raises(ModelIntegrityError, match="refusing to load it"):
        load_model(good, "00" + sha[2:])

    def stranger(d: dict[str, Any]) -> None:
        d["estimator"] = "os.system"

    bad = _rewritten(good, tmp_path / "stranger.model", stranger)
    with pytest.raises(UntrustedModelError, match=r"stranger\.model: names network estimator"):
        load_model(bad, file_sha256(bad))

    def other_network(d: dict[str, Any]) -> None:
        d["model"]["net_config"]["kind"] = "builtins.eval"

    bad = _rewritten(good, tmp_path / "kind.model", other_network)
    with pytest.raises(ModelFileError, match=r"kind\.model: not a whole terrainlog network"):
        load_model(bad, file_sha256(bad))


@pytest.mark.parametrize(
    "breakage", ["truncated", "header cut", "no description", "a tensor missing"]
)
def test_damaged_network_files_name_the_file(
    breakage: str, fitted_cnn: Any, tmp_path: Path
) -> None:
    from safetensors.numpy import load, save

    good = tmp_path / "good.model"
    save_model(fitted_cnn, good)
    whole = good.read_bytes()
    tensors = load(whole)
    planted = tmp_path / "planted.model"
    if breakage == "truncated":
        planted.write_bytes(whole[: len(whole) - 100])
    elif breakage == "header cut":
        planted.write_bytes(whole[:40])
    elif breakage == "no description":
        planted.write_bytes(save(tensors))
    else:
        meta = _header(good)["__metadata__"]
        tensors.pop(sorted(k for k in tensors if k.startswith("net0."))[0])
        planted.write_bytes(save(tensors, metadata=meta))
    with pytest.raises(ModelFileError, match=r"planted\.model: not a whole terrainlog network"):
        load_model(planted, file_sha256(planted))


def test_the_registry_does_not_import_torch() -> None:
    code = (
        "import sys\n"
        "from terrainlog.models.registry import describe_pipelines, make_pipeline\n"
        "import terrainlog.models.sailr_cnn, terrainlog.models.resnet\n"
        "describe_pipelines()\n"
        "make_pipeline('sailr-cnn', ('taxels/f.normal_0',))\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_class_head_of_a_stores_taxonomy() -> None:
    import dataclasses

    from terrainlog.labels.taxonomy import Terrain, builtin_taxonomy
    from terrainlog.models.sailr_cnn import class_head_of, class_mapping

    taxonomy = builtin_taxonomy()
    own = dataclasses.replace(
        taxonomy, terrains={**taxonomy.terrains, "moss": Terrain("moss", "deformable")}
    )
    head = class_head_of(own, ["moss", "ice", "asphalt", "lava", "moss"])
    assert head == "asphalt=high_friction,ice=low_friction,moss=deformable"
    assert class_mapping(head) == {"asphalt": "high_friction", "ice": "low_friction",
                                   "moss": "deformable"}  # fmt: skip
    assert class_head_of(taxonomy, ["asphalt", "flooring", "lava"]) == "none"  # one class
    make_pipeline("sailr-cnn", CHANNELS, class_head=head)._check_params()
