"""docker/: the image's files and the compose file's services, run as their containers would run them.

The test machines have no container runtime, so the deployment is replayed without one: the files the
Dockerfile copies are staged in a folder of their own (the image's WORKDIR), and the compose file's
``api`` and ``worker`` commands run there as written, with the environment the two files give them, the
container paths (``/data``, ``/keys``) under the test's folder and the test PostgreSQL in place of the
``postgres`` service. The ``api`` service's own healthcheck decides when the worker starts, as its
``depends_on`` says. A TA submission of the demo workbook then has to come back with an EC record that
verifies with the key the API publishes: the worker signs with the key the API created on the shared
``/keys`` volume.
"""

from __future__ import annotations

import glob
import os
import re
import shlex
import shutil
import subprocess
import sys
from importlib.resources import files
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest
import yaml
from helpers.databases import fresh_database
from helpers.processes import ServiceProcess, free_port, wait_until

from app.services.verification import published_key, verify_document
from app.services.waiting import submit_file_and_wait

pytestmark = [pytest.mark.slow, pytest.mark.postgres]
REPOSITORY = Path(__file__).resolve().parents[2]
DOCKER = REPOSITORY / "docker"


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(instruction, its arguments) of docker/Dockerfile, continuation lines joined, comments left out."""
    lines = [
        line for line in (DOCKER / "Dockerfile").read_text().splitlines() if not line.lstrip().startswith("#")
    ]
    joined = re.sub(r"\\\n\s*", " ", "\n".join(lines))
    return [tuple(line.split(None, 1)) for line in joined.splitlines() if line.strip()]


def image_environment(instructions: list[tuple[str, str]]) -> dict[str, str]:
    environment: dict[str, str] = {}
    for instruction, arguments in instructions:
        if instruction == "ENV":
            environment.update(item.split("=", 1) for item in shlex.split(arguments))
    return environment


def stage_image_files(instructions: list[tuple[str, str]], root: Path) -> Path:
    """Copies what the Dockerfile's COPY instructions copy (from the build context, the repository) to
    the image's WORKDIR under ``root``; returns that folder."""
    workdir = root
    for instruction, arguments in instructions:
        if instruction == "WORKDIR":
            workdir = root / arguments.strip().lstrip("/")
            workdir.mkdir(parents=True, exist_ok=True)
        elif instruction == "COPY":
            *sources, destination = arguments.split()
            target = workdir / destination
            for pattern in sources:
                for source in map(Path, glob.glob(str(REPOSITORY / pattern))):
                    if source.is_dir():
                        shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
                    else:
                        shutil.copy2(source, target / source.name if destination.endswith("/") else target)
    return workdir


def with_defaults(value: str) -> str:
    """A compose value as compose fills it in when none of its ``${NAME:-default}`` or ``${NAME}``
    variables is set."""
    return re.sub(r"\$\{\w+(?::-([^}]*))?\}", lambda match: match[1] or "", str(value))


def in_folder(value: str, root: Path) -> str:
    """A container's absolute path as the same path under ``root``."""
    return str(root / value.lstrip("/")) if value.startswith("/") else value


@pytest.fixture
def test_postgres_url(tmp_path):
    yield from fresh_database("postgresql", tmp_path)


def test_the_compose_services_run_from_the_image_files_and_certify_a_ta_submission(
    tmp_path, test_postgres_url
):
    instructions = dockerfile_instructions()
    root = tmp_path / "container"
    workdir = stage_image_files(instructions, root)
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    services = compose["services"]

    # the database URL the services are given names the postgres service as it is configured
    postgres = services["postgres"]["environment"]
    compose_url = urlsplit(services["api"]["environment"]["CO2TA_DATABASE_URL"])
    assert (compose_url.hostname, compose_url.username, compose_url.password, compose_url.path) == (
        "postgres", postgres["POSTGRES_USER"], postgres["POSTGRES_PASSWORD"], f"/{postgres['POSTGRES_DB']}"
    )  # fmt: skip
    assert services["api"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert services["worker"]["depends_on"]["api"]["condition"] == "service_healthy"

    port = free_port()
    container_port = services["api"]["ports"][0].split(":")[-1]

    def container_command(command: list[str]) -> list[str]:
        return [part.replace(container_port, str(port)) for part in command]

    def environment_of(service: str) -> dict[str, str]:
        given = {**image_environment(instructions), **services[service]["environment"]}
        environment = {name: in_folder(with_defaults(value), root) for name, value in given.items()}
        environment["CO2TA_DATABASE_URL"] = test_postgres_url
        inherited = {name: value for name, value in os.environ.items() if not name.startswith("CO2TA_")}
        # the image's interpreter (with the installed dependencies) on the PATH; its sources first
        inherited["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{inherited['PATH']}"
        return {**inherited, **environment, "PYTHONPATH": str(workdir)}

    api_environment = environment_of("api")
    imported = subprocess.run(
        ["python", "-c", "import app, simcore; print(app.__file__, simcore.__file__)"],
        env=api_environment, cwd=workdir, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert all(Path(path).is_relative_to(workdir) for path in imported.stdout.split()), imported.stdout

    api = ServiceProcess(
        container_command(services["api"]["command"]), api_environment, tmp_path / "api.log",
        program=[], cwd=workdir,
    )  # fmt: skip
    worker = None
    try:
        healthcheck = container_command(services["api"]["healthcheck"]["test"])
        assert healthcheck[0] == "CMD"

        def healthy() -> bool:
            assert api.process.poll() is None, f"the api service exited:\n{api.log()}"
            checked = subprocess.run(healthcheck[1:], env=api_environment, cwd=workdir, capture_output=True)
            return checked.returncode == 0

        wait_until(healthy, 60, "the api service's healthcheck", api)
        worker = ServiceProcess(
            services["worker"]["command"], environment_of("worker"), tmp_path / "worker.log",
            program=[], cwd=workdir,
        )  # fmt: skip

        # what an operator runs with `docker compose exec api …`
        def exec_in_api(*arguments: str) -> str:
            return subprocess.run(
                ["co2ta", *arguments],
                env=api_environment,
                cwd=workdir,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()

        exec_in_api("orgs", "create", "Demo Motors", "--kind", "manufacturer", "--wmi", "AAA")
        api_key = exec_in_api("keys", "create", "--org", "Demo Motors", "--role", "manufacturer")
        base_url = f"http://127.0.0.1:{port}"
        workbook = workdir / "app" / "data" / "co2mpas_conventional_ta.xlsx"
        assert workbook.read_bytes() == files("app.data").joinpath(workbook.name).read_bytes()
        # the client of `co2ta submit`: raises unless the job succeeded
        result = submit_file_and_wait(base_url, workbook, "ta", 300, api_key)
        assert worker.process.poll() is None, worker.log()
        notification = httpx.get(
            f"{base_url}{result['notification_url']}",
            headers={"Authorization": f"Bearer {api_key}"},
            timeout=60,
        ).json()
        public_key = published_key(base_url, notification["record"]["key_id"])
        assert verify_document(notification, public_key)[0] == []
        assert (root / "keys" / "signing-key.pem").is_file()  # on the volume the two services share
    finally:
        grace_seconds = float(services["worker"]["stop_grace_period"].removesuffix("s"))
        for service in (worker, api):
            if service is not None:
                service.stop(timeout_seconds=grace_seconds)
