"""An example planner package for jet-mj (examples/my_planner)."""
