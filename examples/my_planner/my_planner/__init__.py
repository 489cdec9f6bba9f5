"""A skidpad planner for fsactors, in its own package (the tutorial's example)."""
