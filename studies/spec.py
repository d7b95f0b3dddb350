"""Study specifications: TOML files validated by pydantic (issue: study engine).

A spec names the agent preset and environment scenario, the fixed seeds, the training
budget, the loss, and either a TPE search space or a grid. Parameter names address the
agent's hyperparameters directly (``lr``, ``gamma``, ``batch_size``, ...), hidden layer
sizes as ``hidden_1`` .. ``hidden_N``, and environment fields with an ``env.`` prefix
(``env.tmax_xy_n``).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args, get_origin

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from agents.config import PRESET_ENVIRONMENTS, AgentConfigError, DQNConfig
from agents.search_space import ParamSpec, check_space, extreme_points
from lander.config import SCENARIOS, ConfigError, EnvConfig, make_config
from lander.configmodel import invalid_text, wanted
from studies.spec_pbt import PBTSpec, check_pbt

if TYPE_CHECKING:
    from agents.registry import AgentKind


DEVICES = ("cpu", "cuda", "mps")
"""What ``[parallel] device`` may name."""

PRESET_PARAM = "preset"
"""The grid or search parameter that names a trial's hyperparameter set."""


class SpecError(ValueError):
    """A study spec that cannot be used; the message names the file and the field."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AgentSpec(_Model):
    preset: str = "reward-optimised"
    overrides: dict[str, Any] = Field(default_factory=dict)


class EnvSpec(_Model):
    scenario: str | None = None
    """Default: the scenario the preset was used in."""
    id: str | None = None
    """Optional env id; it must match the agent's action space (checked)."""
    overrides: dict[str, Any] = Field(default_factory=dict)

    @field_validator("scenario")
    @classmethod
    def _known_scenario(cls, value: str | None) -> str | None:
        if value is not None and value not in SCENARIOS:
            raise ValueError(f"{value!r} is unknown; allowed: {sorted(SCENARIOS)}")
        return value


class SamplerSpec(_Model):
    seed: int = 0
    multivariate: bool = True
    constant_liar: bool = True
    n_startup_trials: int = Field(10, ge=0)
    allow_repeats: bool = False
    """Whether a trial may re-run the parameters of a finished trial (off: it is re-asked)."""


class BootstrapSpec(_Model):
    method: Literal["percentile", "basic", "BCa"] = "BCa"
    n_resamples: int = Field(9999, ge=100)
    confidence: float = Field(0.95, gt=0.0, lt=1.0)


