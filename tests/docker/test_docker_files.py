"""The docker/ files, checked without a Docker engine: services, ports, commands, images.

Each check is a function of a docker folder that returns its problems, one line each.
The tests run every check on the real folder (no problems) and on temporary copies with
one deliberate break each (that break is reported), so no check can pass vacuously.
"""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path
from typing import Any

import pytest
import yaml

from cli.main import build_parser

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
SPECS = ROOT / "studies" / "specs"
#: Values for the ${VAR} references of compose.yaml; SPEC is left to compose's own default.
ENV = {"POSTGRES_USER": "u", "POSTGRES_PASSWORD": "p"}
SERVICES = {"postgres", "mlflow", "ray-head", "ray-worker", "sweep"}
PUBLISHED = {"mlflow": ["127.0.0.1:5000:5000"], "ray-head": ["127.0.0.1:8265:8265"]}


def project_packages() -> list[str]:
    """The top-level packages pyproject.toml installs (``include = ["lander*", ...]``)."""
    import tomllib

    data = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    include = data["tool"]["setuptools"]["packages"]["find"]["include"]
    return sorted({pattern.rstrip("*") for pattern in include})


def _subst(text: str) -> str:
    def repl(m: re.Match[str]) -> str:
        name, _, default = m.group(1).partition(":-")
        return ENV.get(name, default)

    return re.sub(r"\$\{([^}]+)\}", repl, text)


def _compose(docker: Path) -> dict[str, Any]:
    data = yaml.safe_load((docker / "compose.yaml").read_text())
    assert isinstance(data, dict) and isinstance(data.get("services"), dict), "no services"
    return data


def _example(docker: Path) -> dict[str, str]:
    lines = (docker / "env.example").read_text().splitlines()
    pairs = [ln.split("=", 1) for ln in lines if "=" in ln and not ln.lstrip().startswith("#")]
    return {k.strip(): v.strip() for k, v in pairs}


# ------------------------------------------------------------------------ checks


def service_problems(docker: Path) -> list[str]:
    compose = _compose(docker)
    services = compose["services"]
    problems = []
    if set(services) != SERVICES:
        problems.append(f"services are {sorted(services)}, expected {sorted(SERVICES)}")
    for name in ("postgres", "mlflow", "ray-head"):
        if "test" not in services.get(name, {}).get("healthcheck", {}):
            problems.append(f"{name} has no healthcheck test")
    waits = services.get("sweep", {}).get("depends_on", {})
    for name in ("postgres", "mlflow", "ray-head"):
        condition = waits.get(name, {}).get("condition")
        if condition != "service_healthy":
            problems.append(f"sweep waits for {name} with condition {condition!r}")
    missing = {"pgdata", "artifacts"} - set(compose.get("volumes") or {})
    if missing:
        problems.append(f"volumes {sorted(missing)} are not declared")
    mlflow = services.get("mlflow", {})
    if "artifacts:/artifacts" not in mlflow.get("volumes", []):
        problems.append("mlflow does not mount the artifacts volume at /artifacts")
    command = [str(c) for c in mlflow.get("command", [])]
    if "--artifacts-destination" not in command or command[
        command.index("--artifacts-destination") + 1
    ] != ("/artifacts"):
        problems.append("mlflow does not store artifacts in /artifacts")
    return problems


def port_problems(docker: Path) -> list[str]:
    published = {
        name: [str(p) for p in s["ports"]]
        for name, s in _compose(docker)["services"].items()
        if s.get("ports")
    }
    if published != PUBLISHED:
        return [f"published ports are {published}, expected {PUBLISHED}"]
    return []


def secret_problems(docker: Path) -> list[str]:
    text = (docker / "compose.yaml").read_text()
    problems = []
    if "change-me" in text:
        problems.append("compose.yaml contains the example password")
    if "POSTGRES_PASSWORD: ${POSTGRES_PASSWORD}" not in text:
        problems.append("postgres does not take its password from ${POSTGRES_PASSWORD}")
    example = _example(docker)
    used = set(re.findall(r"\$\{(\w+)", text))
    if not {"POSTGRES_USER", "POSTGRES_PASSWORD", "SPEC"} <= used:
        problems.append(f"compose.yaml references only {sorted(used)}")
    for var in sorted(used - set(example)):
        problems.append(f"{var} is used in compose.yaml but not set in env.example")
    for name, service in _compose(docker)["services"].items():
        if service.get("env_file") != ".env":
            problems.append(f"{name} does not read env_file .env")
    spec = example.get("SPEC")
    if spec is not None and not (SPECS / spec).is_file():
        problems.append(f"env.example SPEC={spec} is not a spec in studies/specs")
    return problems


