"""Shared by the tests: the package on the path, whether iceoryx2 is installed."""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
PACKAGE_ROOT = os.path.dirname(HERE)
if PACKAGE_ROOT not in sys.path:
    sys.path.insert(0, PACKAGE_ROOT)
if HERE not in sys.path:
    sys.path.insert(0, HERE)

try:
    import iceoryx2  # noqa: F401

    HAVE_IOX = True
except ImportError:
    HAVE_IOX = False


def subprocess_env():
    """The environment of a subprocess that imports this checkout's package."""
    env = dict(os.environ)
    env["PYTHONPATH"] = PACKAGE_ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env