class ParallelSpec(_Model):
    trials_in_flight: int = Field(2, ge=1)
    seeds_per_task: int = Field(8, ge=1)
    threads_per_task: int = Field(1, ge=1)
    seed_waves: int = Field(1, ge=1)
    """Run a trial's seeds in this many waves, one after the other (the ``wilcoxon``
    pruner decides between waves); 1: all seeds at once."""
    checkpoint_every_steps: int = Field(0, ge=0)
    """0: a seed task keeps nothing until it ends (a killed one retrains from the start);
    N: it checkpoints every N environment steps under ``ROOT/checkpoints/<study>/`` and a
    task rerun after a kill resumes there, bit for bit (agents with checkpoints: DQN)."""
    trials_per_program: int = Field(1, ge=1)
    """DQN: train this many trials, each with its seeds, as one batched program in one Ray
    task (:mod:`agents.population`; TPE asks them together, with ``constant_liar``); 1:
    each trial's seed batches train on their own, as ever."""
    device: Literal["cpu", "cuda", "mps"] = "cpu"
    """Where a program's networks train (the environments stay on the host); other than
    ``cpu``, every trial trains as a program (of one, if ``trials_per_program`` is 1), and
    ``cuda`` asks Ray for one GPU per program."""
    population_layout: Literal["padded", "grouped"] = "padded"
    """``padded``: one program, every network padded to the search space's (or grid's)
    upper bounds, so that a trial's numbers never depend on its mates; ``grouped``: one
    program per layer-size tuple, no padded units (it pays when the layer sizes are fixed)."""

    @field_validator("device", "population_layout", mode="before")
    @classmethod
    def _known_choice(cls, value: Any, info: Any) -> Any:
        allowed = {"device": DEVICES, "population_layout": ("padded", "grouped")}[info.field_name]
        if value not in allowed:
            raise ValueError(f"{value!r} is unknown; allowed: {list(allowed)}")
        return value

    @property
    def population(self) -> bool:
        """Whether trials train as population programs (:mod:`studies.population_task`)."""
        return self.trials_per_program > 1 or self.device != "cpu"

    @staticmethod
    def available_devices() -> list[str]:
        """The devices this machine's torch can train on."""
        import torch

        found = ["cpu"]
        if torch.cuda.is_available():
            found.append("cuda")
        if torch.backends.mps.is_available():
            found.append("mps")
        return found

    def check(self, spec: StudySpec, kind: AgentKind, source: str) -> None:
        """Refuse a population setting the study cannot use (one :class:`SpecError` line).

        A program is one Ray task, so what stops or splits a trial's own tasks (a
        pruner, seed waves, checkpoints of seed tasks) is refused with it rather than
        half done; TPE with ``constant_liar = false`` is refused because the program's
        trials are asked before any is told, and without the liar TPE draws them all from
        one unchanged model.
        """
        if not self.population:
            return
        if self.trials_per_program > 1:
            what = f"parallel.trials_per_program: {self.trials_per_program}"
            allowed = "allowed: 1"
        else:
            what, allowed = f"parallel.device: {self.device!r}", "allowed: 'cpu'"
        if spec.kind not in ("tpe", "grid"):
            raise SpecError(
                f"{source}: {what} with kind = {spec.kind!r}; {allowed} (programs of "
                "trials are for 'tpe' and 'grid' studies)"
            )
        if not issubclass(kind.config_type, DQNConfig):
            raise SpecError(
                f"{source}: {what} with the {kind.name} agent (agent.preset = "
                f"{spec.agent.preset!r}); {allowed} (populations train DQN agents only)"
            )
        if spec.pruner.active:
            raise SpecError(
                f"{source}: {what} with the {spec.pruner.type!r} pruner (a program's trials "
                f"share one task, which a pruner cannot stop for one of them); {allowed} or "
                "pruner type = 'none'"
            )
        for name, value in (
            ("seed_waves", self.seed_waves),
            ("checkpoint_every_steps", self.checkpoint_every_steps),
        ):
            if value != ParallelSpec.model_fields[name].default:
                raise SpecError(
                    f"{source}: {what} with parallel.{name} = {value} (seed tasks only); "
                    f"{allowed} or parallel.{name} = {ParallelSpec.model_fields[name].default}"
                )
        if spec.kind == "tpe" and self.trials_per_program > 1 and not spec.sampler.constant_liar:
            raise SpecError(
                f"{source}: sampler.constant_liar: false with {what} (TPE asks a program's "
                "trials before it tells any; without the liar it draws them from one "
                "unchanged model); allowed: true"
            )
        available = self.available_devices()
        if self.device not in available:
            raise SpecError(
                f"{source}: parallel.device: {self.device!r} is not available on this "
                f"machine; available: {available}"
            )
        from studies.population_task import population_bounds

        try:
            population_bounds(spec)
        except (AgentConfigError, ValueError) as exc:
            raise SpecError(f"{source}: parallel.population_layout: {exc}") from None


class PrunerSpec(BaseModel):
    """``[pruner]``: off (``none``) by default; see :mod:`studies.pruning`."""

    model_config = ConfigDict(extra="allow", frozen=True)

    type: Literal["median", "percentile", "successive-halving", "hyperband", "wilcoxon", "none"] = (
        "none"
    )
    report_every: int = Field(100, ge=1)
    """Episodes between a seed task's reports (learning-curve pruners)."""

    @property
    def arguments(self) -> dict[str, Any]:
        """The Optuna pruner's own arguments (the table's other keys)."""
        return dict(self.model_extra or {})

    @property
    def active(self) -> bool:
        return self.type != "none"


