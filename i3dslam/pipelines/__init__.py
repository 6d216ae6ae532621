"""Recipes: the stage functions called in a row (the demo, benchmark harnesses)."""
