"""``catviz drive``: closed-loop trials in catworld (render, model, planner, move)."""
