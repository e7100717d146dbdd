"""``python -m columba_agent.runinfo --run RUN [--agent A]``: prints what run RUN's info
blackboard holds (the run's facts and each agent's entry: status, the incarnation a hello must
carry, the last verdict and the last rejected command) as JSON."""
from __future__ import annotations

import argparse
import json
import sys

from .info import InfoError, read


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m columba_agent.runinfo", description=__doc__.split(":", 1)[1].strip())
    p.add_argument("--run", required=True, help="the run id (`columba host` prints it)")
    p.add_argument("--agent", type=int, help="only this agent's entry")
    p.add_argument("--timeout", type=float, default=5.0, help="how long to wait for the host (s)")
    args = p.parse_args(argv)
    try:
        print(json.dumps(read(args.run, args.timeout, args.agent), indent=1))
    except (InfoError, OSError, ValueError) as e:
        print(f"columba-agent: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
