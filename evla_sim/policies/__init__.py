"""Policy recipes (the files in the repository's ``policies/`` folder) and the code that builds a
runnable policy from one. Today: the scripted expert; learned E-VLA policies follow."""

from evla_sim.policies.recipes import PolicyRecipe, available_recipes, load_recipe, make_policy

__all__ = ["PolicyRecipe", "available_recipes", "load_recipe", "make_policy"]
