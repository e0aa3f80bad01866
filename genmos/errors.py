"""Typed exceptions of the GenMOS core (no gRPC here).

The server maps each class to one gRPC status code in ``genmos/server/errors.py``;
anything that is not a :class:`GenMOSError` is an internal error. Every error
is raised *before* any state is modified, so a rejected request leaves the
agent exactly as it was.
"""


class GenMOSError(Exception):
    """Base class of every error the core raises on purpose."""


# --- bad input (INVALID_ARGUMENT) -------------------------------------------------
class InvalidInputError(GenMOSError, ValueError):
    """An argument is malformed or out of range; the message names it."""


class InvalidConfigError(InvalidInputError):
    """The agent or planner configuration does not validate (names the key)."""


class InvalidPointCloudError(InvalidInputError):
    """A point cloud is empty, has the wrong shape/size, or holds no finite point."""


class InvalidPoseError(InvalidInputError):
    """A pose has NaN/inf entries or a quaternion that is not unit length."""


class InvalidKeyError(InvalidInputError):
    """Integer grid keys are out of range for the octree level asked."""


class UnknownObjectError(InvalidInputError):
    """A detection or request names an object id that the agent does not search for."""


# --- lookups (NOT_FOUND) / conflicts (ALREADY_EXISTS) ------------------------------
class UnknownAgentError(GenMOSError, KeyError):
    """No agent is registered under this robot_id."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else "unknown agent"


class AgentExistsError(GenMOSError):
    """An agent with this robot_id already exists."""


# --- wrong order of calls (FAILED_PRECONDITION) -----------------------------------
class PreconditionError(GenMOSError):
    """The call is valid but not in the agent's current lifecycle state."""


class AgentNotReadyError(PreconditionError):
    """The agent has no search region yet (call UpdateSearchRegion first)."""


class PlannerNotSetError(PreconditionError):
    """PlanAction before CreatePlanner."""


class ActionInFlightError(PreconditionError):
    """A planned action has not been reported finished or aborted yet."""


class StaleActionError(PreconditionError):
    """An observation names an action id that is not the action in flight."""


class SearchFinishedError(PreconditionError):
    """Every target is already found: there is nothing left to plan."""


# --- limits (RESOURCE_EXHAUSTED) --------------------------------------------------
class ResourceLimitError(GenMOSError):
    """A request exceeds a configured size limit."""
