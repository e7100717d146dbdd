"""Columba agents in Python: fly the UAVs of a Columba run over iceoryx2 shared memory.

- :func:`serve` runs a controller for one agent's UAVs (needs the ``iceoryx2`` package);
- :mod:`columba_agent.wire` mirrors every payload with ``ctypes`` (no iceoryx2 needed);
- :mod:`columba_agent.layout` prints the mirrors' layouts (``python -m columba_agent.layout``);
- :mod:`columba_agent.info` reads the run's info blackboard;
- :mod:`columba_agent.demo` is an example controller (``python -m columba_agent.demo``).

See docs/python.md.
"""
from .agent import (
    AgentError,
    AgentLost,
    Force,
    HelloRefused,
    HostGone,
    PortsTaken,
    Rejection,
    Setpoints,
    ViewRef,
    serve,
)
from .wire import WIRE_VERSION

__version__ = "0.1.0"

__all__ = [
    "AgentError",
    "AgentLost",
    "Force",
    "HelloRefused",
    "HostGone",
    "PortsTaken",
    "Rejection",
    "Setpoints",
    "ViewRef",
    "WIRE_VERSION",
    "serve",
]
