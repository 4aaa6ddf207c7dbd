"""docker-compose.yml, checked offline (no Docker engine runs here): Debian's docker-compose
parses and interpolates it (`config -q`), the compose specification's JSON schema (vendored by
check-jsonschema) validates it, and the scheduler's own settings classes accept the environment
it gives the scheduler. A broken copy fails each check."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
import yaml
from deploykit import COMPOSE, COMPOSE_ENV, REPO, run, settings_read_by_code, tool


def compose_config(path: Path = COMPOSE, env_file: Path | None = COMPOSE_ENV) -> tuple[int, str, str]:
    args = [tool("docker-compose")]
    if env_file is not None:
        args += ["--env-file", str(env_file)]
    p = run([*args, "--project-directory", str(REPO), "-f", str(path), "config"])
    return p.returncode, p.stdout, p.stderr


@pytest.fixture(scope="module")
def resolved() -> dict:
    rc, out, err = compose_config()
    assert rc == 0, err
    return yaml.safe_load(out)


def test_docker_compose_config_accepts_the_file():
    p = run([tool("docker-compose"), "--env-file", str(COMPOSE_ENV), "-f", str(COMPOSE), "config", "-q"])
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip() == "", p.stderr  # no warnings either (unset variables, deprecated keys)


def test_the_compose_spec_schema_accepts_the_file():
    p = run([tool("check-jsonschema"), "--builtin-schema", "vendor.compose-spec", str(COMPOSE)])
    assert p.returncode == 0, p.stdout + p.stderr


def test_a_missing_secret_stops_the_config_naming_it(tmp_path):
    empty = tmp_path / "empty.env"
    empty.write_text("")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("BAKEFARM_", "POSTGRES_", "S3_"))}
    p = run([tool("docker-compose"), "--env-file", str(empty), "-f", str(COMPOSE), "config", "-q"], env=env)
    assert p.returncode != 0
    assert re.search(r"(POSTGRES_PASSWORD|S3_ACCESS_KEY|S3_SECRET_KEY|BAKEFARM_\w+_TOKEN)", p.stderr), p.stderr


def test_a_broken_compose_file_fails_both_checks(tmp_path):
    """Shown once: a misspelt healthcheck key."""
    doc = yaml.safe_load(COMPOSE.read_text())
    doc["services"]["worker"]["healthcheck"]["intervall"] = doc["services"]["worker"]["healthcheck"].pop("interval")
    broken = tmp_path / "docker-compose.yml"
    broken.write_text(yaml.safe_dump(doc, sort_keys=False))
    rc, _, err = compose_config(broken)
    assert rc != 0 and "intervall" in err, err
    p = run([tool("check-jsonschema"), "--builtin-schema", "vendor.compose-spec", str(broken)])
    assert p.returncode != 0 and "intervall" in p.stdout + p.stderr, p.stdout


def test_services_and_their_health_checks(resolved):
    services = resolved["services"]
    assert set(services) == {"postgres", "s3", "scheduler", "worker"}
    assert "seaweedfs" in services["s3"]["image"] and "weed server" in services["s3"]["command"][0]
    assert "-s3" in services["s3"]["command"][0].split()
    assert services["worker"]["deploy"]["replicas"] == 2  # BAKEFARM_WORKERS of the example env
    # the scheduler's real readiness endpoint; workers wait for it, it waits for its database and store
    assert "/api/v1/health" in " ".join(services["scheduler"]["healthcheck"]["test"])
    assert services["scheduler"]["depends_on"] == {
        "postgres": {"condition": "service_healthy"},
        "s3": {"condition": "service_healthy"},
    }
    assert services["worker"]["depends_on"] == {"scheduler": {"condition": "service_healthy"}}
    assert "/api/v1/health" in " ".join(services["worker"]["healthcheck"]["test"])
    for name in ("scheduler", "worker"):
        assert services[name]["build"]["dockerfile"] == f"deploy/{name}/Dockerfile"
        assert (REPO / services[name]["build"]["dockerfile"]).is_file()
    # the watcher watches a repository on its own volume
    assert services["scheduler"]["environment"]["BAKEFARM_VCS_REPO"].startswith("/srv/git/")
    assert any(v.startswith("assets-repo:/srv/git") for v in services["scheduler"]["volumes"])


def test_every_bakefarm_variable_is_one_the_code_reads(resolved):
    read = settings_read_by_code()
    for name, service in resolved["services"].items():
        for var in service.get("environment", {}):
            if var.startswith("BAKEFARM_"):
                assert var in read, f"docker-compose.yml: services.{name}.environment.{var} is read by no code"


def test_the_scheduler_settings_accept_the_compose_environment(resolved, tmp_path):
    """The settings classes themselves (pydantic-settings from the environment, the watcher's
    from_env) take what the compose file sets: tokens long enough and distinct, the store spec
    and database URL parseable."""
    from bakefarm.vcs.config import VcsConfig
    from bakefarm_service.settings import Settings

    env = {k: str(v) for k, v in resolved["services"]["scheduler"]["environment"].items()}
    saved = dict(os.environ)
    try:
        os.environ.update(env)
        settings = Settings()
        vcs = VcsConfig.from_env(tmp_path, env)
    finally:
        os.environ.clear()
        os.environ.update(saved)
    assert settings.database_url == "postgresql://bakefarm@postgres:5432/bakefarm"
    assert settings.store_spec.startswith("s3://bakefarm/blobs?")
    assert vcs is not None and vcs.branch == "main" and vcs.poll_interval_s == 30
    assert env["BAKEFARM_WORKER_TOKEN"] not in repr(settings)  # a secret, never printed
