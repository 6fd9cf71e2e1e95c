"""One retrain: inputs moved? new dataset version, candidates, champion on the same folds,
decision, report, suggestions, cursor.

Each step leaves the store whole if the process dies after it, and a retrain redoes or reuses
what a killed one left:

1. the cursor (`retrain_cursor`) holds the table versions, index hash and config hash the last
   retrain saw: all unchanged is "nothing to do" without building anything; moved tables whose
   selection is still the same index (only model suggestions were added, say) is "nothing to
   do" too, and neither writes anything;
2. `create_dataset` appends one version (atomic; an identical newest version is reused);
3. every candidate is trained (one store transaction per run); a run already recorded for
   the same version, pipeline, parameters and seed is reused, so a killed retrain's finished
   runs are not fitted again;
4. the champion (the model's current run) is scored on the same folds by its configuration's
   run on the new version; the best other candidate is the challenger, promoted only if it
   beats the champion by more than the margin;
5. the model event and the record land in one `Store.transaction` (the record is the commit
   point): a kill leaves neither or both;
6. the report is written, the new current model labels the segments (`model:<run>` events),
   and the cursor is appended. A kill between 5 and 6 is finished by the next retrain (it finds
   the record without a cursor).
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pyarrow.compute as pc

from terrainlog.errors import TerrainlogError
from terrainlog.retrain.config import Candidate, RetrainConfig
from terrainlog.retrain.lock import retrain_lock
from terrainlog.retrain.records import (
    Cursor,
    RetrainTables,
    event_row,
    failure_row,
    new_id,
    run_score,
)
from terrainlog.store import Store

__all__ = ["Outcome", "RetrainError", "retrain", "run_hook"]

Say = Callable[[str], None]
CHANGED = ("first", "promoted", "refreshed")  # decisions that change the current model
PROMOTED = ("first", "promoted")
HOOK_TIMEOUT_S = 60
_CONFIG_TERMS = (  # (an option of dataset create or train, the retrain config's key), in order
    ("pass --allow-untestable", "set allow_untestable: true in the retrain config"),
    ("--allow-untestable", "allow_untestable: true"),
    ("--folds N", "dataset.folds: N"),
    ("use --folds ", "use dataset.folds: "),
    ("--folds", "dataset.folds"),
    ("--split ", "split: "),
)


class RetrainError(TerrainlogError):
    """A retrain that could not finish; the current model is left as it was."""


@dataclass
class Outcome:
    """What one retrain did."""

    name: str
    did_work: bool
    message: str
    decision: str | None = None
    reason: str | None = None  # why the decision, or why there was nothing to do
    retrain_id: str | None = None
    dataset: str | None = None
    current_run: str | None = None
    previous_run: str | None = None
    candidates: list[dict[str, Any]] = field(default_factory=list)
    report: Path | None = None
    predicted: int = 0
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)  # what was chosen (fitted folds)

    def as_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "did_work": self.did_work,
            "message": self.message,
            "decision": self.decision,
            "reason": self.reason,
            "retrain_id": self.retrain_id,
            "dataset": self.dataset,
            "current_run": self.current_run,
            "previous_run": self.previous_run,
            "candidates": self.candidates,
            "report": str(self.report) if self.report else None,
            "predicted": self.predicted,
            "seconds": round(self.seconds, 3),
            "notes": self.notes,
        }


def retrain(
    store: Store,
    config: RetrainConfig,
    *,
    wait: float = 0.0,
    progress: Say | None = None,
    on_step: Callable[[int, int], None] | None = None,
) -> Outcome:
    """Retrain model `config.name` if its inputs moved (see the module's docstring).

    One retrain at a time per store (`retrain.lock`; `wait` seconds for a running one, then
    `RetrainBusyError`). A failure runs the config's on_failure hook and raises `RetrainError`
    (the current model stays); a promotion runs on_promotion. `on_step` is told (steps
    done, steps in all): the dataset version, each candidate trained, the commit, the rest.
    """
    say = progress or (lambda _text: None)
    started = time.perf_counter()
    with retrain_lock(store.root, f"retrain {config.name}", wait=wait):
        job = _Retrain(store, config, say, on_step)
        try:
            outcome = job.run()
        except Exception as exc:
            why = (
                _config_terms(str(exc))
                if isinstance(exc, TerrainlogError)
                else f"{type(exc).__name__}: {exc}"
            )
            message = f"retrain of {config.name} failed: {why}; " + (
                f"its record {job.committed} landed and the next retrain finishes it"
                if job.committed
                else "the current model is unchanged"
                + (
                    f" (dataset {job.version_ref} was recorded; no retrain record names it, "
                    f"`models show {config.name}` lists it)"
                    if job.version_ref
                    else ""
                )
            )
            if job.version_ref and not job.committed:  # else the store is as it was
                job.record_failure(why, say)
            run_hook(config.hooks.on_failure, {"event": "failure", "error": why}, config, say)
            raise RetrainError(message) from exc
    outcome.seconds = time.perf_counter() - started
    if outcome.decision in PROMOTED:
        run_hook(config.hooks.on_promotion, _hook_values(outcome), config, say)
    return outcome


def _hook_values(outcome: Outcome) -> dict[str, str]:
    return {
        "event": "promotion",
        "decision": outcome.decision or "",
        "run": outcome.current_run or "",
        "previous_run": outcome.previous_run or "",
        "dataset": outcome.dataset or "",
        "retrain_id": outcome.retrain_id or "",
        "report": str(outcome.report or ""),
        "message": outcome.message,
    }


def run_hook(command: str | None, values: dict[str, str], config: RetrainConfig, say: Say) -> None:
    """Run a hook through the shell with TERRAINLOG_RETRAIN_* variables; a failing hook is
    told to `say`, never raised."""
    if not command:
        return
    env = dict(os.environ)
    env["TERRAINLOG_RETRAIN_NAME"] = config.name
    env.update({f"TERRAINLOG_RETRAIN_{k.upper()}": v for k, v in values.items()})
    try:
        done = subprocess.run(command, shell=True, env=env, timeout=HOOK_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        say(f"warning: hook {command!r} failed: {exc}")
        return
    if done.returncode != 0:
        say(f"warning: hook {command!r} exited {done.returncode}")


@dataclass
class _Scored:
    candidate: Candidate
    run: dict[str, Any] | None
    score: float | None
    error: str | None = None
    reused: bool = False

    def as_json(self) -> dict[str, Any]:
        return {
            "pipeline": self.candidate.pipeline,
            "params": self.candidate.param_dict,
            "seed": self.candidate.seed,
            "calibrate": self.candidate.calibrate,
            "select_channels": self.candidate.select_channels,
            "run_id": self.run["run_id"] if self.run else None,
            "score": self.score,
            "accuracy": run_score(self.run, "accuracy") if self.run else None,
            "macro_f1": run_score(self.run, "macro_f1") if self.run else None,
            "error": self.error,
            "reused": self.reused,
        }


@dataclass
class _Decision:
    decision: str
    reason: str
    current: str | None  # the run that is current after
    challenger: _Scored | None
    champion: _Scored | None


class _Retrain:
    def __init__(
        self,
        store: Store,
        config: RetrainConfig,
        say: Say,
        on_step: Callable[[int, int], None] | None = None,
    ) -> None:
        self.on_step = on_step
        self.steps = (0, 0)  # done, in all
        self.version_ref: str | None = None  # the dataset version this retrain recorded
        self.notes: list[str] = []  # the dataset's notes (folds fitted to the groups)
        self.store = store
        self.config = config
        self.say = say
        self.tables = RetrainTables(store)
        self.sha = config.sha256()
        self.started_at = datetime.now(UTC)
        self.committed: str | None = None  # the retrain id, once its record landed

    def record_failure(self, why: str, say: Say) -> None:
        """Append this failed retrain, which recorded a dataset version, to
        `retrain_failures` (one append: a kill leaves the row or none), so `models show`
        names that version even for a model with no record yet; a failure to
        write it is told to `say`, never raised over the retrain's own error."""
        row = failure_row(self.config.name, self.sha, self.version_ref, why)
        try:
            self.tables.failures.append([row], f"retrain {self.config.name} failed")
        except Exception as exc:  # the retrain's own error is the one to raise
            say(f"warning: the failed retrain was not recorded: {type(exc).__name__}: {exc}")

    def run(self) -> Outcome:
        from terrainlog.datasets.index import build_index, current_versions, read_tables

        name = self.config.name
        cursor = self.tables.last_cursor(name)
        versions = current_versions(self.store)
        now = (versions.logs, versions.segments, versions.labels)
        same_config = cursor is not None and cursor.config_sha256 == self.sha
        if cursor is not None and same_config and cursor.versions == now:
            return self._nothing(f"no table moved since retrain {cursor.retrain_id}", now)
        self.say(f"inputs: logs v{now[0]}, segments v{now[1]}, labels v{now[2]}")
        index = build_index(
            read_tables(self.store, versions), self.config.spec, fit_folds=self.config.fit_folds
        )
        if cursor is not None and same_config and cursor.index_sha256 == index.sha256:
            return self._nothing(
                f"the tables moved since retrain {cursor.retrain_id} but "
                f"{self.config.dataset_name}'s recipe selects the same segments, labels "
                "and folds",
                now,
            )
        unfinished = self._unfinished(index.sha256)
        if unfinished is not None:
            self.say(f"finishing retrain {unfinished['retrain_id']}, cut off after its record")
            self.committed = unfinished["retrain_id"]
            return self._finish(unfinished, resumed=True)
        return self._work()

    def _nothing(self, why: str, now: tuple[int, int, int | None]) -> Outcome:
        current = self.tables.current(self.config.name)
        return Outcome(
            name=self.config.name,
            did_work=False,
            message=f"nothing to do: {why} (logs v{now[0]}, segments v{now[1]}, labels "
            f"v{now[2]}); current model: {current.run_id if current else 'none'}",
            reason=why,
            current_run=current.run_id if current else None,
        )

    def _unfinished(self, index_sha: str) -> dict[str, Any] | None:
        """The newest record of this model and config on this index with no cursor after it."""
        records = [
            r
            for r in self.tables.records_of(self.config.name)
            if r["config_sha256"] == self.sha and r["dataset_sha256"] == index_sha
        ]
        if not records:
            return None
        done = set(self.tables.cursor.read(columns=["retrain_id"]).column("retrain_id").to_pylist())
        return None if records[-1]["retrain_id"] in done else records[-1]

    def _work(self) -> Outcome:
        from terrainlog.datasets.create import create_dataset

        retrain_id = new_id()
        self.steps = (0, len(self.config.candidates) + 3)
        made = create_dataset(
            self.store,
            self.config.dataset_name,
            self.config.spec,
            fit_folds=self.config.fit_folds,
        )
        version = made.version
        self.version_ref = version.ref if made.created else None
        self.notes = [_config_terms(note) for note in made.notes]
        self._step()
        state = "new version" if made.created else "unchanged version"
        self.say(f"dataset {version.ref}: {state}, {version.counts['segments']} segments")
        for note in self.notes:
            self.say(f"note: {note}")
        champion_event = self.tables.current(self.config.name)
        champion_run = (
            self.tables.run_row(champion_event.run_id) if champion_event is not None else None
        )
        scored = [self._step(self._train(version, c)) for c in self.config.candidates]
        champion = self._champion_on(version, champion_run, scored)
        decision = self._decide(version.ref, champion_run, champion, scored)
        self.say(f"decision: {decision.decision}: {decision.reason}")
        record = self._record_row(
            retrain_id, version=version, champion_run=champion_run, decision=decision, scored=scored
        )
        self._commit(record, champion_run, decision)
        self._step()
        outcome = self._finish(record, resumed=False)
        self._step()
        return outcome

    def _step(self, passed: Any = None) -> Any:
        """One step of the work done (told to `on_step`); returns `passed`."""
        done, total = self.steps[0] + 1, self.steps[1]
        self.steps = (done, max(done, total))
        if self.on_step:
            self.on_step(*self.steps)
        return passed

    def _train(self, version: Any, candidate: Candidate) -> _Scored:
        from terrainlog.jobs.train import train

        metric = self.config.promotion.metric
        found = self._existing_run(version, candidate)
        if found is not None:
            self.say(f"{candidate.describe()}: run {found['run_id']} on {version.ref} reused")
            return _Scored(candidate, found, run_score(found, metric), reused=True)
        self.say(f"training {candidate.describe()} on {version.ref}")
        try:
            result = train(
                self.store,
                version.ref,
                candidate.pipeline,
                candidate.param_dict,
                seed=candidate.seed,
                calibrate=candidate.calibrate,
                select_channels=candidate.select_channels,
                select_folds=candidate.select_folds,
                allow_untestable=self.config.allow_untestable,
                progress=lambda step: self.say(f"  {step}"),
            )
        except TerrainlogError as exc:
            error = _config_terms(str(exc))  # the config's key, not train's option
            self.say(f"{candidate.describe()} failed: {error}")
            return _Scored(candidate, None, None, error=error)
        run = self.tables.run_row(result.run_id)
        score = run_score(run, metric)
        self.say(f"{candidate.describe()}: run {result.run_id}, {metric} {score:.3f}")
        return _Scored(candidate, run, score)

    def _existing_run(self, version: Any, candidate: Candidate) -> dict[str, Any] | None:
        runs = self.store.runs.read().to_pylist() if self.store.runs.exists() else []
        for run in sorted(runs, key=lambda r: r["created_at"]):
            same = (
                run["dataset"] == version.ref
                and run["dataset_sha256"] == version.index_sha256
                and run["pipeline"] == candidate.pipeline
                and int(run["seed"]) == candidate.seed
                and _calibration_of(run) == candidate.calibrate
                and _selection_of(run) == (candidate.select_channels, candidate.select_folds)
            )
            if same and _params_match(json.loads(run["params"]), candidate.param_dict):
                return dict(run)
        return None

    def _champion_on(
        self, version: Any, champion_run: dict[str, Any] | None, scored: list[_Scored]
    ) -> _Scored | None:
        """The champion's configuration scored on this version's folds."""
        if champion_run is None:
            return None
        config = champion_config(champion_run)
        for item in scored:
            if item.candidate == config:
                return item
        return self._train(version, config)

    def _decide(
        self,
        ref: str,
        champion_run: dict[str, Any] | None,
        champion: _Scored | None,
        scored: list[_Scored],
    ) -> _Decision:
        promotion = self.config.promotion
        metric, margin = promotion.metric, promotion.margin
        usable = [s for s in scored if s.run is not None and s.score is not None]
        config = champion_config(champion_run) if champion_run is not None else None
        others = [s for s in usable if s.candidate != config]
        best = _best(others)
        if champion_run is None or champion is None:
            if best is None:
                raise RetrainError(_all_failed(scored))
            return _Decision(
                "first",
                f"no current model: the best candidate {best.candidate.describe()} ({metric} "
                f"{best.score:.3f} on {ref}) becomes current",
                _run_id(best),
                best,
                None,
            )
        if champion.score is None:
            if best is None:
                raise RetrainError(_all_failed([champion, *scored]))
            return _Decision(
                "promoted",
                f"the champion's configuration {champion.candidate.describe()} cannot train on "
                f"{ref} ({champion.error}); challenger {best.candidate.describe()} ({metric} "
                f"{best.score:.3f}) becomes current",
                _run_id(best),
                best,
                champion,
            )
        if best is not None and best.score is not None and best.score > champion.score + margin:
            return _Decision(
                "promoted",
                f"challenger {best.candidate.describe()} {metric} {best.score:.3f} beats the "
                f"champion {champion.candidate.describe()}'s {champion.score:.3f} on {ref}'s "
                f"folds by {best.score - champion.score:.3f}, more than the margin {margin:g}",
                _run_id(best),
                best,
                champion,
            )
        return self._keep(ref, champion_run, champion, best)

    def _keep(
        self,
        ref: str,
        champion_run: dict[str, Any],
        champion: _Scored,
        best: _Scored | None,
    ) -> _Decision:
        metric, margin = self.config.promotion.metric, self.config.promotion.margin
        assert champion.score is not None
        if best is None or best.score is None:
            why = "no challenger: every candidate that trained is the champion's configuration"
        else:
            why = (
                f"challenger {best.candidate.describe()} {metric} {best.score:.3f} does not "
                f"beat the champion {champion.candidate.describe()}'s {champion.score:.3f} on "
                f"{ref}'s folds by more than the margin {margin:g}"
            )
        refit = _run_id(champion)
        if self.config.promotion.refresh and refit != champion_run["run_id"]:
            return _Decision(
                "refreshed",
                f"{why}; the champion stays, refitted on {ref} (run {refit})",
                refit,
                best,
                champion,
            )
        return _Decision(
            "kept",
            f"{why}; the champion stays (run {champion_run['run_id']})",
            champion_run["run_id"],
            best,
            champion,
        )

    def _record_row(
        self,
        retrain_id: str,
        *,
        version: Any,
        champion_run: dict[str, Any] | None,
        decision: _Decision,
        scored: list[_Scored],
    ) -> dict[str, Any]:
        from terrainlog.retrain.changes import data_changes

        previous = self.tables.records_of(self.config.name)
        changes = data_changes(self.store, previous[-1]["dataset"] if previous else None, version)
        challenger, champion = decision.challenger, decision.champion
        return {
            "retrain_id": retrain_id,
            "name": self.config.name,
            "started_at": self.started_at,
            "finished_at": datetime.now(UTC),
            "config_sha256": self.sha,
            "dataset": version.ref,
            "dataset_sha256": version.index_sha256,
            "logs_version": version.logs_version,
            "segments_version": version.segments_version,
            "labels_version": version.labels_version,
            "metric": self.config.promotion.metric,
            "margin": self.config.promotion.margin,
            "champion_run": champion_run["run_id"] if champion_run else None,
            "champion_refit_run": _run_id(champion) if champion else None,
            "champion_score": champion.score if champion else None,
            "challenger_run": _run_id(challenger) if challenger else None,
            "challenger_score": challenger.score if challenger else None,
            "candidates": json.dumps([s.as_json() for s in scored]),
            "decision": decision.decision,
            "reason": decision.reason,
            "current_run": decision.current,
            "changes": json.dumps(changes),
            "report": str(self._report_folder(retrain_id)),
        }

    def _report_folder(self, retrain_id: str) -> Path:
        root = self.config.report_root(self.store.local_root).absolute()
        return root / self.config.name / retrain_id

    def _commit(
        self, record: dict[str, Any], champion_run: dict[str, Any] | None, decision: _Decision
    ) -> None:
        """The model event (if the current model changes) and the record, in one transaction."""
        previous = champion_run["run_id"] if champion_run else None
        action = {"first": "promote", "promoted": "promote", "refreshed": "refresh"}
        with self.store.transaction(f"retrain {self.config.name} {record['retrain_id']}") as tx:
            if decision.decision in CHANGED and decision.current is not None:
                event = event_row(
                    self.config.name,
                    self.tables.next_seq(self.config.name),
                    action[decision.decision],
                    decision.current,
                    previous=previous,
                    reason=decision.reason,
                    retrain_id=record["retrain_id"],
                )
                tx.append(self.tables.events, [event], key="event_id")
            tx.append(self.tables.records, [record], key="retrain_id")  # the commit point
        self.committed = record["retrain_id"]

    def _finish(self, record: dict[str, Any], *, resumed: bool) -> Outcome:
        """Report, suggestions and cursor of a recorded retrain (all redone if cut off)."""
        from terrainlog.retrain.report import write_retrain_report

        folder = Path(record["report"]) if record["report"] else None
        if folder is not None and not (folder / "report.html").is_file():
            write_retrain_report(self.store, self.tables, record, folder)
        predicted = 0
        current = record["current_run"]
        if self.config.predict and record["decision"] in CHANGED and current:
            predicted = self._suggest(current)
        self._advance_cursor(record)
        candidates = json.loads(record["candidates"])
        prefix = "finished cut-off " if resumed else ""
        return Outcome(
            name=self.config.name,
            did_work=True,
            message=f"{prefix}retrain {record['retrain_id']} on {record['dataset']}: "
            f"{record['decision']}: {record['reason']}",
            decision=record["decision"],
            reason=record["reason"],
            retrain_id=record["retrain_id"],
            dataset=record["dataset"],
            current_run=current,
            previous_run=record["champion_run"],
            candidates=candidates,
            report=folder,
            predicted=predicted,
            notes=self.notes,
        )

    def _suggest(self, run_id: str) -> int:
        """The current model labels the segments, once (a resumed retrain does not repeat it)."""
        from terrainlog.jobs.predict import predict

        if self.store.labels.exists():
            origins = self.store.labels.read(columns=["origin"]).column("origin")
            if pc.any(pc.equal(origins, f"model:{run_id}")).as_py():
                self.say(f"run {run_id}'s suggestions are in the store already")
                return 0
        logs = self._logs_for(run_id)
        self.say(f"run {run_id} labels the segments of {len(logs)} logs (model:{run_id})")
        if not logs:
            return 0
        return predict(
            self.store,
            run_id,
            logs,
            author=f"terrainlog retrain {self.config.name}",
            progress=self.say,
        )

    def _logs_for(self, run_id: str) -> list[str]:
        """The logs that have every channel the run's dataset version reads."""
        from terrainlog.datasets.catalog import Catalog

        run = self.tables.run_row(run_id)
        version = Catalog(self.store).resolve(run["dataset"])
        needed = {name.partition("/")[0] for name in version.channel_names}
        logs = self.store.logs.read(columns=["log_id", "channels"]).to_pylist()
        return [r["log_id"] for r in logs if needed <= set(r["channels"] or ())]

    def _advance_cursor(self, record: dict[str, Any]) -> None:
        """Remember the inputs: the versions now if they still select this index (our own
        suggestions moved the labels table), else the versions the dataset read."""
        from terrainlog.datasets.index import build_index, current_versions, read_tables

        used = (record["logs_version"], record["segments_version"], record["labels_version"])
        versions = current_versions(self.store)
        now = (versions.logs, versions.segments, versions.labels)
        seen = used
        if now != used:
            tables = read_tables(self.store, versions)
            index = build_index(tables, self.config.spec, fit_folds=self.config.fit_folds)
            seen = now if index.sha256 == record["dataset_sha256"] else used
        cursor = Cursor(record["retrain_id"], self.sha, seen, record["dataset_sha256"])
        row = self.tables.cursor_row(self.config.name, record["retrain_id"], self.sha, cursor)
        self.tables.cursor.append([row], f"retrain {self.config.name} cursor")


def champion_config(run: dict[str, Any]) -> Candidate:
    """The candidate that makes `run` again on another version: its pipeline, parameters
    (without the rate train takes from the version), seed and calibration."""
    params = {k: v for k, v in json.loads(run["params"]).items() if k != "rate_hz"}
    select, folds = _selection_of(run)
    return Candidate(
        pipeline=run["pipeline"],
        params=tuple(sorted((str(k), _text(v)) for k, v in params.items())),
        seed=int(run["seed"]),
        calibrate=_calibration_of(run),
        select_channels=select,
        select_folds=folds,
    )


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return "none" if value is None else str(value)


def _params_match(stored: dict[str, Any], given: dict[str, str]) -> bool:
    """Whether a run's recorded parameters are `given` (plus the rate train filled in)."""
    if set(stored) - set(given) - {"rate_hz"}:
        return False
    return all(k in stored and _text(stored[k]) == v for k, v in given.items())


def _best(items: list[_Scored]) -> _Scored | None:
    ranked = sorted(enumerate(items), key=lambda p: (-(p[1].score or 0.0), p[0]))
    return ranked[0][1] if ranked else None


def _run_id(item: _Scored | None) -> str | None:
    return str(item.run["run_id"]) if item is not None and item.run is not None else None


def _config_terms(text: str) -> str:
    """A message of `dataset create` or `train` in the retrain config's terms: its keys
    where the message names the command's options."""
    for option, key in _CONFIG_TERMS:
        text = text.replace(option, key)
    return text


def _all_failed(scored: list[_Scored]) -> str:
    """Why no candidate trained: each distinct cause once, after the candidates it failed."""
    causes: dict[str, list[str]] = {}
    for s in scored:
        names = causes.setdefault(s.error, []) if s.error else []
        if s.error and s.candidate.describe() not in names:
            names.append(s.candidate.describe())
    errors = "; ".join(f"{', '.join(names)}: {error}" for error, names in causes.items())
    return f"no candidate trained ({errors or 'no candidates'})"


def _selection_of(run: dict[str, Any]) -> tuple[str, int]:
    """The `--select-channels` method and inner folds a runs-table row was trained with
    (("none", 3) without a selection)."""
    from terrainlog.jobs.train import run_selection

    value = run_selection(run)
    if value is None:
        return "none", 3
    return str(value.get("method", "none")), int(value.get("inner_folds", 3))


def _calibration_of(run: dict[str, Any]) -> str:
    """The `--calibrate` method a runs-table row was trained with ("none" without one)."""
    value = json.loads(run["metrics"]).get("calibration")
    return str(value.get("method", "none")) if isinstance(value, dict) else "none"