class StudySpec(_Model):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")
    kind: Literal["tpe", "grid", "pbt"]
    agent: AgentSpec = AgentSpec()
    env: EnvSpec = EnvSpec()
    seeds: list[int] | int = 8
    """A list of seeds, or a count n meaning seeds 0 .. n-1."""
    episodes: int = Field(ge=2)
    test_episodes: int = Field(0, ge=0)
    test_env: dict[str, Any] = Field(default_factory=dict)
    """Environment overrides for the test episodes only (e.g. a fixed initial state)."""
    loss: Literal["area", "reward", "reward_last_n"] = "reward"
    loss_last_n: int = Field(500, ge=1)
    """Episodes averaged by ``reward_last_n`` (``reward`` is the thesis's 500)."""
    n_trials: int | None = Field(None, ge=1)
    """TPE: trials to run; grid: defaults to the size of the grid."""
    search_space: dict[str, ParamSpec] = Field(default_factory=dict)
    search_space_fn: str | None = None
    """The agent kind's declared default search space instead, by its name (e.g.
    ``sample_ppo_params``, PPO's rl-zoo3-style space)."""
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    demos: str | None = None
    """Demonstration file for presets with k_demo > 0: needed when a trial can get k_demo > 0,
    refused when none can (it would never be drawn from), checked against the environment
    before any work. A relative path is from the folder the command runs in."""
    batch_total: int | None = Field(None, ge=1)
    """If set, batch_size = batch_total - k_demo (the k + k_demo = 104 of §5.4.3)."""
    sampler: SamplerSpec = SamplerSpec()
    bootstrap: BootstrapSpec = BootstrapSpec()
    parallel: ParallelSpec = ParallelSpec()
    pruner: PrunerSpec = PrunerSpec()
    pbt: PBTSpec | None = None
    """``kind = "pbt"``: the population and its scheduler (:mod:`studies.spec_pbt`)."""
    storage: str | None = None
    tracking_uri: str | None = None

    @field_validator("seeds", mode="before")
    @classmethod
    def _seeds(cls, value: Any) -> Any:
        """A count >= 1 or a non-empty list of distinct integers, in one message (the
        union's per-member errors would read ``seeds.list[int]: ... (and 1 more)``)."""
        count = isinstance(value, int) and not isinstance(value, bool) and value >= 1
        listed = (
            isinstance(value, list)
            and bool(value)
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            and len(set(value)) == len(value)
        )
        if not (count or listed):
            raise ValueError(f"expected a count >= 1 or a list of distinct integers, got {value!r}")
        return value

    @model_validator(mode="after")
    def _check(self) -> StudySpec:
        if self.kind == "tpe" and not self.search_space and self.search_space_fn is None:
            raise ValueError("a 'tpe' study needs a [search_space] or a search_space_fn")
        if self.kind == "tpe" and self.n_trials is None:
            raise ValueError("a 'tpe' study needs n_trials")
        if self.kind == "grid" and not self.grid:
            raise ValueError("a 'grid' study needs a [grid]")
        if self.kind == "grid" and any(len(v) == 0 for v in self.grid.values()):
            raise ValueError("every [grid] entry needs at least one value")
        if self.grid and (self.search_space or self.search_space_fn is not None):
            raise ValueError(
                "a spec takes a [grid] (kind = 'grid') or a [search_space] / search_space_fn "
                f"(kind = '{'tpe' if self.kind == 'grid' else self.kind}'), not both: one of "
                "them would be ignored"
            )
        check_space(self.search_space)
        return self

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)

    @property
    def total_trials(self) -> int:
        if self.n_trials is not None:
            return self.n_trials
        return math.prod(len(v) for v in self.grid.values())

    @property
    def scenario(self) -> str:
        return self.env.scenario or PRESET_ENVIRONMENTS.get(self.agent.preset, ("nominal", {}))[0]

    def search_space_in_effect(self) -> dict[str, ParamSpec]:
        """What a TPE trial asks for, in order: the agent kind's declared space when
        ``search_space_fn`` names it, else ``[search_space]``."""
        if self.search_space_fn is not None:
            from agents.registry import kind_of

            return dict(kind_of(self.agent.preset).search_space)
        return dict(self.search_space)

    def configs(self, params: dict[str, Any]) -> tuple[Any, EnvConfig]:
        """The agent and environment configuration of a trial with these parameters.

        ``preset`` names the hyperparameter set the trial starts from (a preset of the
        same agent kind as ``agent.preset``; default: ``agent.preset``), ``env.<field>``
        parameters set environment fields, ``hidden_<n>`` layer n of kinds with layer
        parameters, any other name the agent field of that name.
        """
        from agents.registry import kind_of

        preset = str(params.get(PRESET_PARAM, self.agent.preset))
        kind = kind_of(preset)
        agent_over = dict(self.agent.overrides)
        home, preset_env = PRESET_ENVIRONMENTS.get(preset, ("nominal", {}))
        if self.env.scenario is not None and self.env.scenario != home:
            # Another scenario keeps its own environment (its thrust, its action table):
            # only the state the preset's network reads carries over.
            preset_env = {k: v for k, v in preset_env.items() if k == "observation"}
        env_over = dict(preset_env)
        env_over.update(self.env.overrides)
        layers = None
        if kind.layers is not None:
            layers = list(getattr(kind.make_config(preset, agent_over), kind.layers))
        for name, value in params.items():
            if name == PRESET_PARAM:
                continue
            if name.startswith("env."):
                env_over[name[4:]] = value
            elif layers is not None and name.startswith("hidden_"):
                index = int(name.split("_", 1)[1]) - 1
                while len(layers) <= index:
                    layers.append(layers[-1])
                layers[index] = int(value)
            else:
                agent_over[name] = value
        if kind.layers is not None:
            agent_over[kind.layers] = tuple(layers or ())
        if self.batch_total is not None and kind.accepts_demos:
            k_demo = int(agent_over.get("k_demo", kind.make_config(preset).k_demo))
            if k_demo > self.batch_total:
                raise ValueError(
                    f"k_demo = {k_demo} is more than batch_total = {self.batch_total}, the "
                    f"minibatch it is part of; allowed: 0 to {self.batch_total}"
                )
            agent_over["batch_size"] = self.batch_total - k_demo
        return kind.make_config(preset, agent_over), make_config(self.scenario, **env_over)

    def fingerprint(self) -> dict[str, Any]:
        """What must not change between runs of one stored study: everything that changes
        the meaning of a trial's value (JSON-ready: it is stored as a study user attribute).
        """
        data = {
            "kind": self.kind,
            "seeds": self.seed_list,
            "episodes": self.episodes,
            "loss": self.loss,
            "agent": self.agent.model_dump(),
            "env": self.env.model_dump(),
            "test_env": self.test_env,
            "test_episodes": self.test_episodes,  # a trial's tables are of this size
            "search_space": {k: v.fingerprint() for k, v in self.search_space.items()},
            "search_space_fn": self.search_space_fn,
            "grid": self.grid,
            "bootstrap": self.bootstrap.model_dump(),
            "loss_last_n": self.loss_last_n,
            "batch_total": self.batch_total,
            "demos": None if self.demos is None else Path(self.demos).name,
        }
        if self.pbt is not None:  # a population's members are scheduled by it
            data["pbt"] = self.pbt.model_dump()
        if self.pruner.active:  # which trials complete depends on it (absent: none)
            data["pruner"] = self.pruner.model_dump()
        return dict(json.loads(json.dumps(data)))

    def make_pruner(self) -> Any:
        """The spec's Optuna pruner (``NopPruner`` for ``none``)."""
        from studies.pruning import make_pruner

        p = self.pruner
        return make_pruner(p.type, p.arguments, p.report_every, self.episodes)


