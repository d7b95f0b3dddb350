"""The study engine: one driver owns the Optuna study (ask/tell), Ray trains the seeds.

For every trial the driver asks Optuna for parameters, creates the trial's MLflow parent
run, and submits the trial's seeds as Ray tasks (``seeds_per_task`` seeds per task, each
trained as one batch). It keeps ``trials_in_flight`` trials running, and when all tasks of
a trial are back it reduces the seed losses to the trial loss (upper end of the bootstrap
CI), tells Optuna, and closes the parent run. Running the same command again resumes:
finished trials are kept; trials a killed driver left RUNNING are failed, marked
``interrupted`` and their parameters re-enqueued, so nothing counts twice. A driver holds
the study's lease (studies/driver_lease.py) while it runs, so a second driver on the same
study is refused instead of failing the first one's trials. The stores and the study are
checked before Ray starts, and Ray starts only when there is a trial to run. Ctrl-C,
SIGTERM and SIGHUP stop the driver the same way: its running trials are marked as a killed
driver's would be on resume, and :class:`SweepInterrupted` says how many.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from mlflow.entities import Metric, Param
from optuna.exceptions import UpdateFinishedTrialError
from optuna.trial import FrozenTrial, TrialState

from studies.driver_lease import HEARTBEAT_S, Lease, check_free
from studies.errors import StudyError
from studies.losses import bootstrap_random_state, trial_loss
from studies.spec import StudySpec
from studies.stores import (
    default_storage,
    default_tracking_uri,
    mask_url,
    open_storage,
    open_tracking,
)
from studies.worker import SeedTask, SeedTaskResult, train_seed_batch


@dataclass
class SweepOptions:
    n_trials: int | None = None
    storage: str | None = None
    tracking_uri: str | None = None
    ray_address: str | None = None
    root: Path = Path("runs")
    """Where default storages live."""


@dataclass
class Progress:
    done: int
    total: int
    running: int
    best: float | None
    seeds_per_s: float


@dataclass
class SweepSummary:
    study_name: str
    storage: str
    tracking_uri: str
    experiment_id: str
    finished: int
    best_value: float | None
    best_params: dict[str, Any] = field(default_factory=dict)
    stopped: str | None = None
    """Why the study ended before its trial count (e.g. no unseen configuration left)."""


#: How often a trial asked again when the sampler proposes a finished configuration.
MAX_REASKS = 10
# ----------------------------------------------------------------------- storages


def ensure_ray(address: str | None) -> bool:
    """Start a local Ray, or join ``address`` (or RAY_ADDRESS); reuse one already running.

    A ``host:port`` address is probed with a plain TCP connect first, so that an
    unreachable cluster is a one-line error in seconds rather than a minute of retries.
    Returns whether this call connected (False: a Ray was already initialised).
    """
    import ray

    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address in (None, "local"):
        kwargs: dict[str, Any] = {"address": "local", "_node_ip_address": "127.0.0.1"}
    else:
        _probe(address)
        kwargs = {"address": address}
    try:
        context = ray.init(include_dashboard=False, log_to_driver=False, **kwargs)
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise StudyError(f"cannot reach Ray at {address!r}: {first}") from None
    if kwargs["address"] == "local":  # a Ray we started: clean it up if we are killed
        session_dir = (getattr(context, "address_info", None) or {}).get("session_dir")
        if session_dir:
            from studies.ray_reaper import start_reaper

            start_reaper(os.getpid(), str(session_dir))
    return True


def _probe(address: str) -> None:
    target = address.split("://", 1)[-1]
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        return  # "auto" and other forms: let Ray resolve them
    try:
        with socket.create_connection((host, int(port)), timeout=3.0):
            pass
    except OSError as exc:
        raise StudyError(f"cannot reach Ray at {address!r}: {exc.strerror or exc}") from None


# ------------------------------------------------------------------------ samplers


def sampler_seed(spec_seed: int, n_trials_stored: int) -> int:
    """The sampler's seed for a driver that finds ``n_trials_stored`` trials in the study.

    A fresh seed per resume, so that a resumed study does not replay the start-up draws
    of the first run; the same on every rerun from the same state (deterministic).
    """
    state = np.random.SeedSequence([spec_seed, n_trials_stored]).generate_state(1)
    return int(state[0])


def make_sampler(spec: StudySpec, n_trials_stored: int = 0) -> optuna.samplers.BaseSampler:
    if spec.kind == "grid":
        return optuna.samplers.GridSampler(dict(spec.grid), seed=spec.sampler.seed)
    s = spec.sampler
    return optuna.samplers.TPESampler(
        seed=sampler_seed(s.seed, n_trials_stored),
        multivariate=s.multivariate,
        constant_liar=s.constant_liar,
        n_startup_trials=s.n_startup_trials,
    )


def suggest(trial: optuna.Trial, spec: StudySpec) -> dict[str, Any]:
    """Ask for every parameter of the spec (define-by-run)."""
    if spec.kind == "grid":
        return {name: trial.suggest_categorical(name, values) for name, values in spec.grid.items()}
    if spec.search_space_fn is not None:
        from agents.registry import kind_of

        return kind_of(spec.agent.preset).search_spaces[spec.search_space_fn](trial)
    params: dict[str, Any] = {}
    for name, p in spec.search_space.items():
        if p.type == "categorical":
            assert p.choices is not None
            params[name] = trial.suggest_categorical(name, p.choices)
        elif p.type == "int":
            assert p.low is not None and p.high is not None
            params[name] = trial.suggest_int(
                name, int(p.low), int(p.high), step=int(p.step or 1), log=p.log
            )
        else:
            assert p.low is not None and p.high is not None
            params[name] = trial.suggest_float(name, p.low, p.high, step=p.step, log=p.log)
    return params


# -------------------------------------------------------------------------- driver


def _tell(study: optuna.Study, trial: optuna.Trial | int, **kwargs: Any) -> FrozenTrial:
    """``study.tell`` outside ``optimize``: GridSampler's ``study.stop()`` on an exhausted
    grid raises there, after the result has been stored (Optuna's ``_tell`` stores it in a
    ``finally``), so that one error is expected and ignored."""
    number = trial if isinstance(trial, int) else trial.number
    try:
        return study.tell(trial, **kwargs)
    except RuntimeError as exc:
        if "Study.stop" not in str(exc):
            raise
    return study.get_trials(deepcopy=False)[number]


def _set_metric_name(study: optuna.Study, name: str) -> None:
    """Name the objective (the dashboard shows it instead of "Objective 0")."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.set_metric_names([name])


