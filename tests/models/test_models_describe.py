"""`terrainlog pipelines`: each pipeline's description, channels and parameters, read from
the declarations on its estimator class."""

from __future__ import annotations

import inspect
import json

import pytest

from terrainlog.cli import main
from terrainlog.models.declare import GENERIC_PARAMS, parameter_specs
from terrainlog.models.registry import (
    PIPELINES,
    describe_pipeline,
    describe_pipelines,
    make_config,
    pipeline_names,
    pipelines_json,
    pipelines_text,
)


def test_every_pipeline_is_described_in_registry_order() -> None:
    assert [p.name for p in describe_pipelines()] == pipeline_names()


@pytest.mark.parametrize("name", list(PIPELINES))
def test_declared_parameters_are_the_init_signature_and_the_help_lists_them(
    name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    cls = PIPELINES[name].estimator_class()
    declared = parameter_specs(cls)
    signature = inspect.signature(cls.__init__).parameters
    assert set(declared) == set(signature) - {"self", "channel_names"}
    info = describe_pipeline(name)
    names = [p.name for p in info.params]
    assert names == [*declared, *GENERIC_PARAMS]  # each once, in help order, generic last
    if "random_state" in names:  # shared parameters come after the pipeline's own
        assert names[-1 - len(GENERIC_PARAMS)] == "random_state"
    defaults = make_config(name)
    for param in info.params:
        generic = GENERIC_PARAMS.get(param.name)
        init_default = generic[1] if generic else signature[param.name].default
        expected = PIPELINES[name].defaults.get(param.name, init_default)
        assert param.default == defaults[param.name] == expected
        assert param.doc and "\n" not in param.doc  # one line each, none left undocumented
        assert param.type in {"int", "float", "str", "bool", "float | None"}
    assert info.description and not info.description.startswith(name)
    assert info.channels
    assert main(["pipelines", name]) == 0
    shown = capsys.readouterr().out
    for param in info.params:
        line = next(x for x in shown.splitlines() if x.strip().startswith(f"{param.name}: "))
        assert f"{param.name}: {param.type} = " in line and param.doc in line


def test_text_names_every_parameter_with_type_and_default() -> None:
    text = pipelines_text(describe_pipelines())
    for info in describe_pipelines():
        assert f"\n{info.name}\n" in f"\n{text}\n"
        for param in info.params:
            assert f"{param.name}: {param.type} = " in text
    assert "validity: str = 'wb'" in text
    assert "wheel_radius_m: float | None = none" in text
    assert "taxels/{name}.normal_{i}" in text  # what sailr-svm-puk needs


def test_json_round_trips() -> None:
    raw = json.loads(pipelines_json(describe_pipelines()))
    assert [p["name"] for p in raw] == pipeline_names()
    sherpa = raw[0]
    assert sherpa["channel_patterns"] and "wrench/{name}.force.x" in sherpa["channel_patterns"]
    wheel = next(p for p in sherpa["params"] if p["name"] == "wheel_radius_m")
    assert wheel == {
        "name": "wheel_radius_m",
        "type": "float | None",
        "default": None,
        "doc": "wheel radius R in m; sinkage features need it",
    }
    minirocket = raw[pipeline_names().index("minirocket")]
    assert minirocket["channel_patterns"] == [] and minirocket["channels"] == "any channel rows"
    assert minirocket["confidence"].startswith("softmax of the decision function")
    quant = raw[pipeline_names().index("quant")]
    assert quant["confidence"] == "the predicted class's probability"
