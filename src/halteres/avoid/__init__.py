"""Closed-loop obstacle avoidance from optic flow, with and without derotation."""