def sweep_command_problems(docker: Path) -> list[str]:
    sweep = _compose(docker)["services"].get("sweep", {})
    command = [_subst(str(c)) for c in sweep.get("command", [])]
    try:
        args = build_parser().parse_args(command)
    except SystemExit:
        return [f"lander rejects the sweep command {command}"]
    problems = []
    if args.command != "sweep":
        problems.append(f"the sweep service runs `lander {args.command}`")
    if args.ray_address != "ray-head:6379":
        problems.append(f"sweep --ray-address is {args.ray_address!r}, not ray-head:6379")
    if args.tracking_uri != "http://mlflow:5000":
        problems.append(f"sweep --tracking-uri is {args.tracking_uri!r}, not http://mlflow:5000")
    if not str(args.storage).startswith("postgresql+psycopg://u:p@postgres:5432/"):
        problems.append(f"sweep --storage is {args.storage!r}, not the postgres service")
    spec = Path(str(args.spec))
    mounts = [str(v) for v in sweep.get("volumes", [])]
    if "../studies/specs:/home/lander/specs:ro" not in mounts:
        problems.append(f"the specs folder is not mounted at /home/lander/specs: {mounts}")
    if spec.parent != Path("/home/lander/specs") or not (SPECS / spec.name).is_file():
        problems.append(f"sweep's default spec {spec} is not a spec in studies/specs")
    return problems


def _options(command: list[Any]) -> list[str]:
    return [str(t).split("=")[0] for t in command if str(t).startswith("--")]


def cli_option_problems(docker: Path) -> list[str]:
    from mlflow.cli import server
    from ray.scripts.scripts import start

    services = _compose(docker)["services"]
    problems = []
    mlflow = services.get("mlflow", {})
    command = mlflow.get("command", [])
    if mlflow.get("entrypoint") != ["mlflow"] or command[:1] != ["server"]:
        problems.append(f"mlflow runs {mlflow.get('entrypoint')} {command[:1]}, not mlflow server")
    known = {o for p in server.params for o in p.opts}
    options = _options(command)
    if not options:
        problems.append("mlflow server is given no options")
    problems += [f"mlflow server has no option {o}" for o in options if o not in known]
    known = {o for p in start.params for o in p.opts}
    for name in ("ray-head", "ray-worker"):
        service = services.get(name, {})
        command = service.get("command", [])
        if service.get("entrypoint") != ["ray"] or command[:1] != ["start"]:
            problems.append(f"{name} runs {service.get('entrypoint')} {command[:1]}, not ray start")
        options = _options(command)
        if "--block" not in options:
            problems.append(f"{name}: ray start without --block exits at once")
        problems += [f"{name}: ray start has no option {o}" for o in options if o not in known]
    return problems


def dockerfile_problems(docker: Path, name: str, base_prefix: str) -> list[str]:
    text = (docker / name).read_text()
    problems = []
    bases = re.findall(r"^FROM (\S+)", text, re.M)
    if not bases:
        return [f"{name} has no FROM line"]
    base = bases[0]
    tag = base.partition(":")[2]
    if not tag or tag == "latest" or not re.search(r"\d", tag):
        problems.append(f"{name}: base image {base} is not pinned to a versioned tag")
    if not base.startswith(base_prefix):
        problems.append(f"{name}: base image {base} does not start with {base_prefix}")
    users = re.findall(r"^USER (\S+)", text, re.M)
    if not users or users[-1] in ("root", "0"):
        problems.append(f"{name}: the image runs as {users[-1] if users else 'root'}")
    if 'pip install ".[dev]"' not in text:
        problems.append(f'{name}: the project is not installed with pip install ".[dev]"')
    if '"torch==2.13.0"' not in text:
        problems.append(f"{name}: torch is not pinned to the Makefile's torch==2.13.0")
    for package in project_packages():
        if f"COPY --chown=lander:lander {package} ./{package}" not in text:
            problems.append(f"{name}: package {package} is not copied into the image")
    entry = re.search(r"^ENTRYPOINT (.+)$", text, re.M)
    words = shlex.split(entry.group(1).strip("[]").replace(",", " ")) if entry else []
    if words[:1] != ["lander"]:
        problems.append(f"{name}: the entrypoint is {words}, not lander")
    return problems


DOCKERFILES = {"Dockerfile": "python:3.11", "Dockerfile.gpu": "nvidia/cuda:"}


def all_problems(docker: Path) -> list[str]:
    problems = (
        service_problems(docker)
        + port_problems(docker)
        + secret_problems(docker)
        + sweep_command_problems(docker)
        + cli_option_problems(docker)
    )
    for name, prefix in DOCKERFILES.items():
        problems += dockerfile_problems(docker, name, prefix)
    return problems


# ------------------------------------------------------------------ the real files


def test_services_and_health_checks():
    assert service_problems(DOCKER) == []


def test_only_the_uis_are_published_and_on_loopback():
    assert port_problems(DOCKER) == []


def test_no_secret_is_hard_coded():
    assert secret_problems(DOCKER) == []


def test_sweep_command_uses_the_real_cli_options():
    assert sweep_command_problems(DOCKER) == []


def test_mlflow_and_ray_commands_use_real_options():
    assert cli_option_problems(DOCKER) == []


@pytest.mark.parametrize(("name", "prefix"), sorted(DOCKERFILES.items()))
def test_dockerfiles(name, prefix):
    assert dockerfile_problems(DOCKER, name, prefix) == []


# ------------------------------------------------------------- broken copies

