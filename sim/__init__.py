"""Simulator: the fleet plan driven by differential-drive robots in PyBullet physics, checked, and rendered."""
