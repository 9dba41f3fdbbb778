"""Scripted privileged-state experts that solve the tasks (they make the demonstrations)."""

from evla_sim.experts.pick_place import ExpertParams, PickPlaceExpert

__all__ = ["ExpertParams", "PickPlaceExpert"]
