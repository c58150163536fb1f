"""``python -m aerobridge.missions.receiver_main --config FILE``: the receiver mission on its own.

What ``aerobridge receiver request`` will call (``service.run_receiver_request``); until that
command is wired to the mission, the simulator and the end-to-end test start this instead.
Exit code 0 delivered, 3 rejected, 1 otherwise, 2 bad config.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path

from aerobridge.cli.common import load_config_or_exit, setup_logging
from aerobridge.flight.errors import FlightError
from aerobridge.hw.errors import PayloadError
from aerobridge.link.errors import LinkError
from aerobridge.missions.service import EXIT_FAILED, run_receiver_request


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="aerobridge-receiver-mission")
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--wind", type=float, default=0.0, help="Wind estimate reported, m/s")
    args, _unknown = parser.parse_known_args(argv)  # tolerate the CLI's --position, --heading
    cfg = load_config_or_exit(args.config)
    setup_logging(cfg, "receiver")
    try:
        return asyncio.run(run_receiver_request(cfg, args.wind))
    except (FlightError, PayloadError, LinkError) as err:
        sys.stderr.write(f"error: {type(err).__name__}: {err}\n")
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