BREAKS = [
    # (file, text, replacement, fragment of the expected problem)
    ("compose.yaml", "  sweep:\n", "  sweeper:\n", "services are"),
    (
        "compose.yaml",
        '    healthcheck:\n      test: ["CMD", "python"',
        '    x-hc:\n      test: ["CMD", "python"',
        "mlflow has no healthcheck",
    ),
    (
        "compose.yaml",
        "      mlflow:\n        condition: service_healthy",
        "      mlflow:\n        condition: service_started",
        "sweep waits for mlflow",
    ),
    ("compose.yaml", "\n  artifacts:\n", "\n", "volumes ['artifacts']"),
    ("compose.yaml", "      - /artifacts\n", "      - /tmp/artifacts\n", "artifacts in /artifacts"),
    ("compose.yaml", '"127.0.0.1:5000:5000"', '"5000:5000"', "published ports"),
    (
        "compose.yaml",
        "    shm_size: 2gb\n    depends_on:",
        '    shm_size: 2gb\n    ports: ["127.0.0.1:6380:6379"]\n    depends_on:',
        "published ports",
    ),
    (
        "compose.yaml",
        "POSTGRES_PASSWORD: ${POSTGRES_PASSWORD}",
        "POSTGRES_PASSWORD: change-me",
        "example password",
    ),
    ("env.example", "SPEC=quickstart.toml\n", "", "SPEC is used in compose.yaml but not set"),
    ("env.example", "SPEC=quickstart.toml", "SPEC=nosuch.toml", "SPEC=nosuch.toml is not a spec"),
    ("compose.yaml", "  env_file: .env\n  volumes:", "  volumes:", "mlflow does not read env_file"),
    (
        "compose.yaml",
        "      - --tracking-uri\n",
        "      - --tracking-url\n",
        "lander rejects the sweep command",
    ),
    (
        "compose.yaml",
        "      - ray-head:6379\n",
        "      - localhost:6379\n",
        "--ray-address is 'localhost:6379'",
    ),
    (
        "compose.yaml",
        "      - http://mlflow:5000\n",
        "      - http://localhost:5000\n",
        "--tracking-uri is",
    ),
    ("compose.yaml", "@postgres:5432/optuna", "@localhost:5432/optuna", "--storage is"),
    ("compose.yaml", "${SPEC:-quickstart.toml}", "${SPEC:-nosuch.toml}", "default spec"),
    (
        "compose.yaml",
        "../studies/specs:/home/lander/specs:ro",
        "../studies:/home/lander/specs:ro",
        "not mounted",
    ),
    (
        "compose.yaml",
        "      - --artifacts-destination\n",
        "      - --artifact-destination\n",
        "no option --artifact-destination",
    ),
    (
        "compose.yaml",
        "    command:\n      - server\n",
        "    command:\n      - ui\n",
        "not mlflow server",
    ),
    (
        "compose.yaml",
        "--dashboard-host=0.0.0.0",
        "--dashboard-hostname=0.0.0.0",
        "no option --dashboard-hostname",
    ),
    (
        "compose.yaml",
        '["start", "--address=ray-head:6379", "--block"]',
        '["stop", "--address=ray-head:6379", "--block"]',
        "not ray start",
    ),
    (
        "compose.yaml",
        '"--address=ray-head:6379", "--block"]',
        '"--address=ray-head:6379"]',
        "ray-worker: ray start without --block",
    ),
    ("Dockerfile", "FROM python:3.11.7-slim-bookworm", "FROM python:latest", "not pinned"),
    ("Dockerfile", "FROM python:3.11.7-slim-bookworm", "FROM python:slim", "not pinned"),
    (
        "Dockerfile.gpu",
        "FROM nvidia/cuda:12.6.3-cudnn-runtime-ubuntu24.04",
        "FROM python:3.11.7-slim-bookworm",
        "does not start with nvidia/cuda:",
    ),
    ("Dockerfile", "USER lander", "USER root", "runs as root"),
    ("Dockerfile.gpu", "USER lander\n", "", "runs as root"),
    ("Dockerfile", 'pip install ".[dev]"', "pip install .", 'pip install ".[dev]"'),
    ("Dockerfile", '"torch==2.13.0"', '"torch"', "torch is not pinned"),
    (
        "Dockerfile.gpu",
        "COPY --chown=lander:lander dashboards ./dashboards\n",
        "",
        "dashboards is not copied",
    ),
    ("Dockerfile", 'ENTRYPOINT ["lander"]', 'ENTRYPOINT ["python"]', "not lander"),
]


@pytest.mark.parametrize(("file", "text", "replacement", "fragment"), BREAKS)
def test_a_broken_copy_is_reported(tmp_path, file, text, replacement, fragment):
    copy = tmp_path / "docker"
    shutil.copytree(DOCKER, copy)
    original = (copy / file).read_text()
    assert text in original, f"the break of {file} no longer applies: {text!r}"
    (copy / file).write_text(original.replace(text, replacement, 1))
    problems = all_problems(copy)
    assert any(fragment in p for p in problems), problems
