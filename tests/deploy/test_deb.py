"""The Debian package: its contents, lintian, and dpkg installing, upgrading and purging it here.

The install test changes this machine (it is root, as CI is): it needs that no package
edge is installed and no unit of deploy/install.sh is in /etc (else it skips, and under
CI=1 fails), and it purges the package (and removes the user it made) at the end, passed
or failed. A package of ours that an earlier, killed run left half-installed it purges
first: it cannot be anyone's appliance.
"""

from __future__ import annotations

import fnmatch
import grp
import json
import os
import pwd
import re
import shutil
import stat
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from .artefacts import REPO, debs, missing, recorded_build, run, wheel

pytestmark = pytest.mark.slow

UNIT = Path("/lib/systemd/system/edge.service")
WANTS = Path("/etc/systemd/system/multi-user.target.wants/edge.service")
CONFIG = Path("/etc/edge/cell.yaml")
STATE = Path("/var/lib/edge")
VENV = Path("/opt/edge/venv")
DPKG_ENV = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}


def tool(name: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        missing(f"{name} is not installed")
    assert exe is not None
    return exe


def field(deb: Path, name: str) -> str:
    return run(tool("dpkg-deb"), "--field", deb, name).stdout.strip()


def test_package_holds_the_appliance_and_its_maintainer_scripts() -> None:
    first, second = debs()
    whl = wheel()
    version = whl.name.split("-")[1]
    assert first.name == f"edge_{version}-1_{field(first, 'Architecture')}.deb"
    assert field(second, "Version") == f"{version}-2"
    depends = field(first, "Depends")
    python = run(
        "/usr/bin/python3", "-c", "import sys; print('python%d.%d' % sys.version_info[:2])"
    )
    for needed in [python.stdout.strip(), "libc6 (>=", "libsystemd0", "adduser"]:
        assert needed in depends, depends
    listing = run(tool("dpkg-deb"), "--contents", first).stdout
    paths = {line.split()[5].lstrip(".") for line in listing.splitlines()}
    for wanted in [
        "/opt/edge/venv/bin/edge",
        "/opt/edge/venv/pyvenv.cfg",
        "/usr/bin/edge",
        str(UNIT),
        str(CONFIG),
        "/usr/share/doc/edge/examples/99-edge-rfid.rules",
        "/usr/share/doc/edge/install.md",
        "/usr/share/doc/edge/copyright",
        "/usr/share/doc/edge/changelog.Debian.gz",
        "/usr/share/man/man1/edge.1.gz",
    ]:
        assert wanted in paths, wanted
    assert not [p for p in paths if "__pycache__" in p]  # byte code is made by postinst
    assert "./usr/bin/edge -> /opt/edge/venv/bin/edge" in listing
    info = run(tool("dpkg-deb"), "--info", first).stdout
    for script in ["postinst", "prerm", "postrm", "conffiles", "md5sums"]:
        assert re.search(rf"\s{script}\s", info), script
    conffiles = run(tool("dpkg-deb"), "--info", first, "conffiles").stdout.split()
    assert conffiles == [str(CONFIG)]


def copyright_globs() -> list[str]:
    """The Files: patterns of deploy/debian/copyright (continuation lines too)."""
    globs: list[str] = []
    in_files = False
    for line in (REPO / "deploy" / "debian" / "copyright").read_text().splitlines():
        if line.startswith("Files:"):
            globs += line.removeprefix("Files:").split()
            in_files = True
        elif in_files and line.startswith(" "):
            globs += line.split()
        else:
            in_files = False
    return globs


def test_copyright_names_every_shipped_distribution_and_bundled_library() -> None:
    # What the venv ships, from the package itself: every top-level entry of site-packages
    # (packages, modules, .dist-info folders) and every library a wheel bundles (*.libs/).
    listing = run(tool("dpkg-deb"), "--contents", debs()[0]).stdout
    site = re.compile(r"opt/edge/venv/lib/python3[^/]*/site-packages/")
    shipped = []
    for line in listing.splitlines():
        path = line.split()[5].removeprefix("./")
        rest = site.sub("", path, count=1)
        if rest in (path, "") or rest.startswith(("edge/", "edge-")):  # not in it, or ours
            continue
        top, _, below = rest.partition("/")
        if top.endswith(".libs") and below:
            shipped.append(path)  # each bundled library
        elif not top.endswith(".libs") and not below:
            shipped.append(path)  # a package, a module or a .dist-info folder
    assert any("psycopg_binary.libs/libpq" in p for p in shipped)  # the listing was read
    globs = [g for g in copyright_globs() if g != "*"]  # "*" is edge's own stanza
    uncovered = [p for p in shipped if not any(fnmatch.fnmatchcase(p, g) for g in globs)]
    assert not uncovered, f"no stanza in deploy/debian/copyright for: {uncovered}"


def test_maintainer_scripts_parse_and_pass_shellcheck() -> None:
    scripts = [REPO / "deploy" / "debian" / s for s in ("postinst", "prerm", "postrm")]
    scripts.append(REPO / "deploy" / "build-deb")
    for script in scripts:
        assert os.access(script, os.X_OK), script
        shell = "bash" if script.name == "build-deb" else "sh"
        run(shell, "-n", script)
    done = subprocess.run(
        [tool("shellcheck"), *map(str, scripts)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stdout


# ----------------------------------------------------------------- dpkg on this machine


def dpkg(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return run(tool("dpkg"), *args, env=DPKG_ENV)


def installed_version() -> str | None:
    done = subprocess.run(
        ["dpkg-query", "-W", "-f", "${Status} ${Version}", "edge"], capture_output=True, text=True
    )
    if done.returncode != 0 or not done.stdout.startswith("install ok installed"):
        return None
    return done.stdout.split()[-1]


@pytest.fixture
def machine() -> Iterator[None]:
    """This machine, for a test that installs the package; left as it was found."""
    if os.geteuid() != 0:
        missing("installing a .deb needs root (CI is)")
    tool("dpkg")
    status = subprocess.run(
        ["dpkg-query", "-W", "-f", "${Status}|${Maintainer}", "edge"],
        capture_output=True,
        text=True,
    )
    if status.returncode == 0:
        state, _, maintainer = status.stdout.partition("|")
        if state.startswith("install ok installed") or maintainer != field(debs()[0], "Maintainer"):
            missing(f"a package edge is known to dpkg here already ({state}); not touching it")
        # Ours, left half-way by an earlier run that was killed (it cannot have purged).
        subprocess.run(["dpkg", "--purge", "edge"], capture_output=True, env=DPKG_ENV, timeout=300)
    if Path("/etc/systemd/system/edge.service").exists():
        missing("an edge unit from deploy/install.sh is in /etc/systemd/system")
    had_user = user_exists("edge")
    had_group = group_exists("edge")
    try:
        yield
    finally:
        subprocess.run(["dpkg", "--purge", "edge"], capture_output=True, env=DPKG_ENV, timeout=300)
        if not had_user and user_exists("edge"):
            subprocess.run(["deluser", "--quiet", "--system", "edge"], capture_output=True)
        if not had_group and group_exists("edge"):
            subprocess.run(["delgroup", "--quiet", "--system", "edge"], capture_output=True)


def user_exists(name: str) -> bool:
    return name in {u.pw_name for u in pwd.getpwall()}


def group_exists(name: str) -> bool:
    return name in {g.gr_name for g in grp.getgrall()}


def as_edge(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return run("runuser", "-u", "edge", "--", *args, cwd="/")


def kernels_warmed_up() -> dict[str, object]:
    """``edge warm-up`` as the service would load the kernels: its user, configuration and
    environment (none of numba's variables); what numba's dispatchers counted."""
    environment = ["env", "-i", "PATH=/usr/bin:/bin", f"HOME={STATE}", f"STATE_DIRECTORY={STATE}"]
    done = as_edge(*environment, "/usr/bin/edge", "warm-up", "--config", CONFIG, "--json")
    report: dict[str, object] = json.loads(done.stdout)
    return report


def kernel_caches() -> list[Path]:
    """numba's index files of the kernels in the state folder, one per kernel."""
    return sorted((STATE / "cache").glob("kernels-*/*/*.nbi"))


def test_install_upgrade_remove_purge(machine: None, lintian: Lint) -> None:
    first, second = debs()
    built = recorded_build(wheel())

    # ---- install
    dpkg("--install", first)
    assert installed_version() == field(first, "Version")
    # the files
    assert (VENV / "bin" / "edge").is_file() and os.access(VENV / "bin" / "edge", os.X_OK)
    assert os.readlink("/usr/bin/edge") == str(VENV / "bin" / "edge")
    assert UNIT.read_text() == (REPO / "deploy" / "edge.service").read_text()
    assert CONFIG.read_text() == (REPO / "configs" / "cell.yaml").read_text()
    owned = set(dpkg("--listfiles", "edge").stdout.split())
    assert {str(UNIT), str(CONFIG), "/usr/bin/edge"} <= owned
    assert next(VENV.rglob("__pycache__"), None) is not None  # postinst byte-compiled the venv
    # the user, in dialout, and its state folder
    user = pwd.getpwnam("edge")
    assert user.pw_uid < 1000 and user.pw_dir == str(STATE)
    assert user.pw_shell in ("/usr/sbin/nologin", "/bin/false")
    assert "edge" in grp.getgrnam("dialout").gr_mem
    state = STATE.stat()
    assert (state.st_uid, stat.S_IMODE(state.st_mode)) == (user.pw_uid, 0o750)
    # the unit: enabled (starts at boot), valid for systemd
    assert WANTS.is_symlink() and os.readlink(WANTS) == str(UNIT)
    verify = subprocess.run(
        [tool("systemd-analyze"), "verify", str(UNIT)], capture_output=True, text=True, timeout=60
    )
    assert verify.returncode == 0 and "edge.service" not in verify.stderr, verify.stderr
    # the configuration, checked as the service's user would read it
    assert f"{CONFIG}: OK" in as_edge("/usr/bin/edge", "config", "check", CONFIG).stdout
    assert as_edge("/usr/bin/edge", "--version").stdout.strip() == f"edge {built}"
    assert '"protocol": "modbus"' in as_edge("/usr/bin/edge", "plc-map", "modbus", "--json").stdout
    # the detection's kernels: compiled by postinst into the state folder, the service's
    indexes = kernel_caches()
    assert indexes and all(i.with_suffix(".1.nbc").is_file() for i in indexes), indexes
    assert all(i.stat().st_uid == user.pw_uid for i in indexes)  # numba writes where it caches
    assert not list(VENV.rglob("*.nbi"))  # not in the package folder, which is root's
    # Loaded from that cache, nothing compiled. The cache holds more kernels than the warm-up
    # loads: those only other kernels call are compiled into their callers too.
    warm = kernels_warmed_up()
    assert warm["in_use"] and warm["compiled"] == 0, warm
    assert 0 < int(str(warm["from_cache"])) <= len(indexes), warm
    assert Path(str(warm["cache"])).parent.parent == STATE / "cache", warm

    # ---- upgrade: the edited configuration and the state stay
    edited = CONFIG.read_text().replace("level: INFO", "level: DEBUG") + "# cell 7, hall B\n"
    CONFIG.write_text(edited.replace("level: DEBUG", "level: LOUD"))  # not valid: the warm-up fails
    (STATE / "models.sqlite3").write_bytes(b"the cell's model store")
    (STATE / "frames").mkdir()
    stale = STATE / "cache" / "kernels-0123456789ab"  # the cache of an older build
    as_edge("cp", "-r", indexes[0].parent.parent, stale)
    upgrade = dpkg("--install", second)  # succeeds, saying what went wrong
    assert installed_version() == field(second, "Version")
    assert "logging.level" in upgrade.stderr, upgrade.stderr
    assert "the service compiles them at its first start instead" in upgrade.stderr
    assert "LOUD" in CONFIG.read_text()  # dpkg kept the admin's file, as it was
    CONFIG.write_text(edited)
    assert stale.is_dir()  # not warmed up: nothing removed
    warm_again = kernels_warmed_up()  # the same files as before: the same cache; the stale goes
    assert warm_again["in_use"] and warm_again["compiled"] == 0, warm_again
    assert warm_again["from_cache"] == warm["from_cache"], (warm_again, warm)
    assert kernel_caches() == indexes and not stale.exists()
    assert (STATE / "models.sqlite3").read_bytes() == b"the cell's model store"
    assert (STATE / "frames").is_dir() and STATE.stat().st_uid == user.pw_uid
    assert f"{CONFIG}: OK" in as_edge("/usr/bin/edge", "config", "check", CONFIG).stdout

    # ---- remove: the program goes, the configuration and the state stay
    dpkg("--remove", "edge")
    assert not VENV.exists() and not UNIT.exists() and not Path("/usr/bin/edge").exists()
    assert CONFIG.read_text() == edited and (STATE / "models.sqlite3").exists()

    # ---- purge: they go too (the user stays, as Debian keeps system users)
    dpkg("--purge", "edge")
    for gone in [Path("/etc/edge"), STATE, Path("/opt/edge"), WANTS]:
        assert not gone.exists() and not gone.is_symlink(), gone
    assert not list(Path("/var/lib/systemd/deb-systemd-helper-enabled").rglob("edge.service*"))
    assert user_exists("edge")


@dataclass
class Lint:
    process: subprocess.Popen[bytes]
    out: Path  # its stdout and stderr: thousands of overridden tags would fill a pipe


@pytest.fixture(scope="module")
def lintian(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lint]:
    """lintian on the first build, started at once: it runs (CPU) while dpkg works (disk)."""
    first, _ = debs()
    out = tmp_path_factory.mktemp("lintian") / "lintian.txt"
    command = [tool("lintian"), "--fail-on", "error,warning", "--show-overrides", str(first)]
    with out.open("wb") as sink:
        process = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT)
    try:
        yield Lint(process, out)
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(60)


def test_lintian_finds_nothing_left_unexplained(lintian: Lint) -> None:
    code = lintian.process.wait(600)
    lines = lintian.out.read_text().splitlines()
    tags = [line for line in lines if re.match(r"[EWX]: ", line)]
    assert not tags, "\n".join(tags[:40])
    # --show-overrides lists the overridden tags (O:) and then exits 2 for them too.
    root = "running with root privileges is not recommended!"
    others = [line for line in lines if not line.startswith(("O: ", "N: ")) and line != root]
    assert code in (0, 2) and not others, others[:20]
    overridden = {line.split()[2] for line in lines if line.startswith("O: ")}
    assert (
        "dir-or-file-in-opt" in overridden
    )  # our decision; the rest: deploy/debian/lintian-overrides
