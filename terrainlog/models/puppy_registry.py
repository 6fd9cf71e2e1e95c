"""The registrations of Puppy II's per-step pipelines (seed 004).

`PUPPY_PIPELINES` maps `puppy-lr`, `puppy-elm`, `puppy-rc`, `puppy-rc-sfa` and `puppy-sfa2`
to their registrations (`terrainlog.models.declare.Registration`): the classifier's dotted
path (imported only when a pipeline is built or described), the channel note and a summary.
Their parameters and the `per_step` tag are declared on the classifiers
(`terrainlog.models.puppy.classifiers`). `register_puppy()` puts them into the one
`PIPELINES` map, which `terrainlog.models.registry` calls after its own registrations; this
module imports only `declare`, so neither registry imports the other.
"""

from __future__ import annotations

from terrainlog.models.declare import PIPELINES, ChannelRequirement, Registration

__all__ = ["PUPPY_PIPELINES", "register_puppy"]

_ANY = ChannelRequirement(note="per-step: sequences of a dataset with step targets")
_WHERE = "terrainlog.models.puppy.classifiers."


def _spec(name: str, cls: str, summary: str) -> Registration:
    return Registration(name, _WHERE + cls, requirement=_ANY, summary=summary)


PUPPY_PIPELINES: dict[str, Registration] = {
    spec.name: spec
    for spec in (
        _spec(
            "puppy-lr",
            "PuppyLRClassifier",
            "per-step terrain from the exponential low-pass of the inputs and a "
            "linear-regression readout (Puppy II, seed 004)",
        ),
        _spec(
            "puppy-elm",
            "PuppyELMClassifier",
            "per-step terrain from a leaky ELM (fixed weights in {-1, 0, 1}, tanh nodes) "
            "and a ridge readout (Puppy II, seed 004)",
        ),
        _spec(
            "puppy-rc",
            "PuppyRCClassifier",
            "per-step terrain from a leaky echo state network (standard normal reservoir "
            "scaled to a spectral radius) and a ridge readout (Puppy II, seed 004)",
        ),
        _spec(
            "puppy-rc-sfa",
            "PuppyRCSFAClassifier",
            "unsupervised terrain cells (leaky reservoir, slow feature analysis, FastICA) "
            "read out per step by histograms and Bayes' rule (Puppy II, seed 004)",
        ),
        _spec(
            "puppy-sfa2",
            "PuppySFA2Classifier",
            "the SFA2 baseline: low-passed inputs expanded quadratically, slow feature "
            "analysis, FastICA terrain cells, histogram and Bayes readout (seed 004)",
        ),
    )
}


def register_puppy() -> None:
    """Put the puppy pipelines into `PIPELINES` (once; a second call changes nothing)."""
    for name, spec in PUPPY_PIPELINES.items():
        PIPELINES.setdefault(name, spec)
