"""``swarm image build``: the project's container images, without a registry."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> None:
    from swarm.image import IMAGE_TAG

    p = sub.add_parser("image", help="build the container images (no registry needed)",
                       description="build: the base image (a Debian root file system by "
                       "debootstrap, unless --base names one) and the project image from "
                       "the Dockerfile, for compose.yaml. Podman here needs "
                       "CONTAINERS_CONF=podman/containers.conf (docs/operations.md).")
    p.add_argument("action", choices=("build",))
    p.add_argument("--engine", default="podman", choices=("podman", "docker"),
                   help="the container engine (default podman)")
    p.add_argument("--base", default=None, metavar="IMAGE",
                   help="a base image with Python 3.11 (e.g. python:3.11-slim from a "
                   "registry); default: make one with debootstrap")
    p.add_argument("--tag", default=IMAGE_TAG, help=f"the project image (default {IMAGE_TAG})")
    p.add_argument("--mirror", default="http://deb.debian.org/debian",
                   help="the Debian mirror debootstrap reads")
    p.add_argument("--context", default=None, metavar="DIR",
                   help="the checkout to build (default: this install's)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from swarm.image import ImagePlan, build_images

    extra = {} if args.context is None else {"context": Path(args.context)}
    build_images(ImagePlan(engine=args.engine, base=args.base, tag=args.tag,
                           mirror=args.mirror, **extra))
    return 0
