"""Shared fixtures: simulated scenes are cached, they cost a few hundred ms each."""

from __future__ import annotations

import functools

import pytest

from edge.sim.scenarios import SceneSpec, SimulatedScene, build


@functools.lru_cache(maxsize=64)
def _scene(spec: SceneSpec, seed: int) -> SimulatedScene:
    return build(spec, seed)


@pytest.fixture
def scene():  # type: ignore[no-untyped-def]
    """``scene(seed=1, **SceneSpec fields)`` → a cached simulated scene."""

    def make(seed: int = 1, **kw: object) -> SimulatedScene:
        return _scene(SceneSpec(**kw), seed)  # type: ignore[arg-type]

    return make
