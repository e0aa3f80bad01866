"""The agent part of a checkpoint: a core agent to named byte sections and back (numpy + pickle, no gRPC).

Runs where the agent lives (the server process with the inline backend, the agent's
worker process otherwise), so only bytes cross a process boundary.
:func:`agent_sections` gives ``(meta, sections)``: ``meta`` the JSON-able part (the
agent's class, one of ``genmos.planner``'s, its config, planner config, object ids), ``sections`` ``{"belief:<id>":
OctreeBelief.to_bytes(), "agent": pickle}`` where the pickle holds the rest of the
agent's ``__dict__`` (occupancy without its derived caches, pose, found ids, view
graph, numpy generator state, counters) and the planned action in flight (its tree
action dropped). :func:`agent_from_sections` rebuilds the agent (a fresh planner drawn
from the restored generator, empty visibility cache) and that planned action; it
unpickles with :class:`AgentUnpickler`, which loads only the classes an agent state
is made of.
"""

from __future__ import annotations

import copy
import dataclasses
import io
import pickle
from typing import ClassVar

from genmos.config import AgentConfig, PlannerConfig

# agent attributes kept out of the pickled remainder (stored otherwise, or derived)
NOT_PICKLED = ("planner", "problem", "config", "reward", "_planner_config", "beliefs", "_vis_cache", "_paths")


class AgentUnpickler(pickle.Unpickler):
    """Loads only the classes a search agent's state is made of (no arbitrary callables)."""

    _ALLOWED: ClassVar[frozenset] = frozenset({
        ("builtins", "set"), ("builtins", "frozenset"), ("builtins", "bytearray"), ("builtins", "complex"),
        ("numpy", "dtype"), ("numpy", "ndarray"), ("numpy._core.numeric", "_frombuffer"),
        ("numpy.core.numeric", "_frombuffer"), ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy.random._pickle", "__bit_generator_ctor"), ("numpy.random._pickle", "__generator_ctor"),
        ("numpy.random._pcg64", "PCG64"), ("numpy.random.bit_generator", "SeedSequence"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
    })
    _PACKAGES = ("genmos.octree.", "genmos.planner.")

    def find_class(self, module, name):
        if (module, name) in self._ALLOWED:
            return super().find_class(module, name)
        if module.startswith(self._PACKAGES):
            obj = super().find_class(module, name)
            if isinstance(obj, type):
                return obj
        raise pickle.UnpicklingError(f"checkpoint names {module}.{name}, which an agent state never holds")


def agent_sections(agent, planned=None) -> tuple[dict, dict[str, bytes]]:
    """``(meta, sections)`` of ``agent`` and the planned action in flight (module doc)."""
    sections = {"belief:" + oid: belief.to_bytes() for oid, belief in agent.beliefs.items()}
    state = {k: v for k, v in agent.__dict__.items() if k not in NOT_PICKLED}
    occupancy = copy.copy(agent.occupancy)
    occupancy._cache = {}  # derived (solid/inflated grids, the ray-casting scene)
    state["occupancy"] = occupancy
    if planned is not None:
        planned = dataclasses.replace(planned, action=None)  # the tree's action object is derived
    sections["agent"] = pickle.dumps({"state": state, "planned": planned}, protocol=5)
    meta = {
        "class": f"{type(agent).__module__}.{type(agent).__qualname__}",
        "config": agent.config.model_dump(mode="json"),
        "planner": None if agent._planner_config is None else agent._planner_config.model_dump(mode="json"),
        "objects": list(agent.beliefs),
    }
    return meta, sections


def planned_from_sections(sections) -> object:
    """The planned action in flight stored in ``sections`` (None when none was)."""
    return AgentUnpickler(io.BytesIO(sections["agent"])).load()["planned"]


def agent_from_sections(meta: dict, sections):
    """``(agent, planned)`` rebuilt from :func:`agent_sections`' output (``sections`` maps names to bytes)."""
    from genmos.octree.belief import OctreeBelief
    from genmos.planner.agent import SearchAgent
    from genmos.planner.planners import make_planner

    saved = AgentUnpickler(io.BytesIO(sections["agent"])).load()
    cls = SearchAgent
    if meta.get("class", "genmos.planner.agent.SearchAgent") != "genmos.planner.agent.SearchAgent":
        module, name = meta["class"].rsplit(".", 1)
        cls = AgentUnpickler(io.BytesIO(b"")).find_class(module, name)  # genmos.planner classes only
    agent = cls.__new__(cls)
    agent.__dict__.update(saved["state"])
    agent.config = AgentConfig.model_validate(meta["config"])
    agent.reward = agent.config.reward
    agent.beliefs = {oid: OctreeBelief.from_bytes(sections["belief:" + oid]) for oid in meta["objects"]}
    agent._vis_cache = {}
    agent._paths = None
    agent.problem = None
    agent.planner = None
    agent._planner_config = None
    if meta["planner"] is not None:
        agent._planner_config = PlannerConfig.model_validate(meta["planner"])
        agent.planner = make_planner(agent._planner_config, agent.rng)
    return agent, saved["planned"]
