"""Fleet timing and resolution: schedules, continuous-time conflicts, SIPP corrections, plan_fleet."""

from __future__ import annotations

from planner.fleet.scheduler import UnresolvableConflictError, plan_fleet

__all__ = ["UnresolvableConflictError", "plan_fleet"]
