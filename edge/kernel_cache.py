"""The detection's compiled kernels as the appliance keeps them: loaded before ``READY=1``.

numba compiles a kernel once and caches it on disk. A checkout caches beside its
sources; an installed appliance, whose package folder its user may not write, in
its state folder (:func:`kernel_cache_dir`), one folder per build of the sources,
so that an upgrade never loads a kernel of the version before it.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

from edge import detection
from edge.cellconfig import CellConfig
from edge.detection.subpixel import kernel

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Kernels:
    """What loading the detection's compiled kernels did (``edge warm-up`` prints it)."""

    needed: bool  # the configured pipeline has kernels (detection.method: edge)
    in_use: bool  # loaded: the detection runs compiled
    from_cache: int  # kernels numba loaded from its disk cache
    compiled: int  # kernels compiled now (a cold cache)
    cache: str  # the folder numba keeps them in ("" when none)
    why_not: str | None = None  # why they are not in use

    def describe(self) -> str:
        if not self.needed:
            return "none needed (detection.method: paper)"
        if not self.in_use:
            return f"unavailable, detection on numpy ({self.why_not})"
        return f"{self.from_cache} loaded from the cache, {self.compiled} compiled ({self.cache})"


def load_kernels(config: CellConfig) -> Kernels:
    """Load (or compile, with a cold cache) the kernels the configured detection runs.

    numba caches beside the package when it may write there (a checkout), else in
    ``NUMBA_CACHE_DIR``, else in :func:`kernel_cache_dir` (an installed appliance, whose
    package folder its user may not write). Once that cache is the one in use, the folders
    of other builds beside it are removed.
    """
    if config.detection.method != "edge":
        return Kernels(needed=False, in_use=False, from_cache=0, compiled=0, cache="")
    cache_dir = kernel_cache_dir(config)
    if not kernel.load(cache_dir):
        return Kernels(True, False, 0, 0, "", kernel.unavailable())
    hits = misses = 0
    where = ""
    module = kernel.compiled()
    for value in vars(module).values() if module is not None else ():  # numba's dispatchers
        stats = getattr(value, "stats", None)
        if stats is not None and hasattr(stats, "cache_hits"):
            hits += sum(stats.cache_hits.values())
            misses += sum(stats.cache_misses.values())
            where = stats.cache_path
    if where and Path(where).is_relative_to(cache_dir):
        _remove_other_builds(cache_dir)
    return Kernels(True, True, hits, misses, where)


def kernel_cache_dir(config: CellConfig) -> Path:
    """The kernels' cache in the state folder, one folder per build of their sources.

    numba invalidates a cached kernel when the file it is written in changes, not when a
    module it takes constants from does (numba's "Notes on Caching": "Cache invalidation
    fails to recognize changes in symbols defined in a different file"): the folder's name
    is a digest of every source file of :mod:`edge.detection` and of the compilers' versions.
    """
    return config.state_path / "cache" / f"kernels-{kernel_build_key()}"


def kernel_build_key(root: Path | None = None) -> str:
    """12 hex digits naming the sources under ``root`` (:mod:`edge.detection`) and numba's
    and llvmlite's versions."""
    root = Path(detection.__file__).parent if root is None else root
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(f"{path.relative_to(root).as_posix()}\0".encode())
        digest.update(path.read_bytes())
    for name in ("numba", "llvmlite"):
        try:
            digest.update(f"{name} {importlib.metadata.version(name)}\0".encode())
        except importlib.metadata.PackageNotFoundError:  # then kernel.load says why
            digest.update(f"{name} missing\0".encode())
    return digest.hexdigest()[:12]


def _remove_other_builds(cache_dir: Path) -> None:
    """The state folder's kernel caches of other builds (an upgrade leaves them)."""
    for other in cache_dir.parent.iterdir():
        if other != cache_dir:
            logger.info("removing the kernel cache of another build: %s", other)
            try:
                if other.is_dir():
                    shutil.rmtree(other)
                else:
                    other.unlink(missing_ok=True)
            except OSError as err:  # not ours to remove: it stays, and the kernels are loaded
                logger.warning("could not remove %s: %s", other, err)
