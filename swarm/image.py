"""The project's container images without a registry (``swarm image build``).

* **The base image**: a Debian root file system made by ``debootstrap`` from Debian's
  package mirror (Python 3.11 with venv and headers, a C compiler, CA certificates),
  imported into the engine as ``BASE_TAG``. It is labelled with a digest of what made it
  (suite, mirror, packages), and made again only when that changes.
* **The project image**: the repository's ``Dockerfile`` with ``--build-arg BASE=`` that
  image (or any other: the official ``python:3.11-slim`` where a registry is reachable),
  tagged ``bifurcating-swarm:latest``. The engine's layer cache keeps the dependencies'
  layer until ``pyproject.toml`` changes. The host's CA bundle goes to pip as the build
  secret ``pip_cert``, so a build behind a TLS-inspecting proxy reaches the package index as
  the host's pip does.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from swarm_protocol.validate import ParameterError

__all__ = ["BASE_TAG", "IMAGE_TAG", "ImagePlan", "build_images", "ca_bundle"]

BASE_TAG = "localhost/bifurcating-swarm-base:bookworm"
IMAGE_TAG = "bifurcating-swarm:latest"
#: what the base image holds (the Dockerfile's needs: python3 -m venv, Python.h, gcc)
BASE_PACKAGES = ("python3", "python3-venv", "python3-dev", "gcc", "libc6-dev",
                 "ca-certificates")
DIGEST_LABEL = "io.bifurcating-swarm.base-digest"
ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class ImagePlan:
    """What ``swarm image build`` makes: with ``engine`` (podman or docker), the project
    image ``tag`` on ``base`` (None: the debootstrapped Debian ``suite`` from ``mirror``)."""

    engine: str = "podman"
    base: str | None = None
    tag: str = IMAGE_TAG
    suite: str = "bookworm"
    mirror: str = "http://deb.debian.org/debian"
    context: Path = ROOT

    def base_digest(self) -> str:
        what = "\n".join([self.suite, self.mirror, *BASE_PACKAGES])
        return hashlib.sha256(what.encode()).hexdigest()[:16]


def ca_bundle() -> Path | None:
    """The CA bundle the host's pip trusts (PIP_CERT, REQUESTS_CA_BUNDLE, SSL_CERT_FILE, or
    the system's), None if there is none."""
    for var in ("PIP_CERT", "REQUESTS_CA_BUNDLE", "SSL_CERT_FILE"):
        if os.environ.get(var) and Path(os.environ[var]).is_file():
            return Path(os.environ[var])
    system = Path("/etc/ssl/certs/ca-certificates.crt")
    return system if system.is_file() else None


def _run(cmd: list[str], what: str, quiet: bool = False) -> str:
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise ParameterError(what, f"{cmd[0]} is not installed") from None
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise ParameterError(what, f"{' '.join(cmd[:3])} ... failed: {tail[0][:200]}")
    if not quiet:
        print(f"swarm image: {what}: done", file=sys.stderr, flush=True)
    return proc.stdout


def _base_is_current(plan: ImagePlan) -> bool:
    proc = subprocess.run([plan.engine, "image", "inspect", "--format",
                           f'{{{{ index .Config.Labels "{DIGEST_LABEL}" }}}}', BASE_TAG],
                          capture_output=True, text=True, check=False)
    return proc.returncode == 0 and proc.stdout.strip() == plan.base_digest()


def _make_base(plan: ImagePlan) -> None:
    if shutil.which("debootstrap") is None:
        raise ParameterError("debootstrap", "is not installed (apt-get install debootstrap), "
                             "or give a base image: --base python:3.11-slim")
    if os.geteuid() != 0:
        raise ParameterError("debootstrap", "needs root to make the base image's file system")
    with tempfile.TemporaryDirectory(prefix="swarm-base-") as tmp:
        rootfs = Path(tmp) / "rootfs"
        print(f"swarm image: debootstrap {plan.suite} from {plan.mirror} (a few minutes)",
              file=sys.stderr, flush=True)
        _run(["debootstrap", "--variant=minbase", f"--include={','.join(BASE_PACKAGES)}",
              plan.suite, str(rootfs), plan.mirror], "debootstrap")
        tar = Path(tmp) / "rootfs.tar"
        _run(["tar", "-C", str(rootfs), "--numeric-owner", "-cf", str(tar), "."], "tar",
             quiet=True)
        _run([plan.engine, "import", "--change", f"LABEL {DIGEST_LABEL}={plan.base_digest()}",
              "--change", 'CMD ["/bin/bash"]', str(tar), BASE_TAG],
             f"base image {BASE_TAG}")


def build_images(plan: ImagePlan) -> str:
    """Make the base image if it is missing or stale (``plan.base`` None), then the project
    image; returns the project image's tag. ParameterError (one line) naming what failed."""
    if not (plan.context / "Dockerfile").is_file():
        raise ParameterError("--context", f"{str(plan.context)[:200]} holds no Dockerfile "
                             "(give the checkout to build)")
    if shutil.which(plan.engine) is None:
        raise ParameterError("--engine", f"{plan.engine} is not installed")
    base = plan.base
    if base is None:
        if _base_is_current(plan):
            print(f"swarm image: base image {BASE_TAG} is current", file=sys.stderr)
        else:
            _make_base(plan)
        base = BASE_TAG
    cmd = [plan.engine, "build", "--build-arg", f"BASE={base}", "-t", plan.tag]
    ca = ca_bundle()
    if ca is not None:
        cmd += ["--secret", f"id=pip_cert,src={ca}"]
    _run([*cmd, str(plan.context)], f"project image {plan.tag} on {base}")
    return plan.tag
