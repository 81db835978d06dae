"""docker/Dockerfile installs the package with the README's command and runs the reproduction."""

import json
import re
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _readme_command() -> tuple[str, list[str]]:
    for line in (ROOT / "README.md").read_text().splitlines():
        if "pip install" in line:
            command = line.split("#", 1)[0].strip()
            install, _, run = command.partition("&&")
            return install.strip(), shlex.split(run)
    raise AssertionError("README.md has no pip install line")


def _instructions() -> list[tuple[str, str]]:
    text = (ROOT / "docker" / "Dockerfile").read_text()
    text = re.sub(r"\\\n", " ", text)
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def test_readme_first_command_is_install_then_reproduce():
    install, run = _readme_command()
    assert install == "pip install -e ."
    assert run[:3] == ["harness", "reproduce", "--out"]


def test_dockerfile_installs_like_the_readme():
    install, _ = _readme_command()
    runs = [rest for word, rest in _instructions() if word == "RUN"]
    assert install in runs


def test_dockerfile_copies_the_source_before_installing():
    words = [w for w, _ in _instructions()]
    assert words.index("COPY") < words.index("RUN")
    assert words[0] == "FROM"


def test_dockerfile_runs_reproduce_headless_into_the_mounted_folder():
    _, run = _readme_command()
    ins = _instructions()
    cmd = json.loads(next(rest for word, rest in ins if word == "CMD"))
    volume = json.loads(next(rest for word, rest in ins if word == "VOLUME"))
    assert cmd[:3] == run[:3]  # harness reproduce --out
    assert cmd[3] in volume
    env = " ".join(rest for word, rest in ins if word == "ENV")
    assert "MPLBACKEND=Agg" in env


def test_build_context_leaves_out_results_caches_and_history():
    # BuildKit applies docker/Dockerfile.dockerignore to `docker build -f docker/Dockerfile .`
    lines = (ROOT / "docker" / "Dockerfile.dockerignore").read_text().splitlines()
    patterns = {line.strip() for line in lines if line.strip() and not line.startswith("#")}
    assert {".git", "results", "*.egg-info", "**/__pycache__", ".hypothesis"} <= patterns
    # and nothing the install needs is excluded
    needed = {"pyproject.toml", "README.md", "harness", "formation", "robot_models"}
    assert not needed & patterns
