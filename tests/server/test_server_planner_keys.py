"""CreatePlanner over the wire sets every PlannerConfig key; bad values are refused and change nothing."""

import pytest
from server_scene import SMALL_YAML, START, assert_same, scene_cloud, snapshot

from genmos.client.errors import InvalidArgumentError

NEW_KEYS = {"min_sims": 32, "check_sims": 16, "stop_stable": 3, "stop_gap": 0.25, "move_to": "all",
            "look_directions": 5, "find_needs_detection": False, "rollout_policy": "target", "mr_levels": [0, 2]}


@pytest.fixture()
def agent(client):
    client.create_agent("pk", SMALL_YAML)
    client.update_search_region("pk", scene_cloud(), START)
    return "pk"


def test_every_planner_key_reaches_the_agent(server, client, agent):
    srv, _ = server
    assert client.create_planner(agent, type="mr-pouct", num_sims=64, **NEW_KEYS) == "mr-pouct"
    pc = srv.registry.get(agent).config.planner
    got = {k: getattr(pc, k) for k in NEW_KEYS}
    assert got == {**NEW_KEYS, "mr_levels": (0, 2)}
    assert (pc.type, pc.num_sims) == ("mr-pouct", 64)
    # keys left out keep the config's values (here the defaults), not the previous call's
    client.create_planner(agent, type="pouct")
    pc = srv.registry.get(agent).config.planner
    assert (pc.move_to, pc.look_directions, pc.rollout_policy) == ("all", 5, "target")


@pytest.mark.parametrize("bad, match", [
    ({"look_directions": 0}, "look_directions"),
    ({"stop_gap": 1000.0}, "stop_gap"),
    ({"mr_levels": [1, 1]}, "mr_levels"),
    ({"mr_levels": [9]}, "mr_levels"),
    ({"check_sims": 0}, "check_sims"),
])
def test_bad_planner_keys_are_refused_and_change_nothing(server, client, agent, bad, match):
    srv, _ = server
    client.create_planner(agent)
    client.process_observation(agent, START)
    before = snapshot(client, agent, srv)
    with pytest.raises(InvalidArgumentError, match=match):
        client.create_planner(agent, **bad)
    assert_same(before, snapshot(client, agent, srv))


def test_client_refuses_unknown_enum_names_before_sending(client, agent):
    with pytest.raises(ValueError, match="move_to"):
        client.create_planner(agent, move_to="nearest")
    with pytest.raises(ValueError, match="unknown planner parameters"):
        client.create_planner(agent, mr_level=[0])
