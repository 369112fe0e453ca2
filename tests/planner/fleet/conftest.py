"""Fixtures shared by the fleet planner's tests: the independent sampling check of a fleet's separation
(test_pbs, test_improve)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest


def _sampled_gap(robots, dt: float = 0.01) -> float:
    """The smallest centre distance [m] of any pair sampled every dt [s] until all are parked (+1 s), each at
    its start before its first time and at its goal after its last."""
    end = max(r.times[-1] for r in robots) + 1.0
    t = np.arange(0.0, end + dt, dt)
    pos = np.stack([np.stack([np.interp(t, r.times, [p[0] for p in r.path]),
                              np.interp(t, r.times, [p[1] for p in r.path])], axis=1) for r in robots])
    return min(float(np.linalg.norm(pos[i + 1:] - pos[i][None], axis=2).min()) for i in range(len(robots) - 1))


@pytest.fixture(scope="session")
def sampled_gap() -> Callable[..., float]:
    """Independent check of a fleet's plans: sampled_gap(robots, dt=0.01), the smallest centre distance [m]."""
    return _sampled_gap
