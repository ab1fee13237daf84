# The project's image for compose.yaml: the `swarm` CLI and its dependencies (rerun's CLI
# and web viewer come with rerun-sdk), in a virtual environment at /opt/swarm.
#
# BASE: any Debian-based image with Python 3.11 and venv. The default is the official
# python image; where no registry is reachable, `swarm image build` makes a Debian root file
# system with debootstrap and passes it here (docs/operations.md). A build secret `pip_cert`
# (a CA bundle) is given to pip where the host's TLS goes through its own authority.
ARG BASE=python:3.11-slim
FROM ${BASE}
WORKDIR /app
ENV PATH=/opt/swarm/bin:$PATH PYTHONUNBUFFERED=1
# the dependencies first, in their own layer: reused until pyproject.toml changes
COPY pyproject.toml ./
RUN --mount=type=secret,id=pip_cert \
    python3 -m venv /opt/swarm \
    && python3 -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
    && PIP_CERT=$( [ -s /run/secrets/pip_cert ] && echo /run/secrets/pip_cert ) \
       pip install --no-cache-dir -r /tmp/requirements.txt
COPY setup.py README.md ./
COPY agent ./agent
COPY world ./world
COPY ground_station ./ground_station
COPY engine ./engine
COPY swarm ./swarm
COPY swarm_protocol ./swarm_protocol
COPY scenarios ./scenarios
COPY missions ./missions
# a C compiler for the compiled modules (setup.py: _world_dynamics and _agent_dense,
# required; _agent_native, optional), installed for the build where the base has none
RUN --mount=type=secret,id=pip_cert \
    if command -v gcc > /dev/null; then added=""; else added="gcc libc6-dev"; \
        apt-get update && apt-get install -y --no-install-recommends $added; fi \
    && PIP_CERT=$( [ -s /run/secrets/pip_cert ] && echo /run/secrets/pip_cert ) \
       pip install --no-cache-dir --no-deps . \
    && if [ -n "$added" ]; then apt-get purge -y --auto-remove $added \
        && rm -rf /var/lib/apt/lists/*; fi \
    && python -c "import _world_dynamics, _agent_dense, _agent_native" && mkdir -p /runs
CMD ["swarm", "--help"]