def _fields_at(model: type[BaseModel], loc: Sequence[Any]) -> list[str] | None:
    """The field names of the table at ``loc`` in ``model`` (through nested models,
    dicts, lists and optional ones), or None where that is not one model."""
    current: Any = model
    keyed = False  # the part after a dict field is its key
    for part in loc:
        if isinstance(part, int) or keyed:
            keyed = False
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return None
        field = current.model_fields.get(str(part))
        if field is None:
            return None
        keyed = get_origin(field.annotation) is dict
        current = _model_in(field.annotation)
    if isinstance(current, type) and issubclass(current, BaseModel):
        return sorted(current.model_fields)
    return None


def _model_in(annotation: Any) -> Any:
    """The one model class an annotation holds (``X | None``, ``dict[str, X]``, ...)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    found = {m for a in get_args(annotation) if (m := _model_in(a)) is not None}
    return found.pop() if len(found) == 1 else None


def format_validation_errors(
    path: str, exc: ValidationError, model: type[BaseModel] | None = None
) -> str:
    """One line per error of a pydantic validation: ``PATH: FIELD: message``, or
    ``PATH: FIELD = VALUE is invalid; allowed: ...`` where pydantic names what it wanted
    (phrased as every configuration's errors are, :mod:`lander.configmodel`)."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        known = None
        if err["type"] == "extra_forbidden" and model is not None:
            known = _fields_at(model, err["loc"][:-1])
        allowed = wanted(err)
        if known is not None:
            parts.append(f"{path}: {loc}: unknown field; allowed: {known}")
        elif allowed is not None and "input" in err:
            parts.append(f"{path}: {invalid_text(loc, err['input'], allowed)}")
        else:
            parts.append(f"{path}: {loc}: {str(err['msg']).removeprefix('Value error, ')}")
    return "\n".join(parts)


def parse_spec(data: dict[str, Any], source: str = "<spec>") -> StudySpec:
    """Validate a spec dict and check it against the presets and config fields."""
    try:
        spec = StudySpec.model_validate(data)
    except ValidationError as exc:
        raise SpecError(format_validation_errors(source, exc, StudySpec)) from None
    from agents.registry import all_presets, check_env_id, kind_of

    if spec.agent.preset not in all_presets():
        raise SpecError(
            f"{source}: agent.preset: {spec.agent.preset!r} is unknown; allowed: {all_presets()}"
        )
    kind = kind_of(spec.agent.preset)
    try:
        check_env_id(spec.agent.preset, spec.env.id)
    except AgentConfigError as exc:
        raise SpecError(f"{source}: env.id: {exc}") from None
    problem = check_pbt(spec, kind)
    if problem is not None:
        raise SpecError(f"{source}: {problem}")
    spec.parallel.check(spec, kind, source)  # first: a program refuses any pruner
    _check_pruner(spec, kind, source)
    if spec.search_space_fn is not None and spec.search_space_fn != kind.search_space_name:
        raise SpecError(
            f"{source}: search_space_fn: {spec.search_space_fn!r} is not registered for "
            f"{kind.name}; allowed: {[kind.search_space_name]}"
        )
    try:
        agent, env = spec.configs({})
        env.replace(**spec.test_env)
    except (ConfigError, ValueError) as exc:
        raise SpecError(f"{source}: overrides: {exc}") from None
    if spec.demos is not None and not spec.demos.strip():
        raise SpecError(f"{source}: demos: {spec.demos!r} is empty; allowed: a `lander demos` file")
    if spec.demos is not None and not kind.accepts_demos:
        raise SpecError(
            f"{source}: demos: the {kind.name} agent does not use demonstrations; allowed: no demos"
        )
    drawing: list[int] = []  # the k_demo > 0 that trials can get

    def check_k_demo(agent: Any, what: str) -> None:
        k_demo = getattr(agent, "k_demo", 0)
        if k_demo > 0 and spec.demos is None:
            raise SpecError(
                f"{source}: {what} gives k_demo = {k_demo}, which draws from a "
                "demonstration file; allowed: set demos = FILE, or k_demo = 0"
            )
        if k_demo > 0:
            drawing.append(k_demo)

    check_k_demo(agent, f"agent: preset {spec.agent.preset!r}")
    where = "grid" if spec.kind == "grid" else "search_space"
    try:
        names = (
            [p.target(n) for n, p in spec.search_space.items()]
            if spec.kind != "grid"
            else list(spec.grid)
        )
        for name in names:
            _check_name(name, kind)
    except (ConfigError, ValueError) as exc:
        raise SpecError(f"{source}: {where}: {exc}") from None
    # Every value a trial can be given, not only the first: a bad end of a range must be
    # refused here, before a study is created, not in the trial that draws it.
    for name, value, params in boundary_points(spec):
        if name == PRESET_PARAM and value not in kind.presets:
            raise SpecError(
                f"{source}: {where}.{name}: the value {value!r} is not a {kind.name} preset "
                f"(agent.preset is {spec.agent.preset!r}); allowed: {sorted(kind.presets)}"
            )
        try:
            agent, _ = spec.configs(params)
        except (ConfigError, ValueError) as exc:
            if str(exc).startswith(f"{name} = "):  # the field itself refused the value
                raise SpecError(f"{source}: {where}.{exc}") from None
            raise SpecError(f"{source}: {where}.{name}: the value {value!r}: {exc}") from None
        check_k_demo(agent, f"{where}.{name}: the value {value!r}")
    if spec.demos is not None and not drawing:
        raise SpecError(
            f"{source}: demos: every trial has k_demo = 0, so no demonstration would be "
            "drawn; allowed: k_demo > 0 in agent.overrides, grid or search_space, or no demos"
        )
    return spec


def boundary_points(spec: StudySpec) -> Iterator[tuple[str, Any, dict[str, Any]]]:
    """(name, value, params) for every value a trial's parameter can be given, the others at
    a fixed point: each grid value with the rest at their first, or each end and choice of
    the search space (:func:`extreme_points`). A check that holds at all of them holds for
    every trial a per-parameter check can refuse."""
    if spec.kind == "grid":
        first = {k: v[0] for k, v in spec.grid.items()}
        return ((k, x, {**first, k: x}) for k, values in spec.grid.items() for x in values)
    return extreme_points(spec.search_space_in_effect())


def _check_pruner(spec: StudySpec, kind: AgentKind, source: str) -> None:
    """A pruner the spec can use: its arguments, its reports, the agent's stepping."""
    p = spec.pruner
    if not p.active:
        if spec.parallel.seed_waves > len(spec.seed_list):
            raise SpecError(
                f"{source}: parallel.seed_waves: {spec.parallel.seed_waves} waves for "
                f"{len(spec.seed_list)} seeds; allowed: 1 to {len(spec.seed_list)}"
            )
        if p.arguments:
            raise SpecError(
                f"{source}: pruner: {sorted(p.arguments)} given to no pruner (type = 'none'); "
                "allowed: set type"
            )
        return
    if p.type == "wilcoxon" and "report_every" in p.model_fields_set:
        raise SpecError(
            f"{source}: pruner.report_every: not used by the wilcoxon pruner, which is told "
            "each seed's loss as its wave finishes; allowed: leave it out"
        )
    if p.type != "wilcoxon" and p.report_every > spec.episodes:
        raise SpecError(
            f"{source}: pruner.report_every: {p.report_every} is more than the "
            f"{spec.episodes} episodes of a trial; allowed: 1 to {spec.episodes}"
        )
    try:
        spec.make_pruner()
    except ValueError as exc:
        raise SpecError(f"{source}: pruner: {exc}") from None
    waves, seeds = spec.parallel.seed_waves, len(spec.seed_list)
    if waves > seeds:
        raise SpecError(
            f"{source}: parallel.seed_waves: {waves} waves for {seeds} seeds; allowed: 1 to {seeds}"
        )
    if p.type == "wilcoxon":
        if waves < 2:
            raise SpecError(
                f"{source}: parallel.seed_waves: the wilcoxon pruner decides between seed "
                f"waves; allowed: 2 to {seeds}"
            )
        return
    if waves > 1:
        raise SpecError(
            f"{source}: parallel.seed_waves: {waves} with the {p.type!r} pruner, which "
            "prunes on learning curves; allowed: 1 (or pruner type = 'wilcoxon')"
        )
    if p.type != "wilcoxon" and spec.loss == "area" and p.report_every < 2:
        raise SpecError(
            f"{source}: pruner.report_every: 1 with loss = 'area' (the area under a curve "
            f"needs 2 episodes); allowed: 2 to {spec.episodes}"
        )
    if kind.checkpoints is None:
        raise SpecError(
            f"{source}: pruner: the {kind.name} agent trains in one piece and cannot report "
            "its learning curve; allowed: type = 'none' for it"
        )


def _check_name(name: str, kind: AgentKind) -> None:
    """A ``ValueError`` unless ``name`` addresses an environment field, a layer of a kind
    with layer parameters, a field of the kind's config, or the preset."""
    fields = sorted(kind.config_type.model_fields)
    if name == PRESET_PARAM:
        return
    if name.startswith("env."):
        if name[4:] not in EnvConfig.model_fields:
            raise ValueError(
                f"{name!r}: unknown environment field; allowed: {sorted(EnvConfig.model_fields)}"
            )
    elif kind.layers is not None and name.startswith("hidden_"):
        suffix = name.split("_", 1)[1]
        if not suffix.isdigit() or int(suffix) < 1:
            raise ValueError(f"{name!r}: hidden layers are named hidden_1, hidden_2, ...")
    elif kind.layers is not None and name == kind.layers:
        # configs() sets the layers from the preset and hidden_<n>: a whole-list
        # parameter would be overwritten, so it is refused rather than ignored.
        raise ValueError(f"{name!r}: search layer sizes as hidden_1, hidden_2, ...")
    elif name not in fields:
        layers = "hidden_<n>, " if kind.layers is not None else ""
        raise ValueError(
            f"{name!r}: unknown parameter; allowed: {PRESET_PARAM}, {layers}env.<field>, {fields}"
        )


def read_toml(path: str | Path) -> dict[str, Any]:
    """The table of a spec file; a missing or unreadable file is one :class:`SpecError` line."""
    path = Path(path)
    if path.is_dir():
        raise SpecError(f"{path}: is a folder; allowed: a spec file (.toml)")
    if path.exists() and not path.is_file():
        raise SpecError(f"{path}: not a regular file; allowed: a spec file (.toml)")
    if not path.is_file():
        raise SpecError(f"{path}: no such spec file")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None


def load_spec(path: str | Path) -> StudySpec:
    """Read and validate a TOML study spec; errors name the file and the field."""
    return parse_spec(read_toml(path), str(path))


__all__ = [
    "ParamSpec",
    "SpecError",
    "StudySpec",
    "format_validation_errors",
    "load_spec",
    "parse_spec",
    "read_toml",
]