def _finished(trials: list[FrozenTrial]) -> list[FrozenTrial]:
    """Trials that count: complete, or failed for a reason of their own (not interrupted,
    not a re-asked duplicate configuration)."""
    return [
        t
        for t in trials
        if t.state == TrialState.COMPLETE
        or (
            t.state == TrialState.FAIL
            and not t.user_attrs.get("interrupted")
            and "duplicate_of" not in t.user_attrs
        )
    ]


def _key(params: dict[str, Any]) -> str:
    return repr(sorted(params.items()))


@dataclass
class _InFlight:
    trial: optuna.Trial
    run_id: str
    refs: list[Any]
    results: list[SeedTaskResult] = field(default_factory=list)
    error: str | None = None


class StudyDriver:
    """Runs one study to its trial count; see the module docstring."""

    def __init__(self, spec: StudySpec, options: SweepOptions) -> None:
        self.spec = spec
        self.root = options.root
        self.storage_url = options.storage or spec.storage or default_storage(options.root)
        self.tracking_uri = (
            options.tracking_uri or spec.tracking_uri or default_tracking_uri(options.root)
        )
        self.n_trials = options.n_trials or spec.total_trials
        self.ray_address = options.ray_address
        # Everything that can fail is opened before any work starts.
        if spec.demos is not None and not Path(spec.demos).is_file():
            raise StudyError(
                f"spec {spec.name!r}: demos = {spec.demos!r} does not exist "
                "(make it with `lander demos --out FILE`)"
            )
        address = self.ray_address or os.environ.get("RAY_ADDRESS") or None
        if address not in (None, "local"):
            _probe(address)  # a cheap TCP check; Ray itself starts only when there is work
        self.storage = open_storage(self.storage_url)
        self.client = open_tracking(self.tracking_uri)
        self.study = self._load_study()  # refuses a changed spec or a held study
        self.experiment_id = self._experiment()
        self.lease: Lease | None = None
        self.stopped: str | None = None
        self.interrupted: int | None = None
        """Trials this driver marked interrupted when it was stopped (None: not stopped)."""
        self._refs: dict[Any, _InFlight] = {}

    def finished(self) -> int:
        """How many trials of the study count (see :func:`_finished`)."""
        return len(_finished(self.study.get_trials(deepcopy=False)))

    def nothing_to_run(self) -> bool:
        """Whether the study already has its trial count (no Ray is needed)."""
        return self.finished() >= self.n_trials

    def _load_study(self) -> optuna.Study:
        names = {s.study_name for s in optuna.get_all_study_summaries(self.storage)}
        fingerprint = self.spec.fingerprint()
        metric = f"loss_{self.spec.loss}_ci_high"
        if self.spec.name in names:
            stored_trials = len(
                optuna.load_study(study_name=self.spec.name, storage=self.storage).get_trials(
                    deepcopy=False
                )
            )
            study = optuna.load_study(
                study_name=self.spec.name,
                storage=self.storage,
                sampler=make_sampler(self.spec, stored_trials),
            )
            check_free(study)  # before anything is written
            stored = study.user_attrs.get("lander_fingerprint")
            if isinstance(stored, dict):
                # A study stored by an older version lacks some keys: compare those it has.
                diff = sorted(k for k in stored if k in fingerprint and stored[k] != fingerprint[k])
                if diff:
                    raise StudyError(
                        f"study {self.spec.name!r} in {mask_url(self.storage_url)} was created "
                        f"with other settings ({', '.join(diff)}); rename the study or restore "
                        "its spec"
                    )
                if set(fingerprint) - set(stored):
                    study.set_user_attr("lander_fingerprint", {**fingerprint, **stored})
            if study.metric_names is None:
                _set_metric_name(study, metric)
            return study
        study = optuna.create_study(
            study_name=self.spec.name,
            storage=self.storage,
            sampler=make_sampler(self.spec),
            direction="minimize",
        )
        _set_metric_name(study, metric)
        study.set_user_attr("lander_fingerprint", fingerprint)
        study.set_user_attr("seeds", self.spec.seed_list)
        return study

    def _experiment(self) -> str:
        found = self.client.get_experiment_by_name(self.spec.name)
        if found is not None:
            return str(found.experiment_id)
        artifacts = (self.root / "mlartifacts" / self.spec.name).resolve()
        artifacts.mkdir(parents=True, exist_ok=True)
        return str(
            self.client.create_experiment(
                self.spec.name,
                artifact_location=artifacts.as_uri(),
                tags={"lander.kind": self.spec.kind},
            )
        )

    # --------------------------------------------------------------- resume

    def recover(self) -> int:
        """Fail and re-enqueue trials a killed driver left RUNNING; close stale runs."""
        recovered = 0
        study_id = self.storage.get_study_id_from_name(self.study.study_name)
        for t in self.study.get_trials(deepcopy=False):
            run_id = t.user_attrs.get("mlflow_run_id")
            if t.state == TrialState.RUNNING:
                trial_id = self.storage.get_trial_id_from_study_id_trial_number(study_id, t.number)
                self.storage.set_trial_user_attr(trial_id, "interrupted", True)
                _tell(self.study, t.number, state=TrialState.FAIL)
                self.study.enqueue_trial(t.params, user_attrs={"retry_of": t.number})
                if run_id:
                    self._close_interrupted(run_id)
                recovered += 1
            elif run_id and t.state in (TrialState.COMPLETE, TrialState.FAIL):
                run = self.client.get_run(run_id)
                if run.info.status == "RUNNING":  # killed between tell and closing the run
                    self._close_parent(run_id, t)
        return recovered

    def _close_interrupted(self, run_id: str) -> None:
        self.client.set_tag(run_id, "lander.interrupted", "true")
        self.client.set_terminated(run_id, "KILLED")
        children = self.client.search_runs(
            [self.experiment_id], f"tags.mlflow.parentRunId = '{run_id}'"
        )
        for child in children:
            self.client.set_tag(child.info.run_id, "lander.interrupted", "true")
            if child.info.status == "RUNNING":
                self.client.set_terminated(child.info.run_id, "KILLED")

    # ---------------------------------------------------------------- trials

    def _seen(self) -> dict[str, int]:
        """Configurations already run (counted trials) or running, by their Optuna params."""
        trials = self.study.get_trials(deepcopy=False)
        running = [t for t in trials if t.state == TrialState.RUNNING]
        return {_key(t.params): t.number for t in _finished(trials) + running}

    def _ask(self) -> tuple[optuna.Trial, dict[str, Any]] | None:
        """A trial with a configuration not run before (unless the spec allows repeats).

        A proposal that repeats a finished or running trial's parameters is told FAIL with
        ``duplicate_of`` (it does not count) and the sampler is asked again, at most
        :data:`MAX_REASKS` times; after that, or when a grid has no point left, the study
        stops here and ``self.stopped`` says why.
        """
        repeats = self.spec.sampler.allow_repeats
        seen = {} if repeats else self._seen()
        if self.spec.kind == "grid" and not repeats:
            size = len({_key(c) for c in _grid_points(self.spec.grid)})
            if len(seen) >= size:
                self.stopped = f"all {size} points of the grid have been run"
                return None
        for _ in range(MAX_REASKS + 1):
            trial = self.study.ask()
            params = suggest(trial, self.spec)
            first = seen.get(_key(trial.params))
            if first is None:
                return trial, params
            trial.set_user_attr("duplicate_of", first)
            _tell(self.study, trial, state=TrialState.FAIL)
        self.stopped = (
            f"the sampler proposed only configurations already run ({MAX_REASKS + 1} times in "
            "a row); the search space looks exhausted (set [sampler] allow_repeats = true to "
            "run configurations again)"
        )
        return None

    def _launch(self) -> _InFlight | None:
        import ray

        asked = self._ask()
        if asked is None:
            return None
        trial, params = asked
        agent, env = self.spec.configs(params)
        if hasattr(agent, "hidden"):
            trial.set_user_attr("hidden", list(agent.hidden))
        run = self.client.create_run(
            self.experiment_id,
            run_name=f"trial-{trial.number}",
            tags={
                "lander.study": self.spec.name,
                "lander.trial": str(trial.number),
                "lander.kind": "trial",
                "lander.optuna_storage": mask_url(self.storage_url),
            },
        )
        run_id = run.info.run_id
        trial.set_user_attr("mlflow_run_id", run_id)
        logged = {
            **{f"param.{k}": v for k, v in params.items()},
            **{f"agent.{k}": v for k, v in agent.to_dict().items()},
            "env.scenario": self.spec.scenario,
            "episodes": self.spec.episodes,
            "seeds": self.spec.seed_list,
            "loss": self.spec.loss,
        }
        run_params = {k: str(v)[:500] for k, v in logged.items()}
        batch = [Param(k, v) for k, v in run_params.items()]
        for start in range(0, len(batch), 100):  # MLflow takes at most 100 params a call
            self.client.log_batch(run_id, params=batch[start : start + 100])
        par = self.spec.parallel
        remote = ray.remote(num_cpus=par.threads_per_task, max_retries=0)(train_seed_batch)
        seeds = self.spec.seed_list
        refs = []
        for start in range(0, len(seeds), par.seeds_per_task):
            task = SeedTask(
                study=self.spec.name,
                preset=self.spec.agent.preset,
                trial=trial.number,
                seeds=seeds[start : start + par.seeds_per_task],
                agent=agent.to_dict(),
                env=env.to_dict(),
                episodes=self.spec.episodes,
                loss=self.spec.loss,
                loss_last_n=self.spec.loss_last_n,
                test_episodes=self.spec.test_episodes,
                threads=par.threads_per_task,
                tracking_uri=self.tracking_uri,
                experiment_id=self.experiment_id,
                parent_run_id=run_id,
                demos=self.spec.demos,
                test_env=dict(self.spec.test_env),
                run_params=run_params,
            )
            refs.append(remote.remote(task))
        return _InFlight(trial, run_id, refs)

    def _complete(self, job: _InFlight) -> float | None:
        """Tell the trial's result; a trial no longer RUNNING (another driver failed it) is
        logged and skipped, never a crash."""
        try:
            current = self.study.get_trials(deepcopy=False)[job.trial.number].state
            if current != TrialState.RUNNING:
                raise UpdateFinishedTrialError(f"it is {current.name}")
            return self._tell_result(job)
        except UpdateFinishedTrialError as exc:
            print(
                f"warning: trial {job.trial.number} of study {self.spec.name!r} was finished "
                f"elsewhere ({str(exc).splitlines()[0] if str(exc) else 'finished'}); "
                "its result is not recorded",
                file=sys.stderr,
            )
            return None

    def _tell_result(self, job: _InFlight) -> float | None:
        trial, spec = job.trial, self.spec
        seed_losses: dict[int, float] = {}
        diverged: dict[int, int] = {}
        for r in job.results:
            seed_losses.update(r.seed_losses)
            diverged.update(r.diverged)
        trial.set_user_attr("seed_losses", {str(k): v for k, v in sorted(seed_losses.items())})
        reason = job.error
        if reason is None and diverged:
            reason = "diverged: " + ", ".join(
                f"seed {s} at episode {e}" for s, e in sorted(diverged.items())
            )
        if reason is not None:
            trial.set_user_attr("fail_reason", reason)
            frozen = _tell(self.study, trial, state=TrialState.FAIL)
            self._close_parent(job.run_id, frozen)
            return None
        b = spec.bootstrap
        loss = trial_loss(
            [seed_losses[s] for s in spec.seed_list],
            bootstrap_random_state(spec.sampler.seed, trial.number),
            method=b.method,
            n_resamples=b.n_resamples,
            confidence=b.confidence,
        )
        for key, value in dataclasses.asdict(loss).items():
            trial.set_user_attr(f"loss_{key}", value)
        frozen = _tell(self.study, trial, values=loss.value)
        self._close_parent(job.run_id, frozen)
        return loss.value

    def _close_parent(self, run_id: str, t: FrozenTrial) -> None:
        ts = int(time.time() * 1000)
        metrics = []
        if t.state == TrialState.COMPLETE and t.value is not None:
            metrics.append(Metric("loss", t.value, ts, 0))
            for key in ("mean", "ci_low", "ci_high"):
                if f"loss_{key}" in t.user_attrs:
                    metrics.append(Metric(f"loss_{key}", t.user_attrs[f"loss_{key}"], ts, 0))
        for seed, value in t.user_attrs.get("seed_losses", {}).items():
            metrics.append(Metric(f"seed_loss_{seed}", value, ts, 0))
        if metrics:
            self.client.log_batch(run_id, metrics=metrics)
        self.client.set_tag(run_id, "lander.state", t.state.name)
        if "fail_reason" in t.user_attrs:
            self.client.set_tag(run_id, "lander.fail_reason", t.user_attrs["fail_reason"][:5000])
        with tempfile.TemporaryDirectory() as tmp:
            summary = Path(tmp) / "trial_summary.md"
            summary.write_text(trial_summary(self.spec, t))
            self.client.log_artifact(run_id, str(summary))
        self.client.set_terminated(
            run_id, "FINISHED" if t.state == TrialState.COMPLETE else "FAILED"
        )

    # ------------------------------------------------------------------ loop

    def run(self, progress: Callable[[Progress], None] | None = None) -> SweepSummary:
        """Run the study to its trial count. Ray starts only when there is a trial to run.

        SIGTERM and SIGHUP stop the driver like Ctrl-C: the trials in flight are failed,
        marked ``interrupted`` and re-enqueued (as :meth:`recover` does for a killed
        driver), the lease is released and :class:`SweepInterrupted` is raised.
        """
        self.lease = Lease.acquire(self.study)
        started_ray = False
        try:
            self.recover()
            if self.nothing_to_run():
                return self._summary()
            started_ray = ensure_ray(self.ray_address)
            with _signals_interrupt():
                try:
                    return self._run(progress)
                except KeyboardInterrupt:
                    with _signals_ignored():
                        self.interrupted = self._stop_in_flight()
                        raise SweepInterrupted(self.interrupted) from None
        finally:
            self.lease.release()
            if started_ray and self.interrupted is not None:
                import ray

                ray.shutdown()

    def _stop_in_flight(self) -> int:
        """Cancel this driver's Ray tasks and mark its running trials interrupted."""
        import ray

        for ref in self._refs:
            # Already finished, or Ray is going away: nothing to cancel.
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        return self.recover()

    def _run(self, progress: Callable[[Progress], None] | None) -> SweepSummary:
        import ray

        assert self.lease is not None
        inflight: dict[Any, _InFlight] = {}  # ref -> job
        self._refs = inflight
        jobs: list[_InFlight] = []
        seeds_done, t0 = 0, time.perf_counter()
        while True:
            self.lease.refresh()
            done = len(_finished(self.study.get_trials(deepcopy=False)))
            while (
                self.stopped is None
                and not self.lease.lost
                and len(jobs) < self.spec.parallel.trials_in_flight
                and done + len(jobs) < self.n_trials
            ):
                launched = self._launch()
                if launched is None:
                    print(f"study {self.spec.name!r} stops: {self.stopped}", file=sys.stderr)
                    break
                jobs.append(launched)
                inflight.update({ref: launched for ref in launched.refs})
            if progress is not None:
                progress(
                    Progress(
                        done,
                        self.n_trials,
                        len(jobs),
                        self._best(),
                        seeds_done / max(time.perf_counter() - t0, 1e-9),
                    )
                )
            if not jobs:
                break
            ready, _ = ray.wait(list(inflight), num_returns=1, timeout=HEARTBEAT_S)
            for ref in ready:
                job = inflight.pop(ref)
                try:
                    result = ray.get(ref)
                    job.results.append(result)
                    seeds_done += len(result.seed_losses) + len(result.diverged)
                except Exception as exc:  # a task that crashed fails its trial, not the study
                    job.error = (
                        f"task failed: {type(exc).__name__}: {str(exc).splitlines()[-1][:300]}"
                    )
                    job.results.append(SeedTaskResult())
                if len(job.results) == len(job.refs):
                    self._complete(job)
                    jobs.remove(job)
        return self._summary()

    def _summary(self) -> SweepSummary:
        best = self._best_trial()
        return SweepSummary(
            self.spec.name,
            mask_url(self.storage_url),
            mask_url(self.tracking_uri),
            self.experiment_id,
            self.finished(),
            None if best is None else best.value,
            {} if best is None else dict(best.params),
            self.stopped,
        )

    def _best_trial(self) -> FrozenTrial | None:
        complete = self.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        return min(complete, key=lambda t: t.value) if complete else None  # type: ignore[arg-type,return-value]

    def _best(self) -> float | None:
        best = self._best_trial()
        return None if best is None else best.value


