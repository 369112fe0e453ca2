"""The compiled block scans of the arrival tracker against the numpy block rules they replaced (kept here
verbatim as the reference): the same places, times and goal watch on seeded fleets that wait, stop short,
turn sharply and park, for several block sizes."""

from __future__ import annotations

import numpy as np
import pytest

from planner.plan import RobotPlan
from sim.arrivals import AWAY_MARGIN, LEAVE_MARGIN, NEAR_REST, NO_VISIT, Arrivals

DT = 1.0 / 240.0


class ArrayArrivals(Arrivals):
    """sim.arrivals.Arrivals with its block rules as numpy array expressions (the code before the kernel)."""

    def steps(self, times, positions, speeds):
        dg = np.hypot(positions[..., 0] - self._goal_xy[:, 0], positions[..., 1] - self._goal_xy[:, 1])
        resting = (dg <= self.tolerance) & (speeds < self.rest_speed)
        moved = ~resting
        calm = len(times) - 1 - np.argmax(moved[::-1], axis=0)
        began = np.where(moved.any(axis=0), times[np.minimum(calm + 1, len(times) - 1)],
                         np.where(np.isnan(self._goal_rest), times[0], self._goal_rest))
        self._goal_rest = np.where(resting[-1], began, np.nan)
        self._block(times, positions, speeds, np.arange(positions.shape[1]))

    def _block(self, times, xy, speeds, robots):
        x, y = xy[:, robots, 0], xy[:, robots, 1]
        dv = np.hypot(x - self._visit_xy[robots, 0], y - self._visit_xy[robots, 1])
        nx, ny = self._next_xy[robots, 0], self._next_xy[robots, 1]
        dn = np.hypot(x - nx, y - ny)
        visiting = self._visiting[robots] != NO_VISIT
        sp = speeds[:, robots]
        tol = self.tolerance
        at_rest = np.logical_or.accumulate(visiting & (sp < self.rest_speed), axis=0)
        rested_before = np.vstack([np.zeros((1, len(robots)), dtype=bool), at_rest[:-1]]) | ~np.isnan(
            self._rest0[robots])
        leave = tol + np.where(rested_before, LEAVE_MARGIN, 0.0)
        here = np.where(visiting & (dv <= leave), dv, np.inf)
        at_stop = visiting & self._visit_stop[robots]
        seen = np.where(visiting, dv, np.inf)  # the closest approach before each step, this visit
        closest = np.minimum(self._best_d[robots], np.vstack([np.full((1, len(robots)), np.inf),
                                                              np.minimum.accumulate(seen, axis=0)[:-1]]))
        near = visiting & (sp < self.rest_speed) & (dv <= NEAR_REST)  # rested at the place, before each step
        near_before = np.vstack([np.zeros((1, len(robots)), dtype=bool), np.logical_or.accumulate(near, axis=0)[:-1]])
        near_before |= self._near[robots]
        passing = ~at_stop | (near_before & (sp >= self.rest_speed) & (here > closest + AWAY_MARGIN))
        short = (sp < self.rest_speed) & self._next_stop[robots] & ~at_stop
        handover = (dn <= tol) & (((dn < here) & passing) | short)
        past = (x - nx) * (nx - self._prev_xy[robots, 0]) + (y - ny) * (ny - self._prev_xy[robots, 1]) >= 0.0
        crossing = (dn <= self.radius) & past & passing
        lx, ly = self._left_xy[robots, 0], self._left_xy[robots, 1]
        back = ~visiting & (self._left[robots] != NO_VISIT) & (np.hypot(x - lx, y - ly) <= tol)
        event = (visiting & (dv > leave)) | ((dn <= self._next_reach[robots]) & (handover | crossing)) | back
        k = len(times)
        first = np.where(event.any(axis=0), np.argmax(event, axis=0), k)
        rows = np.arange(k)[:, None]
        observe = (rows < first) & visiting
        at_goal = self._at_goal()[robots]
        parked = at_goal & ~np.isnan(self._rest0[robots])
        observe[:, parked] = False
        settling = observe & (at_goal & ~parked) & (sp < self.rest_speed)
        settled = settling.any(axis=0)
        observe &= ~(settled & (rows > np.argmax(settling, axis=0)))
        self._observe_block(robots, times, np.where(observe, dv, np.inf), observe & (sp < self.rest_speed))
        for c in np.flatnonzero(first < k):
            i, j = int(robots[c]), int(first[c])
            self._event(i, float(times[j]), float(xy[j, i, 0]), float(xy[j, i, 1]), float(speeds[j, i]))
            self._refresh(i)
            if j + 1 < k:
                self._block(times[j + 1:], xy[j + 1:], speeds[j + 1:], np.array([i]))

    def _observe_block(self, robots, times, dist, rest):
        best = np.argmin(dist, axis=0)
        d = dist[best, np.arange(len(robots))]
        better = d < self._best_d[robots]
        self._best_d[robots[better]] = d[better]
        self._best_t[robots[better]] = times[best[better]]
        rested = rest.any(axis=0)
        first = times[np.argmax(rest, axis=0)]
        last = times[len(times) - 1 - np.argmax(rest[::-1], axis=0)]
        r = robots[rested]
        self._rest0[r] = np.where(np.isnan(self._rest0[r]), first[rested], self._rest0[r])
        self._rest1[r] = last[rested]
        self._near[robots[(rest & (dist <= NEAR_REST)).any(axis=0)]] = True


