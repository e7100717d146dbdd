"""The errors of the agent package: each says in a sentence why."""


class AgentError(RuntimeError):
    """The agent cannot start or go on; the message says why."""


class InfoError(AgentError):
    """The run's info blackboard cannot be read (no host, or a host of another protocol);
    ``kind`` is iceoryx2's name for the failure (``DoesNotExist``, ...), if any."""

    def __init__(self, message: str, kind: str = ""):
        super().__init__(message)
        self.kind = kind
