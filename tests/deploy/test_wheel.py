"""The wheel as a user installs it: a fresh venv outside the source tree, then the HIL suite.

Offline: the venv gets the wheel and its dependencies from dist/wheels (.ci/build).
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import venv
import zipfile
from pathlib import Path

import pytest

from edge import __version__

from .artefacts import REPO, WHEELS, head, recorded_build, run, wheel

pytestmark = pytest.mark.slow

# pip with none of this machine's configuration: only what dist/wheels holds.
OFFLINE_PIP = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")} | {
    "PIP_CONFIG_FILE": os.devnull
}


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bin/ folder of a new venv with the wheel (and the systemd extra) installed."""
    whl = wheel()
    root = tmp_path_factory.mktemp("wheel-venv")
    assert not root.resolve().is_relative_to(REPO)
    venv.create(root / "venv")
    bin_dir = root / "venv" / "bin"
    # This environment's pip installs into it (pip --python), as a user's pip would; no byte
    # code: compiling scipy's thousands of modules would take longer than the tests here.
    run(
        sys.executable, "-m", "pip", "--python", bin_dir / "python", "install", "--quiet",
        "--no-compile", "--no-index", "--find-links", WHEELS, f"{whl}[systemd]",
        env=OFFLINE_PIP,
    )  # fmt: skip
    return bin_dir


def test_the_wheel_carries_code_data_and_its_revision() -> None:
    names = set(zipfile.ZipFile(wheel()).namelist())
    tree = {str(p.relative_to(REPO)) for p in (REPO / "edge").rglob("*.py")}
    tree |= {f"edge/{folder}/__init__.py" for folder in ("plc_maps", "configs")}
    modules = {n for n in names if n.endswith(".py")}
    assert modules == tree, (sorted(tree - modules)[:5], sorted(modules - tree)[:5])
    for data in [
        "plc_maps/modbus.yaml",
        "plc_maps/s7.yaml",
        "configs/demo.yaml",
        "configs/cell.yaml",
    ]:
        assert f"edge/{data}" in names
    assert not any(n.startswith(("plc_maps/", "configs/", "tests/", "deploy/")) for n in names)
    built = recorded_build(wheel())
    assert built.version == __version__
    assert built.revision == head(), "dist/ is older than this commit: run .ci/build"


def test_installed_edge_runs_from_the_venv_not_the_tree(installed: Path, tmp_path: Path) -> None:
    where = run(installed / "python", "-c", "import edge; print(edge.__file__)", cwd=tmp_path)
    module = Path(where.stdout.strip())
    assert module.is_relative_to(installed.parent) and not module.is_relative_to(REPO)
    version = run(installed / "edge", "--version", cwd=tmp_path).stdout.strip()
    assert version == f"edge {recorded_build(wheel())}"
    maps = run(installed / "edge", "plc-map", "s7", "--json", cwd=tmp_path)
    assert '"protocol": "s7"' in maps.stdout
    check = run(installed / "edge", "config", "check", REPO / "configs" / "cell.yaml", cwd=tmp_path)
    assert "OK" in check.stdout


def test_demo_runs_from_any_folder(installed: Path, tmp_path: Path) -> None:
    """``edge run --demo`` as the Quick start's demo, then SIGTERM ends it cleanly."""
    command = [str(installed / "edge"), "run", "--demo"]
    if os.geteuid() == 0:
        # The demo keeps its state in /tmp/edge-demo: give it a private one, so it neither
        # meets another demo on this machine nor leaves one behind.
        command = [
            "unshare", "--mount", "--propagation", "private", "sh", "-c",
            'mkdir -p /tmp/edge-demo && mount -t tmpfs edge-demo /tmp/edge-demo && exec "$@"',
            "sh", *command,
        ]  # fmt: skip
    demo = subprocess.Popen(
        command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert demo.stdout is not None
        cycles = []
        for line in demo.stdout:
            if line.startswith("#"):
                cycles.append(line)
            if len(cycles) == 3:
                break
        assert len(cycles) == 3, demo.stderr.read() if demo.stderr else ""
        assert all(" pallet " in c for c in cycles), cycles
        demo.send_signal(signal.SIGTERM)
        assert demo.wait(30) == 0
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait(10)
        for pipe in (demo.stdout, demo.stderr):
            if pipe is not None:
                pipe.close()


def test_hil_suite_passes_against_the_installed_edge(installed: Path) -> None:
    # A short folder: the rig's notify socket path must fit AF_UNIX's 108 bytes.
    with tempfile.TemporaryDirectory(prefix="edge-hil-") as short:
        check_hil(installed, Path(short))


def check_hil(installed: Path, base: Path) -> None:
    env = {**os.environ, "EDGE_HIL_EXECUTABLE": str(installed / "edge")}
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--basetemp={base}",
         "tests/hil"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert " passed" in done.stdout and "skipped" not in done.stdout, done.stdout[-2000:]
    # The cycles were journalled by the installed edge, and it says which build it is.
    journals = sorted(base.rglob("journal.sqlite"))
    assert journals
    versions = set()
    for journal in journals:
        with sqlite3.connect(f"file:{journal}?mode=ro", uri=True) as db:
            versions |= {v for (v,) in db.execute("SELECT DISTINCT edge_version FROM cycles")}
    assert versions == {str(recorded_build(wheel()))}