def fleet(rng, n):
    """n plans of random places (some waits, some sharp turns, a short last leg now and then) and, for each,
    a measured run at 240 Hz: the plan's motion with its clock running 0.7-1.3x and a slow wander, rests of
    exactly zero speed where the plan stands, some robots off every place by up to 17 cm, all parked
    at the end (one pushed off its goal and back)."""
    plans, runs = [], []
    for r in range(n):
        m = int(rng.integers(3, 7))
        pts = [rng.uniform(0.0, 6.0, 2)]
        for _ in range(m):
            pts.append(pts[-1] + rng.uniform(-2.0, 2.0, 2))
        if rng.random() < 0.5:
            pts.append(pts[-1] + rng.uniform(-0.05, 0.05, 2))  # a last leg of a few centimetres
        path, times, t = [], [], 0.0
        for k, q in enumerate(pts):
            if k:
                t += float(np.hypot(*(q - pts[k - 1]))) + 0.2
            path.append((float(q[0]), float(q[1])))
            times.append(t)
            if 0 < k < len(pts) - 1 and rng.random() < 0.4:  # a wait
                t += float(rng.uniform(0.2, 1.5))
                path.append((float(q[0]), float(q[1])))
                times.append(t)
        plans.append(RobotPlan(f"r{r}", tuple(path), tuple(times), 0.0))
        clock = np.cumsum(rng.uniform(0.7, 1.3, int((t + 3.0) / DT)) * DT)
        xy = np.stack([np.interp(clock, times, [q[0] for q in path]), np.interp(clock, times, [q[1] for q in path])],
                      axis=1)
        still = np.r_[False, (np.diff(xy, axis=0) == 0.0).all(axis=1)]  # the plan stands (waits, the end)
        drift = rng.normal(0.0, 0.0003, xy.shape) * (rng.random() < 0.7)  # a slow wander, none while standing
        drift[still] = 0.0
        xy += np.cumsum(drift, axis=0)
        xy += rng.uniform(-0.12, 0.12, 2) * (rng.random() < 0.4)  # off its places by up to 17 cm
        if r == 0:  # pushed off the goal and back
            k = len(xy) - int(1.0 / DT)
            xy[k:k + 60] += np.linspace(0.0, 0.3, 60)[:, None]
        runs.append(xy)
    steps = max(len(x) for x in runs)
    xy = np.stack([np.concatenate([x, np.repeat(x[-1:], steps - len(x), axis=0)]) for x in runs], axis=1)
    return plans, xy


def track(cls, plans, xy, block):
    arrivals = cls(plans, tolerance=0.1, radius=0.3)
    steps = np.hypot(*np.moveaxis(np.diff(xy, axis=0, prepend=xy[:1]), -1, 0))
    times = (np.arange(len(xy)) + 1) * DT
    for j in range(0, len(xy), block):
        arrivals.steps(times[j:j + block], xy[j:j + block], steps[j:j + block] / DT)
    return arrivals, arrivals.finish()


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("block", [1, 7, 16])
def test_the_compiled_scan_times_every_vertex_as_the_array_rules_do(seed, block):
    plans, xy = fleet(np.random.default_rng(seed), 6)
    compiled, got = track(Arrivals, plans, xy, block)
    reference, want = track(ArrayArrivals, plans, xy, block)
    assert got == want
    assert compiled.arrive == reference.arrive and compiled.depart == reference.depart
    reached = sum(t is not None for a in want for t in a.vertex_times_s)
    assert reached > len(want) * 3  # the runs do reach places (a test of nothing would pass too)


