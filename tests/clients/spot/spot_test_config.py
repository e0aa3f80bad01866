"""The agent config and the ``spot:`` section the Spot tests run with (the fake's world)."""

from __future__ import annotations

from fake_spot import NCB_MODEL, NCB_SERVICE, FakeSpot

# The fake's world: target "cat" (model label "toy_cat") on table_b, left of the start view.
AGENT_YAML = """
search_region: {octree_size: 16, res: 0.2, region_size: [3.2, 3.2, 1.6], center: [0.4, 0.6, 0.8]}
objects: [{id: cat, size: 0.2}]
detectors:
  cat: {fov_deg: 60, aspect: 1.333, near: 0.2, far: 2.0, true_positive: 0.95, false_positive: 0.01}
view_graph: {num_nodes: 8, sep: 0.4, num_candidates: 120, reach_min: [-1.0, -0.8, 0.6], reach_max: [1.8, 2.0, 1.3]}
planner: {type: pouct, num_sims: 60, max_depth: 4}
seed: 3
"""


def spot_section(fake: FakeSpot, **extra) -> str:
    """The ``spot:`` section pointing at the fake (its port and test CA), fast feedback polling."""
    lines = [
        "spot:",
        "  robot_id: spot-test",
        f"  port: {fake.port}",
        f"  ca_cert: {fake.ca_path}",
        "  power_on: true",
        "  stop_retry_s: 20.0",
        f"  detector: {{service: {NCB_SERVICE}, model: {NCB_MODEL}, labels: {{toy_cat: cat}}}}",
        "  motion: {feedback_interval_s: 0.01, move_timeout_s: 10.0}",
    ]
    lines += [f"  {k}: {v}" for k, v in extra.items()]
    return "\n".join(lines) + "\n"