class SweepInterrupted(KeyboardInterrupt):
    """The driver was stopped (Ctrl-C, SIGTERM, SIGHUP) after marking its trials."""

    def __init__(self, interrupted: int) -> None:
        super().__init__(interrupted)
        self.interrupted = interrupted


_STOP_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name)
)


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def _signals_interrupt() -> Iterator[None]:
    """SIGTERM/SIGHUP raise KeyboardInterrupt while the block runs (main thread only;
    installed after ``ray.init``, which sets handlers of its own)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise_interrupt) for s in _STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def _signals_ignored() -> Iterator[None]:
    """A second Ctrl-C/SIGTERM does not cut the clean-up short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stops = (signal.SIGINT, *_STOP_SIGNALS)
    old = {s: signal.signal(s, signal.SIG_IGN) for s in stops}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def _grid_points(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    import itertools

    names = list(grid)
    return [dict(zip(names, values, strict=True)) for values in itertools.product(*grid.values())]


def trial_summary(spec: StudySpec, t: FrozenTrial) -> str:
    """The trial's parent-run artifact: parameters, seed losses, the loss and its CI."""
    lines = [f"# Study {spec.name!r}, trial {t.number}", "", f"State: {t.state.name}", ""]
    if "fail_reason" in t.user_attrs:
        lines += [f"Fail reason: {t.user_attrs['fail_reason']}", ""]
    lines += ["| parameter | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(t.params.items())]
    seeds = t.user_attrs.get("seed_losses", {})
    lines += ["", f"| seed | loss ({spec.loss}) |", "|---|---|"]
    lines += [f"| {s} | {v:.6g} |" for s, v in seeds.items()]
    if t.state == TrialState.COMPLETE and t.value is not None:
        b = spec.bootstrap
        lines += [
            "",
            f"Trial loss (upper end of the {b.confidence:.0%} {b.method} bootstrap CI of the "
            f"mean seed loss): **{t.value:.6g}**",
            "",
            f"Mean {t.user_attrs.get('loss_mean', float('nan')):.6g}, CI "
            f"[{t.user_attrs.get('loss_ci_low', float('nan')):.6g}, "
            f"{t.user_attrs.get('loss_ci_high', float('nan')):.6g}]",
        ]
    return "\n".join(lines) + "\n"


def run_sweep(
    spec: StudySpec, options: SweepOptions, progress: Callable[[Progress], None] | None = None
) -> SweepSummary:
    """Run (or resume) a study to its trial count and return where its results are."""
    return StudyDriver(spec, options).run(progress)


__all__ = [
    "Progress",
    "StudyDriver",
    "StudyError",
    "SweepInterrupted",
    "SweepOptions",
    "SweepSummary",
    "default_storage",
    "default_tracking_uri",
    "open_storage",
    "run_sweep",
]