def pushed_back_and_ramped():
    """Three robots whose runs take the tracker's rarer turns: r0 is held 12.5 cm short of a wait place,
    overshoots into its disc, stops for an instant, is pushed back out beyond the margin and later drives in
    (the visit resumes); r1 makes a 4.9 cm move through ramp points, stops 1.3 cm short of its end, waits and
    turns back; r2 is pushed back likewise but inside the margin, toward a next place back along a sharp turn
    (not handed on before it rests at the place)."""
    def run(*legs):  # legs of (duration [s], to x, to y) from the first point, at 240 Hz
        xy = [np.array(legs[0], dtype=float)]
        for duration, x, y in legs[1:]:
            n = int(round(duration / DT))
            xy += list(np.linspace(xy[-1], (x, y), n + 1)[1:])
        return np.array(xy)
    plans = [RobotPlan("r0", ((0, 0), (1, 0), (1, 0), (2, 0)), (0.0, 1.0, 3.0, 4.0), 0.0),
             RobotPlan("r1", ((0.0, 0.0), (0.0061, 0.0), (0.0243, 0.0), (0.0425, 0.0), (0.0486, 0.0), (0.0486, 0.0),
                              (0.0156, -0.121), (0.0156, -1.0)), (0.0, 0.11, 0.221, 0.331, 0.441, 2.14, 2.64, 4.0),
                       0.0),
             RobotPlan("r2", ((0, 0), (0.875, 0), (1, 0), (1, 0), (0.894, 0.066), (0.0, 1.0)),
                       (0.0, 0.875, 1.0, 3.0, 3.3, 4.6), 0.0)]
    runs = [run((0, 0), (0.9, 0.902, 0), (0.01, 0.902, 0), (0.09, 0.876, 0), (1.0, 0.876, 0), (0.2, 1.0, 0),
                (0.8, 1.0, 0), (1.0, 2.0, 0), (1.0, 2.0, 0)),
            run((0, 0), (0.4, 0.0356, 0), (1.74, 0.0356, 0), (0.5, 0.0156, -0.121), (1.36, 0.0156, -1.0),
                (1.0, 0.0156, -1.0)),
            run((0, 0), (0.9, 0.9006, 0), (0.005, 0.9006, 0), (0.295, 0.8806, 0), (0.8, 0.8806, 0), (0.2, 1.0, 0),
                (0.8, 1.0, 0), (0.3, 0.894, 0.066), (1.3, 0.0, 1.0), (1.0, 0.0, 1.0))]
    steps = max(len(x) for x in runs)
    return plans, np.stack([np.concatenate([x, np.repeat(x[-1:], steps - len(x), axis=0)]) for x in runs], axis=1)


@pytest.mark.parametrize("block", [1, 7, 16])
def test_the_compiled_scan_resumes_a_visit_and_passes_ramp_points_as_the_array_rules_do(block):
    plans, xy = pushed_back_and_ramped()
    compiled, got = track(Arrivals, plans, xy, block)
    reference, want = track(ArrayArrivals, plans, xy, block)
    assert got == want
    assert compiled.arrive == reference.arrive and compiled.depart == reference.depart
    assert got[0].vertex_times_s[2] == pytest.approx(3.0, abs=2 * DT)  # the pushed-back visit was resumed
    assert got[1].vertex_times_s[5] == pytest.approx(2.14, abs=2 * DT)  # the ramped move's wait was reached
    assert got[2].vertex_times_s[3] == pytest.approx(3.0, abs=2 * DT)  # not handed on while pushed back
    assert all(a.reached_goal for a in got)


def test_the_reference_itself_tells_runs_apart():
    """Negative control: the comparison above can fail (a run with a place missed gives other times)."""
    plans, xy = fleet(np.random.default_rng(1), 6)
    moved = xy.copy()
    moved[:, 1] += 0.2  # robot r1 runs 20 cm off its path: its places are crossed, not visited
    assert track(Arrivals, plans, moved, 16)[1] != track(ArrayArrivals, plans, xy, 16)[1]
