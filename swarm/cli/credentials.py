"""``swarm credentials make DIR``: credentials for a swarm across hosts or in compose."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from swarm_protocol.validate import ParameterError


def add_parser(sub) -> None:
    p = sub.add_parser("credentials", help="credentials for a swarm across hosts or in compose",
                       description="make DIR --agents N: a fresh password for the world, the "
                       "ground station, the launcher and agents 0..N-1, one file each (0600, "
                       "in a 0700 folder), the router's users dictionary and access-control "
                       "list. Give each host only the files its processes use: the router "
                       "DIR/users and DIR/acl.json, the world DIR/world, agent K DIR/agent-K.")
    p.add_argument("action", choices=("make",))
    p.add_argument("folder", metavar="DIR")
    p.add_argument("--agents", type=int, required=True, metavar="N",
                   help="agent ids 0..N-1 get credentials")
    p.add_argument("--swarm", default="default", help="swarm name (key prefix)")
    p.add_argument("--force", action="store_true", help="replace credentials already in DIR")
    p.add_argument("--compose", metavar="FILE", default=None,
                   help="also write FILE: compose.yaml's agents, a service each with its "
                   "own credential as a secret (docker compose -f compose.yaml -f FILE up), "
                   "and DIR/zenohd.json5, the router's configuration there")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from swarm.credentials import make_credentials
    from swarm_protocol.access import USERS_FILE
    from swarm_protocol.keys import Keys

    folder = Path(args.folder)
    if args.agents < 1:
        raise ParameterError("--agents", f"{args.agents}: at least 1")
    if (folder / USERS_FILE).exists() and not args.force:
        raise ParameterError(args.folder, "already holds credentials (--force replaces "
                             "them, and every process must then be given the new ones)")
    made = make_credentials(folder, Keys(args.swarm), range(args.agents))
    if args.compose:
        import json

        from swarm.credentials import (
            ROUTER_CONFIG,
            compose_agents,
            compose_router,
            write_private,
        )

        write_private(folder / ROUTER_CONFIG, compose_router(Keys(args.swarm),
                                                             range(args.agents)))
        Path(args.compose).write_text(
            "# made by swarm credentials make: one service per agent, each with its own "
            "secret\n" + json.dumps(compose_agents(range(args.agents)), indent=2) + "\n",
            encoding="utf-8")
    print(f"swarm credentials: {len(made) - 2} users for swarm {args.swarm!r} in {folder}: "
          f"router --credentials (users, acl.json{', zenohd.json5' if args.compose else ''}), "
          f"world, gs, launcher, agent-0..agent-{args.agents - 1}", file=sys.stderr)
    return 0
