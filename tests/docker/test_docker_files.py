"""The docker/ files, checked without a Docker engine: services, ports, commands, images."""

import re
import shlex
from pathlib import Path

import pytest
import yaml

from studies.cli import build_parser

DOCKER = Path(__file__).resolve().parents[2] / "docker"
ENV = {"POSTGRES_USER": "u", "POSTGRES_PASSWORD": "p", "SPEC": "quickstart.toml"}


def _subst(text: str) -> str:
    def repl(m: re.Match[str]) -> str:
        name, _, default = m.group(1).partition(":-")
        return ENV.get(name, default)

    return re.sub(r"\$\{([^}]+)\}", repl, text)


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def test_services_and_health_checks(compose):
    services = compose["services"]
    assert set(services) == {"postgres", "mlflow", "ray-head", "ray-worker", "sweep"}
    for name in ("postgres", "mlflow", "ray-head"):
        assert "healthcheck" in services[name], name
    assert services["sweep"]["depends_on"]["mlflow"]["condition"] == "service_healthy"
    assert {"pgdata", "artifacts"} <= set(compose["volumes"])
    assert "/artifacts" in " ".join(services["mlflow"]["command"])


def test_only_the_uis_are_published_and_on_loopback(compose):
    published = {
        name: s.get("ports", []) for name, s in compose["services"].items() if s.get("ports")
    }
    assert published == {"mlflow": ["127.0.0.1:5000:5000"], "ray-head": ["127.0.0.1:8265:8265"]}


def test_no_secret_is_hard_coded(compose):
    text = (DOCKER / "compose.yaml").read_text()
    assert "change-me" not in text and "POSTGRES_PASSWORD: ${POSTGRES_PASSWORD}" in text
    example = (DOCKER / "env.example").read_text()
    for var in set(re.findall(r"\$\{(\w+)", text)):
        assert f"{var}=" in example, var
    for service in compose["services"].values():
        assert service.get("env_file") == ".env"


def test_sweep_command_uses_the_real_cli_options(compose):
    command = [_subst(str(c)) for c in compose["services"]["sweep"]["command"]]
    args = build_parser().parse_args(command)
    assert args.command == "sweep" and args.ray_address == "ray-head:6379"
    assert args.tracking_uri == "http://mlflow:5000" and args.storage.startswith("postgresql")


def test_mlflow_and_ray_commands_use_real_options(compose):
    from click.testing import CliRunner
    from mlflow.cli import server
    from ray.scripts.scripts import start

    mlflow_opts = {o for p in server.params for o in p.opts}
    for token in compose["services"]["mlflow"]["command"]:
        if str(token).startswith("--"):
            assert token in mlflow_opts, token
    ray_opts = {o for p in start.params for o in p.opts}
    for name in ("ray-head", "ray-worker"):
        for token in compose["services"][name]["command"]:
            if token.startswith("--"):
                assert token.split("=")[0] in ray_opts, token
    assert CliRunner  # click is what both CLIs are built on


@pytest.mark.parametrize("name", ["Dockerfile", "Dockerfile.gpu"])
def test_dockerfiles(name):
    text = (DOCKER / name).read_text()
    base = re.search(r"^FROM (\S+)", text, re.M).group(1)
    assert ":" in base and not base.endswith(":latest") and re.search(r"\d", base.split(":")[1])
    users = re.findall(r"^USER (\S+)", text, re.M)
    assert users and users[-1] not in ("root", "0")
    assert 'pip install ".[dev]"' in text and "torch==2.13.0" in text
    for package in ("lander", "agents", "studies", "dashboards"):
        assert f"COPY --chown=lander:lander {package} ./{package}" in text
    entry = re.search(r"^ENTRYPOINT (.+)$", text, re.M).group(1)
    assert shlex.split(entry.strip("[]").replace(",", " "))[0].strip('"') == "lander"
    if name.endswith("gpu"):
        assert base.startswith("nvidia/cuda:")
